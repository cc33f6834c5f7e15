#include <algorithm>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <iterator>
#include <stdexcept>

#include "atomic_file.h"
#include "image_io.h"
#include "bake_session.h"
#include "gpu/context.h"

namespace radbake {

struct Baker::Slot {
  std::unique_ptr<gpu::Context> context;  // null: none could be made (error says why)
  std::string error;
  std::size_t messages_taken = 0;
};

namespace {

// The file's bytes; empty, with `note` saying why, when it cannot be read.
std::vector<std::byte> read_pipeline_cache(const std::filesystem::path& path, std::string& note) {
  std::error_code error;
  if (!std::filesystem::exists(path, error)) {
    note = "pipeline cache " + path.string() + ": none yet";
    return {};
  }
  std::ifstream in(path, std::ios::binary);
  std::vector<std::byte> bytes;
  if (in) {
    const std::string text((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
    if (!in.bad()) bytes.assign(reinterpret_cast<const std::byte*>(text.data()), reinterpret_cast<const std::byte*>(text.data()) + text.size());
  }
  note = "pipeline cache " + path.string() + ": " + (bytes.empty() ? "could not be read (compiling afresh)" : std::to_string(bytes.size()) + " bytes");
  return bytes;
}

}  // namespace

Baker::Baker(BakerOptions options) : options_(std::move(options)) {
  std::vector<std::byte> pipeline_cache;
  if (!options_.pipeline_cache_file.empty()) {
    pipeline_cache = read_pipeline_cache(options_.pipeline_cache_file, pipeline_cache_note_);
    pipeline_cache_kept_ = pipeline_cache.size();
  }
  for (int i = 0; i < options_.slots; ++i) {
    auto slot = std::make_unique<Slot>();
    try {
      slot->context = std::make_unique<gpu::Context>(
          gpu::ContextOptions{.device = options_.device, .validation = options_.validation, .pipeline_cache = pipeline_cache});
      // The header names another device or driver (an upgrade): the context starts empty, and the
      // first bake's pipelines replace the file.
      if (slot->context->pipeline_cache_origin().starts_with("ignored")) {
        pipeline_cache_kept_ = 0;
        pipeline_cache_note_ += ", " + slot->context->pipeline_cache_origin();
      }
    } catch (const std::exception& e) {
      slot->error = e.what();
    }
    slots_.push_back(std::move(slot));
  }
}

Baker::~Baker() = default;

int Baker::usable_slots() const {
  int usable = 0;
  for (const auto& slot : slots_) usable += slot->context ? 1 : 0;
  return usable;
}

bool Baker::usable(int slot) const { return slots_.at(static_cast<std::size_t>(slot))->context != nullptr; }

std::vector<std::string> Baker::startup_log() const {
  std::vector<std::string> lines;
  for (std::size_t i = 0; i < slots_.size(); ++i) {
    const Slot& slot = *slots_[i];
    lines.push_back(slot.context ? "GPU context " + std::to_string(i) + ": " + slot.context->device_name()
                                 : "warning: GPU context " + std::to_string(i) + " could not be created: " + slot.error);
  }
  if (!pipeline_cache_note_.empty()) lines.push_back(pipeline_cache_note_);
  return lines;
}

std::string Baker::unavailable_reason() const {
  if (usable_slots() > 0) return "";
  return slots_.empty() ? "the daemon was started with no GPU contexts" : "no GPU context could be created: " + slots_.front()->error;
}

std::optional<BakeRefusal> Baker::refuse(const Settings& settings) const {
  if (settings.solver_backend != Backend::vulkan) return std::nullopt;
  if (usable_slots() == 0) return BakeRefusal{BakeRefusal::Kind::unavailable, "", unavailable_reason()};
  // The slots are all on one device (BakerOptions::device): a job may name it, not another.
  if (settings.gpu_device.empty() || settings.gpu_device == options_.device) return std::nullopt;
  const auto usable = std::find_if(slots_.begin(), slots_.end(), [](const auto& s) { return s->context != nullptr; });
  const std::string& name = (*usable)->context->device_name();
  if (name.find(settings.gpu_device) != std::string::npos) return std::nullopt;
  return BakeRefusal{BakeRefusal::Kind::bad_settings, "gpu.device",
                     "setting gpu.device: this daemon bakes on '" + name + "' (its --device); a job cannot choose '" +
                         settings.gpu_device + "'. Leave gpu.device out, or submit to a daemon on that device"};
}

Scene Baker::read_scene(std::span<const std::uint8_t> scene_bytes) { return load_scene(scene_bytes); }

void Baker::check_environment_map(std::string_view exr_bytes, const Settings& settings, std::int64_t max_pixels) {
  environment_lights(image::decode_exr(exr_bytes, "environment part", max_pixels), settings.environment_directions);
}

BakeCost Baker::estimate(const Scene& scene, const Settings& settings, std::size_t scene_bytes) {
  // Fitted to the peak resident sets of `radbake-server bake` (2 iterations; docs/reliability.md
  // "Budgets"): the Cornell box at 256^2 to 2048^2 atlases and the 138k-triangle atrium at 512^2.
  // Per atlas texel about 550 B where a texel is filled (the atlas, the elements, the solver's
  // double arrays and the GPU buffers, which lavapipe keeps in host memory); counted for every
  // texel of the square, filled or not, so that the estimate is a bound. The visibility maps: a
  // 64-bit (depth, id) per pixel, one layer per shooter of a batch (16 bytes before 2026-12-24,
  // when an id and a depth attachment sat beside the compute passes' 64-bit maps).
  // The process, the Vulkan driver and fixed buffers: a 32^2 bake peaks at 106 MiB, 16 of them its
  // maps (256 MiB until 2026-12-18, when OpenImageIO and its 250 libraries left the process).
  constexpr std::int64_t kBase = 112ll << 20;
  constexpr std::int64_t kPerTexel = 560, kPerTriangle = 1600, kPerMapPixel = 8, kPerSceneByte = 3;
  constexpr std::int64_t kOutputPerTexel = 16, kOutputPerSceneByte = 2;  // two EXRs and a PNG; scene.glb
  const std::int64_t side = settings.lightmap_resolution, map = settings.gpu_visibility_resolution;
  BakeCost cost;
  cost.texels = side * side;
  cost.triangles = static_cast<std::int64_t>(scene.triangles.size());
  // A two-sided texel is two elements (docs/elements.md "Sidedness"): counted as two, a bound.
  const bool two_faces = settings.lightmap_two_sided != "shared" &&
                         std::any_of(scene.triangles.begin(), scene.triangles.end(), [](const Triangle& t) { return t.double_sided; });
  cost.memory_bytes = kBase + kPerTexel * (two_faces ? 2 : 1) * cost.texels + kPerTriangle * cost.triangles +
                      kPerMapPixel * std::int64_t{settings.gpu_batch} * map * map + kPerSceneByte * static_cast<std::int64_t>(scene_bytes);
  cost.output_bytes = kOutputPerTexel * cost.texels + kOutputPerSceneByte * static_cast<std::int64_t>(scene_bytes);
  return cost;
}

std::unique_ptr<BakeSession> Baker::begin(int slot, Scene scene, const Settings& settings, std::string_view checkpoint,
                                          const std::function<bool()>& keep_going) {
  Slot& s = *slots_.at(static_cast<std::size_t>(slot));
  if (settings.solver_backend == Backend::vulkan && !s.context) throw std::runtime_error("no GPU context for this bake: " + s.error);
  auto session = std::unique_ptr<BakeSession>(new BakeSession(std::move(scene), settings, s.context.get(), checkpoint, keep_going));
  if (s.context) keep_pipeline_cache(s);  // the session's passes are built: their pipelines are in the cache
  return session;
}

void Baker::keep_pipeline_cache(const Slot& slot) {
  if (options_.pipeline_cache_file.empty()) return;
  std::lock_guard lock(pipeline_cache_mutex_);
  // Each slot's cache holds the file's pipelines and its own, so the largest is the fullest
  // (the slots are separate devices to Vulkan, whose caches cannot be merged).
  const std::vector<std::byte> data = slot.context->pipeline_cache_data();
  if (data.size() <= pipeline_cache_kept_) return;
  try {
    write_file_atomically(options_.pipeline_cache_file, std::string_view(reinterpret_cast<const char*>(data.data()), data.size()));
    pipeline_cache_kept_ = data.size();
  } catch (const std::exception& e) {
    // Never the bake's failure: the next process compiles again. Said once per size.
    std::cerr << "warning: pipeline cache not kept: " << e.what() << "\n";
    pipeline_cache_kept_ = data.size();
  }
}

std::vector<std::string> Baker::take_validation_messages(int slot) {
  Slot& s = *slots_.at(static_cast<std::size_t>(slot));
  if (!s.context) return {};
  std::vector<std::string> messages = s.context->validation_messages();
  std::vector<std::string> fresh(messages.begin() + static_cast<std::ptrdiff_t>(std::min(s.messages_taken, messages.size())), messages.end());
  s.messages_taken = messages.size();
  return fresh;
}

}  // namespace radbake
