#include "reference_solver.h"

#include <algorithm>
#include <array>
#include <chrono>
#include <cmath>
#include <stdexcept>

#include "ray_scene.h"


namespace radbake {

struct ReferenceSolver::Impl {
  const Scene& scene;
  const Elements& elements;
  Settings settings;
  EffectPlan plan;
  RayScene rays;
  double ray_offset = 0;
  Solution solution;
  TailEstimator tail;
  std::vector<double> block_power;                  // unshot power per selection block (solver.patch_size^2 texels), for selection
  std::vector<std::vector<std::uint32_t>> block_members;
  std::vector<std::uint32_t> block_of;
  std::vector<double> delivered_scratch;            // per receiver, one shot
  std::vector<double> factor_scratch;               // per receiver, one shot: its factor
  std::vector<signed char> face_scratch;            // per receiver, one shot: which face (0 front, 1 back) or hemisphere
  bool lights_shot = false;
  std::chrono::steady_clock::time_point start = std::chrono::steady_clock::now();

  Impl(const Scene& s, const Elements& e, const Settings& st, EffectPlan effect_plan)
      : scene(s), elements(e), settings(st), plan(std::move(effect_plan)), rays(s) {
    ray_offset = surface_offset(scene);

    const std::size_t n = elements.size();
    solution.irradiance.assign(3 * n, 0);
    solution.radiosity.assign(3 * n, 0);
    solution.unshot.assign(3 * n, 0);
    solution.backend = "reference";
    solution.device = rays.device_name();
    delivered_scratch.assign(n, 0);
    factor_scratch.assign(n, 0);
    face_scratch.assign(n, 0);
    for (std::size_t i = 0; i < n; ++i) {
      const Vec3 emission = elements.emission(i);
      for (int c = 0; c < 3; ++c) solution.radiosity[3 * i + c] = solution.unshot[3 * i + c] = emission[c];
    }
    // An emitter that reaches nothing (the effect plan's receivers rule) is never shot.
    for (std::uint32_t i : plan.unreaching_emitters)
      for (int c = 0; c < 3; ++c) solution.unshot[3 * i + c] = 0;
    solution.energy = starting_energy(scene, elements, plan);

    const int p = settings.solver_patch_size, res = elements.atlas_resolution;
    const int blocks_per_row = (res + p - 1) / p;
    block_of.resize(n);
    block_power.assign(static_cast<std::size_t>(blocks_per_row) * blocks_per_row, 0);
    block_members.resize(block_power.size());
    for (std::size_t i = 0; i < n; ++i) {
      const std::uint32_t x = elements.texel[i] % res, y = elements.texel[i] / res;
      block_of[i] = (y / p) * blocks_per_row + x / p;
      block_members[block_of[i]].push_back(static_cast<std::uint32_t>(i));
      block_power[block_of[i]] += unshot_power(i);
    }
  }

  double unshot_power(std::size_t i) const {
    return (solution.unshot[3 * i] + solution.unshot[3 * i + 1] + solution.unshot[3 * i + 2]) * elements.area[i];
  }

  // Which side of element j faces point q: +1 front, -1 back (two-sided only), 0 none.
  int facing(std::size_t j, Vec3 to_q) const {
    const double c = dot(elements.normal(j), to_q);
    if (c > 0) return 1;
    if (c < 0 && elements.two_sided[j]) return -1;
    return 0;
  }

  bool visible(Vec3 from, Vec3 to) const { return !rays.occluded(from, to); }

  // Adds `dh` (W/m^2 per channel) of irradiance to receiver j and returns the received power.
  double receive(std::size_t j, Vec3 dh) {
    const Vec3 rho = elements.reflectance(j);
    if (!plan.colour) dh = {dh.x, dh.x, dh.x};  // grey (effects.colour): every channel is the red one
    for (int c = 0; c < 3; ++c) {
      solution.irradiance[3 * j + c] += dh[c];
      solution.radiosity[3 * j + c] += rho[c] * dh[c];
      if (plan.interreflection) solution.unshot[3 * j + c] += rho[c] * dh[c];
    }
    return channel_sum(dh) * elements.area[j];
  }

