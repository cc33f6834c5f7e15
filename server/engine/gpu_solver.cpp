#include "gpu_solver.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <limits>
#include <map>
#include <optional>
#include <mutex>
#include <numbers>
#include <span>
#include <tuple>

#include "gpu/context.h"
#include "gpu/element_buffers.h"
#include "gpu/pass_sequence.h"
#include "gpu/patch_power.h"
#include "gpu/receivers.h"
#include "gpu/shot_apply.h"
#include "gpu/shot_scale.h"
#include "gpu/unshot_power.h"
#include "gpu/visibility.h"
#include "gpu_shared.h"
#include "uv_charts.h"

namespace radbake {
namespace {

std::string env_or(const char* name, const char* fallback) {
  const char* value = std::getenv(name);
  return value && *value ? value : fallback;
}

std::int64_t env_count(const char* name, std::int64_t fallback) {
  const std::string text = env_or(name, "");
  if (text.empty()) return fallback;
  char* end = nullptr;
  const long long value = std::strtoll(text.c_str(), &end, 10);
  if (*end != 0 || value < 0) throw std::runtime_error(std::string(name) + ": expected a count, got '" + text + "'");
  return value;
}

using gpu::Buffer;
using gpu::Shooter;

constexpr int kMaxSplitsPerEdge = 64;
constexpr std::uint32_t kTimestamps = 6;  // per batch: start and the end of each of five passes
// Below this many pieces few clusters are far and small enough for the visibility pass's compute
// rasteriser (the Cornell box's maps are all near pieces), and its dispatch is left out.
constexpr std::size_t kMinPiecesToRaster = 16384;

// The receivers in the order the receivers pass reads them: by chart, and by texel within each
// chart (element order interleaves every chart that crosses an atlas row). A subgroup's lanes
// then hold neighbouring texels of one surface, which mostly agree on whether a shooter can
// reach them (which side of its plane they lie, which face they show it), and a subgroup runs a
// shooter's form factor and visibility test when any of its lanes needs them. On the Cornell box
// the receivers pass took 11% less time at a 256^2 atlas and 18-23% at 640^2 (docs/performance.md,
// 2026-12-24).
std::vector<std::uint32_t> chart_order(const Elements& el, std::vector<std::uint32_t> receivers) {
  std::stable_sort(receivers.begin(), receivers.end(), [&](std::uint32_t a, std::uint32_t b) {
    return std::pair(el.chart[a], el.texel[a]) < std::pair(el.chart[b], el.texel[b]);
  });
  return receivers;
}

// Per scene triangle t and edge k (corner k to k + 1), at [3 t + k]: the triangle across it
// (vertex positions welded), with TRIANGLE_WINDING_FLIPS where both run the edge the same way;
// or TRIANGLE_BOUNDARY, TRIANGLE_NON_MANIFOLD. The receivers' walk along an occluder's surface
// for light shooters reads it (receivers.comp.glsl light_walk).
std::vector<std::uint32_t> triangle_neighbours(const Scene& scene) {
  const Welding welding = weld_triangles(scene);
  std::vector<std::uint32_t> out(scene.triangles.size() * 3);
  for (std::size_t t = 0; t < scene.triangles.size(); ++t)
    for (int k = 0; k < 3; ++k) {
      const int count = welding.edge_uses[t][k], across = welding.neighbours[t][k];
      if (count > 2 || across < 0) {
        out[t * 3 + k] = count > 2 ? TRIANGLE_NON_MANIFOLD : TRIANGLE_BOUNDARY;
        continue;
      }
      // Consistent windings run a shared edge in opposite directions: b to a in the neighbour.
      const auto& v = welding.vertex[t];
      const auto& w = welding.vertex[static_cast<std::size_t>(across)];
      bool opposite = false;
      for (int m = 0; m < 3; ++m) opposite = opposite || (w[m] == v[(k + 1) % 3] && w[(m + 1) % 3] == v[k]);
      out[t * 3 + k] = static_cast<std::uint32_t>(across) | (opposite ? 0u : TRIANGLE_WINDING_FLIPS);
    }
  return out;
}

gpu::vec4 v4(Vec3 v, double w) {
  return {static_cast<float>(v.x), static_cast<float>(v.y), static_cast<float>(v.z), static_cast<float>(w)};
}

// Each triangle cut into n x n similar pieces, n = ceil(longest edge / max_edge): the
// stereographic map bends straight edges, and small pieces keep the bend below a pixel or two.
// Positions relative to `origin` (see Impl::origin).
std::vector<gpu::VisibilityVertex> tessellate(const Scene& scene, double max_edge, Vec3 origin) {
  std::vector<gpu::VisibilityVertex> out;
  for (std::size_t t = 0; t < scene.triangles.size(); ++t) {
    const auto& p = scene.triangles[t].position;
    const double longest = std::max({length(p[1] - p[0]), length(p[2] - p[1]), length(p[0] - p[2])});
    const int n = std::clamp(static_cast<int>(std::ceil(longest / max_edge)), 1, kMaxSplitsPerEdge);
    const auto at = [&](int i, int j) {
      const Vec3 q = p[0] + (p[1] - p[0]) * (double(i) / n) + (p[2] - p[0]) * (double(j) / n) - origin;
      return gpu::VisibilityVertex{static_cast<float>(q.x), static_cast<float>(q.y), static_cast<float>(q.z),
                                   static_cast<std::uint32_t>(t)};
    };
    for (int i = 0; i < n; ++i)
      for (int j = 0; i + j < n; ++j) {
        out.push_back(at(i, j)), out.push_back(at(i + 1, j)), out.push_back(at(i, j + 1));
        if (i + j + 1 < n) out.push_back(at(i + 1, j)), out.push_back(at(i + 1, j + 1)), out.push_back(at(i, j + 1));
      }
  }
  return out;
}

Buffer upload(const gpu::Context& context, std::size_t count, const std::function<gpu::vec4(std::size_t)>& value, gpu::Memory memory) {
  Buffer buffer = context.create_buffer(std::max<std::size_t>(count, 1) * sizeof(gpu::vec4), vk::BufferUsageFlagBits::eStorageBuffer, memory);
  std::vector<gpu::vec4> values(count);
  for (std::size_t i = 0; i < count; ++i) values[i] = value(i);
  context.upload(buffer, std::span<const gpu::vec4>(values));
  return buffer;
}

template <typename T>
Buffer upload_values(const gpu::Context& context, std::span<const T> values, gpu::Memory memory) {
  Buffer buffer = context.create_buffer(std::max<std::size_t>(values.size_bytes(), 16), vk::BufferUsageFlagBits::eStorageBuffer, memory);
  context.upload(buffer, values);
  return buffer;
}

// gpu.memory: auto puts the large buffers in device memory on a discrete GPU only.
gpu::Memory memory_for(const Settings& settings, const gpu::Context& context) {
  if (settings.gpu_memory == "device") return gpu::Memory::device;
  if (settings.gpu_memory == "host") return gpu::Memory::host;
  return context.discrete() ? gpu::Memory::device : gpu::Memory::host;
}

// gpu.batch, or fewer where a batch's factors (one per element and shooter) or maps (one pixel per
// map texel and shooter) would not fit one texel-buffer view: the receivers and apply passes bind
// them as texel buffers (receivers.comp.glsl), whose views hold at most maxTexelBufferElements
// texels (2^27 on lavapipe: 32 shooters at 4.2M texels or at 2048^2 maps). A batch is at least
// the two maps of a point light's hemispheres (map_layers).
std::uint32_t batch_for(const Settings& settings, const gpu::Context& context, std::uint32_t element_count) {
  const std::uint64_t map = std::uint64_t(settings.gpu_visibility_resolution) * std::uint64_t(settings.gpu_visibility_resolution);
  const std::uint64_t per_shooter = std::max<std::uint64_t>({element_count, map, 1});
  const std::uint64_t fits = context.max_texel_buffer_elements() / per_shooter;
  if (fits < 2)
    throw SceneError("the atlas's " + std::to_string(element_count) + " texels and " + std::to_string(settings.gpu_visibility_resolution) +
                     "^2 maps are more than " + context.device_name() + " can bind for two shooters (" +
                     std::to_string(context.max_texel_buffer_elements()) + " texels per buffer); lower lightmap.resolution or gpu.visibility_resolution");
  return static_cast<std::uint32_t>(std::min<std::uint64_t>(settings.gpu_batch, fits));
}

}  // namespace

std::uint32_t map_side(double power, double largest, std::uint32_t full, std::uint32_t least) {
  least = std::min(least, full);
  if (!(largest > 0) || !(power < largest)) return full;
  const double side = std::ceil(double(full) * std::cbrt(std::max(power, 0.0) / largest) / 8) * 8;
  return static_cast<std::uint32_t>(std::clamp(side, double(least), double(full)));
}

// Runs of consecutive indices, in the order given: (first, count) each.
std::vector<std::pair<std::uint32_t, std::uint32_t>> index_runs(std::span<const std::uint32_t> indices) {
  std::vector<std::pair<std::uint32_t, std::uint32_t>> runs;
  for (std::uint32_t i : indices) {
    if (!runs.empty() && runs.back().first + runs.back().second == i)
      ++runs.back().second;
    else
      runs.push_back({i, 1});
  }
  return runs;
}

struct GpuSolver::Impl {
  const Scene& scene;
  const Elements& elements;
  Settings settings;
  EffectPlan plan;
  gpu::Context& context;
  std::uint32_t element_count;
  std::uint32_t batch;
  gpu::Memory memory;  // of the per-element and per-triangle buffers (gpu.memory)
  // Unshot radiosity the host has taken for the batch being built: zeroed in device memory at the
  // start of the next submission (in host memory at once).
  std::vector<std::uint32_t> unshot_to_clear;
  // Every position the GPU sees is relative to the centre of the scene's bounds, in float: a
  // scene 1e5 m from the world origin then keeps the precision it has at the origin (float's
  // step there is 8 mm), and moving a scene changes nothing the GPU computes.
  Vec3 origin;
  double eye_offset, depth_range;
  // gpu.light_shadows=rays and the scene has lights of its own: their receivers test their own
  // rays (SHOOTER_LIGHT_RAYS, and the receivers pass's second pipeline).
  bool light_rays = false;
  Buffer shooters;
  gpu::ElementBuffers buffers;
  std::unique_ptr<gpu::VisibilityPass> visibility;
  std::unique_ptr<gpu::ReceiverPass> receivers;
  std::unique_ptr<gpu::ShotScalePass> shot_scale;
  std::unique_ptr<gpu::ShotApplyPass> shot_apply;
  std::unique_ptr<gpu::PatchPowerPass> patch_power;  // null when solver.patch_size is 1
  std::unique_ptr<gpu::UnshotPowerPass> selection;
  std::vector<std::uint32_t> patch_first, patch_members;  // members of patch p: [first[p], first[p+1])
  vk::raii::QueryPool timestamps = nullptr;
  // RADBAKE_GPU_DUMP=<dir> (a developer's switch, docs/gpu.md): the buffers each pass of the first
  // RADBAKE_GPU_DUMP_BATCHES (default 2) batches wrote, as the pass left them.
  std::filesystem::path dump_dir = env_or("RADBAKE_GPU_DUMP", "");
  std::int64_t dump_batches = env_count("RADBAKE_GPU_DUMP_BATCHES", 2);
  Solution solution;
  TailEstimator tail;
  bool lights_shot = false, selection_fresh = false;
  std::chrono::steady_clock::time_point start = std::chrono::steady_clock::now();

