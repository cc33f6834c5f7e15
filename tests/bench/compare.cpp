// radbake_compare: bakes one scene on two backends (or two settings) and prints how far apart
// the irradiance is: relative RMS and max over covered texels, and the absorbed power.
//   radbake_compare SCENE [--set k=v ...] [--a k=v ...] [--b k=v ...]
// --set applies to both bakes, --a to the first (default backend reference), --b to the second
// (default backend vulkan).
#include <algorithm>
#include <cmath>
#include <cstdio>

#include <CLI/CLI.hpp>

#include "bake.h"

int main(int argc, char** argv) {
  CLI::App app{"Compare two bakes of one scene"};
  std::string scene_path;
  std::vector<std::string> both, only_a, only_b;
  app.add_option("scene", scene_path)->required();
  app.add_option("--set", both);
  app.add_option("--a", only_a);
  app.add_option("--b", only_b);
  std::size_t worst_count = 0;
  app.add_option("--worst", worst_count, "Print the N texels that differ most");
  CLI11_PARSE(app, argc, argv);
  try {
    std::vector<std::string> a = both, b = both;
    a.insert(a.begin(), "solver.backend=reference");
    b.insert(b.begin(), "solver.backend=vulkan");
    a.insert(a.end(), only_a.begin(), only_a.end());
    b.insert(b.end(), only_b.begin(), only_b.end());
    const radbake::Scene scene = radbake::load_scene_file(scene_path);
    const radbake::BakeResult ra = radbake::bake(scene, radbake::parse_settings(a));
    const radbake::BakeResult rb = radbake::bake(scene, radbake::parse_settings(b));
    if (ra.elements.size() != rb.elements.size()) throw std::runtime_error("the two bakes have different texels");
    double sum_sq = 0, sum_ref = 0, worst = 0, mean_ref = 0;
    std::size_t n = 0;
    for (std::size_t i = 0; i < ra.elements.size(); ++i) mean_ref += ra.solution.irradiance[3 * i] + ra.solution.irradiance[3 * i + 1] + ra.solution.irradiance[3 * i + 2];
    mean_ref /= 3.0 * ra.elements.size();
    for (std::size_t i = 0; i < 3 * ra.elements.size(); ++i) {
      const double d = rb.solution.irradiance[i] - ra.solution.irradiance[i];
      sum_sq += d * d, sum_ref += ra.solution.irradiance[i] * ra.solution.irradiance[i], ++n;
      worst = std::max(worst, std::abs(d) / std::max(ra.solution.irradiance[i], 0.1 * mean_ref));
    }
    std::printf("texels %zu  rel_rms %.4f  max_rel %.3f  absorbed a %.6f b %.6f (%.3f%%)  solve a %.1f ms b %.1f ms  shots a %lld b %lld\n",
                ra.elements.size(), std::sqrt(sum_sq / sum_ref), worst, ra.solution.energy.absorbed, rb.solution.energy.absorbed,
                100 * (rb.solution.energy.absorbed / ra.solution.energy.absorbed - 1), ra.timings.solve_ms, rb.timings.solve_ms,
                static_cast<long long>(ra.solution.last.shots), static_cast<long long>(rb.solution.last.shots));
    // The texels that differ most, to see where and why.
    std::vector<std::pair<double, std::size_t>> order;
    for (std::size_t i = 0; i < ra.elements.size(); ++i) {
      const double ha = ra.solution.irradiance[3 * i] + ra.solution.irradiance[3 * i + 1] + ra.solution.irradiance[3 * i + 2];
      const double hb = rb.solution.irradiance[3 * i] + rb.solution.irradiance[3 * i + 1] + rb.solution.irradiance[3 * i + 2];
      order.push_back({std::abs(hb - ha) / std::max(ha, 0.1 * 3 * mean_ref), i});
    }
    std::sort(order.rbegin(), order.rend());
    for (std::size_t k = 0; k < std::min<std::size_t>(order.size(), worst_count); ++k) {
      const std::size_t i = order[k].second;
      const auto& e = ra.elements;
      std::printf("  texel %u at (%.4f %.4f %.4f) n (%.2f %.2f %.2f) area %.2e: a %.4g b %.4g\n", e.texel[i], e.position_x[i],
                  e.position_y[i], e.position_z[i], e.normal_x[i], e.normal_y[i], e.normal_z[i], e.area[i],
                  ra.solution.irradiance[3 * i] + ra.solution.irradiance[3 * i + 1] + ra.solution.irradiance[3 * i + 2],
                  rb.solution.irradiance[3 * i] + rb.solution.irradiance[3 * i + 1] + rb.solution.irradiance[3 * i + 2]);
    }
    return 0;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "error: %s\n", e.what());
    return 1;
  }
}
