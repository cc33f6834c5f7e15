// The seam between the engine and whatever drives a bake: the daemon (server/service), the
// `radbake-server bake` command and the benches. A Baker owns the devices bakes run on; a
// BakeSession is one bake's whole life, in the order it happens:
//
//   Baker baker({.device = "...", .slots = 2});          // devices, made once per process
//   if (auto refusal = baker.refuse(settings)) ...       // before any work: can this baker run it?
//   auto session = baker.begin(slot, scene, settings,    // scene -> atlas -> elements -> plan -> solver,
//                              checkpoint);              //   resumed from a checkpoint if one is given
//   session->layout();                                   // what a viewer needs before the first shot
//   session->set_checkpoint_sink(save);                  // every solver.checkpoint_s: the whole state
//   session->run(on_iteration);                          // shoots; previews via radiosity_now()
//   session->write_results(dir);                         // irradiance.exr ... report.json
//
// Which backend runs (settings.solver_backend) is decided here, inside the engine: a caller
// never sees a GPU context, and the service does not link Vulkan.
#pragma once

#include <cstdint>
#include <filesystem>
#include <functional>
#include <memory>
#include <mutex>
#include <optional>
#include <span>
#include <stdexcept>
#include <string_view>
#include <string>
#include <vector>

#include "bake.h"
#include "setup_stop.h"
#include "scene.h"
#include "settings.h"
#include "solver.h"

namespace radbake {

struct BakerOptions {
  std::string device;       // gpu.device for every slot (docs/settings.md); empty: the best device
  bool validation = false;  // the Khronos validation layer on every slot's device
  int slots = 1;            // bakes that may run at once (one GPU context each)
  // Where the slots' pipeline cache is kept across runs (the daemon: DATA_DIR/pipeline_cache.bin);
  // empty: each context's cache lives as long as the process. Read at start, written whole and
  // atomically when a bake's set-up compiled pipelines the file did not hold; a file that cannot
  // be read or written only costs compile time (startup_log() and stderr say why).
  std::string pipeline_cache_file = {};
};

// Why a job cannot run on this baker, decided from its settings before any work.
struct BakeRefusal {
  enum class Kind { unavailable, bad_settings } kind;  // unavailable: no device could be made (retry elsewhere)
  std::string field;                                   // the setting at fault (bad_settings)
  std::string message;
};

// What a bake will cost at most, from its scene and settings alone, before any work: the daemon
// refuses a job over its budgets at submission (docs/api.md "Budgets"). The memory figure is a
// model fitted to measured peak resident sets (docs/reliability.md "Budgets"): the bake's peak
// lies between half of it and all of it.
struct BakeCost {
  std::int64_t texels = 0;        // at most: the atlas holds no more than lightmap.resolution^2
  std::int64_t triangles = 0;     // the scene's, after loading
  std::int64_t memory_bytes = 0;  // peak resident set of the bake (host, and device memory on lavapipe)
  std::int64_t output_bytes = 0;  // the result files together
};

// What a viewer needs before the first shot.
struct BakeLayout {
  std::int64_t texels = 0;
  int atlas_resolution = 0;
  std::shared_ptr<const std::vector<std::uint32_t>> texel;  // the atlas texel of each element
  std::vector<EffectDecision> effects;                       // the effect plan's decisions
};

class BakeSession {
 public:
  ~BakeSession();
  BakeSession(const BakeSession&) = delete;
  BakeSession& operator=(const BakeSession&) = delete;

  const BakeLayout& layout() const { return layout_; }
  // scene.glb without the lightmap (layout_glb in bake.h): the web page draws previews on it.
  std::string layout_glb() const;

  // Shoots until the bake converges, its budget (solver.max_iterations, solver.max_seconds)
  // runs out, or `on_iteration` returns false (the bake stops with what it has: StopReason
  // cancelled). `on_iteration` runs on this thread after every iteration; radiosity_now() may be
  // called from it. Call once.
  void run(const ProgressCallback& on_iteration);
  // Checkpoints (docs/outputs.md "Checkpoints"): while run() goes on, every solver.checkpoint_s
  // seconds (0: never) `sink` is given checkpoint(), on this thread, between iterations. A sink
  // that throws stops the bake with its error.
  void set_checkpoint_sink(std::function<void(const std::string& checkpoint)> sink) { checkpoint_sink_ = std::move(sink); }
  // The bake's whole state now, as bytes (checkpoint.h): between iterations, or after run()
  // stopped early (a drain); Baker::begin resumes from it. Empty when there is no solver.
  std::string checkpoint() const;
  // B so far, per element RGB interleaved: between iterations (from on_iteration) or after run.
  std::vector<double> radiosity_now() const;

