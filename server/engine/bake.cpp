#include "bake.h"

#include <chrono>
#include <cmath>
#include <optional>
#include <set>
#include <sstream>
#include <stdexcept>

#include "bake_session.h"
#include "checkpoint.h"
#include "effect_plan.h"
#include "image_io.h"
#include "error_model.h"

namespace radbake {
namespace {

double ms_since(std::chrono::steady_clock::time_point t0) {
  return std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
}

}  // namespace

namespace {

// The luminous efficacy glTF's photometric units assume for white light: 683 lm per W.
constexpr double kLumensPerWatt = 683;

// About what the lights and the emissive surfaces send, summed over the channels (W): a point
// light 4 pi I, a spot the same times its cone's share of the sphere, a directional light its
// irradiance over the scene's bounding box seen along it; an emitter pi L per emitting face and
// m^2 (its factor: a texture can only darken it).
struct LightBalance {
  double lights = 0, emitters = 0;
};

LightBalance light_balance(const Scene& scene) {
  LightBalance b;
  const Vec3 extent = scene.bounds_max - scene.bounds_min;
  for (const Light& l : scene.lights) {
    const double sum = l.intensity.x + l.intensity.y + l.intensity.z;
    switch (l.type) {
      case Light::Type::point: b.lights += 4 * kPi * sum; break;
      case Light::Type::spot: b.lights += 4 * kPi * sum * 0.5 * (1 - std::cos(l.outer_cone)); break;
      case Light::Type::directional:
        b.lights += sum * (std::abs(l.direction.x) * extent.y * extent.z + std::abs(l.direction.y) * extent.x * extent.z +
                           std::abs(l.direction.z) * extent.x * extent.y);
        break;
    }
  }
  for (const Triangle& t : scene.triangles) {
    const Material& m = scene.materials[t.material];
    b.emitters += kPi * (m.emission.x + m.emission.y + m.emission.z) * t.area() * (t.double_sided ? 2 : 1);
  }
  return b;
}

}  // namespace

// The environment's k-th of n directions towards the sky: the Fibonacci spiral with its axis up (+y).
static Vec3 sky_direction(int k, int n) {
  const Vec3 d = fibonacci_direction(k, n);
  return {d.x, d.z, d.y};
}

Vec3 equirect_direction(double u, double v) {
  const double phi = (u - 0.5) * 2 * kPi, theta = v * kPi;
  return {std::sin(theta) * std::sin(phi), std::cos(theta), -std::sin(theta) * std::cos(phi)};
}

std::vector<Light> environment_lights(const image::RgbaImage& map, int directions) {
  if (map.width < 1 || map.height < 1) throw SettingsError("environment.map", "the image is empty");
  const int n = directions;
  std::vector<Vec3> towards(static_cast<std::size_t>(n));
  for (int k = 0; k < n; ++k) towards[k] = sky_direction(k, n);
  // The map box-filtered to at most 512 x 256 cells first (radiance times solid angle summed, so
  // no light is lost), then every cell's light goes to its nearest direction.
  const int cw = std::min(map.width, 512), ch = std::min(map.height, 256);
  std::vector<Vec3> cell_power(static_cast<std::size_t>(cw) * ch);  // sum of L dOmega, W/m^2 at normal incidence
  for (int y = 0; y < map.height; ++y) {
    const double top = kPi * y / map.height, bottom = kPi * (y + 1) / map.height;
    const double solid_angle = (2 * kPi / map.width) * (std::cos(top) - std::cos(bottom));
    const int cy = static_cast<int>(static_cast<long long>(y) * ch / map.height);
    for (int x = 0; x < map.width; ++x) {
      const float* p = &map.pixels[(static_cast<std::size_t>(y) * map.width + x) * 4];
      const Vec3 radiance{p[0], p[1], p[2]};
      if (!is_finite(radiance) || std::min({radiance.x, radiance.y, radiance.z}) < 0)
        throw SettingsError("environment.map", "pixel (" + std::to_string(x) + ", " + std::to_string(y) +
                                                   ") is negative or not finite: a sky's radiance is finite and >= 0");
      const int cx = static_cast<int>(static_cast<long long>(x) * cw / map.width);
      cell_power[static_cast<std::size_t>(cy) * cw + cx] += radiance * solid_angle;
    }
  }
  std::vector<Vec3> carried(static_cast<std::size_t>(n));
  for (int cy = 0; cy < ch; ++cy)
    for (int cx = 0; cx < cw; ++cx) {
      const Vec3& power = cell_power[static_cast<std::size_t>(cy) * cw + cx];
      if (!(power.x + power.y + power.z > 0)) continue;
      const Vec3 d = equirect_direction((cx + 0.5) / cw, (cy + 0.5) / ch);
      int nearest = 0;
      for (int k = 1; k < n; ++k)
        if (dot(towards[k], d) > dot(towards[nearest], d)) nearest = k;
      carried[nearest] += power;
    }
  std::vector<Light> lights;
  for (int k = 0; k < n; ++k) {
    if (!(carried[k].x + carried[k].y + carried[k].z > 0)) continue;  // a black part of the sky shines nowhere
    lights.push_back({.type = Light::Type::directional,
                      .name = "environment " + std::to_string(k),
                      .intensity = carried[k],
                      .direction = towards[k] * -1.0});
  }
  return lights;
}

namespace {

// environment=L: a uniform sky all round the scene, as environment.directions directional lights
// at the points of a Fibonacci sphere, each carrying its 4 pi / N of the sphere's solid angle:
// a surface facing one gets L 4 pi / N from it. Summed over the directions in front of a face
// the cosines give pi L (to 0.1% at 256, docs/units.md "Environment"), what an unoccluded face
// under a uniform sky receives. environment.map: the same directions, each carrying the light of
// the map's pixels nearer to it than to any other direction, L x solid angle summed (environment_lights).
// They are ordinary lights to the solvers, shot in batches.
void add_environment(Scene& scene, const Settings& settings) {
  if (!settings.environment_map.empty()) {
    image::RgbaImage map;
    try {
      map = image::read_exr(settings.environment_map);
    } catch (const std::exception& e) {
      throw SettingsError("environment.map", e.what());
    }
    for (Light& light : environment_lights(map, settings.environment_directions)) scene.lights.push_back(std::move(light));
    return;
  }
  if (!(channel_sum(settings.environment) > 0)) return;
  const int n = settings.environment_directions;
  for (int k = 0; k < n; ++k)
    scene.lights.push_back({.type = Light::Type::directional,
                            .name = "environment " + std::to_string(k),
                            .intensity = settings.environment * (4 * kPi / n),
                            .direction = sky_direction(k, n) * -1.0});
}

// Lights and emitters a hundredfold apart are rarely what the user meant: Blender writes its
// lamps' watts as candela and lux (x 683) but emission strength as it is.
std::optional<std::string> light_balance_warning(const Scene& scene, const Settings& settings) {
  const LightBalance b = light_balance(scene);
  if (!(b.lights > 0 && b.emitters > 0)) return std::nullopt;
  const double ratio = b.lights / b.emitters;
  if (ratio < 100 && ratio > 0.01) return std::nullopt;
  std::ostringstream text;
  text.precision(3);
  text << "the lights send about " << b.lights << " W and the emissive surfaces about " << b.emitters << " W, "
       << (ratio >= 100 ? ratio : 1 / ratio) << " times " << (ratio >= 100 ? "more" : "less") << ": ";
  if (ratio >= 100 && settings.lights_units == "radiometric")
    text << "an exporter that writes lights in photometric units (Blender: watts x 683 as candela and lux) but emission as it is "
            "makes them about 683 times apart; lights.units=photometric reads the lights divided by 683 (docs/units.md)";
  else
    text << "check the lights' and the emissive materials' strengths (docs/units.md)";
  return text.str();
}

}  // namespace

BakeResult bake(Scene scene, const Settings& settings, const ProgressCallback& on_progress, gpu::Context* gpu_context,
                const SolverReadyCallback& on_solver_ready) {
  BakeSession session(std::move(scene), settings, gpu_context);
  if (on_solver_ready) on_solver_ready(session.solver_.get(), session.result_);
  session.run(on_progress);
  return std::move(session.result_);
}

BakeSession::BakeSession(Scene scene, const Settings& settings, gpu::Context* context, std::string_view checkpoint,
                         const std::function<bool()>& keep_going) {
  SetupStop stop(keep_going);
  BakeResult& result = result_;
  result.scene = std::move(scene);
  result.settings = settings;
  if (settings.lights_units == "photometric")
    for (Light& light : result.scene.lights) light.intensity = light.intensity * (1.0 / kLumensPerWatt);
  if (auto warning = light_balance_warning(result.scene, settings)) result.scene.report.warnings.push_back(*warning);
  add_environment(result.scene, settings);  // after the balance test, which is about the glTF's own lights
  stop.begin("the atlas");
  auto t0 = std::chrono::steady_clock::now();
  result.atlas = build_atlas(result.scene, settings, stop);
  for (const std::string& warning : result.atlas.warnings) result.scene.report.warnings.push_back(warning);
  result.timings.atlas_ms = ms_since(t0);
  stop.begin("the elements");
  t0 = std::chrono::steady_clock::now();
  result.elements = build_elements(result.scene, result.atlas,
                                   settings.lightmap_two_sided == "shared" ? Faces::shared : Faces::separate, stop);
  result.timings.elements_ms = ms_since(t0);
  stop.begin("the effect plan");
  t0 = std::chrono::steady_clock::now();
  result.plan = plan_effects(result.scene, result.elements, settings);
  result.timings.plan_ms = ms_since(t0);
  // Black lightmaps are a valid answer, but rarely the one a user meant (issue 15: a scene
  // exported without its lights); say so where the client and report.json show warnings.
  if (!result.plan.light && settings.effects_light == EffectSwitch::automatic)
    result.scene.report.warnings.push_back(
        "the scene has no light: no material emits (emissiveFactor) and no KHR_lights_punctual light shines, so every "
        "lightmap is black; export the lights (Blender: Include > Punctual Lights), give a material emission, or set "
        "environment=L for a uniform sky");
  // Nothing emits: the answer is zero, known without a solver (or a GPU).
  stop.begin("the solver");
  t0 = std::chrono::steady_clock::now();
  if (result.plan.light) solver_ = make_solver(result.scene, result.elements, settings, context, result.plan, stop);
  result.timings.solver_setup_ms = ms_since(t0);
  if (solver_ && !checkpoint.empty()) {
    try {
      Checkpoint saved = decode_checkpoint(checkpoint, identity());
      const std::int64_t from = saved.state.solution.last.iteration;
      solver_->restore_state(std::move(saved.state));
      result.resume = {.times = saved.resumes + 1, .from_iteration = from};
    } catch (const std::exception& e) {  // CheckpointError, or a state the solver refused
      result.scene.report.warnings.push_back(std::string("not resumed, baked from the start: ") + e.what());
    }
  }
  layout_.texels = static_cast<std::int64_t>(result.elements.size() - result.elements.back_count());
  layout_.atlas_resolution = result.elements.atlas_resolution;
  layout_.texel = std::make_shared<const std::vector<std::uint32_t>>(result.elements.texel);
  layout_.effects = result.plan.decisions;
}

BakeSession::~BakeSession() = default;

std::string BakeSession::layout_glb() const { return radbake::layout_glb(result_); }

// What a checkpoint must match to be restored: the same settings and the same elements.
nlohmann::json BakeSession::identity() const {
  return {{"settings", settings_to_json(result_.settings)},
          {"backend", to_string(result_.settings.solver_backend)},
          {"triangles", result_.scene.triangles.size()},
          {"texels", result_.elements.size()},
          {"atlas_resolution", result_.elements.atlas_resolution}};
}

std::string BakeSession::checkpoint() const {
  if (!solver_) return {};
  return encode_checkpoint(identity(), {.state = solver_->save_state(), .resumes = result_.resume.times});
}

void BakeSession::run(const ProgressCallback& on_iteration) {
  if (ran_) throw std::logic_error("BakeSession::run called twice");
  ran_ = true;
  const auto t0 = std::chrono::steady_clock::now();
  Solution& s = result_.solution;
  if (!solver_) {
    s.irradiance.assign(3 * result_.elements.size(), 0.0);
    s.radiosity = s.unshot = s.irradiance;
    s.backend = to_string(result_.settings.solver_backend);
    s.device = "none: the effect plan found nothing to light";
    s.history.push_back(s.last);
  } else {
    // Checkpoints between iterations, every solver.checkpoint_s of this run's time.
    auto last_checkpoint = std::chrono::steady_clock::now();
    const double interval_s = result_.settings.solver_checkpoint_s;
    s = solver_->solve([&](const SolverProgress& progress) {
      if (on_iteration && !on_iteration(progress)) return false;
      const auto now = std::chrono::steady_clock::now();
      if (checkpoint_sink_ && interval_s > 0 && std::chrono::duration<double>(now - last_checkpoint).count() >= interval_s) {
        checkpoint_sink_(checkpoint());
        last_checkpoint = std::chrono::steady_clock::now();
      }
      return true;
    });
    if (result_.settings.solver_ambient) apply_ambient_correction(s, result_.elements);
    if (result_.settings.solver_extrapolate) apply_extrapolated_tail(s, result_.elements);
  }
  result_.timings.solve_ms = ms_since(t0);
  finished_ = true;
}

std::vector<double> BakeSession::radiosity_now() const {
  if (finished_) return result_.solution.radiosity;
  if (!solver_) return std::vector<double>(3 * result_.elements.size(), 0.0);
  return solver_->current_radiosity();
}

StopReason BakeSession::stop_reason() const { return result_.solution.stop_reason; }
const SolverProgress& BakeSession::last() const { return result_.solution.last; }
std::vector<std::string> BakeSession::warnings() const { return result_.scene.report.warnings; }
void BakeSession::write_results(const std::filesystem::path& dir) const { write_outputs(result_, dir); }

std::vector<float> atlas_image(const Elements& elements, const std::vector<double>& per_element_rgb,
                               const std::vector<std::uint8_t>& stored) {
  const std::size_t res = static_cast<std::size_t>(elements.atlas_resolution);
  std::vector<float> image(res * res * 4, 0.0f);
  for (std::size_t i = 0; i < elements.size(); ++i) {
    if (stored.empty() ? elements.back[i] != 0 : stored[i] == 0) continue;
    float* px = &image[static_cast<std::size_t>(elements.texel[i]) * 4];
    for (int c = 0; c < 3; ++c) px[c] = static_cast<float>(per_element_rgb[3 * i + c]);
    px[3] = 1.0f;
  }
  return image;
}

namespace {

// report.json's "two_sided": how the doubleSided texels were solved and which face each chart stores.
nlohmann::json two_sided_report(const BakeResult& r) {
  const Elements& e = r.elements;
  std::size_t separate = 0, shared = 0;
  std::set<std::uint32_t> charts, charts_back;
  const std::vector<std::uint8_t> stored =
      r.solution.irradiance.size() == 3 * e.size() ? stored_faces(e, r.solution.irradiance, r.settings.lightmap_two_sided)
                                                    : std::vector<std::uint8_t>{};
  for (std::size_t i = 0; i < e.size(); ++i) {
    shared += e.two_sided[i];
    if (!e.back[i]) continue;
    ++separate;
    charts.insert(e.chart[i]);
    if (!stored.empty() && stored[i]) charts_back.insert(e.chart[i]);
  }
  return {{"mode", r.settings.lightmap_two_sided},
          {"texels_with_two_faces", separate},
          {"texels_with_one_element_for_both_faces", shared},
          {"charts", charts.size()},
          {"charts_storing_the_back", charts_back.size()}};
}

}  // namespace

nlohmann::json make_report(const BakeResult& r) {
  using nlohmann::json;
  const Solution& s = r.solution;
  json history = json::array();
  // Every iteration up to 4096 entries; beyond that an even stride, always keeping the last.
  const std::size_t n = s.history.size(), stride = n > 4096 ? (n + 4095) / 4096 : 1;
  for (std::size_t i = 0; i < n; ++i)
    if (i % stride == 0 || i + 1 == n)
      history.push_back({{"iteration", s.history[i].iteration}, {"residual", s.history[i].residual},
                         {"elapsed_ms", s.history[i].elapsed_ms}});
  json warnings = r.scene.report.warnings;
  if (!r.settings.target_error_warning.empty()) warnings.push_back(r.settings.target_error_warning);
  const ErrorEstimate estimate = estimate_error(r.settings, static_cast<int>(r.elements.atlas_resolution), s);
  if (r.elements.clipped_triangles > 0)
    warnings.push_back(std::to_string(r.elements.clipped_triangles) + " triangles lie partly outside the [0,1]^2 atlas; " +
                       std::to_string(r.elements.clipped_area) + " m^2 not baked");
  return json{
      {"radbake_version", RADBAKE_VERSION},
      {"texels", r.elements.size() - r.elements.back_count()},
      {"elements", r.elements.size()},
      {"triangles", r.scene.triangles.size()},
      {"degenerate_triangles_dropped", r.scene.report.degenerate_triangles},
      {"primitives_skipped", r.scene.report.skipped_primitives},
      {"lights", r.scene.lights.size()},
      {"atlas",
       {{"resolution", r.atlas.resolution},
        {"generated", r.atlas.generated},
        {"texels_per_meter", r.atlas.texels_per_meter},
        {"charts", r.atlas.chart_count},
        {"curved_charts", r.atlas.curved_charts},
        {"used_fraction", r.atlas.used_fraction},
        {"covered_fraction", static_cast<double>(r.elements.size() - r.elements.back_count()) / (static_cast<double>(r.atlas.resolution) * r.atlas.resolution)},
        {"stretch",
         {{"within_half_to_double", r.atlas.stretch.within_half_to_double},
          {"p05", r.atlas.stretch.p05},
          {"p50", r.atlas.stretch.p50},
          {"p95", r.atlas.stretch.p95}}}}},
      {"two_sided", two_sided_report(r)},
      {"iterations", s.last.iteration},
      {"shots", s.last.shots},
      {"residual", s.last.residual},
      {"stop_reason", to_string(s.stop_reason)},
      {"resumed", {{"times", r.resume.times}, {"from_iteration", r.resume.from_iteration}}},
      {"converged_by", s.converged_by},
      {"chart_residual", s.chart_residual},
      {"elapsed_ms", r.timings.atlas_ms + r.timings.elements_ms + r.timings.plan_ms + r.timings.solver_setup_ms + r.timings.solve_ms},
      {"timings_ms",
       {{"atlas", r.timings.atlas_ms}, {"elements", r.timings.elements_ms}, {"plan", r.timings.plan_ms}, {"solver_setup", r.timings.solver_setup_ms}, {"solve", r.timings.solve_ms}}},
      {"effects", r.plan.to_json()},
      {"energy_w",
       {{"emitted", s.energy.emitted},
        {"injected", s.energy.injected},
        {"absorbed", s.energy.absorbed},
        {"unshot", s.energy.unshot},
        {"escaped", s.energy.escaped},
        {"unfollowed", s.energy.unfollowed}}},
      {"solver", {{"backend", s.backend}, {"device", s.device}}},
      {"ambient_w_m2", {s.ambient.x, s.ambient.y, s.ambient.z}},
      // The extrapolated tail (solver.extrapolate): the power it adds, or would add when off.
      {"tail",
       {{"applied", r.settings.solver_extrapolate && !s.tail.empty()},
        {"power_w", s.tail_power},
        {"share", s.tail_share},
        {"next_bounce", s.tail_next_bounce}}},
      {"error_estimate",
       {{"target", r.settings.quality_target_error},
        {"estimate", estimate.estimate},
        {"floor", estimate.floor},
        {"floor_terms", {{"maps", estimate.maps}, {"emitters", estimate.emitters}, {"patches", estimate.patches}}},
        {"residual_term", estimate.residual_term},
        {"tail_term", estimate.tail_term},
        {"model", describe_error_model(r.settings)}}},
      {"conservation",
       {{"shots", s.conservation.shots},
        {"closed", s.conservation.closed},
        {"scaled_down", s.conservation.scaled_down},
        {"scaled_up", s.conservation.scaled_up},
        {"highest_ratio", s.conservation.highest_ratio},
        {"lowest_closed_ratio", s.conservation.lowest_closed_ratio}}},
      {"gpu_pass_ms",
       {{"visibility", s.gpu_passes.visibility_ms},
        {"receivers", s.gpu_passes.receivers_ms},
        {"conservation", s.gpu_passes.conservation_ms},
        {"apply", s.gpu_passes.apply_ms},
        {"selection", s.gpu_passes.selection_ms},
        {"batches", s.gpu_passes.batches},
        {"batch_shooters", s.gpu_passes.batch_shooters}}},
      {"visibility_maps",
       {{"maps", s.map_sides.maps},
        {"mean_side", s.map_sides.maps > 0 ? s.map_sides.side_sum / double(s.map_sides.maps) : 0.0},
        {"smallest_side", s.map_sides.smallest},
        {"largest_side", r.settings.gpu_visibility_resolution}}},
      {"settings", settings_to_json(r.settings)},
      {"warnings", warnings},
      {"history", history},
  };
}

}  // namespace radbake
