// radbake_converge: one bake's true error as it converges, against a stored converged reference
// (tests/bench/reference/, each with the command that made it). At roughly log-spaced iterations
// it reads the bake back and compares the irradiance, texel for texel, with the reference's
// irradiance.exr: as it stands and with the extrapolated tail added (TailEstimator, solver.h).
//   radbake_converge SCENE --reference DIR/irradiance.exr [--set k=v ...] [--csv FILE] [--label L] [--step 1.25]
//   radbake_converge SCENE --reference REF.exr --compare A.exr [B.exr ...] [--set k=v ...]
// --compare bakes nothing: it measures other lightmaps of the same atlas (a peer baker's, an
// earlier bake's) against the reference by the same measure, over the texels this scene's atlas
// covers, and prints one line each.
// The time column leaves out the read-backs' own cost. The last line printed is the finished bake
// as bake() returns it (with its settings' tail or ambient, if any), with its time.
#include <chrono>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <memory>

#include <CLI/CLI.hpp>
#include "bake.h"
#include "image_io.h"

namespace {

// RGBA float texels of an EXR, row by row.
std::vector<float> read_exr(const std::string& path, int& resolution) {
  radbake::image::RgbaImage exr = radbake::image::read_exr(path);
  if (exr.width != exr.height) throw std::runtime_error(path + ": not a square lightmap");
  resolution = exr.width;
  return std::move(exr.pixels);
}

// The bake's texels the reference holds no value for (alpha 0): a supersampled Cycles reference
// (cycles_bake.py --supersample) leaves out a sliver texel none of whose pixels lies on a
// triangle. They are left out of both measures.
void report_unsampled_texels(const radbake::Elements& e, const std::vector<float>& reference) {
  std::size_t count = 0;
  double area = 0, total = 0;
  for (std::size_t i = 0; i < e.size(); ++i) {
    total += e.area[i];
    if (reference[static_cast<std::size_t>(e.texel[i]) * 4 + 3] > 0) continue;
    ++count, area += e.area[i];
  }
  if (count > 0) std::printf("reference: no value for %zu of the bake's %zu texels (%.3f%% of its area), left out\n", count, e.size(), 100 * area / total);
}

// Relative RMS of the channel-summed irradiance (area-weighted), the measure of docs/accuracy.md.
double relative_rms(const radbake::Elements& e, const std::vector<float>& reference, const std::vector<double>& irradiance,
                    const std::vector<double>* tail) {
  double diff = 0, truth = 0;
  for (std::size_t i = 0; i < e.size(); ++i) {
    const float* px = &reference[static_cast<std::size_t>(e.texel[i]) * 4];
    if (!(px[3] > 0)) continue;  // a texel the reference has no value for (report_unsampled_texels)
    const double t = double(px[0]) + px[1] + px[2];
    double h = irradiance[3 * i] + irradiance[3 * i + 1] + irradiance[3 * i + 2];
    if (tail && tail->size() == irradiance.size()) h += (*tail)[3 * i] + (*tail)[3 * i + 1] + (*tail)[3 * i + 2];
    diff += (h - t) * (h - t) * e.area[i];
    truth += t * t * e.area[i];
  }
  if (!(truth > 0)) throw std::runtime_error("the reference is black over this bake's texels");
  return std::sqrt(diff / truth);
}

// The area-weighted RMS of each texel's own relative error (the reference clamped below at 1% of
// its area mean): where relative_rms is ruled by the bright texels, this one shows the dim ones.
double texel_rms(const radbake::Elements& e, const std::vector<float>& reference, const std::vector<double>& irradiance) {
  double mean = 0, area = 0;
  for (std::size_t i = 0; i < e.size(); ++i) {
    const float* px = &reference[static_cast<std::size_t>(e.texel[i]) * 4];
    if (!(px[3] > 0)) continue;
    mean += (double(px[0]) + px[1] + px[2]) * e.area[i], area += e.area[i];
  }
  mean /= area;
  double sum = 0;
  for (std::size_t i = 0; i < e.size(); ++i) {
    const float* px = &reference[static_cast<std::size_t>(e.texel[i]) * 4];
    if (!(px[3] > 0)) continue;
    const double t = std::max(double(px[0]) + px[1] + px[2], 0.01 * mean);
    const double h = irradiance[3 * i] + irradiance[3 * i + 1] + irradiance[3 * i + 2];
    sum += (h - t) / t * (h - t) / t * e.area[i];
  }
  return std::sqrt(sum / area);
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"One bake's true error as it converges, against a stored reference lightmap"};
  std::string scene_path, reference_path, csv_path, label = "bake";
  std::vector<std::string> settings;
  std::vector<std::string> compare_paths;
  double step = 1.25;
  app.add_option("scene", scene_path, "glTF 2.0 or GLB scene")->required();
  app.add_option("--reference", reference_path, "irradiance.exr of a converged bake at the same atlas")->required();
  app.add_option("--set", settings, "Setting key=value (docs/settings.md); repeatable");
  app.add_option("--csv", csv_path, "Append label,iteration,seconds,residual,chart_residual,rms,rms_with_tail rows here");
  app.add_option("--label", label, "The first column of the CSV rows");
  app.add_option("--step", step, "Ratio between the iterations read back (> 1)")->check(CLI::Range(1.01, 100.0));
  app.add_option("--compare", compare_paths, "Lightmaps (irradiance EXR, same atlas) to measure against the reference; no bake");
  CLI11_PARSE(app, argc, argv);
  try {
    int reference_resolution = 0;
    const std::vector<float> reference = read_exr(reference_path, reference_resolution);
    const radbake::Settings parsed = radbake::parse_settings(settings);
    if (parsed.lightmap_resolution != reference_resolution)
      throw std::runtime_error("the reference is " + std::to_string(reference_resolution) + " texels wide, the bake's atlas " +
                               std::to_string(parsed.lightmap_resolution));
    if (!compare_paths.empty()) {
      const radbake::Scene scene = radbake::load_scene_file(scene_path);
      const radbake::Elements elements = radbake::build_elements(scene, radbake::build_atlas(scene, parsed));
      report_unsampled_texels(elements, reference);
      for (const std::string& path : compare_paths) {
        int resolution = 0;
        const std::vector<float> pixels = read_exr(path, resolution);
        if (resolution != reference_resolution) throw std::runtime_error(path + ": not the reference's resolution");
        std::vector<double> irradiance(3 * elements.size());
        for (std::size_t i = 0; i < elements.size(); ++i)
          for (std::size_t c = 0; c < 3; ++c) irradiance[3 * i + c] = pixels[static_cast<std::size_t>(elements.texel[i]) * 4 + c];
        std::printf("%s rms %.5f\n", path.c_str(), relative_rms(elements, reference, irradiance, nullptr));
      }
      return 0;
    }
    std::unique_ptr<std::ofstream> csv;
    if (!csv_path.empty()) csv = std::make_unique<std::ofstream>(csv_path, std::ios::app);
    const radbake::Solver* solver = nullptr;
    const radbake::Elements* elements = nullptr;
    double next = 1, readback_ms = 0;
    const auto on_ready = [&](const radbake::Solver* s, const radbake::BakeResult& so_far) {
      solver = s, elements = &so_far.elements;
      report_unsampled_texels(so_far.elements, reference);
    };
    const auto on_progress = [&](const radbake::SolverProgress& p) {
      if (!solver || double(p.iteration) < next) return true;
      next = std::max(next * step, next + 1);
      const auto t0 = std::chrono::steady_clock::now();
      const radbake::Solution now = solver->snapshot();
      const double raw = relative_rms(*elements, reference, now.irradiance, nullptr);
      const double with_tail = relative_rms(*elements, reference, now.irradiance, &now.tail);
      const double texels = radbake::chart_residual(*elements, now.unshot, now.radiosity);
      const double local = texel_rms(*elements, reference, now.irradiance);
      const double seconds = (p.elapsed_ms - readback_ms) / 1000;
      std::printf("iteration %6lld  %8.2f s  residual %.2e  chart residual %.2e  rms %.4f  with tail %.4f  texel rms %.4f  tail share %.3f\n",
                  static_cast<long long>(p.iteration), seconds, p.residual, texels, raw, with_tail, local, now.tail_share);
      if (csv)
        *csv << label << "," << p.iteration << "," << seconds << "," << p.residual << "," << texels << "," << raw << "," << with_tail << "\n";
      readback_ms += std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
      return true;
    };
    const radbake::BakeResult result = radbake::bake(radbake::load_scene_file(scene_path), parsed, on_progress, nullptr, on_ready);
    const double rms = relative_rms(result.elements, reference, result.solution.irradiance, nullptr);
    std::printf("finished: %lld iterations, %lld shots, residual %.2e, solve %.2f s (%.2f s less read-backs), rms %.4f\n",
                static_cast<long long>(result.solution.last.iteration), static_cast<long long>(result.solution.last.shots),
                result.solution.last.residual, result.timings.solve_ms / 1000, (result.timings.solve_ms - readback_ms) / 1000, rms);
    if (csv)
      *csv << label << ",final," << (result.timings.solve_ms - readback_ms) / 1000 << "," << result.solution.last.residual << ","
           << result.solution.chart_residual << "," << rms << "," << rms << "\n";
    return 0;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "radbake_converge: %s\n", e.what());
    return 1;
  }
}