  // Without a context from the caller, bakes share one per device for the life of the process:
  // creating an instance and device per bake costs more than many small bakes, and never
  // tearing it down keeps the driver loaded until exit (LeakSanitizer then names the driver's
  // own leftovers, which tests/lsan.supp suppresses, instead of an unknown module).
  static gpu::Context& pick(gpu::Context* given, const Settings& settings) {
    if (given) return *given;
    static std::mutex mutex;
    static auto* contexts = new std::map<std::string, std::unique_ptr<gpu::Context>>();
    std::lock_guard lock(mutex);
    auto& context = (*contexts)[settings.gpu_device];
    if (!context) context = std::make_unique<gpu::Context>(gpu::ContextOptions{.device = settings.gpu_device, .validation = false});
    return *context;
  }

  Impl(const Scene& s, const Elements& e, const Settings& st, gpu::Context* given, EffectPlan effect_plan, const SetupStop& stop)
      : scene(s),
        elements(e),
        settings(st),
        plan(std::move(effect_plan)),
        context(pick(given, st)),
        element_count(static_cast<std::uint32_t>(e.size())),
        batch(batch_for(st, context, element_count)),
        memory(memory_for(st, context)) {
    if (element_count == 0) throw SceneError("the scene has no surface that covers a lightmap texel");
    origin = (scene.bounds_min + scene.bounds_max) * 0.5;
    eye_offset = surface_offset(scene);
    depth_range = 2 * std::max(scene.diagonal(), 1e-6) + 4 * eye_offset;

    const auto& el = elements;
    buffers.position_area = upload(context, element_count, [&](std::size_t i) { return v4(el.position(i) - origin, el.area[i]); }, memory);
    buffers.normal_sided = upload(context, element_count, [&](std::size_t i) { return v4(el.normal(i), el.two_sided[i] ? 1 : 0); }, memory);
    buffers.reflectance = upload(context, element_count, [&](std::size_t i) { return v4(el.reflectance(i), 0); }, memory);
    stop.check();
    // Unshot starts at the emission, irradiance and its compensation at zero. The radiosity is
    // E + rho H throughout, computed from H where it is read (radiosity()).
    // An emitter that reaches nothing (the effect plan's receivers rule) is never shot.
    std::vector<std::uint8_t> shoots(element_count, 1);
    for (std::uint32_t i : plan.unreaching_emitters) shoots[i] = 0;
    buffers.unshot = upload(context, element_count, [&](std::size_t i) { return shoots[i] ? v4(el.emission(i), 0) : gpu::vec4{0, 0, 0, 0}; }, memory);
    const auto zero = [](std::size_t) { return gpu::vec4{0, 0, 0, 0}; };
    buffers.irradiance = upload(context, element_count, zero, memory);
    buffers.irradiance_compensation = upload(context, element_count, zero, memory);
    stop.check();
    buffers.triangle = upload_values(context, std::span<const std::uint32_t>(el.triangle.data(), element_count), memory);
    buffers.area = upload_values(context, std::span<const float>(el.area.data(), element_count), memory);
    shooters = context.create_buffer(GPU_MAX_BATCH * sizeof(Shooter));

    stop.check();
    const auto vertices = tessellate(scene, settings.gpu_max_edge * scene.diagonal(), origin);
    std::vector<float> planes;
    std::vector<float> width(scene.triangles.size());
    std::vector<std::uint32_t> two_sided(scene.triangles.size());
    std::vector<gpu::vec4> corners;
    corners.reserve(scene.triangles.size() * 3);
    for (std::size_t t = 0; t < scene.triangles.size(); ++t) {
      const auto& p = scene.triangles[t].position;
      for (const Vec3& corner : p) corners.push_back(v4(corner - origin, 0));
      const Vec3 c = cross(p[1] - p[0], p[2] - p[0]);
      const Vec3 n = normalize(c);
      const gpu::vec4 plane = v4(n, dot(n, p[0] - origin));
      planes.insert(planes.end(), {plane.x, plane.y, plane.z, plane.w});
      const double longest = std::max({length(p[1] - p[0]), length(p[2] - p[1]), length(p[0] - p[2])});
      width[t] = static_cast<float>(length(c) / longest);  // 2 area / longest edge
      two_sided[t] = plan.back_receives(scene.triangles[t], t) ? 1u : 0u;
    }
    buffers.triangle_width = upload_values(context, std::span<const float>(width), memory);
    buffers.triangle_corners = upload_values(context, std::span<const gpu::vec4>(corners), memory);
    buffers.triangle_two_sided = upload_values(context, std::span<const std::uint32_t>(two_sided), memory);
    // Only the scene's own lights walk the occluders' surfaces (a placeholder where none does).
    light_rays = settings.gpu_light_shadows == "rays" && plan.visibility &&
                 std::any_of(scene.lights.begin(), scene.lights.end(), [](const Light& l) { return l.instance >= 0; });
    const std::vector<std::uint32_t> neighbours = light_rays ? triangle_neighbours(scene) : std::vector<std::uint32_t>(4, TRIANGLE_BOUNDARY);
    buffers.triangle_neighbours = upload_values(context, std::span<const std::uint32_t>(neighbours), memory);
    visibility = std::make_unique<gpu::VisibilityPass>(context, vertices, planes,
                                                       static_cast<std::uint32_t>(settings.gpu_visibility_resolution), map_layers(), shooters,
                                                       static_cast<float>(settings.gpu_max_edge_angle_deg * std::numbers::pi / 180), memory,
                                                       vertices.size() / 3 >= kMinPiecesToRaster
                                                           ? static_cast<float>(settings.gpu_small_piece_pixels)
                                                           : 0.0f,
                                                       settings.gpu_cut_pieces == "cast");
    stop.check();
    std::vector<std::uint32_t> receiver_list;
    for (std::uint32_t j = 0; j < element_count; ++j)
      if (plan.receiver(j)) receiver_list.push_back(j);
    receiver_list = chart_order(el, std::move(receiver_list));
    receivers = std::make_unique<gpu::ReceiverPass>(context, shooters, buffers, element_count, map_layers(), *visibility, receiver_list, memory,
                                                    light_rays);
    shot_scale = std::make_unique<gpu::ShotScalePass>(context, shooters, *receivers, *visibility, buffers.triangle_two_sided, map_layers(),
                                                      settings.solver_normalize_shots);
    shot_apply = std::make_unique<gpu::ShotApplyPass>(context, shooters, buffers, element_count, *receivers, *shot_scale);
    if (settings.solver_patch_size > 1 || settings.emitter_patch_size() > 1) {
      build_patches(stop);
      patch_power = std::make_unique<gpu::PatchPowerPass>(context, buffers.unshot, buffers.area, patch_first, patch_members, memory);
      selection = std::make_unique<gpu::UnshotPowerPass>(context, patch_power->patch_power(), patch_power->unit_area(),
                                                         patch_power->patch_count(), batch);
    } else {
      selection = std::make_unique<gpu::UnshotPowerPass>(context, buffers.unshot, buffers.area, element_count, batch);
    }
    stop.check();
    if (context.timestamp_period_ns() > 0)
      timestamps = vk::raii::QueryPool(context.device(), vk::QueryPoolCreateInfo{.queryType = vk::QueryType::eTimestamp, .queryCount = kTimestamps});

    solution.backend = "vulkan";
    solution.device = context.device_name();
    solution.energy = starting_energy(scene, elements, plan);
  }

