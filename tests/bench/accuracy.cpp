// radbake_accuracy: what accuracy costs in time. For each scene it bakes a base configuration and
// then varies one accuracy setting at a time (plus the combinations that matter), and records
// time, iterations and the irradiance error against a trusted answer: the closed form where there
// is one (furnace, parallel plates), else a converged reference-solver bake of the same scene.
//   radbake_accuracy --out DIR [--scenes cornell,furnace,plates,occluder] [--presets] [--targets]
//                    [--furnace-reflectance RHO] [--target-set key=value ...]
// Writes DIR/accuracy.csv (one row per bake), DIR/convergence.csv (error and residual against time
// through one bake of each scene), with --presets DIR/presets.csv and with --targets
// DIR/target.csv (quality.target_error's estimate against the true error). tests/bench/run_accuracy.sh
// turns them into the plots and tables of docs/accuracy.md.
#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <functional>
#include <map>
#include <unordered_map>

#include <CLI/CLI.hpp>

#include "bake.h"
#include "error_model.h"
#include "gltf_builder.h"

namespace radbake::bench {
namespace {

namespace fs = std::filesystem;

// The trusted irradiance at an element (RGB summed), and which elements count.
struct Truth {
  std::function<bool(const Elements&, std::size_t)> counts;
  std::function<double(const Elements&, std::size_t)> irradiance;
};

struct Study {
  std::string name;
  Scene scene;
  std::vector<std::string> base;  // settings every bake of this scene starts from
  Truth truth;       // at the base's atlas: texel for texel where it comes from a reference bake
  Truth fine_truth;  // for bakes at other atlas resolutions: a reference at twice the base's
};

double element_sum(const std::vector<double>& rgb, std::size_t i) { return rgb[3 * i] + rgb[3 * i + 1] + rgb[3 * i + 2]; }

struct Error {
  double rms = 0;  // area-weighted RMS of the difference / area-weighted RMS of the truth
  double max = 0;  // largest |difference| / area-weighted mean of the truth
};

Error measure(const Elements& e, const std::vector<double>& irradiance, const Truth& truth) {
  double area = 0, sum_sq_diff = 0, sum_sq_truth = 0, sum_truth = 0, worst = 0;
  for (std::size_t i = 0; i < e.size(); ++i) {
    if (!truth.counts(e, i)) continue;
    const double t = truth.irradiance(e, i), d = element_sum(irradiance, i) - t;
    area += e.area[i];
    sum_sq_diff += d * d * e.area[i];
    sum_sq_truth += t * t * e.area[i];
    sum_truth += t * e.area[i];
    worst = std::max(worst, std::abs(d));
  }
  if (area <= 0 || sum_truth <= 0) throw std::runtime_error("no element carries the truth");
  return {std::sqrt(sum_sq_diff / sum_sq_truth), worst / (sum_truth / area)};
}

// The reference bake as a truth: each element looks up the reference element nearest to its
// centre among those facing the same way (a uniform grid over the reference's elements).
Truth nearest_truth(BakeResult reference) {
  auto ref = std::make_shared<BakeResult>(std::move(reference));
  const Elements& e = ref->elements;
  double mean_area = 0;
  for (std::size_t i = 0; i < e.size(); ++i) mean_area += e.area[i];
  mean_area /= static_cast<double>(e.size());
  const double cell = 2 * std::sqrt(mean_area);
  auto key = [cell](double x, double y, double z) {
    auto q = [cell](double v) { return static_cast<std::int64_t>(std::floor(v / cell)) & 0x1fffff; };
    return (q(x) << 42) | (q(y) << 21) | q(z);
  };
  auto grid = std::make_shared<std::unordered_multimap<std::int64_t, std::size_t>>();
  for (std::size_t i = 0; i < e.size(); ++i) grid->emplace(key(e.position_x[i], e.position_y[i], e.position_z[i]), i);
  Truth truth;
  truth.counts = [](const Elements&, std::size_t) { return true; };
  truth.irradiance = [ref, grid, key, cell](const Elements& t, std::size_t i) {
    const Elements& r = ref->elements;
    const double x = t.position_x[i], y = t.position_y[i], z = t.position_z[i];
    double best = 1e300;
    std::size_t best_j = 0;
    for (int dx = -1; dx <= 1; ++dx)
      for (int dy = -1; dy <= 1; ++dy)
        for (int dz = -1; dz <= 1; ++dz) {
          const auto range = grid->equal_range(key(x + dx * cell, y + dy * cell, z + dz * cell));
          for (auto it = range.first; it != range.second; ++it) {
            const std::size_t j = it->second;
            if (t.normal_x[i] * r.normal_x[j] + t.normal_y[i] * r.normal_y[j] + t.normal_z[i] * r.normal_z[j] < 0.9) continue;
            const double d2 = (r.position_x[j] - x) * (r.position_x[j] - x) + (r.position_y[j] - y) * (r.position_y[j] - y) +
                              (r.position_z[j] - z) * (r.position_z[j] - z);
            if (d2 < best) best = d2, best_j = j;
          }
        }
    return best < 1e300 ? element_sum(ref->solution.irradiance, best_j) : 0.0;
  };
  return truth;
}

Scene furnace_scene(double rho) {
  test::SceneBuilder b;
  const int wall = b.add_material({.name = "furnace", .base_color = {rho, rho, rho}, .emissive = {1, 1, 1}});
  b.add_box_interior({0, 0, 0}, {1, 1, 1}, wall);
  return b.load();
}

// View factor from a differential area to a parallel rectangle [0,a] x [0,b] at height h whose
// corner lies straight above it (Howell's catalogue, B-3), extended oddly to negative a and b so
// corner sums cover any point.
double corner_view_factor(double a, double b, double h) {
  const double A = std::abs(a) / h, B = std::abs(b) / h;
  const double f = (A / std::sqrt(1 + A * A) * std::atan(B / std::sqrt(1 + A * A)) +
                    B / std::sqrt(1 + B * B) * std::atan(A / std::sqrt(1 + B * B))) / (2 * kPi);
  return (a < 0) != (b < 0) ? -f : f;
}

std::vector<Study> make_studies(const std::vector<std::string>& names, const std::string& cornell_path, double furnace_rho) {
  std::vector<Study> studies;
  for (const std::string& name : names) {
    Study s;
    s.name = name;
    if (name == "furnace") {
      // Every face emits pi W/m^2 and reflects rho (0.5 unless --furnace-reflectance): H = E / (1 - rho) everywhere.
      s.scene = furnace_scene(furnace_rho);
      s.base = {"lightmap.resolution=64", "solver.patch_size=4"};
      s.truth.counts = [](const Elements&, std::size_t) { return true; };
      s.truth.irradiance = [furnace_rho](const Elements&, std::size_t) { return 3 * kPi / (1 - furnace_rho); };
      s.fine_truth = s.truth;
    } else if (name == "plates") {
      // A black emitting unit square 1 m above a black unit square: H(x, z) = pi F(x, z).
      test::SceneBuilder b;
      const int emitter = b.add_material({.name = "emitter", .base_color = {0, 0, 0}, .emissive = {1, 1, 1}});
      const int black = b.add_material({.name = "black", .base_color = {0, 0, 0}});
      b.add_quad({0, 1, 0}, {1, 0, 0}, {0, 0, 1}, emitter);
      b.add_quad({0, 0, 0}, {0, 0, 1}, {1, 0, 0}, black);
      s.scene = b.load();
      s.base = {"lightmap.resolution=64", "solver.patch_size=4"};
      s.truth.counts = [](const Elements& e, std::size_t i) { return e.normal_y[i] > 0.99; };
      s.truth.irradiance = [](const Elements& e, std::size_t i) {
        const double x = e.position_x[i], z = e.position_z[i];
        const double f = corner_view_factor(1 - x, 1 - z, 1) - corner_view_factor(-x, 1 - z, 1) - corner_view_factor(1 - x, -z, 1) +
                         corner_view_factor(-x, -z, 1);
        return 3 * kPi * f;
      };
      s.fine_truth = s.truth;
    } else if (name == "occluder" || name == "cornell") {
      if (name == "occluder") {
        // An emitter above a grey floor with a square occluder between them: a shadow with a
        // penumbra, and light bouncing between floor and occluder.
        test::SceneBuilder b;
        const int emitter = b.add_material({.name = "emitter", .base_color = {0, 0, 0}, .emissive = {4, 4, 4}});
        const int grey = b.add_material({.name = "grey", .base_color = {0.6, 0.6, 0.6}});
        b.add_quad({-0.25, 1.5, -0.25}, {0.5, 0, 0}, {0, 0, 0.5}, emitter);
        b.add_quad({-1, 0, -1}, {0, 0, 2}, {2, 0, 0}, grey, 4);
        b.add_quad({-0.3, 0.6, -0.3}, {0, 0, 0.6}, {0.6, 0, 0}, grey);  // occluder top
        b.add_quad({-0.3, 0.6, -0.3}, {0.6, 0, 0}, {0, 0, 0.6}, grey);  // occluder bottom
        s.scene = b.load();
      } else {
        s.scene = load_scene_file(cornell_path);
      }
      s.base = {"lightmap.resolution=64", "solver.patch_size=4"};
      // The truth: the reference solver, texel by texel, converged far: at the base's atlas (the
      // same texels, so the comparison is exact) and at twice its resolution (for the bakes at
      // other resolutions, which are compared at their texels' centres).
      for (const char* resolution : {"64", "128"}) {
        std::vector<std::string> ref = {"solver.backend=reference", std::string("lightmap.resolution=") + resolution,
                                        "solver.stop_residual=2e-4"};
        const auto t0 = std::chrono::steady_clock::now();
        BakeResult reference = bake(s.scene, parse_settings(ref));
        std::fprintf(stderr, "%s: reference at %s (%zu texels, residual %.1e) in %.1f s\n", name.c_str(), resolution,
                     reference.elements.size(), reference.solution.last.residual,
                     std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count());
        (std::string(resolution) == "64" ? s.truth : s.fine_truth) = nearest_truth(std::move(reference));
      }
    } else {
      throw std::runtime_error("unknown scene '" + name + "' (cornell, furnace, plates, occluder)");
    }
    studies.push_back(std::move(s));
  }
  return studies;
}

struct Point {
  std::string group, parameter, value;
  std::vector<std::string> settings;
};

// One setting at a time from the base, then the combinations that trade against each other.
std::vector<Point> sweep() {
  std::vector<Point> points = {{"base", "base", "-", {}}};
  auto vary = [&](const std::string& key, const std::vector<std::string>& values) {
    for (const std::string& v : values) points.push_back({key, key, v, {key + "=" + v}});
  };
  vary("gpu.visibility_resolution", {"32", "64", "128", "512"});
  vary("solver.subdisks", {"1", "3", "4"});
  vary("solver.patch_size", {"1", "2", "8"});
  vary("gpu.batch", {"1", "8"});
  vary("solver.stop_residual", {"0.1", "0.03", "0.01", "0.003", "0.0003"});
  vary("lightmap.resolution", {"32", "48", "64", "96", "128"});
  vary("gpu.max_edge", {"0.4", "0.2", "0.05"});
  for (const char* patch : {"2", "4", "8"})
    for (const char* stop : {"0.03", "0.01", "0.003"})
      points.push_back({"patch x stop", std::string("patch_size ") + patch + ", stop " + stop, "-",
                        {std::string("solver.patch_size=") + patch, std::string("solver.stop_residual=") + stop}});
  return points;
}

// The three presets the quality setting names (settings.cpp), measured the same way.
std::vector<Point> presets() {
  return {{"preset", "quality", "draft", {"quality=draft"}},
          {"preset", "quality", "preview", {"quality=preview"}},
          {"preset", "quality", "production", {"quality=production"}}};
}

std::string csv_quote(const std::string& text) { return "\"" + text + "\""; }

void run_points(const std::vector<Study>& studies, const std::vector<Point>& points, const fs::path& csv_path) {
  std::ofstream csv(csv_path);
  csv << "scene,group,parameter,value,time_s,iterations,shots,texels,residual,rms,max\n";
  for (const Study& s : studies)
    for (const Point& p : points) {
      std::vector<std::string> settings = s.base;
      // A preset sets the patch size itself; the base's explicit one would override it.
      if (p.group == "preset")
        std::erase_if(settings, [](const std::string& kv) { return kv.starts_with("solver.patch_size="); });
      settings.insert(settings.end(), p.settings.begin(), p.settings.end());
      const auto t0 = std::chrono::steady_clock::now();
      const BakeResult r = bake(s.scene, parse_settings(settings));
      const double seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
      const bool other_atlas = p.group == "lightmap.resolution";
      const Error err = measure(r.elements, r.solution.irradiance, other_atlas ? s.fine_truth : s.truth);
      csv << s.name << "," << csv_quote(p.group) << "," << csv_quote(p.parameter) << "," << csv_quote(p.value) << "," << seconds << ","
          << r.solution.last.iteration << "," << r.solution.last.shots << "," << r.elements.size() << "," << r.solution.last.residual
          << "," << err.rms << "," << err.max << "\n";
      csv.flush();
      std::fprintf(stderr, "%-9s %-28s %-10s %7.2f s  %6lld it  rms %.4f  max %.3f\n", s.name.c_str(), p.parameter.c_str(),
                   p.value.c_str(), seconds, static_cast<long long>(r.solution.last.iteration), err.rms, err.max);
    }
}

// quality.target_error: each scene baked with only its atlas given and a target, the model's
// estimate (report.json error_estimate) against the true error. The ratio true / estimate is
// how optimistic the estimate was.
void run_targets(const std::vector<Study>& studies, const std::vector<std::string>& extra, const fs::path& csv_path) {
  std::ofstream csv(csv_path);
  // The stops target mode set (the chart residual, the tail's error) and what they reached, with
  // the estimate's parts, so that the residual terms' gains can be read off the table where the
  // estimate misses: sqrt(true^2 - floor^2) / chart_residual, or over the tail's share.
  csv << "scene,target,patch_size,emitter_patch_size,stop_chart_residual,stop_tail_error,time_s,iterations,residual,chart_residual,"
         "tail_share,tail_next_bounce,floor,residual_term,tail_term,estimate,rms,rms_without_tail,max,true_over_estimate\n";
  for (const Study& s : studies)
    for (const char* target : {"0.05", "0.02", "0.01"}) {
      std::vector<std::string> settings;
      for (const std::string& kv : s.base)
        if (kv.starts_with("lightmap.")) settings.push_back(kv);
      settings.push_back(std::string("quality.target_error=") + target);
      settings.insert(settings.end(), extra.begin(), extra.end());
      const Settings parsed = parse_settings(settings);
      const auto t0 = std::chrono::steady_clock::now();
      const BakeResult r = bake(s.scene, parsed);
      const double seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
      const Error err = measure(r.elements, r.solution.irradiance, s.truth);
      // What the tail bought: the same bake's answer with it taken out again.
      std::vector<double> no_tail = r.solution.irradiance;
      if (r.settings.solver_extrapolate && r.solution.tail.size() == no_tail.size())
        for (std::size_t k = 0; k < no_tail.size(); ++k) no_tail[k] -= r.solution.tail[k];
      const double rms_without_tail = measure(r.elements, no_tail, s.truth).rms;
      const ErrorEstimate e = estimate_error(parsed, static_cast<int>(r.elements.atlas_resolution), r.solution);
      csv << s.name << "," << target << "," << parsed.solver_patch_size << "," << parsed.emitter_patch_size() << ","
          << parsed.solver_stop_chart_residual << "," << parsed.solver_stop_tail_error << "," << seconds << "," << r.solution.last.iteration
          << "," << r.solution.last.residual << "," << r.solution.chart_residual << "," << r.solution.tail_share << ","
          << r.solution.tail_next_bounce << "," << e.floor << ","
          << e.residual_term << "," << e.tail_term << "," << e.estimate << "," << err.rms << "," << rms_without_tail << "," << err.max << ","
          << err.rms / e.estimate << "\n";
      csv.flush();
      std::fprintf(stderr, "%-9s target %-5s p %d q %d chart stop %.3f reached %.3f  %7.2f s  floor %.4f  estimate %.4f  true %.4f  tail share %.3f next bounce %.3f\n",
                   s.name.c_str(), target, parsed.solver_patch_size, parsed.emitter_patch_size(), parsed.solver_stop_chart_residual,
                   r.solution.chart_residual, seconds, e.floor, e.estimate, err.rms, r.solution.tail_share, r.solution.tail_next_bounce);
    }
}

// Error and residual against time through one bake of each scene (base settings, run to a
// tighter residual); snapshots are taken at roughly log-spaced iterations and their cost is
// subtracted from the clock.
void run_convergence(const std::vector<Study>& studies, const fs::path& csv_path) {
  std::ofstream csv(csv_path);
  csv << "scene,iteration,time_s,residual,rms,max\n";
  for (const Study& s : studies) {
    std::vector<std::string> settings = s.base;
    settings.push_back("solver.stop_residual=0.0003");
    const Solver* solver = nullptr;
    const Elements* elements = nullptr;
    double snapshot_ms = 0;
    std::int64_t next = 1;
    auto on_progress = [&](const SolverProgress& p) {
      if (p.iteration < next || !solver) return true;
      next = std::max<std::int64_t>(next + 1, static_cast<std::int64_t>(std::ceil(static_cast<double>(next) * 1.25)));
      const auto t0 = std::chrono::steady_clock::now();
      const Solution now = solver->snapshot();
      const Error err = measure(*elements, now.irradiance, s.truth);
      csv << s.name << "," << p.iteration << "," << (p.elapsed_ms - snapshot_ms) / 1000 << "," << p.residual << "," << err.rms << ","
          << err.max << "\n";
      snapshot_ms += std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
      return true;
    };
    bake(s.scene, parse_settings(settings), on_progress, nullptr, [&](const Solver* sv, const BakeResult& so_far) {
      solver = sv;
      elements = &so_far.elements;
    });
  }
}

}  // namespace
}  // namespace radbake::bench