  // Does the ray from `from` along unit `d` first hit a face that receives light from there: a
  // double-sided one or the front of a single-sided one (the back of a single-sided face absorbs)?
  bool receives_along(Vec3 from, Vec3 d, double far) const {
    const RayScene::Hit hit = rays.first_hit(from, d, 0, far);
    if (hit.triangle < 0) return false;
    const Triangle& triangle = scene.triangles[hit.triangle];
    return plan.back_receives(triangle, static_cast<std::size_t>(hit.triangle)) || dot(triangle.normal(), d) < 0;
  }

  // Whether receiving faces close the hemisphere around `axis` seen from `eye`: on a kCoverageGrid^2
  // grid of the stereographic map the GPU renders, the cells whose ray hits no such face
  // (leaving out the disk's outer two cells) weigh at most 1% of the hemisphere, cosine-weighted
  // for an element, by solid angle for a light, as on the GPU (shaders/shot_scale.comp.glsl,
  // which also grows every covered pixel by one for the rasteriser's slivers; rays leave none).
  // `whole` is what the shooter sends through it, in the receivers' unit.
  struct Coverage {
    double whole = 0;
    bool closed = false;
  };
  static constexpr int kCoverageGrid = 64;
  // The rays go in kCoverageRounds interleaved rounds, each spread over the whole disk, and stop
  // as soon as the open weight passes 1%: an open scene (the Cornell box's missing wall) is
  // decided after the first round. The open weight only grows, so stopping early gives the
  // answer all the rays would.
  static constexpr int kCoverageRounds = 8;
  Coverage hemisphere_coverage(Vec3 eye, Vec3 axis, bool cosine, double whole) const {
    if (!plan.visibility) return {whole, plan.shots_closed};  // no rays: the effect plan knows
    Vec3 t, b;
    orthonormal_basis(axis, t, b);
    const int g = kCoverageGrid;
    const double far = 4 * scene.diagonal() + 1;
    const double inner_rim = 1 - 4.0 / g;
    const auto cell = [g](int p) { return std::array<double, 2>{(p % g + 0.5) / g * 2 - 1, (p / g + 0.5) / g * 2 - 1}; };
    const auto weight_of = [cosine](double q) {
      const double solid = 1 / ((1 + q) * (1 + q));
      return cosine ? solid * (1 - q) / (1 + q) : solid;
    };
    double all = 0;
    for (int p = 0; p < g * g; ++p) {
      const auto [x, y] = cell(p);
      if (const double q = x * x + y * y; q < 1) all += weight_of(q);
    }
    const double open_limit = 1e-2 * all;
    double open = 0;
    for (int round = 0; round < kCoverageRounds && open <= open_limit; ++round) {
      double open_in_round = 0;
#pragma omp parallel for schedule(static) reduction(+ : open_in_round)
      for (int p = round; p < g * g; p += kCoverageRounds) {
        const auto [x, y] = cell(p);
        const double q = x * x + y * y;
        if (q >= inner_rim * inner_rim) continue;  // the rim, and outside the disk
        const Vec3 d = (t * (2 * x) + b * (2 * y) + axis * (1 - q)) / (1 + q);
        if (!receives_along(eye, d, far)) open_in_round += weight_of(q);
      }
      open += open_in_round;
    }
    return {whole, all > 0 && open <= open_limit};
  }

