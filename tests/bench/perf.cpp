// radbake_perf: the Cornell box at several atlas sizes on both backends, in one run, printing a
// markdown table (tests/bench/run_performance.sh writes it to docs/performance.md).
//
// Per backend and size: texels; ms per shot, amortized over the batch, measured over the
// iterations after the lights (steady state, setup excluded); texel-shots per second; GPU ms per
// pass per shot from timestamp queries; time to residual 1% (under a time cap); peak RSS.
#include <sys/resource.h>

#include <chrono>
#include <cstdio>

#include <CLI/CLI.hpp>

#include "bake.h"

namespace {

double peak_rss_mib() {
  rusage usage{};
  getrusage(RUSAGE_SELF, &usage);
  return static_cast<double>(usage.ru_maxrss) / 1024.0;
}

struct Row {
  std::size_t texels = 0;
  double ms_per_shot = 0, visibility = 0, receivers = 0, conservation = 0, apply = 0, selection = 0;
  std::int64_t shots = 0;
};

// Steady-state cost: shots and time between the first iteration after the lights and the last.
Row measure(const radbake::Scene& scene, std::vector<std::string> settings, std::int64_t iterations) {
  settings.push_back("solver.max_iterations=" + std::to_string(iterations + static_cast<std::int64_t>(scene.lights.size()) + 1));
  settings.push_back("solver.stop_residual=0");
  const radbake::BakeResult r = radbake::bake(scene, radbake::parse_settings(settings));
  Row row;
  row.texels = r.elements.size();
  const auto& h = r.solution.history;
  if (h.size() >= 2) {
    const auto& a = h.front();
    const auto& b = h.back();
    row.shots = b.shots - a.shots;
    row.ms_per_shot = (b.elapsed_ms - a.elapsed_ms) / static_cast<double>(std::max<std::int64_t>(row.shots, 1));
  }
  const double shots = static_cast<double>(std::max<std::int64_t>(r.solution.last.shots, 1));
  row.visibility = r.solution.gpu_passes.visibility_ms / shots;
  row.receivers = r.solution.gpu_passes.receivers_ms / shots;
  row.conservation = r.solution.gpu_passes.conservation_ms / shots;
  row.apply = r.solution.gpu_passes.apply_ms / shots;
  row.selection = r.solution.gpu_passes.selection_ms / shots;
  return row;
}

double time_to_residual(const radbake::Scene& scene, std::vector<std::string> settings, double residual, double cap_s) {
  settings.push_back("solver.stop_residual=" + std::to_string(residual));
  settings.push_back("solver.max_seconds=" + std::to_string(cap_s));
  const radbake::BakeResult r = radbake::bake(scene, radbake::parse_settings(settings));
  if (r.solution.stop_reason != radbake::StopReason::converged) return -1;
  return (r.timings.atlas_ms + r.timings.elements_ms + r.timings.solve_ms) / 1000;
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"Cornell box performance on both backends"};
  std::string scene_path;
  std::vector<int> resolutions = {320, 640, 1280};
  std::vector<std::string> backends = {"vulkan", "reference"};
  std::vector<std::string> extra;
  double cap_s = 120;
  std::int64_t iterations = 40;
  app.add_option("scene", scene_path)->required();
  app.add_option("--resolutions", resolutions, "lightmap.resolution values");
  app.add_option("--backends", backends);
  app.add_option("--set", extra, "Settings for every bake");
  app.add_option("--cap", cap_s, "Seconds allowed for the time-to-1% bake; beyond it the cell says so");
  app.add_option("--iterations", iterations, "Iterations measured for the per-shot cost");
  bool header = true;
  app.add_option("--header", header, "Print the table's header (peak RSS is per process: run one row per process)");
  CLI11_PARSE(app, argc, argv);
  try {
    const radbake::Scene scene = radbake::load_scene_file(scene_path);
    if (header) std::printf("| backend | atlas | texels | ms / shot | texel-shots / s | visibility ms / shot | receivers ms / shot | conservation ms / shot | apply ms / shot | receivers ns / texel-shot | selection ms / shot | to 1%% residual | peak RSS MiB |\n");
    if (header) std::printf("|---|---|---|---|---|---|---|---|---|---|---|---|---|\n");
    for (int res : resolutions)
      for (const std::string& backend : backends) {
        std::vector<std::string> settings = extra;
        settings.insert(settings.begin(), {"solver.backend=" + backend, "lightmap.resolution=" + std::to_string(res)});
        // The reference shoots one element at a time: measure it over fewer iterations.
        const bool gpu = backend == "vulkan";
        const Row row = measure(scene, settings, backend == "reference" ? std::max<std::int64_t>(iterations / 8, 4) : iterations);
        const double to_1 = time_to_residual(scene, settings, 1e-2, cap_s);
        char reached[64];
        if (to_1 >= 0) std::snprintf(reached, sizeof reached, "%.1f s", to_1);
        else std::snprintf(reached, sizeof reached, "> %.0f s", cap_s);
        const auto cell = [&](double ms) { return gpu ? std::to_string(ms).substr(0, 5) : std::string("-"); };
        // All three per-texel passes over every texel and shot: the "ns per texel-shot".
        const double ns_per_texel_shot = (row.receivers + row.conservation + row.apply) * 1e6 / static_cast<double>(row.texels);
        std::printf("| %s | %d^2 | %zu | %.3f | %.3g | %s | %s | %s | %s | %s | %s | %s | %.0f |\n", backend.c_str(), res, row.texels,
                    row.ms_per_shot, static_cast<double>(row.texels) / (row.ms_per_shot * 1e-3), cell(row.visibility).c_str(),
                    cell(row.receivers).c_str(), cell(row.conservation).c_str(), cell(row.apply).c_str(),
                    gpu ? std::to_string(ns_per_texel_shot).substr(0, 5).c_str() : "-", cell(row.selection).c_str(), reached,
                    peak_rss_mib());
        std::fflush(stdout);
      }
    return 0;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "error: %s\n", e.what());
    return 1;
  }
}
