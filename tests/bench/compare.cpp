// radbake_compare: bakes one scene twice, by default on the reference and then the vulkan
// backend, and prints how far apart the irradiance is: relative RMS and worst texel over all
// texels, the absorbed power, time and shots of each.
//   radbake_compare SCENE [--set k=v ...] [--a k=v ...] [--b k=v ...] [--variant k=v,k=v ...] [--worst N]
// --set applies to every bake, --a to the first, --b to the second; each --variant is one more
// second bake with its settings added to --b's (the first bake is made once).
#include <algorithm>
#include <cmath>
#include <cstdio>

#include <CLI/CLI.hpp>

#include "bake.h"

namespace {

double texel_sum(const radbake::BakeResult& r, std::size_t i) {
  return r.solution.irradiance[3 * i] + r.solution.irradiance[3 * i + 1] + r.solution.irradiance[3 * i + 2];
}

void report(const radbake::BakeResult& a, const radbake::BakeResult& b, std::size_t worst_count) {
  if (a.elements.size() != b.elements.size()) throw std::runtime_error("the two bakes have different texels");
  const std::size_t n = a.elements.size();
  double mean = 0;
  for (std::size_t i = 0; i < n; ++i) mean += texel_sum(a, i);
  mean /= 3.0 * static_cast<double>(n);
  double sum_sq = 0, sum_ref = 0, worst = 0;
  for (std::size_t i = 0; i < 3 * n; ++i) {
    const double d = b.solution.irradiance[i] - a.solution.irradiance[i];
    sum_sq += d * d, sum_ref += a.solution.irradiance[i] * a.solution.irradiance[i];
    worst = std::max(worst, std::abs(d) / std::max(a.solution.irradiance[i], 0.1 * mean));
  }
  std::printf("texels %zu  rel_rms %.4f  max_rel %.3f  absorbed a %.6f b %.6f (%.3f%%)  solve a %.1f ms b %.1f ms  shots a %lld b %lld\n",
              n, std::sqrt(sum_sq / sum_ref), worst, a.solution.energy.absorbed, b.solution.energy.absorbed,
              100 * (b.solution.energy.absorbed / a.solution.energy.absorbed - 1), a.timings.solve_ms, b.timings.solve_ms,
              static_cast<long long>(a.solution.last.shots), static_cast<long long>(b.solution.last.shots));
  // The texels that differ most, to see where and why.
  std::vector<std::pair<double, std::size_t>> order;
  for (std::size_t i = 0; i < n; ++i)
    order.push_back({std::abs(texel_sum(b, i) - texel_sum(a, i)) / std::max(texel_sum(a, i), 0.3 * mean), i});
  std::sort(order.rbegin(), order.rend());
  for (std::size_t k = 0; k < std::min(order.size(), worst_count); ++k) {
    const std::size_t i = order[k].second;
    const auto& e = a.elements;
    std::printf("  texel %u at (%.4f %.4f %.4f) n (%.2f %.2f %.2f) area %.2e: a %.4g b %.4g\n", e.texel[i], e.position_x[i],
                e.position_y[i], e.position_z[i], e.normal_x[i], e.normal_y[i], e.normal_z[i], e.area[i], texel_sum(a, i),
                texel_sum(b, i));
  }
  std::fflush(stdout);
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"Compare two bakes of one scene"};
  std::string scene_path;
  std::vector<std::string> both, only_a, only_b, variants;
  std::size_t worst_count = 0;
  app.add_option("scene", scene_path)->required();
  app.add_option("--set", both, "Setting for every bake");
  app.add_option("--a", only_a, "Setting for the first bake (default solver.backend=reference)");
  app.add_option("--b", only_b, "Setting for the second bake (default solver.backend=vulkan)");
  app.add_option("--variant", variants, "One more second bake: comma-separated k=v added to --b's; repeatable");
  app.add_option("--worst", worst_count, "Print the N texels that differ most");
  CLI11_PARSE(app, argc, argv);
  try {
    std::vector<std::string> a = both, b = both;
    a.insert(a.begin(), "solver.backend=reference");
    b.insert(b.begin(), "solver.backend=vulkan");
    a.insert(a.end(), only_a.begin(), only_a.end());
    b.insert(b.end(), only_b.begin(), only_b.end());
    const radbake::Scene scene = radbake::load_scene_file(scene_path);
    const radbake::BakeResult first = radbake::bake(scene, radbake::parse_settings(a));
    if (variants.empty()) variants.push_back("");
    for (const std::string& variant : variants) {
      std::vector<std::string> settings = b;
      for (std::size_t start = 0; start < variant.size();) {
        const std::size_t comma = std::min(variant.find(',', start), variant.size());
        settings.push_back(variant.substr(start, comma - start));
        start = comma + 1;
      }
      if (!variant.empty()) std::printf("[%s] ", variant.c_str());
      report(first, radbake::bake(scene, radbake::parse_settings(settings)), worst_count);
    }
    return 0;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "error: %s\n", e.what());
    return 1;
  }
}