  // Patches: the texels of one chart (and one sidedness) inside an aligned p x p atlas block.
  // With solver.emitter_patch_size set apart from p, emitting texels form their own patches of
  // that size: their first shots are the direct light, most of the irradiance, and a coarse
  // emitter patch is most of a coarse bake's error floor (docs/accuracy.md "Target error").
  void build_patches(const SetupStop& stop) {
    const std::uint32_t p = static_cast<std::uint32_t>(settings.solver_patch_size), res = elements.atlas_resolution;
    const std::uint32_t emitter_p = static_cast<std::uint32_t>(settings.emitter_patch_size());
    std::map<std::tuple<bool, std::uint32_t, std::uint32_t, std::uint32_t>, std::vector<std::uint32_t>> groups;
    for (std::uint32_t i = 0; i < element_count; ++i) {
      if (i % 65536 == 0) stop.check();
      const bool own_level = emitter_p != p && channel_sum(elements.emission(i)) > 0;
      const std::uint32_t q = own_level ? emitter_p : p;
      const std::uint32_t block = (elements.texel[i] / res / q) * ((res + q - 1) / q) + elements.texel[i] % res / q;
      groups[{own_level, block, elements.chart[i], elements.two_sided[i]}].push_back(i);
    }
    patch_first.push_back(0);
    for (const auto& [key, members] : groups) {
      patch_members.insert(patch_members.end(), members.begin(), members.end());
      patch_first.push_back(static_cast<std::uint32_t>(patch_members.size()));
    }
  }

