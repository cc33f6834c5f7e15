#include "solver.h"

#include <algorithm>
#include <cmath>

#include "error_model.h"
#include "gpu_solver.h"
#include "reference_solver.h"

namespace radbake {

double spot_attenuation(const Light& light, double cos_angle) {
  const double cos_outer = std::cos(light.outer_cone), cos_inner = std::cos(light.inner_cone);
  const double t = std::clamp((cos_angle - cos_outer) / std::max(cos_inner - cos_outer, 1e-9), 0.0, 1.0);
  return t * t;
}

double shot_scale(double gathered, double whole, bool closed, bool normalize) {
  if (!normalize || !(gathered > 0)) return 1;
  return closed ? whole / gathered : std::min(1.0, whole / gathered);
}

double surface_offset(const Scene& scene) { return 1e-5 * scene.diagonal(); }

EnergyBalance starting_energy(const Scene& scene, const Elements& elements, const EffectPlan& plan) {
  EnergyBalance e;
  for (std::size_t i = 0; i < elements.size(); ++i) e.emitted += channel_sum(elements.emission(i)) * elements.area[i];
  e.injected = e.emitted;
  for (std::uint32_t i : plan.unreaching_emitters) {
    const double power = channel_sum(elements.emission(i)) * elements.area[i];
    e.escaped += power, e.injected -= power;
  }
  for (const Light& light : scene.lights)
    if (light.type != Light::Type::directional) e.emitted += channel_sum(light.intensity) * light_solid_angle_weight(light);
  return e;
}

double light_solid_angle_weight(const Light& light) {
  if (light.type == Light::Type::point) return 4 * kPi;
  // 2 pi integral of the attenuation over the cone, by the midpoint rule (smooth integrand).
  const int steps = 4096;
  double sum = 0;
  for (int i = 0; i < steps; ++i) {
    const double theta = (i + 0.5) / steps * light.outer_cone;
    sum += spot_attenuation(light, std::cos(theta)) * std::sin(theta);
  }
  return 2 * kPi * sum * light.outer_cone / steps;
}

void Solution::Conservation::record(double gathered, double whole, bool closed_map, double scale) {
  ++shots;
  if (closed_map) ++closed;
  if (scale < 1 - 1e-6) ++scaled_down;
  if (scale > 1 + 1e-6) ++scaled_up;
  if (whole > 0 && gathered > 0) {
    highest_ratio = std::max(highest_ratio, gathered / whole);
    if (closed_map) lowest_closed_ratio = std::min(lowest_closed_ratio, gathered / whole);
  }
}

const char* to_string(StopReason reason) {
  switch (reason) {
    case StopReason::converged: return "converged";
    case StopReason::max_iterations: return "max_iterations";
    case StopReason::max_seconds: return "max_seconds";
    case StopReason::cancelled: return "cancelled";
  }
  return "unknown";
}

double chart_residual(const Elements& elements, const std::vector<double>& unshot, const std::vector<double>& radiosity) {
  struct Chart {
    double unshot = 0, radiosity = 0, reflected = 0, area = 0;
  };
  const auto most = std::max_element(elements.chart.begin(), elements.chart.end());
  std::vector<Chart> charts(most == elements.chart.end() ? 0 : *most + 1);  // ids are the atlas's, 0 up
  for (std::size_t i = 0; i < elements.size(); ++i) {
    const double a = elements.area[i];
    Chart& c = charts[elements.chart[i]];
    c.unshot += std::max(unshot[3 * i] + unshot[3 * i + 1] + unshot[3 * i + 2], 0.0) * a;
    c.radiosity += (radiosity[3 * i] + radiosity[3 * i + 1] + radiosity[3 * i + 2]) * a;
    c.reflected += channel_sum(elements.reflectance(i)) / 3 * a;
    c.area += a;
  }
  double squares = 0, area = 0;
  for (const Chart& c : charts) {
    if (!(c.radiosity > 0)) continue;
    const double r = std::min(c.unshot / c.radiosity / std::max(1 - c.reflected / c.area, 1e-6), 1.0);
    squares += r * r * c.area;
    area += c.area;
  }
  return area > 0 ? std::sqrt(squares / area) : 0;
}

void run_progressive_refinement(const Settings& settings, Solution& solution, const std::function<double()>& residual,
                                const std::function<ChartStopMeasures()>& measure_now, const std::function<bool()>& shoot_next,
                                const ProgressCallback& on_progress) {
  const SolverProgress& last = solution.last;
  const bool by_charts = settings.solver_stop_chart_residual > 0;
  // Kept in the solution, so that a bake resumed from a checkpoint evaluates when it would have.
  double& evaluated_residual = solution.chart_residual_evaluated_residual;
  std::int64_t& evaluated_iteration = solution.chart_residual_evaluated_iteration;
  const auto stop = [&](StopReason reason, const char* by) {
    solution.stop_reason = reason;
    solution.converged_by = by;
  };
  while (true) {
    const double r = residual();
    if (by_charts) {
      if (evaluated_residual < 0 || r <= 0.9 * evaluated_residual || last.iteration >= evaluated_iteration + 16) {
        const ChartStopMeasures now = measure_now();
        solution.chart_residual = now.chart_residual, solution.tail_share = now.tail_share, solution.tail_next_bounce = now.tail_next_bounce;
        evaluated_residual = r, evaluated_iteration = last.iteration;
      }
      const bool tail_small = !(settings.solver_stop_tail_error > 0) ||
                              ErrorModel::tail_term(solution.tail_share, solution.tail_next_bounce) <= settings.solver_stop_tail_error;
      if (solution.chart_residual <= settings.solver_stop_chart_residual && tail_small) return stop(StopReason::converged, "chart_residual");
    } else if (r <= settings.solver_stop_residual) {
      return stop(StopReason::converged, "residual");
    }
    if (last.iteration >= settings.solver_max_iterations) return stop(StopReason::max_iterations, "");
    if (settings.solver_max_seconds > 0 && last.elapsed_ms >= settings.solver_max_seconds * 1000) return stop(StopReason::max_seconds, "");
    if (!shoot_next()) return stop(StopReason::converged, "nothing_unshot");
    if (on_progress && !on_progress(last)) return stop(StopReason::cancelled, "");
  }
}

void apply_ambient_correction(Solution& s, const Elements& elements) {
  double area = 0;
  Vec3 unshot_power{0, 0, 0}, reflected{0, 0, 0};
  for (std::size_t i = 0; i < elements.size(); ++i) {
    const Vec3 rho = elements.reflectance(i);
    area += elements.area[i];
    for (int c = 0; c < 3; ++c) {
      unshot_power[c] += s.unshot[3 * i + c] * elements.area[i];
      reflected[c] += rho[c] * elements.area[i];
    }
  }
  if (area <= 0) return;
  for (int c = 0; c < 3; ++c) {
    const double rho_mean = reflected[c] / area;
    // A scene of perfect mirrors of light (rho = 1) has no finite ambient: leave it out.
    s.ambient[c] = rho_mean < 1 ? unshot_power[c] / area / (1 - rho_mean) : 0;
  }
  for (std::size_t i = 0; i < elements.size(); ++i) {
    const Vec3 rho = elements.reflectance(i);
    for (int c = 0; c < 3; ++c) {
      s.irradiance[3 * i + c] += s.ambient[c];
      s.radiosity[3 * i + c] += rho[c] * s.ambient[c];
    }
  }
}

void TailEstimator::observe(double unshot, const std::function<std::vector<double>()>& read_irradiance) {
  if (!checkpoints_.empty() && !(unshot <= 0.5 * checkpoints_.back().unshot)) return;
  checkpoints_.push_back({unshot, read_irradiance()});
  if (checkpoints_.size() > 2) checkpoints_.erase(checkpoints_.begin());
}

TailEstimator::Extrapolation TailEstimator::extrapolate(const Elements& elements, const std::vector<double>& irradiance, double unshot) const {
  // Nothing unshot, nothing to come; and a window in which nothing was shot (both 0, as in a
  // direct-only bake once the lights have shot) would make the gain 0 / 0.
  if (!(unshot > 0)) return {};
  for (auto c = checkpoints_.rbegin(); c != checkpoints_.rend(); ++c) {
    if (!(c->unshot >= 1.5 * unshot) || c->irradiance.size() != irradiance.size()) continue;
    const double fall = c->unshot - unshot, gain = unshot / fall;
    Extrapolation out;
    out.tail.resize(irradiance.size());
    double delivered = 0;  // W, the three channels summed, as the unshot power is
    for (std::size_t k = 0; k < out.tail.size(); ++k) {
      const double window = std::max(irradiance[k] - c->irradiance[k], 0.0);
      out.tail[k] = window * gain;
      delivered += window * elements.area[k / 3];
    }
    out.next_bounce = delivered > 0 ? fall / delivered : 0;
    return out;
  }
  return {};
}

namespace {

double tail_share_of(const Elements& elements, const std::vector<double>& irradiance, const std::vector<double>& tail) {
  if (tail.size() != irradiance.size()) return 0;
  double tail_squares = 0, answer_squares = 0;
  for (std::size_t i = 0; i < elements.size(); ++i) {
    const double extra = tail[3 * i] + tail[3 * i + 1] + tail[3 * i + 2];
    const double answer = extra + irradiance[3 * i] + irradiance[3 * i + 1] + irradiance[3 * i + 2];
    tail_squares += extra * extra * elements.area[i];
    answer_squares += answer * answer * elements.area[i];
  }
  return answer_squares > 0 ? std::sqrt(tail_squares / answer_squares) : 0;
}

}  // namespace

void TailEstimator::estimate(Solution& solution, const Elements& elements, double unshot) const {
  Extrapolation e = extrapolate(elements, solution.irradiance, unshot);
  solution.tail = std::move(e.tail);
  solution.tail_power = 0;
  for (std::size_t k = 0; k < solution.tail.size(); ++k) solution.tail_power += solution.tail[k] * elements.area[k / 3];
  solution.tail_share = tail_share_of(elements, solution.irradiance, solution.tail);
  solution.tail_next_bounce = e.next_bounce;
}

TailEstimator::Measures TailEstimator::measure(const Elements& elements, const std::vector<double>& irradiance, double unshot) const {
  const Extrapolation e = extrapolate(elements, irradiance, unshot);
  return {.share = tail_share_of(elements, irradiance, e.tail), .next_bounce = e.next_bounce};
}

ChartStopMeasures chart_stop_measures(const Settings& settings, const Elements& elements, const TailEstimator& tail,
                                      const std::vector<double>& irradiance, const std::vector<double>& unshot,
                                      const std::vector<double>& radiosity, double unshot_power) {
  ChartStopMeasures out{.chart_residual = chart_residual(elements, unshot, radiosity)};
  if (settings.solver_stop_tail_error > 0) {
    const TailEstimator::Measures m = tail.measure(elements, irradiance, unshot_power);
    out.tail_share = m.share, out.tail_next_bounce = m.next_bounce;
  }
  return out;
}

void apply_extrapolated_tail(Solution& s, const Elements& elements) {
  if (s.tail.size() != s.irradiance.size()) return;
  for (std::size_t i = 0; i < elements.size(); ++i) {
    const Vec3 rho = elements.reflectance(i);
    for (int c = 0; c < 3; ++c) {
      s.irradiance[3 * i + c] += s.tail[3 * i + c];
      s.radiosity[3 * i + c] += rho[c] * s.tail[3 * i + c];
    }
  }
}

std::unique_ptr<Solver> make_solver(const Scene& scene, const Elements& elements, const Settings& settings, gpu::Context* context,
                                    const EffectPlan& plan, const SetupStop& stop) {
  switch (settings.solver_backend) {
    case Backend::reference: return std::make_unique<ReferenceSolver>(scene, elements, settings, plan);
    case Backend::vulkan: return std::make_unique<GpuSolver>(scene, elements, settings, context, plan, stop);
  }
  throw SettingsError("solver.backend", "unknown backend");
}

}  // namespace radbake
