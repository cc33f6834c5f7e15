#include "job_service.h"

#include <malloc.h>

#include <algorithm>
#include <chrono>
#include <cerrno>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <ctime>
#include <deque>
#include <future>
#include <iostream>
#include <random>
#include <sstream>

#include <boost/asio/post.hpp>

#include "atomic_file.h"
#include "bake_session.h"
#include "sha256.h"
#include "wire.h"

namespace radbake::service {
namespace {

// A number as a person would write it in a message: 3600, 0.5, 1e+07.
std::string number_text(double value) {
  std::ostringstream text;
  text << value;
  return text.str();
}

using Clock = std::chrono::steady_clock;
using v1::JobStatus;

enum StopRequest : int { keep_going = 0, stop_cancel = 1 };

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
};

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

  baker_ = std::make_unique<Baker>(BakerOptions{.device = options_.device,
                                                .validation = options_.validation,
                                                .slots = options_.gpu_contexts,
                                                .pipeline_cache_file = (options_.data_dir / "pipeline_cache.bin").string()});
  for (const std::string& line : baker_->startup_log()) log.push_back(line);
  metrics_.gpu_contexts_idle = baker_->usable_slots();
  for (int i = 0; i < options_.gpu_contexts; ++i) workers_.emplace_back([this, i] { worker(i); });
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
void JobService::check_environment(const std::string& bytes, const Settings& settings) const {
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

JobService::Submitted JobService::submit(std::string scene_bytes, v1::JobSpec spec, const std::string& idempotency_key,
                                         std::string environment_bytes) {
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
  if (queue_->size() >= options_.max_queue)
    throw ApiError(429, "queue_full", std::to_string(queue_->size()) + " jobs are queued (--max-queue " +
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
  std::lock_guard lock(jobs_mutex_);
  const auto it = jobs_.find(id);
  if (it == jobs_.end()) throw not_found("no job '" + id + "'");
  return it->second;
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
  if (!file) throw not_found("job '" + id + "': " + name + " is missing from its results");
  return *file;
}

std::filesystem::path JobService::layout_file(const std::string& id) const {
  const JobStatus st = status(id);
  auto file = store_->layout_file(id);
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

void JobService::finish(Job& job, JobStatus::State state) {
  store_->discard_checkpoint(job.stored.id());  // finished: nothing to resume
  update_status(job, [&](JobStatus& status) {
    status.set_state(state);
    status.set_finished_at(rfc3339_now());
    status.set_eta_s(0);
    status.set_queue_position(0);
  });
  job.hub->finish();
  metrics_.count_finished(state_name(state));
}

void JobService::worker(int slot) {
  const bool usable = baker_->usable(slot);
  while (auto next = queue_->pop()) {
    std::shared_ptr<Job> job;
    {
      std::lock_guard lock(jobs_mutex_);
      const auto it = jobs_.find(next->id);
      if (it == jobs_.end()) continue;
      job = it->second;
    }
    if (usable) {
      --metrics_.gpu_contexts_idle;
      ++metrics_.gpu_contexts_busy;
    }
    try {
      run(*job, slot);
    } catch (const std::exception& e) {
      // run() handles the bake's own errors; whatever escapes it (the store, the hub) fails
      // this job, never the daemon.
      std::cerr << "error: job " << next->id << ": " << e.what() << std::endl;
      fail_in_memory(*job, e.what());
    }
    for (const std::string& message : baker_->take_validation_messages(slot))
      std::cerr << "vulkan validation: job " << next->id << ": " << message << std::endl;
    if (usable) {
      ++metrics_.gpu_contexts_idle;
      --metrics_.gpu_contexts_busy;
    }
    // A bake frees its atlas, elements and images, but glibc keeps freed pages of its thread
    // arenas mapped: without this, RSS stays at the high-water mark of the busiest moment
    // (radbake_load: +65 MiB after 200 small jobs, flat over later rounds). When the queue has
    // run dry, hand them back (a few milliseconds).
    if (queue_->size() == 0) ::malloc_trim(0);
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
    // DELETE during set-up (a large atlas takes seconds to lay out) ends it between its steps.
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
    store_->save_layout(job.stored.id(), session.layout_glb());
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
  });
}

void JobService::save_results(Job& job, const BakeSession& session) {
  const std::string& id = job.stored.id();
  try {
    session.write_results(store_->begin_results(id));
    store_->commit_results(id);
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
  drained_ = true;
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