  // A patch shot as one shooter. Only members that hold unshot power count, weighted by it: the
  // shooter's area is theirs, its centre and normal their power-weighted means, U = power / area,
  // and the sub-disks fill the rectangle with their second moments along its principal axes.
  // (A floor patch half under a box would otherwise shoot from under the box; a strip of texels
  // at a chart's edge would become a square hanging over the edge, behind the next wall.)
  // Returns the power shot (the caller zeroes the members' unshot radiosity).
  // `unshot` holds the members' unshot radiosity, in patch_members order.
  double take_patch(std::uint32_t patch, std::span<const gpu::vec4> unshot, std::vector<Shooter>& slots) {
    double area = 0, weight = 0;
    Vec3 centre{}, normal{}, power{};
    std::vector<std::pair<std::uint32_t, double>> active;  // member, its unshot power
    for (std::uint32_t k = patch_first[patch]; k < patch_first[patch + 1]; ++k) {
      const std::uint32_t i = patch_members[k];
      const double a = elements.area[i];
      const gpu::vec4 u = unshot[k - patch_first[patch]];
      const Vec3 p = Vec3{u.x, u.y, u.z} * a;
      const double w = channel_sum(p);
      if (!(w > 0)) continue;
      active.push_back({i, w});
      area += a, weight += w;
      centre = centre + elements.position(i) * w;
      normal = normal + elements.normal(i) * w;
      power = power + p;
    }
    if (active.empty()) return 0;
    const std::uint32_t first = active.front().first;
    centre = centre / weight;
    normal = length(normal) > 1e-12 ? normalize(normal) : elements.normal(first);
    Vec3 t, b;
    orthonormal_basis(normal, t, b);
    double stt = 0, sbb = 0, stb = 0;
    for (const auto& [i, w] : active) {
      const double a = elements.area[i];
      const Vec3 d = elements.position(i) - centre;
      const double x = dot(d, t), y = dot(d, b);
      stt += w * (x * x + a / 12), sbb += w * (y * y + a / 12), stb += w * x * y;  // a texel is a square of side sqrt(a)
    }
    stt /= weight, sbb /= weight, stb /= weight;
    const double angle = 0.5 * std::atan2(2 * stb, stt - sbb);
    const double mean = 0.5 * (stt + sbb), spread = std::sqrt(0.25 * (stt - sbb) * (stt - sbb) + stb * stb);
    double side_x = std::sqrt(12 * std::max(mean + spread, 0.0)), side_y = std::sqrt(12 * std::max(mean - spread, 0.0));
    const double keep_area = side_x * side_y > 0 ? std::sqrt(area / (side_x * side_y)) : 0;
    side_x = keep_area > 0 ? side_x * keep_area : std::sqrt(area);
    side_y = keep_area > 0 ? side_y * keep_area : std::sqrt(area);
    const Vec3 axis_x = t * std::cos(angle) + b * std::sin(angle), axis_y = cross(normal, axis_x);
    const Vec3 u = power / area;
    // On a convex surface (a sphere's facets, a cylinder's) the members' weighted centre lies
    // inside the solid, below the surface by the patch's sag: about a centimetre for 8 x 8 texels
    // of 5 cm on a 1 m sphere, against an eye offset of 1e-5 of the scene. An eye there is behind
    // every member's facet and sees only the solid's inner faces, so the patch's light never left
    // the solid: a single-sided solid's backs absorbed it (the floor round a sphere lacked all of
    // the sphere's bounce), a doubleSided one's backs took it. So the disk, and its eye with it,
    // is lifted along its normal by the least that puts the eye its offset in front of some
    // member's facet: outside a locally convex solid, where it sees the world. A flat patch's
    // eye is in front of its facets already, whatever the tilt of the members' mean normal, and a
    // concave patch's centre is in the open: neither moves, bit for bit, unless the lift needed
    // exceeds the eye's offset itself.
    const auto lift = [&](double side) {
      const Vec3 n = normal * side;
      double least = std::numeric_limits<double>::infinity();
      for (const auto& [i, w] : active) {
        Vec3 facet = scene.triangles[elements.triangle[i]].normal();
        if (dot(facet, elements.normal(i) * side) < 0) facet = facet * -1.0;
        const double along = dot(facet, n);
        if (!(along > 0.5)) continue;  // a facet far from the disk's direction bounds nothing here
        // The eye at centre + n (eye_offset + t) stands eye_offset in front of this facet's plane at:
        least = std::min(least, (eye_offset - dot(facet, centre - elements.position(i))) / along - eye_offset);
      }
      return least > eye_offset && std::isfinite(least) ? least : 0.0;
    };
    const auto make = [&](double side) {
      Shooter s = element_shooter(first, side, {static_cast<float>(u.x), static_cast<float>(u.y), static_cast<float>(u.z), 0});
      s.origin = v4(centre + normal * (side * lift(side)) - origin, eye_offset);
      s.axis_z = v4(normal * side, area);
      s.axis_x = v4(axis_x, 0);
      s.axis_y = v4(axis_y, s.axis_y.w);
      s.shape = {0, static_cast<float>(side_x), static_cast<float>(side_y), 0};
      return s;
    };
    slots.push_back(make(1));
    if (elements.two_sided[first]) slots.push_back(make(-1));
    return channel_sum(power);
  }