  // Adds factor_scratch[j] x power x scale[face] to every receiver that has a factor, records
  // the conservation of each face, and returns the power that arrived.
  double deliver(Vec3 power, const std::array<double, 2>& gathered, const std::array<Coverage, 2>& coverage, int faces) {
    std::array<double, 2> scale{1, 1};
    for (int f = 0; f < faces; ++f) {
      scale[f] = shot_scale(gathered[f], coverage[f].whole, coverage[f].closed, settings.solver_normalize_shots);
      solution.conservation.record(gathered[f], coverage[f].whole, coverage[f].closed, scale[f]);
    }
    const long count = static_cast<long>(elements.size());
#pragma omp parallel for schedule(static)
    for (long jl = 0; jl < count; ++jl) {
      const std::size_t j = static_cast<std::size_t>(jl);
      const double f = factor_scratch[j];
      delivered_scratch[j] = f > 0 ? receive(j, power * (f * scale[face_scratch[j]])) : 0;
    }
    double delivered = 0;
    for (double d : delivered_scratch) delivered += d;
    return delivered;
  }

  // Shoots element i's unshot radiosity to every receiver; returns the power that arrived.
  double shoot_element(std::size_t i) {
    const Vec3 u{solution.unshot[3 * i], solution.unshot[3 * i + 1], solution.unshot[3 * i + 2]};
    const Vec3 ci = elements.position(i), ni = elements.normal(i);
    const double area_i = elements.area[i];
    const bool two_sided_i = elements.two_sided[i] != 0;
    const int m = settings.solver_subdisks;
    const double side = std::sqrt(area_i);
    Vec3 t, b;
    orthonormal_basis(ni, t, b);
    const std::size_t n = elements.size();
    const long count = static_cast<long>(n);
#pragma omp parallel for schedule(dynamic, 256)
    for (long jl = 0; jl < count; ++jl) {
      const std::size_t j = static_cast<std::size_t>(jl);
      factor_scratch[j] = 0;
      if (j == i || !plan.receiver(j)) continue;
      const Vec3 cj = elements.position(j);
      const Vec3 to_shooter = ci - cj;
      const int side_j = facing(j, to_shooter);
      const double cos_i_centre = -dot(ni, to_shooter);
      const int side_i = cos_i_centre > 0 ? 1 : (two_sided_i && cos_i_centre < 0 ? -1 : 0);
      if (side_j == 0 || side_i == 0) continue;
      const Vec3 nj = elements.normal(j) * side_j, ni_facing = ni * side_i;
      // Near field (receiver within two shooter widths): the disk approximation saturates, so
      // the shooter is split finer there; far receivers keep the configured m.
      const int sub = dot(to_shooter, to_shooter) < 4 * area_i ? std::max(m, kNearFieldSubdisks) : m;
      const double sub_area = area_i / (sub * sub);
      double f = 0;
      for (int a = 0; a < sub; ++a)
        for (int c = 0; c < sub; ++c) {
          const Vec3 s = ci + t * (((a + 0.5) / sub - 0.5) * side) + b * (((c + 0.5) / sub - 0.5) * side);
          const Vec3 d = s - cj;
          const double r2 = dot(d, d), r = std::sqrt(r2);
          f += point_to_disk(sub_area, dot(nj, d) / r, -dot(ni_facing, d) / r, r2);
        }
      if (two_sided_i) f *= 0.5;  // a two-sided element sends half its exitance out of each face
      if (f <= 0) continue;
      if (plan.visibility && !visible(cj + nj * ray_offset, ci + ni_facing * ray_offset)) continue;
      factor_scratch[j] = f;
      face_scratch[j] = side_i > 0 ? 0 : 1;
    }
    // Conservation per face (docs/gpu.md): what the receivers gathered against what the face's
    // hemisphere can give.
    const int faces = two_sided_i ? 2 : 1;
    const double share = two_sided_i ? 0.5 : 1.0;
    std::array<double, 2> gathered{0, 0};
    for (std::size_t j = 0; j < n; ++j)
      if (factor_scratch[j] > 0) gathered[face_scratch[j]] += factor_scratch[j] * elements.area[j];
    std::array<Coverage, 2> coverage;
    for (int face = 0; face < faces; ++face) {
      const Vec3 axis = face == 0 ? ni : ni * -1.0;
      coverage[face] = hemisphere_coverage(ci + axis * ray_offset, axis, true, share * area_i);
    }
    return deliver(u, gathered, coverage, faces);
  }

