#include "settings.h"

#include <algorithm>
#include <charconv>
#include <cmath>
#include <functional>
#include <iterator>

#include <nlohmann/json.hpp>

#include "error_model.h"

namespace radbake {
namespace {

template <typename T>
T parse_number(const std::string& key, std::string_view text) {
  T value{};
  const char* end = text.data() + text.size();
  auto [ptr, ec] = std::from_chars(text.data(), end, value);
  if (ec != std::errc() || ptr != end || text.empty()) {
    throw SettingsError(key, "'" + std::string(text) + "' is not a number");
  }
  if constexpr (std::is_floating_point_v<T>) {
    if (!std::isfinite(value)) throw SettingsError(key, "must be finite");
  }
  return value;
}

template <typename T>
void check_range(const std::string& key, T value, T lo, T hi) {
  if (value < lo || value > hi) {
    throw SettingsError(key, "must be in [" + nlohmann::json(lo).dump() + ", " +
                                 nlohmann::json(hi).dump() + "], got " +
                                 nlohmann::json(value).dump());
  }
}

struct Field {
  const char* key;
  std::function<void(Settings&, const std::string& key, std::string_view)> set;
  std::function<nlohmann::json(const Settings&)> get;
};

template <typename T>
Field number_field(const char* key, T Settings::*member, T lo, T hi) {
  return Field{key,
               [member, lo, hi](Settings& s, const std::string& k, std::string_view text) {
                 T v = parse_number<T>(k, text);
                 check_range(k, v, lo, hi);
                 s.*member = v;
               },
               [member](const Settings& s) { return nlohmann::json(s.*member); }};
}

Field switch_field(const char* key, bool Settings::*member) {
  return Field{key,
               [member](Settings& s, const std::string& k, std::string_view text) {
                 if (text == "on" || text == "true" || text == "1") s.*member = true;
                 else if (text == "off" || text == "false" || text == "0") s.*member = false;
                 else throw SettingsError(k, "'" + std::string(text) + "' is not on or off");
               },
               [member](const Settings& s) { return nlohmann::json(s.*member ? "on" : "off"); }};
}

// One of a few names, kept as written: "'x' is not a, b or c" for anything else.
Field choice_field(const char* key, std::string Settings::*member, std::vector<std::string> choices) {
  return Field{key,
               [member, choices](Settings& s, const std::string& k, std::string_view text) {
                 if (std::find(choices.begin(), choices.end(), text) != choices.end()) {
                   s.*member = std::string(text);
                   return;
                 }
                 std::string known;
                 for (std::size_t i = 0; i < choices.size(); ++i)
                   known += (i == 0 ? "" : i + 1 == choices.size() ? " or " : ", ") + choices[i];
                 throw SettingsError(k, "'" + std::string(text) + "' is not " + known);
               },
               [member](const Settings& s) { return nlohmann::json(s.*member); }};
}

// `can_be_off`: false for the rules that only save work (colour, receivers): turning them off
// would have no meaning but a different answer.
Field effect_field(const char* key, EffectSwitch Settings::*member, bool can_be_off = true) {
  return Field{key,
               [member, can_be_off](Settings& s, const std::string& k, std::string_view text) {
                 if (text == "auto") s.*member = EffectSwitch::automatic;
                 else if (text == "on") s.*member = EffectSwitch::on;
                 else if (text == "off" && can_be_off) s.*member = EffectSwitch::off;
                 else if (text == "off") throw SettingsError(k, "'off' is not allowed: this rule only skips work that cannot change the answer; use auto or on");
                 else throw SettingsError(k, "'" + std::string(text) + "' is not auto, on or off");
               },
               [member](const Settings& s) {
                 const EffectSwitch v = s.*member;
                 return nlohmann::json(v == EffectSwitch::automatic ? "auto" : v == EffectSwitch::on ? "on" : "off");
               }};
}

// The presets quality= names: each is a target error (docs/accuracy.md "Presets"), which
// apply_target_error turns into the accuracy settings at the job's atlas resolution; "custom" is
// none, the plain defaults of settings.h.
const std::vector<std::pair<std::string, std::vector<std::string>>>& presets() {
  static const std::vector<std::pair<std::string, std::vector<std::string>>> table = {
      {"custom", {}},
      {"draft", {"quality.target_error=0.05"}},
      {"preview", {"quality.target_error=0.02"}},
      {"production", {"quality.target_error=0.01"}},
  };
  return table;
}

// A job that gives none of these gets quality=preview; one that gives any is custom unless it
// names a preset, so the keys it gives mean what they say, with the plain defaults for the rest.
bool is_accuracy_key(std::string_view key) {
  static constexpr std::string_view keys[] = {"quality", "quality.target_error", "solver.patch_size", "solver.emitter_patch_size",
                                              "solver.stop_residual", "solver.stop_chart_residual", "solver.stop_tail_error", "solver.subdisks",
                                              "gpu.visibility_resolution", "gpu.visibility_min_resolution"};
  return std::find(std::begin(keys), std::end(keys), key) != std::end(keys);
}

const std::vector<Field>& fields() {
  static const std::vector<Field> table = {
      Field{"quality",
            [](Settings& s, const std::string& k, std::string_view text) {
              for (const auto& [name, values] : presets())
                if (text == name) {
                  for (const std::string& kv : values) apply_setting(s, kv);
                  s.quality = name;
                  return;
                }
              throw SettingsError(k, "unknown preset '" + std::string(text) + "' (known: custom, draft, preview, production)");
            },
            [](const Settings& s) { return nlohmann::json(s.quality); }},
      number_field("lightmap.resolution", &Settings::lightmap_resolution, 4, 16384),
      number_field("lightmap.texels_per_meter", &Settings::lightmap_texels_per_meter, 0.0, 1e9),
      number_field("lightmap.padding", &Settings::lightmap_padding, 1, 64),
      number_field("lightmap.chart_angle_deg", &Settings::lightmap_chart_angle_deg, 0.0, 89.0),
      choice_field("lightmap.uv", &Settings::lightmap_uv, {"auto", "texcoord1", "generate"}),
      choice_field("lightmap.two_sided", &Settings::lightmap_two_sided, {"auto", "front", "back", "shared"}),
      switch_field("lightmap.stitch_seams", &Settings::lightmap_stitch_seams),
      Field{"solver.backend",
            [](Settings& s, const std::string& k, std::string_view text) {
              if (text != "reference" && text != "vulkan") {
                throw SettingsError(k, "unknown backend '" + std::string(text) +
                                           "' (known: vulkan, reference)");
              }
              s.solver_backend = text == "vulkan" ? Backend::vulkan : Backend::reference;
            },
            [](const Settings& s) { return nlohmann::json(to_string(s.solver_backend)); }},
      number_field("solver.stop_residual", &Settings::solver_stop_residual, 0.0, 1.0),
      number_field("solver.stop_chart_residual", &Settings::solver_stop_chart_residual, 0.0, 1.0),
      number_field("solver.stop_tail_error", &Settings::solver_stop_tail_error, 0.0, 1.0),
      number_field("solver.max_iterations", &Settings::solver_max_iterations, std::int64_t{0},
                   std::int64_t{1} << 40),
      number_field("solver.max_seconds", &Settings::solver_max_seconds, 0.0, 1e7),
      number_field("solver.checkpoint_s", &Settings::solver_checkpoint_s, 0.0, 1e7),
      number_field("solver.subdisks", &Settings::solver_subdisks, 1, 16),
      number_field("solver.patch_size", &Settings::solver_patch_size, 1, 64),
      number_field("solver.emitter_patch_size", &Settings::solver_emitter_patch_size, 0, 64),
      number_field("quality.target_error", &Settings::quality_target_error, 0.0, 1.0),
      switch_field("solver.ambient", &Settings::solver_ambient),
      switch_field("solver.extrapolate", &Settings::solver_extrapolate),
      switch_field("solver.normalize_shots", &Settings::solver_normalize_shots),
      choice_field("lights.units", &Settings::lights_units, {"radiometric", "photometric"}),
      Field{"environment",
            // One radiance for grey, or three comma-separated for red, green and blue.
            [](Settings& s, const std::string& k, std::string_view text) {
              std::vector<double> values;
              for (std::size_t start = 0;;) {
                const std::size_t comma = text.find(',', start);
                values.push_back(parse_number<double>(k, text.substr(start, comma == std::string_view::npos ? comma : comma - start)));
                if (comma == std::string_view::npos) break;
                start = comma + 1;
              }
              if (values.size() != 1 && values.size() != 3)
                throw SettingsError(k, "'" + std::string(text) + "' is not one radiance or three (r,g,b)");
              for (double v : values) check_range(k, v, 0.0, 1e9);
              s.environment = values.size() == 1 ? Vec3{values[0], values[0], values[0]} : Vec3{values[0], values[1], values[2]};
            },
            [](const Settings& s) { return nlohmann::json::array({s.environment.x, s.environment.y, s.environment.z}); }},
      number_field("environment.directions", &Settings::environment_directions, 16, 4096),
      Field{"environment.map",
            [](Settings& s, const std::string& k, std::string_view text) {
              if (text.empty()) throw SettingsError(k, "needs the path of an equirectangular EXR");
              const std::string_view extension = text.substr(std::min(text.size(), text.rfind('.') == std::string_view::npos ? text.size() : text.rfind('.')));
              if (extension != ".exr" && extension != ".EXR")
                throw SettingsError(k, "'" + std::string(text) + "' is not an .exr; radbake reads OpenEXR only (convert with `oiiotool IN -o OUT.exr`)");
              s.environment_map = std::string(text);
            },
            [](const Settings& s) { return nlohmann::json(s.environment_map); }},
      effect_field("effects.light", &Settings::effects_light),
      effect_field("effects.visibility", &Settings::effects_visibility),
      effect_field("effects.interreflection", &Settings::effects_interreflection),
      effect_field("effects.colour", &Settings::effects_colour, false),
      effect_field("effects.receivers", &Settings::effects_receivers, false),
      Field{"gpu.device",
            [](Settings& s, const std::string&, std::string_view text) { s.gpu_device = std::string(text); },
            [](const Settings& s) { return nlohmann::json(s.gpu_device); }},
      choice_field("gpu.memory", &Settings::gpu_memory, {"auto", "host", "device"}),
      number_field("gpu.batch", &Settings::gpu_batch, 1, 32),
      number_field("gpu.visibility_resolution", &Settings::gpu_visibility_resolution, 16, 4096),
      number_field("gpu.visibility_min_resolution", &Settings::gpu_visibility_min_resolution, 0, 4096),
      number_field("gpu.max_edge", &Settings::gpu_max_edge, 1e-3, 10.0),
      number_field("gpu.max_edge_angle_deg", &Settings::gpu_max_edge_angle_deg, 0.5, 180.0),
      number_field("gpu.small_piece_pixels", &Settings::gpu_small_piece_pixels, 0.0, 64.0),
      choice_field("gpu.cut_pieces", &Settings::gpu_cut_pieces, {"cast", "tessellate"}),
      choice_field("gpu.light_shadows", &Settings::gpu_light_shadows, {"rays", "pixels"}),
      number_field("gpu.depth_bias", &Settings::gpu_depth_bias, 0.0, 0.1),
  };
  return table;
}

}  // namespace

void apply_setting(Settings& settings, std::string_view key_value) {
  const auto eq = key_value.find('=');
  if (eq == std::string_view::npos) {
    throw SettingsError(std::string(key_value), "expected key=value");
  }
  const std::string key(key_value.substr(0, eq));
  const std::string_view value = key_value.substr(eq + 1);
  for (const Field& field : fields()) {
    if (key == field.key) {
      field.set(settings, key, value);
      return;
    }
  }
  throw SettingsError(key, "unknown setting (see docs/settings.md)");
}

const char* to_string(Backend backend) { return backend == Backend::vulkan ? "vulkan" : "reference"; }

Settings parse_settings(const std::vector<std::string>& key_values) {
  Settings settings;
  // A preset first, wherever it is in the list: the keys given with it refine it. With no
  // accuracy key at all, the default preset.
  const auto key_of = [](const std::string& kv) { return std::string_view(kv).substr(0, kv.find('=')); };
  if (std::none_of(key_values.begin(), key_values.end(), [&](const std::string& kv) { return is_accuracy_key(key_of(kv)); }))
    apply_setting(settings, std::string("quality=") + kDefaultQuality);
  for (const std::string& kv : key_values)
    if (kv.starts_with("quality=")) apply_setting(settings, kv);
  std::vector<std::string> explicit_keys;
  for (const std::string& kv : key_values)
    if (!kv.starts_with("quality=")) {
      apply_setting(settings, kv);
      explicit_keys.emplace_back(key_of(kv));
    }
  if (!settings.environment_map.empty() && (settings.environment.x > 0 || settings.environment.y > 0 || settings.environment.z > 0))
    throw SettingsError("environment.map", "give environment (a uniform sky) or environment.map (a sky from a file), not both");
  if (settings.solver_ambient && settings.solver_extrapolate)
    throw SettingsError("solver.extrapolate", "solver.ambient and solver.extrapolate both estimate the light still unshot; turn one off");
  // Then a target error picks the accuracy settings the job did not give (error_model.h).
  settings.target_error_warning = apply_target_error(settings, explicit_keys);
  if (settings.solver_stop_tail_error > 0 && !(settings.solver_stop_chart_residual > 0))
    throw SettingsError("solver.stop_tail_error", "is a condition of the chart-residual stop; give solver.stop_chart_residual as well");
  return settings;
}

nlohmann::json settings_to_json(const Settings& settings) {
  nlohmann::json out = nlohmann::json::object();
  for (const Field& field : fields()) out[field.key] = field.get(settings);
  return out;
}

std::vector<std::string> setting_keys() {
  std::vector<std::string> keys;
  for (const Field& field : fields()) keys.emplace_back(field.key);
  return keys;
}

}  // namespace radbake