  std::uint32_t map_layers() const { return std::max(batch, 2u); }

  Shooter element_shooter(std::uint32_t i, double side_sign, gpu::vec4 unshot) const {
    const Vec3 n = elements.normal(i) * side_sign;
    Vec3 t, b;
    orthonormal_basis(elements.normal(i), t, b);
    const double area = elements.area[i];
    return Shooter{.origin = v4(elements.position(i) - origin, eye_offset),
                   .axis_z = v4(n, area),
                   .axis_x = v4(t, 0),
                   .axis_y = v4(b, elements.two_sided[i] ? 0.5 : 1.0),
                   .power = {unshot.x, unshot.y, unshot.z, static_cast<float>(depth_range)},
                   .spot = {0, 0, 0, 0},
                   .shape = {0, static_cast<float>(std::sqrt(area)), static_cast<float>(std::sqrt(area)), 0},
                   .info = {SHOOTER_ELEMENT, i, 0, 0}};
  }

  std::vector<Shooter> light_shooters(const Light& light) const {
    const auto make = [&](std::uint32_t type, Vec3 eye, Vec3 axis, double half_extent, double range, bool inclusive) {
      Vec3 t, b;
      orthonormal_basis(axis, t, b);
      return Shooter{.origin = v4(eye - origin, 0),
                     .axis_z = v4(axis, 0),
                     .axis_x = v4(t, half_extent),
                     .axis_y = v4(b, 1),
                     .power = v4(light.intensity, range),
                     .spot = v4(light.direction, std::cos(light.outer_cone)),
                     // w: what one hemisphere sends per unit intensity (sr), for shot_scale.comp.glsl.
                     .shape = {static_cast<float>(std::cos(light.inner_cone)), 0, 0,
                                    static_cast<float>(light.type == Light::Type::spot ? light_solid_angle_weight(light) : 2 * kPi)},
                     // The scene's own lights test their receivers' rays; the environment's many
                     // directions sum to soft light, where the pixels do (docs/gpu.md "Lights").
                     .info = {type, 0xffffffffu, (inclusive ? SHOOTER_RIM_INSIDE : 0u) | (light_rays && light.instance >= 0 ? SHOOTER_LIGHT_RAYS : 0u), 0}};
    };
    switch (light.type) {
      case Light::Type::point:
        return {make(SHOOTER_POINT, light.position, {0, 1, 0}, 0, depth_range + length(light.position - scene.bounds_min), true),
                make(SHOOTER_POINT, light.position, {0, -1, 0}, 0, depth_range + length(light.position - scene.bounds_min), false)};
      case Light::Type::spot:
        // glTF caps the outer cone at 90 degrees: one hemisphere around the direction holds it.
        return {make(SHOOTER_SPOT, light.position, light.direction, 0, depth_range + length(light.position - scene.bounds_min), true)};
      case Light::Type::directional: {
        const Vec3 centre = (scene.bounds_min + scene.bounds_max) * 0.5, towards = -light.direction;
        const double radius = 0.5 * std::max(scene.diagonal(), 1e-6) * 1.01;
        return {make(SHOOTER_DIRECTIONAL, centre + towards * (2 * radius), towards, radius, 4 * radius, true)};
      }
    }
    return {};
  }

  // Gives each shooter of the batch its map's side (info.w) and puts the batch where the passes
  // read it. Lights get the full side; element shots by map_side, against the largest element
  // shot so far, this batch's included.
  void place_batch(std::span<Shooter> slots) {
    const auto element_power = [](const Shooter& s) {
      return (double(s.power.x) + s.power.y + s.power.z) * s.axis_z.w * s.axis_y.w;  // U x area x this face's share
    };
    Solution::MapSides& sides = solution.map_sides;
    for (const Shooter& s : slots)
      if (s.info.x == SHOOTER_ELEMENT) sides.largest_element_shot_w = std::max(sides.largest_element_shot_w, element_power(s));
    const std::uint32_t full = visibility->resolution();
    // 0: every map full (the default; quality.target_error sets half the side).
    const std::uint32_t least = settings.gpu_visibility_min_resolution > 0 ? static_cast<std::uint32_t>(settings.gpu_visibility_min_resolution)
                                                                           : full;
    for (Shooter& s : slots) {
      s.info.w = s.info.x == SHOOTER_ELEMENT ? map_side(element_power(s), sides.largest_element_shot_w, full, least) : full;
      if (!plan.visibility) continue;
      ++sides.maps;
      sides.side_sum += s.info.w;
      sides.smallest = sides.smallest == 0 ? s.info.w : std::min<std::int64_t>(sides.smallest, s.info.w);
    }
    std::memcpy(shooters.mapped, slots.data(), slots.size() * sizeof(Shooter));
  }

