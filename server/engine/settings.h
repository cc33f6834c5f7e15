// Bake settings: named keys with documented defaults (docs/settings.md lists every key).
#pragma once

#include <cstdint>
#include <stdexcept>
#include <string>
#include <string_view>
#include <vector>

#include <nlohmann/json_fwd.hpp>

#include "math.h"

namespace radbake {

// A bad key or value; the message names the key.
class SettingsError : public std::runtime_error {
 public:
  SettingsError(std::string key, const std::string& message)
      : std::runtime_error(key + ": " + message), key_(std::move(key)) {}
  const std::string& key() const { return key_; }

 private:
  std::string key_;
};

// effects.*: auto (the effect plan decides from the scene, docs/effects.md), on or off.
enum class EffectSwitch { automatic, on, off };

// solver.backend: the GPU solver (Vulkan; lavapipe without a GPU) or the CPU reference (Embree).
enum class Backend { vulkan, reference };
const char* to_string(Backend backend);

// The preset of a job that gives no accuracy key (parse_settings).
inline constexpr const char* kDefaultQuality = "preview";

struct Settings {
  // quality: the preset the accuracy settings started from (docs/accuracy.md); "custom" when none.
  // parse_settings gives kDefaultQuality to a job that names no accuracy key; a Settings made in
  // code keeps the plain defaults below.
  std::string quality = "custom";
  // quality.target_error: 0, or the relative RMS error to reach (server/engine/error_model.h picks
  // the accuracy settings the job does not give itself)
  double quality_target_error = 0;
  // Set by parse_settings when the target is below the floor, or a preset's target was raised to
  // what the atlas can reach.
  std::string target_error_warning;
  // lightmap.*
  int lightmap_resolution = 256;         // atlas width = height, texels
  double lightmap_texels_per_meter = 0;  // generated atlases; 0 = densest that fits
  int lightmap_padding = 1;              // generated charts: 1 keeps their bilinear lookups apart, each more a ring between them
  double lightmap_chart_angle_deg = 45;  // a chart's normals lie within this angle of its average (uv_charts.h)
  std::string lightmap_uv = "auto";      // auto, texcoord1 or generate: where the atlas comes from (atlas.h)
  // auto, front, back or shared: a doubleSided texel's two faces (elements.h "Two-sided texels")
  std::string lightmap_two_sided = "auto";
  bool lightmap_stitch_seams = true;     // irradiance.exr and radiosity.exr stitched along smooth seams (seams.h)
  // solver.*
  Backend solver_backend = Backend::vulkan;
  double solver_stop_residual = 1e-3;    // stop when unshot / injected power falls below
  double solver_stop_chart_residual = 0;  // > 0: stop on every chart's own residual instead (chart_residual, solver.h)
  // > 0, with the chart-residual stop: stop only once the extrapolated tail's error term
  // (ErrorModel::tail_term) has also fallen to this
  double solver_stop_tail_error = 0;
  std::int64_t solver_max_iterations = 1'000'000;
  double solver_max_seconds = 0;         // 0 = no time budget
  double solver_checkpoint_s = 30;       // a daemon's bake saves a checkpoint this often (s); 0 = only at a drain
  int solver_subdisks = 2;               // shooter split into m x m sub-disks
  int solver_patch_size = 1;             // shooters are aligned p x p texel blocks
  int solver_emitter_patch_size = 0;     // emitting texels' blocks (vulkan); 0: solver_patch_size (emitter_patch_size())
  bool solver_ambient = false;           // add Cohen et al.'s ambient term for the unshot power (closed scenes)
  bool solver_extrapolate = false;       // add the extrapolated tail of light still unshot (TailEstimator, solver.h)
  bool solver_normalize_shots = true;    // no shot delivers more than the geometry it sees (docs/gpu.md)
  // lights.units: radiometric (glTF's values as W/sr and W/m^2) or photometric (candela and lux,
  // divided by 683 lm/W; docs/units.md)
  std::string lights_units = "radiometric";
  // environment: a uniform sky of this radiance (W/(m^2 sr) per channel) all round the scene,
  // shot as environment_directions directional lights spread over the sphere (docs/units.md
  // "Environment"); zero: none.
  Vec3 environment{0, 0, 0};
  int environment_directions = 256;
  // environment.map: an equirectangular EXR of the sky's radiance instead (bake.h
  // environment_lights); a path on the baking machine, so `radbake-server bake` only: the daemon
  // refuses it in a job.
  std::string environment_map;
  // effects.* (server/engine/effect_plan.h)
  EffectSwitch effects_light = EffectSwitch::automatic;            // off: a zero lightmap
  EffectSwitch effects_visibility = EffectSwitch::automatic;       // off: no shadows
  EffectSwitch effects_interreflection = EffectSwitch::automatic;  // off: direct light only
  EffectSwitch effects_colour = EffectSwitch::automatic;           // auto or on (off is refused)
  EffectSwitch effects_receivers = EffectSwitch::automatic;        // auto or on (off is refused)
  // gpu.* (the vulkan backend)
  std::string gpu_device;                // name substring or index; empty: $RADBAKE_DEVICE, then the best
  std::string gpu_memory = "auto";       // auto, host or device: where the large buffers live (gpu::Memory)
  int gpu_batch = 32;                    // shooters per pass (K)
  int gpu_visibility_resolution = 256;   // stereographic visibility map, pixels per side (lights, the brightest shots)
  int gpu_visibility_min_resolution = 0;  // the side dimmer shots' maps may shrink to (gpu_solver.cpp map_side); 0: none, all full
  double gpu_max_edge = 0.5;             // projected triangles split to edges <= this x scene diagonal
  double gpu_max_edge_angle_deg = 8;     // and, per shooter, until no edge segment subtends more (degrees)
  std::string gpu_cut_pieces = "cast";   // cast or tessellate: how pieces near a shooter get their bent outline
  std::string gpu_light_shadows = "rays";  // rays or pixels: how a light's receivers test the map (receivers.comp.glsl)
  double gpu_small_piece_pixels = 16;     // far pieces under this many map pixels are rasterised in compute (0: all drawn)
  double gpu_depth_bias = 1e-5;          // visibility depth tolerance, relative to the distance

  // The emitting texels' patch size in effect: solver.emitter_patch_size, or the patch size where 0.
  int emitter_patch_size() const { return solver_emitter_patch_size > 0 ? solver_emitter_patch_size : solver_patch_size; }
};

// Applies "key=value"; throws SettingsError naming the key on an unknown key or a bad value.
void apply_setting(Settings& settings, std::string_view key_value);
// A job's "key=value" list: a preset (quality=; kDefaultQuality when the list names no accuracy
// key: quality, quality.target_error, solver.patch_size, solver.emitter_patch_size,
// solver.stop_residual, solver.stop_chart_residual, solver.stop_tail_error, solver.subdisks, gpu.visibility_resolution,
// gpu.visibility_min_resolution), then the keys in order, then the target error's picks for the
// keys the list does not give (apply_target_error).
Settings parse_settings(const std::vector<std::string>& key_values);

// Every key with its current value, in documentation order.
nlohmann::json settings_to_json(const Settings& settings);
// The names of all keys (for the docs test).
std::vector<std::string> setting_keys();

}  // namespace radbake