  // Lambert's law from one light; returns the power that arrived.
  // A point light is two hemispheres, around +y and -y (a receiver with dz = 0 in the upper
  // one), and a spot one around its direction, as on the GPU; a directional light has no
  // hemisphere and is not scaled.
  double shoot_light(const Light& light) {
    const std::size_t n = elements.size();
    const long count = static_cast<long>(n);
    const double far = 4 * scene.diagonal() + 1;
#pragma omp parallel for schedule(dynamic, 256)
    for (long jl = 0; jl < count; ++jl) {
      const std::size_t j = static_cast<std::size_t>(jl);
      factor_scratch[j] = 0;
      face_scratch[j] = 0;
      if (!plan.receiver(j)) continue;
      const Vec3 cj = elements.position(j);
      Vec3 to_light;
      double scale;
      if (light.type == Light::Type::directional) {
        to_light = -light.direction;
        scale = 1;
      } else {
        to_light = light.position - cj;
        const double r2 = dot(to_light, to_light);
        if (!(r2 > 0)) continue;
        scale = 1 / r2;
        to_light = to_light / std::sqrt(r2);
        if (light.type == Light::Type::spot) scale *= spot_attenuation(light, dot(light.direction, -to_light));
        if (light.type == Light::Type::point && to_light.y > 0) face_scratch[j] = 1;  // below the light: the -y hemisphere
      }
      const int side = facing(j, to_light);
      if (side == 0 || scale <= 0) continue;
      const Vec3 nj = elements.normal(j) * side;
      const double cos_j = dot(nj, to_light);
      const Vec3 target = light.type == Light::Type::directional ? cj + to_light * far : light.position;
      if (plan.visibility && !visible(cj + nj * ray_offset, target)) continue;
      factor_scratch[j] = scale * cos_j;
    }
    std::array<double, 2> gathered{0, 0};
    for (std::size_t j = 0; j < n; ++j)
      if (factor_scratch[j] > 0) gathered[face_scratch[j]] += factor_scratch[j] * elements.area[j];
    std::array<Coverage, 2> coverage;
    int faces = 1;
    if (light.type == Light::Type::point) {
      faces = 2;
      coverage[0] = hemisphere_coverage(light.position, {0, 1, 0}, false, 2 * kPi);
      coverage[1] = hemisphere_coverage(light.position, {0, -1, 0}, false, 2 * kPi);
    } else if (light.type == Light::Type::spot) {
      coverage[0] = hemisphere_coverage(light.position, light.direction, false, light_solid_angle_weight(light));
    } else {
      faces = 0;  // directional: scale 1
    }
    return deliver(light.intensity, gathered, coverage, faces);
  }

  void refresh_block_power() {
    std::fill(block_power.begin(), block_power.end(), 0.0);
    for (std::size_t i = 0; i < elements.size(); ++i) block_power[block_of[i]] += unshot_power(i);
  }

  void record(std::int64_t iterations_done) {
    solution.last.iteration = iterations_done;
    solution.last.residual = residual();
    solution.last.elapsed_ms = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - start).count();
    solution.history.push_back(solution.last);
    tail.observe(solution.energy.unshot, [&] { return solution.irradiance; });
  }

  double total_unshot() const {
    double s = 0;
    for (std::size_t i = 0; i < elements.size(); ++i) s += unshot_power(i);
    return s;
  }

  double residual() const {
    return solution.energy.injected > 0 ? solution.energy.unshot / solution.energy.injected : 0.0;
  }
};

ReferenceSolver::ReferenceSolver(const Scene& scene, const Elements& elements, const Settings& settings, EffectPlan plan)
    : impl_(std::make_unique<Impl>(scene, elements, settings, std::move(plan))) {
  impl_->solution.energy.unshot = impl_->total_unshot();
}

ReferenceSolver::~ReferenceSolver() = default;

