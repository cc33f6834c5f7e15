#include "job_service.h"

#include <malloc.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cerrno>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <ctime>
#include <condition_variable>
#include <deque>
#include <fstream>
#include <future>
#include <iterator>
#include <iostream>
#include <random>
#include <sstream>

#include <boost/asio/post.hpp>

#include "atomic_file.h"
#include "bake_session.h"
#include "number_text.h"
#include "sha256.h"
#include "wire.h"

namespace radbake::service {
namespace {

using Clock = std::chrono::steady_clock;
using v1::JobStatus;

// stop_lost: a farm's job that another daemon took over (this one was silent past AckWait): the
// bake here stops and writes nothing more.
enum StopRequest : int { keep_going = 0, stop_cancel = 1, stop_lost = 2 };

// Milliseconds, so that the start order of jobs a few ms apart can be read back.
std::string rfc3339_now() {
  const auto now = std::chrono::system_clock::now();
  const std::time_t seconds = std::chrono::system_clock::to_time_t(now);
  const auto ms = std::chrono::duration_cast<std::chrono::milliseconds>(now.time_since_epoch()).count() % 1000;
  std::tm utc{};
  gmtime_r(&seconds, &utc);
  char text[40];
  const std::size_t n = std::strftime(text, sizeof text, "%Y-%m-%dT%H:%M:%S", &utc);
  std::snprintf(text + n, sizeof text - n, ".%03dZ", static_cast<int>(ms));
  return text;
}

std::string new_job_id() {
  static std::mutex mutex;
  static std::mt19937_64 random{std::random_device{}()};
  std::lock_guard lock(mutex);
  static const char* hex = "0123456789abcdef";
  std::string id = "j-";
  for (int i = 0; i < 20; ++i) id += hex[random() & 15];
  return id;
}

std::vector<std::string> settings_key_values(const v1::JobSpec& spec) {
  // protobuf maps have no order; sorted keys make the content key and error order stable.
  std::map<std::string, std::string> sorted(spec.settings().begin(), spec.settings().end());
  std::vector<std::string> key_values;
  for (const auto& [key, value] : sorted) key_values.push_back(key + "=" + value);
  return key_values;
}

std::string state_name(JobStatus::State state) { return JobStatus::State_Name(state); }

// Estimated time to the stop residual: the fall of log(residual) per second over the last ten
// seconds, extrapolated. Progressive refinement slows as it converges, so this errs early.
class EtaEstimator {
 public:
  double update(double elapsed_s, double residual, double stop_residual) {
    if (residual <= 0) return 0;
    const double log_r = std::log(residual);
    if (samples_.empty() || elapsed_s - samples_.back().first >= 0.2) samples_.emplace_back(elapsed_s, log_r);
    while (samples_.size() > 2 && elapsed_s - samples_.front().first > 10) samples_.pop_front();
    if (samples_.size() < 3 || residual <= stop_residual) return residual <= stop_residual ? 0 : -1;
    const double dt = elapsed_s - samples_.front().first, fall = samples_.front().second - log_r;
    if (dt <= 0 || fall <= 0) return -1;
    return (log_r - std::log(stop_residual)) / (fall / dt);
  }

 private:
  std::deque<std::pair<double, double>> samples_;
};

// Links are derived, not stored: they follow the id and whether results exist.
void add_links(JobStatus& st) {
  auto* links = st.mutable_links();
  links->set_self("/v1/jobs/" + st.id());
  links->set_events("/v1/jobs/" + st.id() + "/events");
  if (st.texels() > 0) links->set_layout("/v1/jobs/" + st.id() + "/layout.glb");
  if (wire::has_results(st))
    for (const std::string& name : result_names()) (*links->mutable_results())[name] = "/v1/jobs/" + st.id() + "/result/" + name;
}

ApiError not_found(const std::string& what) { return ApiError(404, "not_found", what); }

}  // namespace

// The clocks of one bake's progress events: since it started, since the last iteration, and the ETA.
struct JobService::ProgressClock {
  explicit ProgressClock(Clock::time_point start) : started(start), last_iteration(start) {}
  Clock::time_point started, last_iteration;
  EtaEstimator eta;
};

struct JobService::Job {
  mutable std::mutex mutex;  // guards status
  std::uint64_t status_version = 0;  // changes made to status (under mutex)
  std::mutex status_write_mutex;     // held while status.json is written and the change published
  std::uint64_t status_written = 0;  // the newest change written (under status_write_mutex)
  v1::StoredJob stored;
  JobStatus status;
  std::atomic<int> stop{keep_going};
  std::shared_ptr<EventHub> hub = std::make_shared<EventHub>();
  Clock::time_point queued_at = Clock::now();
  // A farm's (--queue), under mutex: whether this daemon bakes the job now, the revision of its
  // record last written or seen, the work-queue message this daemon claimed it under, and
  // whether a cancel was asked on some daemon.
  bool baking_here = false;
  std::uint64_t revision = 0;
  std::uint64_t claim = 0;
  bool cancel_requested = false;
  bool has_environment = false;
  std::shared_ptr<Subscriber> relay;  // forwards this bake's progress and previews to the farm
  Clock::time_point progress_recorded{};  // the last progress written into the record
};

namespace {

// A bake's subscriber that relays its progress and previews (the default kind, at most once a
// second) to the farm, for subscribers on other daemons; status goes through the job's record.
class FarmRelay final : public Subscriber {
 public:
  FarmRelay(Farm& farm, std::string job_id) : farm_(farm), job_id_(std::move(job_id)) {}
  // Progress at most ten times a second: a small scene iterates hundreds of times a second.
  void send_text(std::shared_ptr<const std::string> json) override {
    if (!json->starts_with("{\"progress\"")) return;
    const auto now = Clock::now().time_since_epoch().count();
    auto last = last_progress_.load();
    if (now - last < std::chrono::duration_cast<Clock::duration>(std::chrono::milliseconds(100)).count()) return;
    if (last_progress_.compare_exchange_strong(last, now)) farm_.publish_event(job_id_, "progress", *json);
  }
  void send_frame(std::shared_ptr<const std::string> frame) override { farm_.publish_event(job_id_, "frame", *frame); }
  void finish() override {}