  // One submission: visibility maps and receivers for `count` shooters (none: selection only),
  // then the selection pass for the next batch. Returns the delivered power.
  double run_batch(std::uint32_t count) {
    // Timestamps: 0 start, 1 after visibility, 2 receivers, 3 conservation, 4 apply, 5 selection.
    const auto stamp = [&](const vk::raii::CommandBuffer& cmd, std::uint32_t query) {
      if (*timestamps) cmd.writeTimestamp(vk::PipelineStageFlagBits::eBottomOfPipe, *timestamps, query);
    };
    // The opt-in dump (RADBAKE_GPU_DUMP): every buffer each pass of the first batches wrote.
    std::optional<gpu::BufferDump> dump;
    if (!dump_dir.empty() && solution.gpu_passes.batches < dump_batches) dump.emplace(context);
    context.submit_and_wait([&](const vk::raii::CommandBuffer& cmd) {
      // The barriers between the passes come from what each reads and writes (pass_sequence.h).
      gpu::PassSequence passes(context, cmd, dump ? &*dump : nullptr);
      if (!unshot_to_clear.empty())
        passes.run("unshot_clears",
                   {{.buffer = &buffers.unshot, .name = "Unshot", .stages = vk::PipelineStageFlagBits::eTransfer,
                     .reads = {}, .writes = vk::AccessFlagBits::eTransferWrite}},
                   [&] { record_unshot_clears(cmd); });
      if (*timestamps) {
        cmd.resetQueryPool(*timestamps, 0, kTimestamps);
        cmd.writeTimestamp(vk::PipelineStageFlagBits::eTopOfPipe, *timestamps, 0);
      }
      if (count > 0) {
        if (plan.visibility) {
          // The maps' sides are the placed shooters' own (place_batch).
          std::vector<std::uint32_t> sides;
          for (const Shooter& s : shooters.as<const Shooter>().first(count)) sides.push_back(s.info.w);
          passes.run("visibility", visibility->uses(), [&] { visibility->record(cmd, count, sides); });
        }
        stamp(cmd, 1);
        const gpu::ReceiverPush push{.element_count = element_count,
                                     .shooter_count = count,
                                     .subdisks = static_cast<std::uint32_t>(settings.solver_subdisks),
                                     .near_subdisks = kNearFieldSubdisks,
                                     .receiver_offset = static_cast<float>(eye_offset),
                                     .depth_bias = static_cast<float>(settings.gpu_depth_bias),
                                     .test_visibility = plan.visibility ? 1u : 0u,
                                     .receiver_count = 0,  // the pass fills it in
                                     .map_resolution = 0,  // and this
                                     .pad1 = 0,
                                     .pad2 = 0,
                                     .pad3 = 0};
        const auto batch_shooters = shooters.as<const Shooter>().first(count);
        const bool batch_rays = std::any_of(batch_shooters.begin(), batch_shooters.end(),
                                            [](const Shooter& s) { return (s.info.z & SHOOTER_LIGHT_RAYS) != 0u; });
        passes.run("receivers", receivers->uses(), [&] { receivers->record(cmd, push, batch_rays); });
        stamp(cmd, 2);
        passes.run("shot_scale", shot_scale->uses(), [&] {
          shot_scale->record(cmd, count, plan.visibility ? SHOT_CLOSED_FROM_MAP : plan.shots_closed ? SHOT_CLOSED : SHOT_OPEN);
        });
        stamp(cmd, 3);
        passes.run("shot_apply", shot_apply->uses(), [&] { shot_apply->record(cmd, count, plan.interreflection, !plan.colour); });
        stamp(cmd, 4);
      } else {
        for (std::uint32_t query = 1; query <= 4; ++query) stamp(cmd, query);
      }
      if (patch_power) passes.run("patch_power", patch_power->uses(), [&] { patch_power->record(cmd); });
      passes.run("selection", selection->uses(), [&] { selection->record(cmd); });
      stamp(cmd, 5);
      passes.finish_for_host();
    });
    if (dump) {
      char name[32];
      std::snprintf(name, sizeof name, "batch-%04lld", static_cast<long long>(solution.gpu_passes.batches));
      dump->write(dump_dir / name);
    }
    if (*timestamps) {
      const auto [result, ticks] = timestamps.getResults<std::uint64_t>(0, kTimestamps, kTimestamps * sizeof(std::uint64_t), sizeof(std::uint64_t),
                                                                         vk::QueryResultFlagBits::e64 | vk::QueryResultFlagBits::eWait);
      if (result == vk::Result::eSuccess) {
        const double ms = context.timestamp_period_ns() * 1e-6;
        const auto span = [&](std::uint32_t from) { return double(ticks[from + 1] - ticks[from]) * ms; };
        solution.gpu_passes.visibility_ms += span(0);
        solution.gpu_passes.receivers_ms += span(1);
        solution.gpu_passes.conservation_ms += span(2);
        solution.gpu_passes.apply_ms += span(3);
        solution.gpu_passes.selection_ms += span(4);
      }
    }
    ++solution.gpu_passes.batches;
    solution.gpu_passes.batch_shooters = batch;
    selection_fresh = true;
    solution.energy.unshot = selection->total_power();
    if (count == 0) return 0.0;
    for (std::uint32_t slot = 0; slot < count; ++slot) record_scale(shot_scale->scale(slot));
    return shot_apply->delivered_power();
  }

  void record_scale(const gpu::ShotScale& scale) {
    solution.conservation.record(scale.gathered, scale.whole, scale.closed != 0, scale.scale);
  }

  void record_progress() {
    ++solution.last.iteration;
    solution.last.residual = solution.energy.injected > 0 ? solution.energy.unshot / solution.energy.injected : 0.0;
    solution.last.elapsed_ms = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - start).count();
    solution.history.push_back(solution.last);
    tail.observe(solution.energy.unshot, [&] { return irradiance(); });
  }

  void shoot_lights() {
    if (lights_shot) return;
    lights_shot = true;
    // Directional lights (an environment is hundreds, bake.cpp) share batches: each is one map,
    // and all they need back is the sum delivered.
    std::vector<Shooter> directional;
    for (const Light& light : scene.lights) {
      if (light.type == Light::Type::directional) {
        const std::vector<Shooter> slots = light_shooters(light);
        directional.insert(directional.end(), slots.begin(), slots.end());
        ++solution.last.shots;
        continue;
      }
      std::vector<Shooter> slots = light_shooters(light);
      // A point light's two hemispheres need two layers; with gpu.batch=1 they go one at a time.
      double delivered = 0;
      for (std::size_t first = 0; first < slots.size(); first += batch) {
        const std::uint32_t count = static_cast<std::uint32_t>(std::min<std::size_t>(batch, slots.size() - first));
        place_batch(std::span(slots).subspan(first, count));
        delivered += run_batch(count);
      }
      solution.energy.injected += delivered;
      solution.energy.escaped += channel_sum(light.intensity) * light_solid_angle_weight(light) - delivered;
      ++solution.last.shots;
      record_progress();
    }
    for (std::size_t first = 0; first < directional.size(); first += batch) {
      const std::uint32_t count = static_cast<std::uint32_t>(std::min<std::size_t>(batch, directional.size() - first));
      place_batch(std::span(directional).subspan(first, count));
      const double delivered = run_batch(count);
      solution.energy.injected += delivered;
      solution.energy.emitted += delivered;
      record_progress();
    }
    if (!selection_fresh) run_batch(0);
  }

