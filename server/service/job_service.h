// The daemon's core, without the network: accepts jobs, orders them, runs each bake on a leased
// GPU context, publishes its events, stores its results, and survives restarts. The HTTP layer
// (http_server.h) translates requests into these calls and ApiErrors into responses.
#pragma once

#include <atomic>
#include <condition_variable>
#include <deque>
#include <chrono>
#include <filesystem>
#include <functional>
#include <map>
#include <memory>
#include <mutex>
#include <optional>
#include <stdexcept>
#include <string>
#include <thread>
#include <unordered_map>
#include <vector>

#include <boost/asio/thread_pool.hpp>

#include "api_error.h"
#include "event_hub.h"
#include "farm.h"
#include "job_queue.h"
#include "job_store.h"
#include "metrics.h"
#include "radbake.pb.h"

namespace radbake::service {

struct ServiceOptions {
  std::filesystem::path data_dir = "radbake-data";
  int gpu_contexts = 1;
  std::size_t max_queue = 64;
  // A job the daemon died during this many times ends FAILED (code "crashed") at the next start
  // instead of being baked again: a scene that crashes the daemon cannot crash it for ever.
  int max_attempts = 3;
  // Budgets per job, checked at submission against Baker::estimate (422 naming the number and
  // the limit). 0: the default, set by the daemon from the machine (main.cpp).
  std::int64_t max_texels = 4096ll * 4096;
  std::int64_t max_triangles = 4'000'000;
  std::int64_t max_job_memory_mb = 0;  // 0: no limit (the daemon sets 3/4 of RAM over --gpu-contexts)
  std::int64_t max_output_mb = 4096;
  // A job's solver time at most, seconds: a spec's solver.max_seconds over it is refused, and a
  // job without one stops there (STOPPED, max_seconds, its results kept). 0: none.
  double max_job_seconds = 6 * 3600;
  // An uploaded environment map's pixels at most: the sky is box-filtered to 512 x 256 cells
  // anyway, and a small compressed EXR can decode to gigabytes.
  std::int64_t max_environment_pixels = 4096ll * 2048;
  std::string device;  // gpu.device for every context
  // The Khronos validation layer on every context; each message is printed to stderr as
  // "vulkan validation: ..." (the service tests fail on any).
  bool validation = false;
  // --queue nats://HOST:PORT: one daemon of a farm (farm.h, docs/farm.md). The jobs live in
  // NATS JetStream, and --data-dir holds only working copies of the bakes and fetched results.
  // Empty: a lone daemon with its own queue and store.
  std::string queue_url;
  std::string daemon_name;  // in the farm's records; default: HOSTNAME-PID
  std::chrono::seconds farm_ack_wait{30};
};

// The five files a finished job serves (docs/outputs.md).
const std::vector<std::string>& result_names();

class JobService {
 public:
  JobService(ServiceOptions options, Metrics& metrics, std::unique_ptr<JobStore> store = nullptr,
             std::unique_ptr<JobQueue> queue = nullptr);
  ~JobService();  // drains if drain() was not called

  // Re-reads the store (finished jobs served, unfinished ones re-queued), creates the GPU
  // contexts and starts one bake worker per context. Lines for the log go to `log`.
  void start(std::vector<std::string>& log);

  struct Submitted {
    v1::JobStatus status;
    bool replayed = false;  // an existing job, found by its idempotency key
  };
  // Loads the scene and parses the settings before accepting, so bad input is refused at once.
  // `environment_bytes`: the job's environment.map, an equirectangular EXR uploaded with it
  // (multipart part "environment"); empty for none.
  // The bytes are views: of an upload the HTTP layer keeps on disk (mapped) until this returns.
  Submitted submit(std::string_view scene_bytes, v1::JobSpec spec, const std::string& idempotency_key,
                   std::string_view environment_bytes = {});
  // The two kinds of key a job is found by, in namespaces of their own so that neither can
  // name the other's job: a client's Idempotency-Key as "client:<key>", and without one the
  // content key "sha256:<hex>" of the scene, the priority and the settings (each part
  // length-prefixed, so no value can forge a boundary: a newline in gpu.device once could).
  static std::string client_key(const std::string& idempotency_key) { return "client:" + idempotency_key; }
  static std::string content_key(const std::string& scene_sha256, int priority, const std::vector<std::string>& key_values);
  v1::JobStatus status(const std::string& id) const;
  v1::JobList list(const std::string& state_filter, int page_size, const std::string& page_token) const;
  struct Cancelled {
    v1::JobStatus status;
    bool pending = false;  // a running bake was asked to stop and has not yet
  };
  Cancelled cancel(const std::string& id);
  std::shared_ptr<EventHub> events(const std::string& id) const;
  std::filesystem::path result_file(const std::string& id, const std::string& name) const;
  // layout.glb (JobStore::save_layout); 404 until the bake has built its atlas.
  std::filesystem::path layout_file(const std::string& id) const;

  // Why the daemon is not ready (draining, no GPU context), or nullptr when it is.
  std::unique_ptr<ApiError> not_ready() const;
  // Stops accepting, stops running bakes at their next iteration and re-queues them (persisted),
  // and joins the workers. Idempotent.
  void drain();
  std::string metrics_text() const;