void ReferenceSolver::shoot_lights() {
  Impl& s = *impl_;
  if (s.lights_shot) return;
  s.lights_shot = true;
  for (const Light& light : s.scene.lights) {
    const double delivered = s.shoot_light(light);
    s.solution.energy.injected += delivered;
    if (light.type == Light::Type::directional) {
      s.solution.energy.emitted += delivered;  // no finite output: it is what reaches the scene
    } else {
      s.solution.energy.escaped += channel_sum(light.intensity) * light_solid_angle_weight(light) - delivered;
    }
    ++s.solution.last.shots;
    s.solution.energy.unshot = s.total_unshot();
    s.record(s.solution.last.iteration + 1);
  }
  s.refresh_block_power();
}

bool ReferenceSolver::shoot_next_block() {
  Impl& s = *impl_;
  const auto best = std::max_element(s.block_power.begin(), s.block_power.end());
  if (best == s.block_power.end() || !(*best > 0)) return false;
  const std::size_t block = static_cast<std::size_t>(best - s.block_power.begin());
  for (std::uint32_t i : s.block_members[block]) {
    const double shot = s.unshot_power(i);
    if (!(shot > 0)) continue;
    const double delivered = s.shoot_element(i);
    s.solution.energy.escaped += shot - delivered;
    for (int c = 0; c < 3; ++c) s.solution.unshot[3 * i + c] = 0;
    ++s.solution.last.shots;
  }
  // Receivers anywhere may have gained unshot power: recompute the selection table.
  s.refresh_block_power();
  s.solution.energy.unshot = s.total_unshot();
  s.record(s.solution.last.iteration + 1);
  return true;
}

EnergyBalance ReferenceSolver::energy() const {
  EnergyBalance e = impl_->solution.energy;
  e.absorbed = e.unfollowed = 0;
  for (std::size_t j = 0; j < impl_->elements.size(); ++j) {
    const Vec3 rho = impl_->elements.reflectance(j);
    for (int c = 0; c < 3; ++c) {
      const double power = impl_->solution.irradiance[3 * j + c] * impl_->elements.area[j];
      e.absorbed += (1 - rho[c]) * power;
      if (!impl_->plan.interreflection) e.unfollowed += rho[c] * power;
    }
  }
  e.unshot = impl_->total_unshot();
  return e;
}

double ReferenceSolver::residual() const { return impl_->residual(); }
const Solution& ReferenceSolver::state() const { return impl_->solution; }
std::vector<double> ReferenceSolver::current_radiosity() const { return impl_->solution.radiosity; }
Solution ReferenceSolver::snapshot() const {
  Solution out = impl_->solution;
  out.energy = energy();
  impl_->tail.estimate(out, impl_->elements, impl_->solution.energy.unshot);
  return out;
}

SolverState ReferenceSolver::save_state() const { return {.solution = impl_->solution, .tail = impl_->tail.checkpoints(), .buffers = {}}; }

void ReferenceSolver::restore_state(SolverState state) {
  Impl& s = *impl_;
  const std::size_t values = 3 * s.elements.size();
  if (state.solution.irradiance.size() != values || state.solution.radiosity.size() != values || state.solution.unshot.size() != values)
    throw std::invalid_argument("reference solver state: " + std::to_string(state.solution.irradiance.size()) + " values for " +
                                std::to_string(values));
  state.solution.backend = s.solution.backend;
  state.solution.device = s.solution.device;
  s.solution = std::move(state.solution);
  s.tail.restore(std::move(state.tail));
  s.lights_shot = true;
  s.refresh_block_power();
}

Solution ReferenceSolver::solve(const ProgressCallback& on_progress) {
  Impl& s = *impl_;
  s.start = solve_start(s.solution);
  shoot_lights();
  run_progressive_refinement(
      s.settings, s.solution, [&] { return s.residual(); },
      [&] {
        return chart_stop_measures(s.settings, s.elements, s.tail, s.solution.irradiance, s.solution.unshot, s.solution.radiosity,
                                   s.solution.energy.unshot);
      },
      [&] { return shoot_next_block(); }, on_progress);
  s.solution.energy = energy();
  return snapshot();
}

}  // namespace radbake