  // The unshot radiosity of `indices` (the host's copy of it), and each one zeroed before the
  // next submission's passes run.
  std::vector<gpu::vec4> take_unshot(const std::vector<std::uint32_t>& indices) {
    std::vector<gpu::Context::Region> regions;
    for (const auto& [first, count] : index_runs(indices))
      regions.push_back({.offset = vk::DeviceSize{first} * sizeof(gpu::vec4), .size = vk::DeviceSize{count} * sizeof(gpu::vec4)});
    const std::vector<std::byte> bytes = context.download_regions(buffers.unshot, regions);
    std::vector<gpu::vec4> values(indices.size());
    std::memcpy(values.data(), bytes.data(), bytes.size());
    if (buffers.unshot.mapped) {
      auto unshot = buffers.unshot.as<gpu::vec4>();
      for (std::uint32_t i : indices) unshot[i] = {0, 0, 0, 0};  // host-coherent: visible to the next submission
    } else {
      unshot_to_clear.insert(unshot_to_clear.end(), indices.begin(), indices.end());
    }
    return values;
  }

  // Zeroes what take_unshot took, in device memory: one fill per run of consecutive elements (a
  // pass of its own, so the passes after it wait for the fills).
  void record_unshot_clears(const vk::raii::CommandBuffer& cmd) {
    if (unshot_to_clear.empty()) return;
    std::sort(unshot_to_clear.begin(), unshot_to_clear.end());
    // The previous submission's passes are done (it was waited for); the fills go before this one's.
    for (const auto& [first, count] : index_runs(unshot_to_clear))
      cmd.fillBuffer(*buffers.unshot.buffer, vk::DeviceSize{first} * sizeof(gpu::vec4), vk::DeviceSize{count} * sizeof(gpu::vec4), 0);
    unshot_to_clear.clear();
  }

  bool shoot_next_batch() {
    if (!selection_fresh) run_batch(0);
    // The candidates that fit the batch (a two-sided shooter takes two maps; it always fits an
    // empty batch, since the maps hold two), then their unshot radiosity in one read.
    std::vector<std::uint32_t> taken, members;
    std::size_t slots_used = 0;
    for (const gpu::Brightest& candidate : selection->brightest_groups(batch)) {
      const std::uint32_t i = candidate.element;  // a patch when patch_power is on
      const bool two_sided = elements.two_sided[patch_power ? patch_members[patch_first[i]] : i] != 0;
      // A patch with nothing unshot takes no map (take_patch adds no shooter for it).
      const std::size_t needs = patch_power && !(candidate.power > 0) ? 0 : two_sided ? 2 : 1;
      if (needs > 0 && slots_used + needs > (slots_used == 0 ? map_layers() : batch)) continue;
      slots_used += needs;
      taken.push_back(i);
      if (patch_power)
        members.insert(members.end(), patch_members.begin() + patch_first[i], patch_members.begin() + patch_first[i + 1]);
      else
        members.push_back(i);
    }
    if (taken.empty()) return false;
    const std::vector<gpu::vec4> unshot = take_unshot(members);
    std::vector<Shooter> slots;
    double shot = 0;
    std::size_t at = 0;
    for (const std::uint32_t i : taken) {
      if (patch_power) {
        const std::uint32_t size = patch_first[i + 1] - patch_first[i];
        shot += take_patch(i, std::span(unshot).subspan(at, size), slots);  // the slots it takes: its active members' sidedness
        at += size;
        solution.last.shots += size;
        continue;
      }
      const gpu::vec4 u = unshot[at++];
      slots.push_back(element_shooter(i, 1, u));
      if (elements.two_sided[i]) slots.push_back(element_shooter(i, -1, u));
      shot += (double(u.x) + u.y + u.z) * elements.area[i];
      ++solution.last.shots;
    }
    if (slots.empty()) return false;
    place_batch(slots);
    const double delivered = run_batch(static_cast<std::uint32_t>(slots.size()));
    solution.energy.escaped += shot - delivered;
    record_progress();
    return true;
  }

  std::vector<gpu::vec4> read(const Buffer& buffer) const { return context.download<gpu::vec4>(buffer); }

  // What a checkpoint holds of the GPU (SolverState::buffers, in this order).
  std::vector<const Buffer*> state_buffers() const { return {&buffers.irradiance, &buffers.irradiance_compensation, &buffers.unshot}; }

  // From the irradiance, its compensation and the unshot radiosity as read back.
  EnergyBalance energy_of(std::span<const gpu::vec4> h, std::span<const gpu::vec4> hc, std::span<const gpu::vec4> u) const {
    EnergyBalance e = solution.energy;
    e.absorbed = e.unshot = e.unfollowed = 0;
    for (std::size_t j = 0; j < element_count; ++j) {
      const Vec3 rho = elements.reflectance(j);
      const double area = elements.area[j];
      const Vec3 hj{double(h[j].x) - hc[j].x, double(h[j].y) - hc[j].y, double(h[j].z) - hc[j].z};
      e.absorbed += ((1 - rho.x) * hj.x + (1 - rho.y) * hj.y + (1 - rho.z) * hj.z) * area;
      if (!plan.interreflection) e.unfollowed += (rho.x * hj.x + rho.y * hj.y + rho.z * hj.z) * area;
      e.unshot += (double(u[j].x) + u[j].y + u[j].z) * area;
    }
    return e;
  }
  EnergyBalance energy() const { return energy_of(read(buffers.irradiance), read(buffers.irradiance_compensation), read(buffers.unshot)); }

