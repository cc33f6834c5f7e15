// Invariances the answer must keep: the scene's size and position (form factors are
// dimensionless, so with emissive surfaces only the irradiance of every texel is unchanged) and
// the emitters' strength (radiosity is linear in the emission).
#include <gtest/gtest.h>

#include <cmath>
#include <map>
#include <tuple>

#include "stability_support.h"

namespace radbake::test {
namespace {

// A Cornell-like box of side 1 scaled by `scale` and moved by `offset`: coloured side walls, a
// lamp just under the ceiling and a block on the floor. Lengths are multiples of 1/16, so the
// vertices stay exact in glTF's float positions even 1e5 from the origin.
SceneBuilder cornell_like(double scale, Vec3 offset, double emissive_strength = 1) {
  SceneBuilder b;
  const int white = b.add_material({.name = "white", .base_color = {0.73, 0.71, 0.68}});
  const int red = b.add_material({.name = "red", .base_color = {0.63, 0.065, 0.05}});
  const int green = b.add_material({.name = "green", .base_color = {0.14, 0.45, 0.09}});
  const int lamp = b.add_material({.name = "lamp", .base_color = {0.78, 0.78, 0.78}, .emissive = {1, 0.8, 0.6},
                                   .emissive_strength = 8 * emissive_strength});
  const auto at = [&](Vec3 p) { return offset + p * scale; };
  const auto quad = [&](Vec3 corner, Vec3 u, Vec3 v, int material) { b.add_quad(at(corner), u * scale, v * scale, material); };
  quad({0, 0, 0}, {0, 0, 1}, {1, 0, 0}, white);    // floor
  quad({0, 1, 0}, {1, 0, 0}, {0, 0, 1}, white);    // ceiling
  quad({0, 0, 1}, {0, 1, 0}, {1, 0, 0}, white);    // back wall z = 1, facing -z
  quad({0, 0, 0}, {0, 1, 0}, {0, 0, 1}, red);      // x = 0, facing +x
  quad({1, 0, 0}, {0, 0, 1}, {0, 1, 0}, green);    // x = 1, facing -x
  quad({0.375, 0.9375, 0.375}, {0.25, 0, 0}, {0, 0, 0.25}, lamp);  // facing down
  // The block: four sides and a top, facing out.
  const Vec3 lo{0.5625, 0, 0.25}, d{0.25, 0.375, 0.25};
  quad(lo + Vec3{0, d.y, 0}, {0, 0, d.z}, {d.x, 0, 0}, white);
  quad(lo, {0, d.y, 0}, {d.x, 0, 0}, white);
  quad(lo + Vec3{0, 0, d.z}, {d.x, 0, 0}, {0, d.y, 0}, white);
  quad(lo, {0, 0, d.z}, {0, d.y, 0}, white);
  quad(lo + Vec3{d.x, 0, 0}, {0, d.y, 0}, {0, 0, d.z}, white);
  return b;
}

// Same atlas at every scale: the density scales inversely. 512-pixel maps and 13 texels/m: see
// SizeAndPositionDoNotChangeTheAnswer.
std::vector<std::string> cornell_settings(double scale, double texels_per_meter = 13) {
  return {"lightmap.resolution=64", "lightmap.texels_per_meter=" + std::to_string(texels_per_meter / scale), "solver.stop_residual=1e-2",
          "solver.patch_size=2", "gpu.batch=32", "gpu.visibility_resolution=512"};
}

// Area-weighted mean irradiance (red) per surface, a surface being the texels of one
// reflectance and one normal direction: independent of where the atlas puts texel borders, which
// float rounding of the scaled vertices moves (at 1e-3 a 12-texel chart becomes 12.0000003 and
// takes 13).
std::map<std::tuple<int, int, int, int>, double> surface_means(const SteppedBake& bake) {
  const Solution s = bake.state();
  const Elements& e = bake.elements();
  std::map<std::tuple<int, int, int, int>, std::pair<double, double>> sums;  // power, area
  for (std::size_t i = 0; i < e.size(); ++i) {
    const auto key = std::make_tuple(static_cast<int>(std::lround(e.reflectance_r[i] * 100)), static_cast<int>(std::lround(e.normal_x[i])),
                                     static_cast<int>(std::lround(e.normal_y[i])), static_cast<int>(std::lround(e.normal_z[i])));
    sums[key].first += s.irradiance[3 * i] * e.area[i];
    sums[key].second += e.area[i];
  }
  std::map<std::tuple<int, int, int, int>, double> means;
  for (const auto& [key, sum] : sums) means[key] = sum.first / sum.second;
  return means;
}

struct Comparison {
  double worst_surface = 0;   // largest relative difference of a surface's mean H
  double absorbed_ratio = 0;  // absorbed power / the unit box's, over scale^2 x h_scale
};

Comparison compare(const SteppedBake& unit, const SteppedBake& other, double scale, double h_scale = 1) {
  Comparison c;
  const auto expected = surface_means(unit), got = surface_means(other);
  EXPECT_EQ(expected.size(), got.size());
  for (const auto& [key, value] : expected) {
    const auto found = got.find(key);
    if (found == got.end()) {
      ADD_FAILURE() << "a surface is missing";
      continue;
    }
    c.worst_surface = std::max(c.worst_surface, std::abs(found->second / h_scale / value - 1));
  }
  c.absorbed_ratio = other.energy().absorbed / unit.energy().absorbed / (scale * scale * h_scale);
  return c;
}

class Scale : public BackendTest {};

TEST_P(Scale, SizeAndPositionDoNotChangeTheAnswer) {
  SteppedBake unit(backend(), cornell_like(1, {0, 0, 0}), cornell_settings(1));
  ASSERT_TRUE(unit.run(1e-2, 2000));
  ASSERT_TRUE(solution_finite(unit.state()));
  // The issue asks for 1% everywhere; both backends keep it. Measured worst surface-mean
  // differences (reference, vulkan): millimetre 1.8e-5, 2.0e-4; ten_km 2.0e-6, 2.4e-4; far
  // 1.8e-11, 7.0e-5; far_ten_km 2.0e-6, 2.1e-4. What it took:
  // - the atlas gives a side of 3.0000001 texels (float vertices of the millimetre box) 4
  //   texels, not 5 (chart_texels in atlas.cpp): before, the millimetre box had another atlas,
  //   another discretisation, 4.2% off on vulkan;
  // - element positions are double and both solvers hand float hardware positions relative to
  //   the scene's centre, with a ray offset relative to the scene's size: before, a 1 m box
  //   1e5 m out had 8 mm float steps and a 4 cm ray offset, 4.2% off on the reference;
  // - 13 texels/m, not 12: with 12 the texel centres of the floor and the lamp lie exactly in
  //   the plane of the block's back face, where visibility is a tie the last float bit decides;
  // - 512-pixel visibility maps: at 256, a receiver within a fraction of a pixel of a
  //   silhouette (the block's top edge seen from a lamp patch) is decided by where the pixel
  //   grid falls, and the last-bit differences of a moved box flip a few such penumbra texels
  //   (far: 1.9% on the block's sides). That is the map's resolution, not a loss of precision.
  struct Case {
    const char* name;
    double scale;
    Vec3 offset;
  };
  for (const Case& variant : {Case{"millimetre", 1e-3, {0, 0, 0}}, Case{"ten_km", 1e4, {0, 0, 0}}, Case{"far", 1, {1e5, 0, 0}},
                              Case{"far_ten_km", 1e4, {1e5, 1e5, 1e5}}}) {
    SCOPED_TRACE(variant.name);
    SteppedBake moved(backend(), cornell_like(variant.scale, variant.offset), cornell_settings(variant.scale));
    ASSERT_TRUE(moved.run(1e-2, 2000));
    ASSERT_TRUE(solution_finite(moved.state()));
    record(std::string(variant.name) + "_elements", static_cast<double>(moved.elements().size()));
    const Comparison c = compare(unit, moved, variant.scale);
    record(std::string(variant.name) + "_worst_surface", c.worst_surface);
    record(std::string(variant.name) + "_absorbed_ratio", c.absorbed_ratio);
    EXPECT_LT(c.worst_surface, 0.01);
    EXPECT_NEAR(c.absorbed_ratio, 1, 0.01);
  }
}

TEST_P(Scale, EmissionFromOneMillionthToAMillionIsLinear) {
  // Texel shooters converged to 1e-4: the answer is then the linear system's, whatever the order
  // of shots (the vulkan backend ranks float unshot powers, and scaling them by a factor that is
  // not a power of two flips near-ties). With 2 x 2 patches the converged answer itself depends
  // on the order, within the patches' own error: the same test with solver.patch_size=2 gave a
  // worst surface of 1.1e-5, 1.2e-4 and 0.12 on three atlas layouts of the same box (the
  // packing of 2026-12-23 at padding 1 and 2), the order of the first shots flipped. With
  // texel shooters (default padding), worst surface at 1e-6 and 1e6: reference 4.4e-10 and
  // 2.9e-9, vulkan 3.1e-8 and 2.0e-8.
  // 6 texels/m: three bakes to 1e-4 stay within the suite's time.
  std::vector<std::string> settings = cornell_settings(1, 6);
  settings.push_back("solver.patch_size=1");
  SteppedBake unit(backend(), cornell_like(1, {0, 0, 0}), settings);
  ASSERT_TRUE(unit.run(1e-4, 3000));
  for (double strength : {1e-6, 1e6}) {
    SCOPED_TRACE(strength);
    SteppedBake scaled(backend(), cornell_like(1, {0, 0, 0}, strength), settings);
    ASSERT_TRUE(scaled.run(1e-4, 3000));
    ASSERT_TRUE(solution_finite(scaled.state()));
    const Comparison c = compare(unit, scaled, 1, strength);
    const std::string key = strength < 1 ? "micro" : "mega";
    record(key + "_worst_surface", c.worst_surface);
    record(key + "_absorbed_ratio", c.absorbed_ratio);
    EXPECT_LT(c.worst_surface, 1e-4);
    EXPECT_NEAR(c.absorbed_ratio, 1, 1e-4);
  }
}

INSTANTIATE_TEST_SUITE_P(Backends, Scale, ::testing::ValuesIn(kBackends), param_name);

}  // namespace
}  // namespace radbake::test
