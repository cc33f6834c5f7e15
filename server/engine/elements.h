// Texel elements: every lightmap texel a triangle touches is one radiosity element.
//
// Triangles are rasterised conservatively: each triangle is clipped against every texel square
// it overlaps, so a thin or tiny triangle keeps its texels and each texel's world-space area is
// exactly the area of the triangle pieces inside it (the areas sum to the triangle areas).
// An element's position is the area-weighted centroid of its pieces (so it lies on the surface
// even for texels a triangle only grazes), its normal the area-weighted normal, and its
// reflectance and emission the area-weighted material values at the pieces' centroids.
//
// Struct-of-arrays in 32-bit types so a GPU backend uploads the arrays as they are.
#pragma once

#include <array>
#include <cstdint>
#include <string>
#include <vector>

#include "atlas.h"
#include "math.h"
#include "scene.h"
#include "setup_stop.h"

namespace radbake {

struct Elements {
  int atlas_resolution = 0;
  std::vector<std::uint32_t> texel;                 // y * resolution + x, ascending
  // World space, metres; double, so a scene far from the origin keeps its texels where they are
  // (float's step is 8 mm at 1e5 m); the solvers hand float hardware positions relative to the
  // scene's centre.
  std::vector<double> position_x, position_y, position_z;
  std::vector<float> normal_x, normal_y, normal_z;        // unit, front face
  std::vector<float> area;                          // world space, m^2
  std::vector<float> reflectance_r, reflectance_g, reflectance_b;  // rho in [0, 1]
  std::vector<float> emission_r, emission_g, emission_b;           // exitance E, W/m^2
  std::vector<std::uint32_t> triangle;              // scene triangle with the largest piece
  std::vector<std::uint32_t> chart;
  // Two-sided texels (docs/elements.md "Sidedness"). Faces::separate, the default: a doubleSided
  // triangle's texel is two single-sided elements, its front and then its back (normal reversed,
  // chart front_charts + the front's chart), each with its own radiosity, so light that lands on
  // one face never leaves by the other. Faces::shared: one element for both faces, two_sided 1.
  std::vector<std::uint32_t> two_sided;             // 1: one element for both faces (Faces::shared)
  std::vector<std::uint32_t> back;                  // 1: the back face of a separate two-sided texel
  std::uint32_t front_charts = 0;                   // the atlas's charts; back faces' charts come after
  std::size_t uv_degenerate_triangles = 0;          // zero UV area: whole area in one texel
  std::size_t clipped_triangles = 0;                // partly outside [0,1]^2: outside part lost
  double clipped_area = 0;                          // m^2 lost to clipping

  std::size_t size() const { return texel.size(); }
  std::size_t back_count() const;  // back faces: size() - back_count() texels are covered
  Vec3 position(std::size_t i) const { return {position_x[i], position_y[i], position_z[i]}; }
  Vec3 normal(std::size_t i) const { return {normal_x[i], normal_y[i], normal_z[i]}; }
  Vec3 reflectance(std::size_t i) const { return {reflectance_r[i], reflectance_g[i], reflectance_b[i]}; }
  Vec3 emission(std::size_t i) const { return {emission_r[i], emission_g[i], emission_b[i]}; }
};

enum class Faces { separate, shared };
// `stop` is asked per row of each triangle's texels and per 64k texels merged.
Elements build_elements(const Scene& scene, const Atlas& atlas, Faces two_sided_faces = Faces::separate, const SetupStop& stop = {});

// Which element each texel's lightmap value comes from: 1 for the element stored, 0 for the other
// face of a separate two-sided texel. `mode` (lightmap.two_sided): "front", "back", or "auto":
// per chart the face that received more power (`irradiance`, 3 per element), unless that face's
// mean irradiance is under 5% of the brightest face's (then it counts as unlit); the front on a tie.
std::vector<std::uint8_t> stored_faces(const Elements& elements, const std::vector<double>& irradiance, const std::string& mode);

// The part of convex polygon `poly` (atlas texel units: texel (x, y) is [x, x+1] x [y, y+1])
// inside texel (x, y), in place: fewer than three points when they do not overlap. `scratch`
// is working space. The clipping build_elements does, for tools that check an atlas the same way.
void clip_to_texel(std::vector<Vec2>& poly, int x, int y, std::vector<Vec2>& scratch);

// Whether texel (x, y) lies wholly inside triangle `p` (texel units, either winding): its four
// corners strictly on the inner side of every edge, so clipping would keep all of it. The
// packing's footprints skip the clipping there (most texels of a large chart). build_elements
// still clips them: the same speed there (its time is the pieces' memory), and the
// clipped corners' rounding is part of the elements every reference was made with.
bool texel_inside(const std::array<Vec2, 3>& p, int x, int y);

// Whether a bilinear lookup somewhere on triangle `p` (texel units, either winding, degenerate
// allowed) reads texel (x, y) with a weight above zero: some point of the triangle lies less than
// one texel from the texel's centre along both axes. The texels of a chart's lookups are its
// support; the packing keeps two charts' supports apart (chart_packing.h) and the dilation fills
// the support's empty texels from its own chart (outputs.cpp).
bool lookup_reads_texel(const std::array<Vec2, 3>& p, int x, int y);

// Along one axis, the texels whose centres lie less than one texel from [low, high] (texel
// units): x + 0.5 in (low - 1, high + 1), clamped to [lowest, highest]. The only texels
// lookup_reads_texel can accept for a triangle spanning [low, high]; the packer and
// lookup_owners both take their candidates from here, so that they agree on the supports.
struct TexelSpan {
  int first, last;  // empty when first > last
};
TexelSpan lookup_reach(double low, double high, int lowest, int highest);

// Per atlas texel (y * resolution + x), the chart (Atlas::chart) whose bilinear lookups read it:
// kNoChart where none does, kManyCharts where two or more do (never in a generated atlas; a
// scene's own TEXCOORD_1 may pack its charts closer).
constexpr std::int32_t kNoChart = -1, kManyCharts = -2;
std::vector<std::int32_t> lookup_owners(const Atlas& atlas);

}  // namespace radbake