int main(int argc, char** argv) {
  using namespace radbake::bench;
  CLI::App app{"What accuracy costs in time: sweeps of the accuracy settings against trusted answers"};
  std::string out_dir, scene_list = "cornell,furnace,plates,occluder", cornell = "scenes/cornell_box.glb";
  bool with_presets = false, sweep_points = true, with_targets = false;
  double furnace_rho = 0.5;
  std::vector<std::string> target_extra;
  app.add_option("--out", out_dir, "Directory for the CSV files")->required();
  app.add_option("--scenes", scene_list, "Comma-separated: cornell, furnace, plates, occluder")->capture_default_str();
  app.add_option("--cornell", cornell, "The Cornell box GLB")->capture_default_str();
  app.add_flag("--presets", with_presets, "Also measure the quality presets");
  app.add_flag("--targets", with_targets, "Also check quality.target_error's estimate against the true error");
  app.add_flag("!--no-sweep", sweep_points, "Skip the sweep (presets and convergence only)");
  app.add_option("--furnace-reflectance", furnace_rho, "The furnace's reflectance")->check(CLI::Range(0.0, 0.999))->capture_default_str();
  app.add_option("--target-set", target_extra, "key=value added to every --targets bake (e.g. solver.stop_tail_error=0)");
  CLI11_PARSE(app, argc, argv);
  try {
    std::vector<std::string> names;
    for (std::size_t at = 0; at <= scene_list.size();) {
      const std::size_t comma = std::min(scene_list.find(',', at), scene_list.size());
      names.push_back(scene_list.substr(at, comma - at));
      at = comma + 1;
    }
    std::filesystem::create_directories(out_dir);
    const auto studies = make_studies(names, cornell, furnace_rho);
    if (sweep_points) run_points(studies, sweep(), std::filesystem::path(out_dir) / "accuracy.csv");
    if (with_presets) run_points(studies, presets(), std::filesystem::path(out_dir) / "presets.csv");
    if (with_targets) run_targets(studies, target_extra, std::filesystem::path(out_dir) / "target.csv");
    run_convergence(studies, std::filesystem::path(out_dir) / "convergence.csv");
  } catch (const std::exception& e) {
    std::fprintf(stderr, "error: %s\n", e.what());
    return 1;
  }
  return 0;
}