 private:
  struct Job;
  struct ProgressClock;
  // start() for a lone daemon: the jobs in --data-dir served, the unfinished ones queued again.
  void recover(std::vector<std::string>& log);
  void worker(int slot);
  // A farm's worker: pulls work-queue messages while a context is free, claims each job in its
  // record and bakes it (farm_bake), or acks, terms or drops a message it must not bake.
  void farm_worker(int slot);
  void farm_bake(std::unique_ptr<FarmDelivery> delivery, int slot);
  // The claim: the record made RUNNING for this daemon under the delivery's message, or nullopt
  // when the message is done with (acked or termed here).
  std::optional<Farm::Versioned> farm_claim(FarmDelivery& delivery);
  // submit() for a farm: `job` is made and checked; its key, blobs and record go to the farm.
  Submitted farm_submit(const std::shared_ptr<Job>& job, std::string_view scene_bytes, std::string_view environment_bytes,
                        bool client_keyed);
  Cancelled farm_cancel(const std::string& id);
  // Applies a record every daemon sees (the mirror); `revision` orders them.
  void mirror(const v1::FarmRecord& record, std::uint64_t revision);
  // Writes the status a bake here changed into the job's record (update_status, farm only).
  void write_record(Job& job, const v1::JobStatus& status);
  // The committed results of a bake here into the farm's blobs (throws FarmError).
  void upload_results(const std::string& id);
  // A file of a job baked elsewhere, fetched from the farm's blobs into --data-dir/farm-cache.
  std::filesystem::path farm_file(const std::string& id, const std::string& blob, const std::string& name) const;
  std::shared_ptr<Job> job_from_record(const v1::FarmRecord& record) const;
  // One bake on `slot` of the baker, from RUNNING to its final state (or back to QUEUED at a drain).
  void run(Job& job, int slot);
  // `bake` (which ends in run()) on context `slot`, counted busy meanwhile: whatever escapes it
  // fails the job, never the daemon, and the context's validation messages are written after.
  void bake_on_slot(Job& job, const std::string& id, int slot, const std::function<void()>& bake);
  // run()'s steps, in order.
  v1::JobSpec mark_running(Job& job);
  Scene stored_scene(const Job& job) const;
  void publish_layout(Job& job, const BakeSession& session);
  void publish_progress(Job& job, const BakeSession& session, const SolverProgress& progress, const Settings& settings,
                        ProgressClock& clock);
  void save_checkpoint(Job& job, const std::string& bytes);
  void requeue(Job& job, const BakeSession& session);
  void save_results(Job& job, const BakeSession& session);
  void publish_final_frames(Job& job, const BakeSession& session);
  v1::JobStatus::State record_outcome(Job& job, const BakeSession& session, std::chrono::steady_clock::time_point started);
  void record_failure(Job& job, const std::exception& e);
  // Throws 422 over_budget when the estimate passes a --max-* limit.
  void check_budgets(const BakeCost& cost) const;
  void check_environment(std::string_view bytes, const Settings& settings) const;
  void finish(Job& job, v1::JobStatus::State state);
  // Hands a finished job's hub to the list of the recently finished (kKeptFinalFrames).
  void keep_final_frames(const std::shared_ptr<EventHub>& hub);
  // FAILED with `reason`, for what escapes run(): never throws.
  void fail_in_memory(Job& job, const std::string& reason) noexcept;
  // Applies `change` to the job's status under its mutex, then saves status.json and publishes
  // the change with the mutex released (never throws for a failed write; the log says so).
  void update_status(Job& job, const std::function<void(v1::JobStatus&)>& change);
  v1::JobStatus snapshot(const Job& job) const;
  std::shared_ptr<Job> find(const std::string& id) const;
  // Jobs waiting for a context: this daemon's queue, or a farm's QUEUED records.
  std::size_t queued_count() const;
  // The job an idempotency key already names, if a resubmission should get it (jobs_mutex_ held).
  std::optional<v1::JobStatus> replay_locked(const std::string& key, bool client_key) const;

  ServiceOptions options_;
  Metrics& metrics_;
  std::unique_ptr<JobStore> store_;
  std::unique_ptr<JobQueue> queue_;

  mutable std::mutex jobs_mutex_;
  std::unordered_map<std::string, std::shared_ptr<Job>> jobs_;
  std::map<std::uint64_t, std::shared_ptr<Job>> jobs_by_sequence_;
  std::unordered_map<std::string, std::string> job_by_key_;
  std::uint64_t next_sequence_ = 1;

  std::unique_ptr<Farm> farm_;    // made by start() with --queue
  std::unique_ptr<Baker> baker_;  // made by start(): one slot per --gpu-contexts
  std::vector<std::thread> workers_;
  // The last kKeptFinalFrames finished jobs keep their final previews for late subscribers; older
  // ones give them up (each is tens of KB, and a daemon lists thousands of jobs).
  static constexpr std::size_t kKeptFinalFrames = 32;
  std::mutex finished_mutex_;
  std::deque<std::weak_ptr<EventHub>> recently_finished_;
  // Every 10 s while no bake runs, freed heap pages go back to the system (malloc_trim): the
  // workers trim when the queue runs dry, but pollers and streams go on freeing after that.
  std::thread janitor_;
  std::mutex janitor_mutex_;
  std::condition_variable janitor_wake_;
  bool janitor_stop_ = false;
  std::atomic<bool> draining_{false};
  std::mutex drain_mutex_;
  bool drained_ = false;
  // Encodes previews off the bake threads, so a PNG never delays an iteration.
  boost::asio::thread_pool preview_pool_{1};
};

}  // namespace radbake::service