  // After run():
  StopReason stop_reason() const;
  const SolverProgress& last() const;
  std::vector<std::string> warnings() const;  // the scene's (the effect plan's, the loader's)
  // irradiance.exr, radiosity.exr, preview.png, report.json, scene.glb (write_outputs in bake.h).
  void write_results(const std::filesystem::path& dir) const;
  // Everything the bake made, for benches and tests.
  const BakeResult& result() const { return result_; }

 private:
  friend class Baker;
  friend BakeResult bake(Scene, const Settings&, const ProgressCallback&, gpu::Context*, const SolverReadyCallback&);
  // Scene, atlas, elements, effect plan and solver (none when nothing emits), on `context`
  // (null: the process-wide context for settings.gpu_device).
  // `checkpoint`: bytes from checkpoint() of an earlier session of the same bake, or empty. One
  // that does not fit (another bake's, damaged) is not used: the bake starts afresh, with a warning.
  BakeSession(Scene scene, const Settings& settings, gpu::Context* context, std::string_view checkpoint = {},
              const std::function<bool()>& keep_going = {});
  nlohmann::json identity() const;

  BakeResult result_;
  std::function<void(const std::string&)> checkpoint_sink_;
  BakeLayout layout_;
  std::unique_ptr<Solver> solver_;
  bool ran_ = false, finished_ = false;
};

class Baker {
 public:
  // Makes the slots' devices; a slot whose device cannot be made is kept unusable with the
  // reason (startup_log() says which), so a daemon on a machine without a GPU still serves.
  explicit Baker(BakerOptions options);
  ~Baker();
  Baker(const Baker&) = delete;
  Baker& operator=(const Baker&) = delete;

  int slots() const { return static_cast<int>(slots_.size()); }
  int usable_slots() const;
  bool usable(int slot) const;
  // One line per slot: its device, or why it has none.
  std::vector<std::string> startup_log() const;
  // Why no slot has a device ("" when one has).
  std::string unavailable_reason() const;

  // Whether these settings can run here: a vulkan bake needs a device, and gpu.device must name
  // the one the slots were made on.
  std::optional<BakeRefusal> refuse(const Settings& settings) const;
  // Reads the scene (throws SceneError naming what is wrong and where); for a refusal at
  // submission, before the job is queued.
  static Scene read_scene(std::span<const std::uint8_t> scene_bytes);
  // The bake's cost at most (BakeCost), for budgets checked before it is queued; `scene_bytes`:
  // the size of the file it was read from.
  static BakeCost estimate(const Scene& scene, const Settings& settings, std::size_t scene_bytes);
  // An uploaded environment.map (an equirectangular EXR in memory) decoded and made into its
  // lights, as the bake will, so a map it could not use is refused at submission: throws
  // SettingsError (a pixel the sky cannot have) or std::runtime_error (not an EXR, or more than
  // `max_pixels` pixels, 0 for any), naming what is wrong.
  static void check_environment_map(std::string_view exr_bytes, const Settings& settings, std::int64_t max_pixels);

  // Prepares a bake on `slot` (0 .. slots() - 1; each slot runs one bake at a time). Throws
  // SceneError, SettingsError, or std::runtime_error (no device for a vulkan bake, a device
  // error).
  // `checkpoint`: BakeSession::checkpoint() of an earlier try of the same bake, to resume from.
  // `keep_going`, if given, is asked between the set-up's steps (atlas, elements, effect plan,
  // solver) and inside the long ones, per chart or row of texels (setup_stop.h); false throws
  // SetupCancelled, so a cancelled job does not finish its set-up.
  std::unique_ptr<BakeSession> begin(int slot, Scene scene, const Settings& settings, std::string_view checkpoint = {},
                                     const std::function<bool()>& keep_going = {});
  // The validation layer's messages on `slot` since the last call (empty without validation).
  std::vector<std::string> take_validation_messages(int slot);

 private:
  struct Slot;
  void keep_pipeline_cache(const Slot& slot);

  BakerOptions options_;
  std::vector<std::unique_ptr<Slot>> slots_;
  std::mutex pipeline_cache_mutex_;  // one writer of the file at a time
  std::size_t pipeline_cache_kept_ = 0;  // bytes the file holds (as read or last written)
  std::string pipeline_cache_note_;      // how the file was read, for startup_log()
};

}  // namespace radbake