  // Per element RGB in double. With a compensation (Kahan: the negative of what the running sums
  // lost), the sums less it, never below zero.
  std::vector<double> rgb_of(std::span<const gpu::vec4> v, std::span<const gpu::vec4> lost) const {
    std::vector<double> out(3 * element_count);
    for (std::size_t j = 0; j < element_count; ++j) {
      const double rgb[3] = {v[j].x, v[j].y, v[j].z};
      const float lost_rgb[3] = {lost.empty() ? 0 : lost[j].x, lost.empty() ? 0 : lost[j].y, lost.empty() ? 0 : lost[j].z};
      for (int c = 0; c < 3; ++c) out[3 * j + c] = lost.empty() ? rgb[c] : std::max(rgb[c] - lost_rgb[c], 0.0);
    }
    return out;
  }
  std::vector<double> irradiance() const { return rgb_of(read(buffers.irradiance), read(buffers.irradiance_compensation)); }
  // B = E + rho H, per element RGB, from the irradiance as rgb_of gives it: what the apply pass
  // would have accumulated had it kept B too (it adds rho dH to U and H alike).
  std::vector<double> radiosity_from(const std::vector<double>& h) const {
    std::vector<double> out(3 * element_count);
    for (std::size_t j = 0; j < element_count; ++j) {
      const Vec3 e = elements.emission(j), rho = elements.reflectance(j);
      out[3 * j] = e.x + rho.x * h[3 * j];
      out[3 * j + 1] = e.y + rho.y * h[3 * j + 1];
      out[3 * j + 2] = e.z + rho.z * h[3 * j + 2];
    }
    return out;
  }
  std::vector<double> radiosity() const { return radiosity_from(irradiance()); }
  std::vector<double> unshot_radiosity() const { return rgb_of(read(buffers.unshot), {}); }

  // Each buffer read back once (energy and the arrays share the irradiance and unshot).
  Solution snapshot() const {
    Solution out = solution;
    const auto h = read(buffers.irradiance), hc = read(buffers.irradiance_compensation), u = read(buffers.unshot);
    out.energy = energy_of(h, hc, u);
    out.irradiance = rgb_of(h, hc);
    out.radiosity = radiosity_from(out.irradiance);
    out.unshot = rgb_of(u, {});
    tail.estimate(out, elements, solution.energy.unshot);
    return out;
  }
};

GpuSolver::GpuSolver(const Scene& scene, const Elements& elements, const Settings& settings, gpu::Context* context, EffectPlan plan,
                     const SetupStop& stop) {
  try {
    impl_ = std::make_unique<Impl>(scene, elements, settings, context, std::move(plan), stop);
  } catch (const vk::SystemError& e) {
    throw gpu::VulkanError("GPU solver setup failed: " + gpu::describe_vulkan_failure(e));
  }
}

GpuSolver::~GpuSolver() = default;

void GpuSolver::shoot_lights() { impl_->shoot_lights(); }
bool GpuSolver::shoot_next_batch() { return impl_->shoot_next_batch(); }
EnergyBalance GpuSolver::energy() const { return impl_->energy(); }
Solution GpuSolver::state() const { return impl_->snapshot(); }
std::vector<double> GpuSolver::current_radiosity() const { return impl_->radiosity(); }

// The state lives in three per-element buffers (H, its Kahan compensation, U); the compensation
// is part of it, so a resumed bake adds exactly what the uninterrupted one would.
SolverState GpuSolver::save_state() const {
  const Impl& s = *impl_;
  SolverState state{.solution = s.solution, .tail = s.tail.checkpoints(), .buffers = {}};
  for (const Buffer* b : s.state_buffers()) {
    const std::vector<gpu::vec4> values = s.read(*b);
    state.buffers.emplace_back(reinterpret_cast<const float*>(values.data()), reinterpret_cast<const float*>(values.data() + values.size()));
  }
  return state;
}

void GpuSolver::restore_state(SolverState state) {
  Impl& s = *impl_;
  const std::vector<const Buffer*> buffers = s.state_buffers();
  // A checkpoint written before B was derived from H holds five: H, its compensation, B, B's
  // compensation, U. B is E + rho H in both, so its pair is dropped and the bake resumes.
  if (state.buffers.size() == 5) state.buffers.erase(state.buffers.begin() + 2, state.buffers.begin() + 4);
  if (state.buffers.size() != buffers.size())
    throw std::invalid_argument("GPU solver state: " + std::to_string(state.buffers.size()) + " buffers, expected " + std::to_string(buffers.size()));
  for (const auto& values : state.buffers)
    if (values.size() != 4 * std::size_t{s.element_count})
      throw std::invalid_argument("GPU solver state: a buffer of " + std::to_string(values.size()) + " floats for " +
                                  std::to_string(s.element_count) + " elements");
  for (std::size_t b = 0; b < buffers.size(); ++b) s.context.upload(*buffers[b], std::span<const float>(state.buffers[b]));
  state.solution.backend = s.solution.backend;
  state.solution.device = s.solution.device;
  s.solution = std::move(state.solution);
  s.tail.restore(std::move(state.tail));
  s.unshot_to_clear.clear();
  s.lights_shot = true;
  s.selection_fresh = false;  // the selection runs again on the restored unshot radiosity
}

Solution GpuSolver::solve(const ProgressCallback& on_progress) {
  Impl& s = *impl_;
  try {
    s.start = solve_start(s.solution);
    s.shoot_lights();
    run_progressive_refinement(
        s.settings, s.solution, [&] { return s.solution.energy.injected > 0 ? s.solution.energy.unshot / s.solution.energy.injected : 0.0; },
        [&] {
          const std::vector<double> h = s.irradiance();
          return chart_stop_measures(s.settings, s.elements, s.tail, h, s.unshot_radiosity(), s.radiosity_from(h), s.solution.energy.unshot);
        },
        [&] { return s.shoot_next_batch(); }, on_progress);
    return s.snapshot();
  } catch (const vk::SystemError& e) {
    throw gpu::VulkanError("GPU bake on " + s.context.device_name() + " failed: " + gpu::describe_vulkan_failure(e));
  }
}

}  // namespace radbake