 private:
  Farm& farm_;
  std::string job_id_;
  std::atomic<Clock::rep> last_progress_{0};
};

std::string default_daemon_name() {
  char host[256] = {};
  if (::gethostname(host, sizeof host - 1) != 0) std::snprintf(host, sizeof host, "radbake");
  return std::string(host) + "-" + std::to_string(::getpid());
}

// Submission order across the daemons of a farm: microseconds since the epoch.
std::uint64_t farm_sequence() {
  return static_cast<std::uint64_t>(
      std::chrono::duration_cast<std::chrono::microseconds>(std::chrono::system_clock::now().time_since_epoch()).count());
}

}  // namespace

const std::vector<std::string>& result_names() {
  static const std::vector<std::string> names(result_file::all.begin(), result_file::all.end());
  return names;
}

JobService::JobService(ServiceOptions options, Metrics& metrics, std::unique_ptr<JobStore> store, std::unique_ptr<JobQueue> queue)
    : options_(std::move(options)), metrics_(metrics), store_(std::move(store)), queue_(std::move(queue)) {
  if (!store_) store_ = std::make_unique<DirectoryJobStore>(options_.data_dir);
  if (!queue_) queue_ = std::make_unique<PriorityJobQueue>();
}

JobService::~JobService() {
  drain();
  preview_pool_.join();
}

void JobService::start(std::vector<std::string>& log) {
  if (!options_.queue_url.empty()) {
    if (options_.daemon_name.empty()) options_.daemon_name = default_daemon_name();
    farm_ = std::make_unique<Farm>(FarmOptions{.url = options_.queue_url,
                                               .daemon_name = options_.daemon_name,
                                               .max_attempts = options_.max_attempts,
                                               .ack_wait = options_.farm_ack_wait});
    farm_->on_cancel([this](const std::string& id) {
      std::shared_ptr<Job> job;
      {
        std::lock_guard lock(jobs_mutex_);
        if (const auto it = jobs_.find(id); it != jobs_.end()) job = it->second;
      }
      if (!job) return;
      std::lock_guard lock(job->mutex);
      if (job->baking_here) {
        job->cancel_requested = true;
        job->stop = stop_cancel;
      }
    });
    farm_->on_events([this](const std::string& id, const std::string& kind, std::string bytes) {
      std::shared_ptr<Job> job;
      {
        std::lock_guard lock(jobs_mutex_);
        if (const auto it = jobs_.find(id); it != jobs_.end()) job = it->second;
      }
      if (!job || !job->hub->has_subscribers()) return;
      {
        std::lock_guard lock(job->mutex);
        if (job->baking_here) return;  // this daemon's own relay
      }
      if (kind == "progress") job->hub->publish_progress(bytes);
      else if (kind == "frame") job->hub->publish_frame(PreviewKind{}, std::make_shared<const std::string>(std::move(bytes)), true);
    });
    farm_->watch_records([this](const v1::FarmRecord& record, std::uint64_t revision) { mirror(record, revision); });
    log.push_back("farm: daemon " + options_.daemon_name + " on " + options_.queue_url + " (jobs live there; " + options_.data_dir.string() +
                  " holds working copies)");
  } else {
    recover(log);
  }
  baker_ = std::make_unique<Baker>(BakerOptions{.device = options_.device,
                                                .validation = options_.validation,
                                                .slots = options_.gpu_contexts,
                                                .pipeline_cache_file = (options_.data_dir / "pipeline_cache.bin").string()});
  for (const std::string& line : baker_->startup_log()) log.push_back(line);
  metrics_.gpu_contexts_idle = baker_->usable_slots();
  for (int i = 0; i < options_.gpu_contexts; ++i) workers_.emplace_back([this, i] { farm_ ? farm_worker(i) : worker(i); });
  janitor_ = std::thread([this] {
    std::unique_lock lock(janitor_mutex_);
    while (!janitor_wake_.wait_for(lock, std::chrono::seconds(10), [this] { return janitor_stop_; }))
      if (metrics_.gpu_contexts_busy.load() == 0) ::malloc_trim(0);
  });
}

void JobService::recover(std::vector<std::string>& log) {
  std::vector<std::string> problems;
  std::vector<StoredState> stored = store_->load_all(problems);
  for (const std::string& p : problems) log.push_back("warning: " + p);
  // Corrupt ones last: their sequence, where it did not survive, is made up after the others'.
  std::sort(stored.begin(), stored.end(), [](const StoredState& a, const StoredState& b) {
    return std::pair(a.corrupt, a.job.sequence()) < std::pair(b.corrupt, b.job.sequence());
  });
  std::size_t requeued = 0;
  for (StoredState& s : stored) {
    auto job = std::make_shared<Job>();
    job->stored = std::move(s.job);
    job->status = std::move(s.status);
    if (s.corrupt && (job->stored.sequence() == 0 || jobs_by_sequence_.count(job->stored.sequence())))
      job->stored.set_sequence(next_sequence_);
    next_sequence_ = std::max(next_sequence_, job->stored.sequence() + 1);
    if (job->status.state() == JobStatus::RUNNING) job->status.set_crashed_attempts(job->status.crashed_attempts() + 1);
    if (job->status.state() == JobStatus::RUNNING && job->status.crashed_attempts() >= options_.max_attempts) {
      // The daemon died during each of its last bakes: the job may be what kills it.
      job->status.set_state(JobStatus::FAILED);
      job->status.set_eta_s(-1);
      job->status.set_finished_at(rfc3339_now());
      auto* error = job->status.mutable_error();
      error->set_code("crashed");
      error->set_message("the daemon ended " + std::to_string(job->status.crashed_attempts()) +
                         " times while baking this job (--max-attempts " + std::to_string(options_.max_attempts) +
                         "), so it is not baked again; its scene or settings may be what ends it");
      try {
        store_->save_status(job->status);
      } catch (const std::exception& e) {
        log.push_back("warning: job " + job->stored.id() + ": status not saved: " + e.what());
      }
      log.push_back("job " + job->stored.id() + " failed: " + error->message());
    } else if (!wire::is_finished(job->status.state())) {
      // Queued, or running when the daemon died: run it (again).
      job->status.set_state(JobStatus::QUEUED);
      job->status.set_iteration(0);
      job->status.set_shots(0);
      job->status.set_residual(1);
      job->status.set_eta_s(-1);
      try {
        store_->save_status(job->status);
      } catch (const std::exception& e) {  // a full disk: start and serve all the same
        log.push_back("warning: job " + job->stored.id() + ": status.json not saved: " + e.what());
      }
      queue_->push({job->stored.id(), job->stored.spec().priority(), job->stored.sequence()});
      ++requeued;
    }
    JobStatus published = job->status;
    add_links(published);
    job->hub->publish_status(wire::to_json(published));
    if (wire::is_finished(job->status.state())) job->hub->finish();
    // Jobs stored before the namespaces (2026-12-17) kept a client's key bare.
    const std::string& stored_key = job->stored.idempotency_key();
    const bool namespaced = stored_key.starts_with("client:") || stored_key.starts_with("sha256:");
    if (!stored_key.empty()) job_by_key_[namespaced ? stored_key : client_key(stored_key)] = job->stored.id();
    jobs_by_sequence_[job->stored.sequence()] = job;
    jobs_[job->stored.id()] = std::move(job);
  }
  log.push_back("recovered " + std::to_string(stored.size()) + " jobs from " + options_.data_dir.string() + ", " +
                std::to_string(requeued) + " queued again");
}

std::unique_ptr<ApiError> JobService::not_ready() const {
  if (draining_) return std::make_unique<ApiError>(503, "draining", "the daemon is shutting down", "", 5);
  if (baker_ && baker_->usable_slots() == 0) return std::make_unique<ApiError>(503, "no_gpu", baker_->unavailable_reason(), "", 30);
  return nullptr;
}

std::string JobService::content_key(const std::string& scene_sha256, int priority, const std::vector<std::string>& key_values) {
  std::string material;
  const auto part = [&](const std::string& text) { material += std::to_string(text.size()) + ":" + text + ";"; };
  part(scene_sha256);
  part(std::to_string(priority));
  for (const std::string& kv : key_values) part(kv);
  return "sha256:" + sha256_hex(material);
}

namespace {

// The spec's strings are stored in status.json, rewritten at every state change and returned in
// every list: bounded, and free of control characters (a newline in a value once let two specs
// share a content key).
constexpr std::size_t kMaxNameBytes = 256, kMaxSettings = 64, kMaxSettingKeyBytes = 64, kMaxSettingValueBytes = 1024;

bool has_control_character(std::string_view text) {
  return std::any_of(text.begin(), text.end(), [](char c) { return static_cast<unsigned char>(c) < 0x20 || c == 0x7f; });
}

void check_spec_strings(const v1::JobSpec& spec) {
  if (spec.name().size() > kMaxNameBytes)
    throw ApiError(400, "bad_request", "name: " + std::to_string(spec.name().size()) + " bytes, more than " + std::to_string(kMaxNameBytes), "name");
  if (has_control_character(spec.name())) throw ApiError(400, "bad_request", "name: holds a control character", "name");
  if (static_cast<std::size_t>(spec.settings_size()) > kMaxSettings)
    throw ApiError(422, "bad_settings", std::to_string(spec.settings_size()) + " settings, more than " + std::to_string(kMaxSettings));
  for (const auto& [key, value] : spec.settings()) {
    const std::string shown = key.size() > kMaxSettingKeyBytes ? key.substr(0, kMaxSettingKeyBytes) + "..." : key;
    if (key.size() > kMaxSettingKeyBytes || has_control_character(key))
      throw ApiError(422, "bad_settings", "setting key '" + shown + "': at most " + std::to_string(kMaxSettingKeyBytes) +
                                              " bytes, no control characters", shown);
    if (value.size() > kMaxSettingValueBytes)
      throw ApiError(422, "bad_settings", key + ": " + std::to_string(value.size()) + " bytes, more than " + std::to_string(kMaxSettingValueBytes), key);
    if (has_control_character(value)) throw ApiError(422, "bad_settings", key + ": holds a control character", key);
  }
}

}  // namespace

// An uploaded sky map is decoded and turned into its lights once at submission, so a map the
// bake would refuse (not an EXR, too large, a negative pixel) is a 422 naming the part, not a
// FAILED job later.
void JobService::check_environment(std::string_view bytes, const Settings& settings) const {
  if (channel_sum(settings.environment) > 0)
    throw ApiError(422, "bad_settings", "environment: a uniform sky and an uploaded environment map, not both", "environment");
  try {
    Baker::check_environment_map(bytes, settings, options_.max_environment_pixels);
  } catch (const SettingsError& e) {
    throw ApiError(422, "bad_environment", std::string("environment part: ") + std::string(e.what()).substr(e.key().size() + 2), "environment");
  } catch (const std::exception& e) {
    throw ApiError(422, "bad_environment",
                   std::string(e.what()) + " (an equirectangular OpenEXR; shrink a larger one with `oiiotool SKY.exr --resize 4096x2048 -o SKY.exr`, "
                                           "--max-environment-pixels)",
                   "environment");
  }
}

void JobService::check_budgets(const BakeCost& cost) const {
  const auto over = [](const std::string& what, std::int64_t value, std::int64_t limit, const std::string& flag, const std::string& field) {
    return ApiError(422, "over_budget",
                    what + ": " + std::to_string(value) + ", over this daemon's limit of " + std::to_string(limit) + " (" + flag + ")", field);
  };
  constexpr std::int64_t kMiB = 1 << 20;
  if (options_.max_texels > 0 && cost.texels > options_.max_texels)
    throw over("lightmap.resolution: texels at most", cost.texels, options_.max_texels, "--max-texels", "lightmap.resolution");
  if (options_.max_job_memory_mb > 0 && cost.memory_bytes > options_.max_job_memory_mb * kMiB)
    throw over("estimated memory of the bake, MiB", (cost.memory_bytes + kMiB - 1) / kMiB, options_.max_job_memory_mb,
               "--max-job-memory-mb; lightmap.resolution, gpu.visibility_resolution and gpu.batch set it", "lightmap.resolution");
  if (options_.max_output_mb > 0 && cost.output_bytes > options_.max_output_mb * kMiB)
    throw over("estimated size of the results, MiB", (cost.output_bytes + kMiB - 1) / kMiB, options_.max_output_mb, "--max-output-mb",
               "lightmap.resolution");
  if (options_.max_triangles > 0 && cost.triangles > options_.max_triangles)
    throw over("scene: triangles", cost.triangles, options_.max_triangles, "--max-triangles", "scene");
}

JobService::Submitted JobService::submit(std::string_view scene_bytes, v1::JobSpec spec, const std::string& idempotency_key,
                                         std::string_view environment_bytes) {
  if (draining_) throw ApiError(503, "draining", "the daemon is shutting down; submit to another or retry", "", 5);
  if (spec.priority() < -100 || spec.priority() > 100)
    throw ApiError(422, "bad_settings", "priority: must be -100..100, got " + std::to_string(spec.priority()), "priority");
  check_spec_strings(spec);
  const std::vector<std::string> key_values = settings_key_values(spec);
  Settings settings;
  try {
    settings = parse_settings(key_values);
  } catch (const SettingsError& e) {
    throw ApiError(422, "bad_settings", std::string("setting ") + e.what(), e.key());
  }
  if (!settings.environment_map.empty())
    throw ApiError(422, "bad_settings",
                   "setting environment.map: names a file on the daemon's machine, which a job cannot; upload the map itself as the "
                   "multipart part 'environment' (`radbake submit SCENE --set environment.map=FILE` does so), or give a uniform sky "
                   "with environment=L",
                   "environment.map");
  if (!environment_bytes.empty()) check_environment(environment_bytes, settings);
  if (options_.max_job_seconds > 0 && settings.solver_max_seconds > options_.max_job_seconds)
    throw ApiError(422, "over_budget",
                   "solver.max_seconds: " + number_text(settings.solver_max_seconds) + ", over this daemon's limit of " +
                       number_text(options_.max_job_seconds) + " (--max-job-seconds)",
                   "solver.max_seconds");
  const std::string scene_sha = sha256_hex(scene_bytes);
  // The sky map is part of what is baked: the same scene under another sky is another job.
  std::vector<std::string> keyed = key_values;
  if (!environment_bytes.empty()) keyed.push_back("environment:sha256=" + sha256_hex(environment_bytes));
  const std::string key = idempotency_key.empty() ? content_key(scene_sha, spec.priority(), keyed) : client_key(idempotency_key);
  {
    std::lock_guard lock(jobs_mutex_);
    if (auto existing = replay_locked(key, !idempotency_key.empty())) return {*existing, true};
  }
  if (const std::size_t queued = queued_count(); queued >= options_.max_queue)
    throw ApiError(429, "queue_full", std::to_string(queued) + " jobs are queued (--max-queue " +
                                          std::to_string(options_.max_queue) + "); retry later", "", 10);
  if (!baker_) throw ApiError(503, "starting", "the daemon has not started its bake workers yet", "", 1);
  if (const std::optional<BakeRefusal> refusal = baker_->refuse(settings)) {
    if (refusal->kind == BakeRefusal::Kind::unavailable) throw ApiError(503, "no_gpu", refusal->message, "", 30);
    throw ApiError(422, "bad_settings", refusal->message, refusal->field);
  }
  Scene scene;
  try {
    scene = Baker::read_scene(std::span(reinterpret_cast<const std::uint8_t*>(scene_bytes.data()), scene_bytes.size()));
  } catch (const SceneError& e) {
    throw ApiError(422, "bad_scene", std::string("scene: ") + e.what(), "scene");
  }
  check_budgets(Baker::estimate(scene, settings, scene_bytes.size()));

  auto job = std::make_shared<Job>();
  job->stored.set_id(new_job_id());
  *job->stored.mutable_spec() = std::move(spec);
  job->stored.set_idempotency_key(key);
  job->stored.set_created_at(rfc3339_now());
  JobStatus& st = job->status;
  st.set_id(job->stored.id());
  st.set_state(JobStatus::QUEUED);
  *st.mutable_spec() = job->stored.spec();
  st.set_residual(1);
  st.set_eta_s(-1);
  st.set_created_at(job->stored.created_at());
  st.set_scene_sha256(scene_sha);
  st.set_scene_bytes(static_cast<std::int64_t>(scene_bytes.size()));
  for (const std::string& w : scene.report.warnings) st.add_warnings(w);
  if (farm_) return farm_submit(job, scene_bytes, environment_bytes, !idempotency_key.empty());

  std::lock_guard lock(jobs_mutex_);
  // Checked again under the lock: two identical submissions racing get one job.
  if (auto existing = replay_locked(key, !idempotency_key.empty())) return {*existing, true};
  job->stored.set_sequence(next_sequence_++);
  try {
    store_->create(job->stored, scene_bytes, st, environment_bytes);
  } catch (const StoreError& e) {
    if (e.disk_full())
      throw ApiError(507, "disk_full", "the daemon's data disk is full, so the job was not accepted; retry later or submit to another daemon",
                     "", 60);
    throw ApiError(500, "storage", std::string("the job could not be stored: ") + e.what());
  }
  job->hub->publish_status(wire::to_json(st));
  job_by_key_[key] = st.id();
  jobs_by_sequence_[job->stored.sequence()] = job;
  jobs_[st.id()] = job;
  queue_->push({st.id(), job->stored.spec().priority(), job->stored.sequence()});
  ++metrics_.jobs_submitted;
  return {snapshot(*job), false};
}

std::size_t JobService::queued_count() const {
  if (!farm_) return queue_->size();
  std::lock_guard lock(jobs_mutex_);
  std::size_t queued = 0;
  for (const auto& [id, job] : jobs_) {
    std::lock_guard job_lock(job->mutex);
    queued += job->status.state() == JobStatus::QUEUED;
  }
  return queued;
}

std::optional<JobStatus> JobService::replay_locked(const std::string& key, bool client_key) const {
  const auto it = job_by_key_.find(key);
  if (it == job_by_key_.end()) return std::nullopt;
  JobStatus existing = snapshot(*jobs_.at(it->second));
  // A client's own key always names its job; a content key only while that job is good.
  const bool dead = existing.state() == JobStatus::FAILED || existing.state() == JobStatus::CANCELLED;
  if (client_key || !dead) return existing;
  return std::nullopt;
}

std::shared_ptr<JobService::Job> JobService::find(const std::string& id) const {
  {
    std::lock_guard lock(jobs_mutex_);
    const auto it = jobs_.find(id);
    if (it != jobs_.end()) return it->second;
  }
  // A farm's job submitted on another daemon a moment ago may not be mirrored yet.
  if (farm_) {
    std::optional<Farm::Versioned> current;
    try {
      current = farm_->record(id);
    } catch (const FarmError& e) {
      throw ApiError(503, "queue_unavailable", std::string("the farm cannot be reached: ") + e.what(), "", 5);
    }
    if (current) {
      // The mirror's own insertion: find() answers for the service, whose state it is.
      const_cast<JobService*>(this)->mirror(current->record, current->revision);
      std::lock_guard lock(jobs_mutex_);
      if (const auto it = jobs_.find(id); it != jobs_.end()) return it->second;
    }
  }
  throw not_found("no job '" + id + "'");
}

JobStatus JobService::snapshot(const Job& job) const {
  JobStatus st;
  {
    std::lock_guard lock(job.mutex);
    st = job.status;
  }
  if (st.state() == JobStatus::QUEUED) st.set_queue_position(static_cast<std::int32_t>(queue_->position(st.id())));
  add_links(st);
  return st;
}

JobStatus JobService::status(const std::string& id) const { return snapshot(*find(id)); }

v1::JobList JobService::list(const std::string& state_filter, int page_size, const std::string& page_token) const {
  JobStatus::State filter = JobStatus::STATE_UNSPECIFIED;
  if (!state_filter.empty() && !JobStatus::State_Parse(state_filter, &filter))
    throw ApiError(400, "bad_request", "state: unknown state '" + state_filter + "' (QUEUED, RUNNING, CONVERGED, STOPPED, CANCELLED, FAILED, CORRUPT)", "state");
  if (page_size < 1 || page_size > 500)
    throw ApiError(400, "bad_request", "page_size: must be 1..500, got " + std::to_string(page_size), "page_size");
  std::uint64_t before = UINT64_MAX;
  if (!page_token.empty()) {
    try {
      before = std::stoull(page_token);
    } catch (const std::exception&) {
      throw ApiError(400, "bad_request", "page_token: not a token from this daemon", "page_token");
    }
  }
  std::vector<std::shared_ptr<Job>> candidates;
  {
    std::lock_guard lock(jobs_mutex_);
    for (auto it = jobs_by_sequence_.lower_bound(before); it != jobs_by_sequence_.begin();) {
      --it;
      if (it->first < before) candidates.push_back(it->second);
    }
  }
  v1::JobList out;
  for (const auto& job : candidates) {
    JobStatus st = snapshot(*job);
    if (filter != JobStatus::STATE_UNSPECIFIED && st.state() != filter) continue;
    if (out.jobs_size() == page_size) {
      out.set_next_page_token(std::to_string(job->stored.sequence() + 1));
      break;
    }
    *out.add_jobs() = std::move(st);
  }
  return out;
}

JobService::Cancelled JobService::cancel(const std::string& id) {
  const auto job = find(id);
  if (farm_) {
    bool baking_here = false;
    {
      std::lock_guard lock(job->mutex);
      baking_here = job->baking_here;
      if (baking_here) job->cancel_requested = true;
    }
    if (!baking_here) return farm_cancel(id);
  }
  {
    std::unique_lock lock(job->mutex);
    switch (job->status.state()) {
      case JobStatus::QUEUED:
        if (queue_->remove(id)) {
          lock.unlock();
          finish(*job, JobStatus::CANCELLED);
          return {snapshot(*job), false};
        }
        [[fallthrough]];  // a worker has just taken it: it sees the request before it starts
      case JobStatus::RUNNING:
        job->stop = stop_cancel;
        break;
      case JobStatus::CANCELLED:
        break;
      default:
        throw ApiError(409, "conflict", "job '" + id + "' already finished (" + state_name(job->status.state()) + ")");
    }
  }
  const JobStatus st = snapshot(*job);
  return {st, st.state() != JobStatus::CANCELLED};
}

std::shared_ptr<EventHub> JobService::events(const std::string& id) const { return find(id)->hub; }

std::filesystem::path JobService::result_file(const std::string& id, const std::string& name) const {
  if (std::find(result_names().begin(), result_names().end(), name) == result_names().end()) {
    std::string names;
    for (const std::string& n : result_names()) names += (names.empty() ? "" : ", ") + n;
    throw not_found("no result named '" + name + "' (" + names + ")");
  }
  const JobStatus st = status(id);
  if (!wire::has_results(st)) throw not_found("job '" + id + "' has no results (" + state_name(st.state()) + ")");
  std::optional<std::filesystem::path> file;
  try {
    file = store_->result_file(id, name);
  } catch (const StoreError& e) {
    std::cerr << "error: " << e.what() << std::endl;
    throw ApiError(500, "result_damaged", std::string("job ") + e.what() + "; bake the job again");
  }
  if (!file && farm_) return farm_file(id, id + ".result." + name, name);
  if (!file) throw not_found("job '" + id + "': " + name + " is missing from its results");
  return *file;
}

std::filesystem::path JobService::layout_file(const std::string& id) const {
  const JobStatus st = status(id);
  auto file = store_->layout_file(id);
  if (!file && farm_ && st.texels() > 0) return farm_file(id, id + ".layout", "layout.glb");
  if (!file) throw not_found("job '" + id + "' has no layout yet (" + state_name(st.state()) + "): it is written once the bake has built its atlas");
  return *file;
}

void JobService::update_status(Job& job, const std::function<void(JobStatus&)>& change) {
  JobStatus changed;
  std::uint64_t version = 0;
  {
    std::lock_guard lock(job.mutex);
    change(job.status);
    changed = job.status;
    version = ++job.status_version;
  }
  // The write (an fsync) happens outside job.mutex, so status reads never wait on the disk. Two
  // writers keep their order: a change older than the one already written is neither written
  // nor published.
  std::lock_guard write_lock(job.status_write_mutex);
  if (version <= job.status_written) return;
  job.status_written = version;
  // The status in memory is what the API serves; a write that fails (a full disk) is logged and
  // the job goes on: it must not end the process, and the next state change writes again.
  try {
    store_->save_status(changed);
  } catch (const std::exception& e) {
    std::cerr << "warning: job " << job.stored.id() << ": status.json not saved: " << e.what() << std::endl;
  }
  if (farm_) {
    bool baking_here = false;
    {
      std::lock_guard lock(job.mutex);
      baking_here = job.baking_here;
    }
    if (baking_here) write_record(job, changed);
  }
  add_links(changed);
  job.hub->publish_status(wire::to_json(changed));
}

void JobService::fail_in_memory(Job& job, const std::string& reason) noexcept {
  try {
    const std::string code = store_->out_of_space() ? "disk_full" : "internal";
    update_status(job, [&](JobStatus& status) {
      status.set_state(JobStatus::FAILED);
      status.set_finished_at(rfc3339_now());
      status.set_eta_s(0);
      status.mutable_error()->set_code(code);
      status.mutable_error()->set_message(reason);
    });
    try {
      store_->discard_checkpoint(job.stored.id());  // FAILED is final: nothing will resume from it
    } catch (const std::exception& e) {
      std::cerr << "warning: job " << job.stored.id() << ": checkpoint not removed: " << e.what() << std::endl;
    }
    job.hub->finish();
    metrics_.count_finished(state_name(JobStatus::FAILED));
  } catch (const std::exception& e) {
    std::cerr << "error: job " << job.status.id() << ": not even its failure could be recorded: " << e.what() << std::endl;
  }
}

void JobService::keep_final_frames(const std::shared_ptr<EventHub>& hub) {
  std::shared_ptr<EventHub> oldest;
  {
    std::lock_guard lock(finished_mutex_);
    recently_finished_.push_back(hub);
    if (recently_finished_.size() <= kKeptFinalFrames) return;
    oldest = recently_finished_.front().lock();
    recently_finished_.pop_front();
  }
  if (oldest) oldest->forget_frames();
}

void JobService::finish(Job& job, JobStatus::State state) {
  store_->discard_checkpoint(job.stored.id());  // finished: nothing to resume
  if (farm_) farm_->delete_blob(job.stored.id() + ".checkpoint");
  update_status(job, [&](JobStatus& status) {
    status.set_state(state);
    status.set_finished_at(rfc3339_now());
    status.set_eta_s(0);
    status.set_queue_position(0);
  });
  job.hub->finish();
  keep_final_frames(job.hub);
  metrics_.count_finished(state_name(state));
}

void JobService::worker(int slot) {
  while (auto next = queue_->pop()) {
    std::shared_ptr<Job> job;
    {
      std::lock_guard lock(jobs_mutex_);
      const auto it = jobs_.find(next->id);
      if (it == jobs_.end()) continue;
      job = it->second;
    }
    bake_on_slot(*job, next->id, slot, [&] { run(*job, slot); });
    // A bake frees its atlas, elements and images, but glibc keeps freed pages of its thread
    // arenas mapped: without this, RSS stays at the high-water mark of the busiest moment
    // (radbake_load: +65 MiB after 200 small jobs, flat over later rounds). When the queue has
    // run dry, hand them back (a few milliseconds).
    if (queue_->size() == 0) ::malloc_trim(0);
  }
}

void JobService::bake_on_slot(Job& job, const std::string& id, int slot, const std::function<void()>& bake) {
  const bool usable = baker_->usable(slot);
  if (usable) {
    --metrics_.gpu_contexts_idle;
    ++metrics_.gpu_contexts_busy;
  }
  try {
    bake();
  } catch (const std::exception& e) {
    // run() handles the bake's own errors; whatever escapes it (the store, the hub, the farm's
    // blobs) fails this job, never the daemon.
    std::cerr << "error: job " << id << ": " << e.what() << std::endl;
    fail_in_memory(job, e.what());
  }
  for (const std::string& message : baker_->take_validation_messages(slot))
    std::cerr << "vulkan validation: job " << id << ": " << message << std::endl;
  if (usable) {
    ++metrics_.gpu_contexts_idle;
    --metrics_.gpu_contexts_busy;
  }
}

// A bake's life as the daemon sees it: the session (bake_session.h) does the work; this loop
// publishes what it does and stops it when the job is cancelled or the daemon drains.
void JobService::run(Job& job, int slot) {
  const auto started = Clock::now();
  if (job.stop == stop_cancel) return finish(job, JobStatus::CANCELLED);
  metrics_.queue_wait_seconds.observe(std::chrono::duration<double>(started - job.queued_at).count());
  const v1::JobSpec spec = mark_running(job);
  JobStatus::State final_state = JobStatus::FAILED;
  try {
    Settings settings = parse_settings(settings_key_values(spec));
    // The daemon's wall-time budget: a job that gave no time of its own stops there.
    if (options_.max_job_seconds > 0 && !(settings.solver_max_seconds > 0)) settings.solver_max_seconds = options_.max_job_seconds;
    if (const auto sky = store_->environment_file(job.stored.id())) settings.environment_map = sky->string();
    // DELETE during set-up (a large atlas takes seconds to lay out) ends it where the set-up next asks (setup_stop.h).
    const auto session = baker_->begin(slot, stored_scene(job), settings, store_->read_checkpoint(job.stored.id()),
                                       [&] { return job.stop == keep_going; });
    session->set_checkpoint_sink([&](const std::string& bytes) { save_checkpoint(job, bytes); });
    publish_layout(job, *session);
    ProgressClock clock(started);
    session->run([&](const SolverProgress& p) {
      publish_progress(job, *session, p, settings, clock);
      return job.stop == keep_going && !draining_;
    });
    if (session->stop_reason() == StopReason::cancelled && job.stop != stop_cancel) return requeue(job, *session);
    save_results(job, *session);
    publish_final_frames(job, *session);
    final_state = record_outcome(job, *session, started);
  } catch (const SetupCancelled&) {
    update_status(job, [&](JobStatus& status) { status.set_stop_reason("cancelled"); });
    final_state = JobStatus::CANCELLED;
  } catch (const std::exception& e) {
    record_failure(job, e);
  }
  {
    std::lock_guard lock(job.mutex);
    job.status.set_elapsed_s(std::chrono::duration<double>(Clock::now() - started).count());
  }
  metrics_.bake_duration_seconds.observe(std::chrono::duration<double>(Clock::now() - started).count());
  finish(job, final_state);
}

Scene JobService::stored_scene(const Job& job) const {
  const std::string bytes = store_->read_scene(job.stored.id());
  return Baker::read_scene(std::span(reinterpret_cast<const std::uint8_t*>(bytes.data()), bytes.size()));
}

v1::JobSpec JobService::mark_running(Job& job) {
  update_status(job, [&](JobStatus& status) {
    status.set_state(JobStatus::RUNNING);
    status.set_attempts(status.attempts() + 1);
    status.set_started_at(rfc3339_now());
    status.set_queue_position(0);
  });
  return job.stored.spec();
}

void JobService::publish_layout(Job& job, const BakeSession& session) {
  const BakeLayout& layout = session.layout();
  // Before the status says the layout exists: a viewer that sees `texels` may fetch it.
  try {
    const std::string glb = session.layout_glb();
    store_->save_layout(job.stored.id(), glb);
    if (farm_) farm_->put_blob(job.stored.id() + ".layout", glb);
  } catch (const std::exception& error) {
    std::cerr << "warning: job " << job.stored.id() << ": layout.glb not written: " << error.what() << std::endl;
  }
  update_status(job, [&](JobStatus& status) {
    status.set_texels(layout.texels);
    status.clear_effects();
    for (const EffectDecision& d : layout.effects) {
      v1::EffectDecision* out = status.add_effects();
      out->set_effect(d.name);
      out->set_simulated(d.simulated);
      out->set_reason(d.reason);
    }
  });
}

namespace {

std::shared_ptr<const std::string> encode_frame(const BakeLayout& layout, const std::vector<double>& radiosity, const PreviewKind& kind,
                                                std::uint64_t iteration, double residual) {
  const PreviewImage image = encode_preview(layout.atlas_resolution, *layout.texel, radiosity, kind.max_size, kind.encoding);
  wire::PreviewHeader header;
  header.format = kind.encoding == PreviewEncoding::png ? wire::PreviewFormat::png : wire::PreviewFormat::rgba16f;
  header.width = static_cast<std::uint32_t>(image.width);
  header.height = static_cast<std::uint32_t>(image.height);
  header.iteration = iteration;
  header.residual = static_cast<float>(residual);
  header.exposure = image.exposure;
  return std::make_shared<const std::string>(wire::encode_preview_header(header) + image.bytes);
}

}  // namespace

void JobService::publish_progress(Job& job, const BakeSession& session, const SolverProgress& p, const Settings& settings,
                                  ProgressClock& clock) {
  const auto now = Clock::now();
  const double elapsed_s = std::chrono::duration<double>(now - clock.started).count();
  const double eta_s = clock.eta.update(elapsed_s, p.residual, settings.solver_stop_residual);
  const double iteration_ms = std::chrono::duration<double, std::milli>(now - clock.last_iteration).count();
  clock.last_iteration = now;
  {
    std::lock_guard lock(job.mutex);
    job.status.set_iteration(p.iteration);
    job.status.set_shots(p.shots);
    job.status.set_residual(p.residual);
    job.status.set_elapsed_s(elapsed_s);
    job.status.set_eta_s(eta_s);
  }
  ++metrics_.iterations;
  // A farm's other daemons answer status from the record: its progress every two seconds.
  if (farm_ && now - job.progress_recorded > std::chrono::seconds(2)) {
    job.progress_recorded = now;
    std::lock_guard write_lock(job.status_write_mutex);
    write_record(job, snapshot(job));
  }
  // Built only for someone to send it to: this runs once per iteration.
  if (job.hub->has_subscribers()) {
    v1::Event event;
    v1::Progress* progress = event.mutable_progress();
    progress->set_iteration(p.iteration);
    progress->set_shots(p.shots);
    progress->set_residual(p.residual);
    progress->set_elapsed_s(elapsed_s);
    progress->set_eta_s(eta_s);
    progress->set_iteration_ms(iteration_ms);
    job.hub->publish_progress(wire::to_json(event));
  }
  const std::vector<PreviewKind> due = job.hub->due_previews(now);
  if (due.empty()) return;
  // The read-back happens here, between iterations; the encoding on the preview thread.
  auto radiosity = std::make_shared<const std::vector<double>>(session.radiosity_now());
  boost::asio::post(preview_pool_, [=, hub = job.hub, layout = session.layout()] {
    for (const PreviewKind& kind : due)
      hub->publish_frame(kind, encode_frame(layout, *radiosity, kind, static_cast<std::uint64_t>(p.iteration), p.residual), false);
  });
}

void JobService::save_checkpoint(Job& job, const std::string& bytes) {
  // Without it a later try starts from the beginning: worth a warning, not the bake.
  try {
    store_->save_checkpoint(job.stored.id(), bytes);
    // Where the daemon that takes the job over after this one dies finds it.
    if (farm_) farm_->put_blob(job.stored.id() + ".checkpoint", bytes);
  } catch (const std::exception& e) {
    std::cerr << "warning: job " << job.stored.id() << ": checkpoint not saved: " << e.what() << std::endl;
  }
}

void JobService::requeue(Job& job, const BakeSession& session) {
  // Not a result: the next start of the daemon resumes the bake from this checkpoint.
  save_checkpoint(job, session.checkpoint());
  update_status(job, [](JobStatus& status) {
    status.set_state(JobStatus::QUEUED);
    status.set_eta_s(-1);
    status.clear_daemon();
  });
}

void JobService::save_results(Job& job, const BakeSession& session) {
  const std::string& id = job.stored.id();
  try {
    session.write_results(store_->begin_results(id));
    store_->commit_results(id);
    if (farm_) upload_results(id);
  } catch (const FarmError&) {
    throw;  // not the disk's fault: the job fails naming the farm
  } catch (const std::exception& e) {
    store_->discard_results(id);  // half-written results give their space back
    // The job's error names the file as the store does, never the server's own path (the log has it).
    std::cerr << "error: job " << id << ": results not written: " << e.what() << std::endl;
    const auto* file_error = dynamic_cast<const FileWriteError*>(&e);
    const bool full = (file_error && file_error->disk_full()) || store_->out_of_space();
    const std::string file = file_error ? file_error->path().filename().string() : "results";
    const std::string why = file_error ? std::strerror(file_error->error()) : full ? std::strerror(ENOSPC) : "see the daemon's log";
    throw StoreError(id + "/" + file + ": cannot be written: " + why, full);
  }
}

void JobService::publish_final_frames(Job& job, const BakeSession& session) {
  // The final preview, to every subscriber whatever its rate, and kept for late ones. It goes
  // through the (one-thread, first-in first-out) preview pool after any frame still being
  // encoded, so a stale frame can never replace it; the bake waits for it before finishing.
  std::promise<void> final_frames_sent;
  boost::asio::post(preview_pool_, [&] {
    try {
      const std::vector<double> radiosity = session.radiosity_now();
      for (const PreviewKind kind : {PreviewKind{}, PreviewKind{PreviewEncoding::rgba16f, 256}})
        job.hub->publish_frame(
            kind, encode_frame(session.layout(), radiosity, kind, static_cast<std::uint64_t>(session.last().iteration), session.last().residual),
            true);
    } catch (...) {
      final_frames_sent.set_exception(std::current_exception());
      return;
    }
    final_frames_sent.set_value();
  });
  final_frames_sent.get_future().get();
}

JobStatus::State JobService::record_outcome(Job& job, const BakeSession& session, Clock::time_point started) {
  std::lock_guard lock(job.mutex);
  job.status.set_iteration(session.last().iteration);
  job.status.set_shots(session.last().shots);
  job.status.set_residual(session.last().residual);
  job.status.set_elapsed_s(std::chrono::duration<double>(Clock::now() - started).count());
  job.status.set_stop_reason(to_string(session.stop_reason()));
  job.status.clear_warnings();
  for (const std::string& w : session.warnings()) job.status.add_warnings(w);
  switch (session.stop_reason()) {
    case StopReason::converged: return JobStatus::CONVERGED;
    case StopReason::max_iterations:
    case StopReason::max_seconds: return JobStatus::STOPPED;
    case StopReason::cancelled: job.status.set_partial(true); return JobStatus::CANCELLED;
  }
  return JobStatus::FAILED;
}

void JobService::record_failure(Job& job, const std::exception& e) {
  std::lock_guard lock(job.mutex);
  auto* error = job.status.mutable_error();
  const auto* store_error = dynamic_cast<const StoreError*>(&e);
  const bool disk_full = (store_error && store_error->disk_full()) || store_->out_of_space();
  error->set_code(disk_full ? "disk_full" : "bake_failed");
  error->set_message(disk_full ? std::string("the daemon's data disk is full: ") + e.what() : std::string(e.what()));
  if (const auto* s = dynamic_cast<const SettingsError*>(&e)) error->set_field(s->key());
}

void JobService::drain() {
  std::lock_guard lock(drain_mutex_);
  if (drained_) return;
  // Running bakes see `draining_` at their next iteration and re-queue themselves.
  draining_ = true;
  queue_->close();
  for (std::thread& w : workers_) w.join();
  workers_.clear();
  {
    std::lock_guard janitor_lock(janitor_mutex_);
    janitor_stop_ = true;
  }
  janitor_wake_.notify_all();
  if (janitor_.joinable()) janitor_.join();
  drained_ = true;
}

// ---------------------------------------------------------------------------------------------
// A farm (--queue; farm.h, docs/farm.md). Every daemon mirrors every job's record and answers for
// it; the daemon that claims a job's work-queue message bakes it here as a lone daemon would,
// writing each status change into the record, its checkpoints and results into the farm's blobs.

namespace {

// What a job's record says of it, into the job (its mutex held, or the job not yet shared).
template <typename Job>
void take_record(Job& job, const v1::FarmRecord& record) {
  job.stored = record.job();
  job.status = record.status();
  job.claim = record.claim();
  job.cancel_requested = record.cancel_requested();
  job.has_environment = record.has_environment();
}

}  // namespace

std::shared_ptr<JobService::Job> JobService::job_from_record(const v1::FarmRecord& record) const {
  auto job = std::make_shared<Job>();
  take_record(*job, record);
  return job;
}

void JobService::mirror(const v1::FarmRecord& record, std::uint64_t revision) {
  const std::string& id = record.job().id();
  if (id.empty()) return;
  std::shared_ptr<Job> job;
  bool known = false;
  {
    std::lock_guard lock(jobs_mutex_);
    if (const auto it = jobs_.find(id); it != jobs_.end()) {
      job = it->second;
      known = true;
    } else {
      job = job_from_record(record);
      job->revision = revision;
      jobs_[id] = job;
      jobs_by_sequence_[job->stored.sequence()] = job;
      if (!record.job().idempotency_key().empty()) job_by_key_[record.job().idempotency_key()] = id;
    }
  }
  if (known) {
    std::lock_guard lock(job->mutex);
    // Records arrive in order, but this daemon's own writes may be echoed after newer ones.
    if (job->baking_here || revision <= job->revision) return;
    // Progress alone (written every two seconds) is no status event: the stream has progress.
    const JobStatus& was = job->status;
    const bool changed = was.state() != record.status().state() || was.texels() != record.status().texels() ||
                         was.daemon() != record.status().daemon() || was.attempts() != record.status().attempts();
    job->revision = revision;
    take_record(*job, record);
    if (!changed) return;
  }
  JobStatus published = record.status();
  add_links(published);
  job->hub->publish_status(wire::to_json(published));
  if (wire::is_finished(published.state())) {
    job->hub->finish();
    keep_final_frames(job->hub);
  }
}

JobService::Submitted JobService::farm_submit(const std::shared_ptr<Job>& job, std::string_view scene_bytes,
                                              std::string_view environment_bytes, bool client_keyed) {
  const std::string id = job->stored.id();
  const std::string key = job->stored.idempotency_key();
  job->stored.set_sequence(farm_sequence());
  job->has_environment = !environment_bytes.empty();
  try {
    if (const std::string holder = farm_->claim_key(key, id); holder != id) {
      // Another daemon accepted this submission (or one like it) first.
      std::optional<JobStatus> existing;
      for (int wait_ms = 0; !existing && wait_ms <= 5000; wait_ms += 100) {
        try {
          existing = status(holder);
        } catch (const ApiError&) {
          std::this_thread::sleep_for(std::chrono::milliseconds(100));  // its record is being written
        }
      }
      const bool dead = existing && (existing->state() == JobStatus::FAILED || existing->state() == JobStatus::CANCELLED);
      if (existing && (client_keyed || !dead)) {
        // A retry after a failed answer: its job may not have reached the queue (the id dedups).
        if (existing->state() == JobStatus::QUEUED) farm_->enqueue(holder, holder);
        return {*existing, true};
      }
      farm_->replace_key(key, id);  // a content key whose job failed, or whose submitter died
    }
    farm_->put_blob(id + ".scene", scene_bytes);
    if (!environment_bytes.empty()) farm_->put_blob(id + ".environment", environment_bytes);
    v1::FarmRecord record;
    *record.mutable_job() = job->stored;
    *record.mutable_status() = job->status;
    record.set_has_environment(!environment_bytes.empty());
    farm_->create_record(record);
    {
      std::lock_guard lock(jobs_mutex_);
      jobs_.emplace(id, job);
      jobs_by_sequence_[job->stored.sequence()] = job;
      job_by_key_[key] = id;
    }
    job->hub->publish_status(wire::to_json(job->status));
    farm_->enqueue(id, id);
  } catch (const FarmError& e) {
    std::cerr << "error: submission: " << e.what() << std::endl;
    throw ApiError(503, "queue_unavailable", std::string("the farm's queue cannot be reached, so the job was not accepted: ") + e.what(), "", 5);
  }
  ++metrics_.jobs_submitted;
  return {snapshot(*job), false};
}

std::optional<Farm::Versioned> JobService::farm_claim(FarmDelivery& delivery) {
  const std::string& id = delivery.job_id();
  for (int tries = 0; tries < 20; ++tries) {
    const std::optional<Farm::Versioned> current = farm_->record(id);
    if (!current) {
      std::cerr << "warning: farm: a queued job " << id << " has no record; dropped" << std::endl;
      delivery.term();
      return std::nullopt;
    }
    v1::FarmRecord record = current->record;
    JobStatus& st = *record.mutable_status();
    if (wire::is_finished(st.state())) {  // its final state was written before its baker could ack
      delivery.ack();
      return std::nullopt;
    }
    if (st.state() == JobStatus::RUNNING) {
      // Claimed under another message (a retried submission, a drain racing): that one's baker has it.
      if (record.claim() != delivery.sequence()) {
        delivery.ack();
        return std::nullopt;
      }
      // This message came back: the daemon that claimed it died, or was silent past AckWait.
      std::cerr << "farm: job " << id << ": daemon " << st.daemon() << " stopped answering while baking it; taking it over" << std::endl;
      st.set_crashed_attempts(st.crashed_attempts() + 1);
    }
    const bool given_up = st.crashed_attempts() >= options_.max_attempts || delivery.delivered() > static_cast<std::uint64_t>(options_.max_attempts);
    if (record.cancel_requested() || given_up) {
      st.set_state(record.cancel_requested() ? JobStatus::CANCELLED : JobStatus::FAILED);
      st.set_finished_at(rfc3339_now());
      st.set_eta_s(0);
      if (!record.cancel_requested()) {
        st.mutable_error()->set_code("crashed");
        st.mutable_error()->set_message("the daemons baking this job ended " + std::to_string(st.crashed_attempts()) +
                                        " times (--max-attempts " + std::to_string(options_.max_attempts) +
                                        "), so it is not baked again; its scene or settings may be what ends them");
      }
      if (!farm_->update_record(record, current->revision)) continue;
      if (record.cancel_requested()) delivery.ack();
      else delivery.term();
      return std::nullopt;
    }
    st.set_state(JobStatus::RUNNING);
    st.set_daemon(options_.daemon_name);
    st.set_queue_position(0);
    record.set_claim(delivery.sequence());
    if (const std::optional<std::uint64_t> revision = farm_->update_record(record, current->revision))
      return Farm::Versioned{std::move(record), *revision};
  }
  return std::nullopt;  // contended all along: the message comes back after AckWait
}

void JobService::farm_worker(int slot) {
  while (!draining_) {
    std::unique_ptr<FarmDelivery> delivery = farm_->next(std::chrono::seconds(1));
    if (!delivery || draining_) continue;  // one taken during a drain comes back after AckWait
    const std::string id = delivery->job_id();
    try {
      farm_bake(std::move(delivery), slot);
    } catch (const std::exception& e) {
      // The farm is away past its outage budget: the message, not acked, comes back to some daemon.
      std::cerr << "error: farm: job " << id << ": " << e.what() << std::endl;
    }
    ::malloc_trim(0);
  }
}

void JobService::farm_bake(std::unique_ptr<FarmDelivery> delivery, int slot) {
  const std::optional<Farm::Versioned> claimed = farm_claim(*delivery);
  if (!claimed) return;
  const v1::FarmRecord& record = claimed->record;
  const std::string id = record.job().id();
  std::shared_ptr<Job> job;
  {
    std::lock_guard lock(jobs_mutex_);
    std::shared_ptr<Job>& held = jobs_[id];
    if (!held) {
      held = job_from_record(record);
      jobs_by_sequence_[held->stored.sequence()] = held;
    }
    job = held;
  }
  {
    std::lock_guard lock(job->mutex);
    take_record(*job, record);
    job->revision = claimed->revision;
    job->baking_here = true;
    job->stop = keep_going;
    job->queued_at = Clock::now();
  }
  // "Still baking", a few times per AckWait, for as long as the bake runs.
  std::mutex beat_mutex;
  std::condition_variable beat;
  bool baked = false;
  std::thread heartbeat([&] {
    std::unique_lock lock(beat_mutex);
    const auto interval = std::max<std::chrono::milliseconds>(farm_->options().ack_wait / 4, std::chrono::milliseconds(250));
    while (!beat.wait_for(lock, interval, [&] { return baked; })) delivery->in_progress();
  });
  bake_on_slot(*job, id, slot, [&] {
    // The working copy: the scene (and sky map), and the checkpoint of an attempt that ended.
    store_->forget(id);
    const std::optional<std::string> scene = farm_->get_blob(id + ".scene");
    if (!scene) throw FarmError("farm: job " + id + " has no scene in the farm");
    std::string environment;
    if (record.has_environment()) environment = farm_->get_blob(id + ".environment").value_or("");
    store_->create(record.job(), *scene, record.status(), environment);
    if (const std::optional<std::string> checkpoint = farm_->get_blob(id + ".checkpoint")) {
      store_->save_checkpoint(id, *checkpoint);
      std::cerr << "farm: job " << id << ": resuming from its checkpoint (" << checkpoint->size() << " bytes)" << std::endl;
    }
    job->relay = std::make_shared<FarmRelay>(*farm_, id);
    Subscription relayed;
    relayed.subscriber = job->relay;
    relayed.interval = std::chrono::seconds(1);
    job->hub->subscribe(relayed);
    run(*job, slot);
  });
  {
    std::lock_guard lock(beat_mutex);
    baked = true;
  }
  beat.notify_all();
  heartbeat.join();
  job->relay.reset();
  int stop = keep_going;
  JobStatus::State state = JobStatus::STATE_UNSPECIFIED;
  {
    std::lock_guard lock(job->mutex);
    job->baking_here = false;
    stop = job->stop;
    state = job->status.state();
  }
  if (stop == stop_lost) return;  // the message is another daemon's now: neither acked nor termed here
  if (wire::is_finished(state)) store_->forget(id);  // served from the farm from now on
  if (state == JobStatus::QUEUED) {
    // Drained: a fresh message, so a drain spends none of the job's deliveries.
    farm_->enqueue(id, id + "." + std::to_string(farm_sequence()));
  }
  delivery->ack();
}

void JobService::write_record(Job& job, const JobStatus& status) {
  v1::FarmRecord record;
  std::uint64_t revision = 0;
  {
    std::lock_guard lock(job.mutex);
    if (job.stop == stop_lost) return;
    *record.mutable_job() = job.stored;
    record.set_claim(job.claim);
    record.set_cancel_requested(job.cancel_requested);
    record.set_has_environment(job.has_environment);
    revision = job.revision;
  }
  *record.mutable_status() = status;
  record.mutable_status()->clear_links();
  try {
    for (int tries = 0; tries < 20; ++tries) {
      if (const std::optional<std::uint64_t> written = farm_->update_record(record, revision)) {
        std::lock_guard lock(job.mutex);
        job.revision = *written;
        return;
      }
      // Changed by another daemon: a cancel, or a takeover.
      const std::optional<Farm::Versioned> current = farm_->record(job.stored.id());
      if (!current || current->record.claim() != record.claim() || current->record.status().daemon() != options_.daemon_name) {
        std::cerr << "warning: job " << job.stored.id() << ": another daemon took it over (this one was silent past AckWait); the bake here stops"
                  << std::endl;
        std::lock_guard lock(job.mutex);
        job.stop = stop_lost;
        return;
      }
      if (current->record.cancel_requested()) {
        record.set_cancel_requested(true);
        std::lock_guard lock(job.mutex);
        job.cancel_requested = true;
        if (job.stop == keep_going) job.stop = stop_cancel;
      }
      revision = current->revision;
    }
    std::cerr << "warning: job " << job.stored.id() << ": its record kept changing; this status was not written to the farm" << std::endl;
  } catch (const FarmError& e) {
    std::cerr << "warning: job " << job.stored.id() << ": " << e.what() << std::endl;
  }
}

JobService::Cancelled JobService::farm_cancel(const std::string& id) {
  try {
    for (int tries = 0; tries < 20; ++tries) {
      const std::optional<Farm::Versioned> current = farm_->record(id);
      if (!current) throw not_found("no job '" + id + "'");
      v1::FarmRecord record = current->record;
      JobStatus& st = *record.mutable_status();
      switch (st.state()) {
        case JobStatus::QUEUED:
          // Its message, when some daemon takes it, finds the job cancelled and is acked.
          st.set_state(JobStatus::CANCELLED);
          st.set_finished_at(rfc3339_now());
          st.set_eta_s(0);
          record.set_cancel_requested(true);
          if (const auto revision = farm_->update_record(record, current->revision)) {
            mirror(record, *revision);
            metrics_.count_finished(state_name(JobStatus::CANCELLED));
            return {status(id), false};
          }
          continue;
        case JobStatus::RUNNING:
          if (!record.cancel_requested()) {
            record.set_cancel_requested(true);
            if (!farm_->update_record(record, current->revision)) continue;
          }
          farm_->nudge_cancel(id);  // the baker stops at its next iteration, not its next record write
          return {status(id), true};
        case JobStatus::CANCELLED:
          return {status(id), false};
        default:
          throw ApiError(409, "conflict", "job '" + id + "' already finished (" + state_name(st.state()) + ")");
      }
    }
  } catch (const FarmError& e) {
    throw ApiError(503, "queue_unavailable", std::string("the farm cannot be reached: ") + e.what(), "", 5);
  }
  throw ApiError(503, "busy", "job '" + id + "': its record keeps changing; retry", "", 1);
}

void JobService::upload_results(const std::string& id) {
  // Before the final status names them: a daemon that sees the results listed can fetch them.
  for (const std::string& name : result_names()) {
    const std::optional<std::filesystem::path> file = store_->result_file(id, name);
    if (!file) continue;
    std::ifstream in(*file, std::ios::binary);
    const std::string bytes((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
    if (!in.good() && !in.eof()) throw FarmError("farm: " + id + "/" + name + " could not be read back to upload");
    farm_->put_blob(id + ".result." + name, bytes);
  }
}

std::filesystem::path JobService::farm_file(const std::string& id, const std::string& blob, const std::string& name) const {
  const std::filesystem::path path = options_.data_dir / "farm-cache" / id / name;
  std::error_code ec;
  if (std::filesystem::is_regular_file(path, ec)) return path;
  std::optional<std::string> bytes;
  try {
    bytes = farm_->get_blob(blob);
  } catch (const FarmError& e) {
    throw ApiError(503, "queue_unavailable", std::string("the farm cannot be reached: ") + e.what(), "", 5);
  }
  if (!bytes) throw not_found("job '" + id + "': " + name + " is not in the farm");
  std::filesystem::create_directories(path.parent_path(), ec);
  try {
    write_file_atomically(path, *bytes);
  } catch (const StoreError& e) {
    if (e.disk_full()) throw ApiError(507, "disk_full", "this daemon's data disk is full; fetch it from another daemon", "", 60);
    throw ApiError(500, "storage", e.what());
  }
  return path;
}

std::string JobService::metrics_text() const {
  std::map<std::string, std::size_t> by_state;
  for (int s = JobStatus::QUEUED; s <= JobStatus::CORRUPT; ++s) by_state[state_name(static_cast<JobStatus::State>(s))] = 0;
  {
    std::lock_guard lock(jobs_mutex_);
    for (const auto& [id, job] : jobs_) {
      std::lock_guard job_lock(job->mutex);
      ++by_state[state_name(job->status.state())];
    }
  }
  return metrics_.render(by_state);
}

}  // namespace radbake::service
