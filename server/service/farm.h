// The shared side of a farm of daemons (docs/farm.md), on NATS JetStream (Debian's libnats):
//   - the work queue: stream RADBAKE_QUEUE (work-queue retention, subject radbake.queue.jobs),
//     one message per job to bake, pulled by the durable consumer radbake-bakers; a daemon holds
//     a message while it bakes (InProgress heartbeats), acks it when the job has its final state,
//     and a message whose daemon died comes back after AckWait to another;
//   - KV bucket radbake_jobs: every job's record (its spec, status and which daemon bakes it),
//     which every daemon mirrors, so any of them answers status and list;
//   - KV bucket radbake_keys: idempotency keys, created once, so two daemons cannot both accept
//     one submission;
//   - KV bucket radbake_blobs: scenes, sky maps, checkpoints, layouts and results, chunked under
//     the server's max_payload (libnats 3.4 has KV but no object store);
//   - core subjects radbake.events.<job>.<kind> (the baker's progress and previews, relayed to
//     subscribers on other daemons) and radbake.cancel.<job> (a cancel nudged to the baker).
// Every call that changes the farm retries through a NATS outage for up to `outage_budget`, so
// a restarted NATS server costs time, not jobs; FarmError is what remains.
#pragma once

#include <atomic>
#include <chrono>
#include <cstdint>
#include <filesystem>
#include <functional>
#include <memory>
#include <mutex>
#include <optional>
#include <stdexcept>
#include <string>
#include <string_view>
#include <thread>
#include <vector>

#include "radbake.pb.h"

namespace radbake::service {

class FarmError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

struct FarmOptions {
  std::string url;          // nats://HOST:PORT
  std::string daemon_name;  // this daemon in records and logs: unique in the farm
  int max_attempts = 3;     // ServiceOptions::max_attempts: the consumer's MaxDeliver is one more
  std::chrono::seconds ack_wait{30};  // a silent baker's job goes to another after this
  std::chrono::seconds outage_budget{120};
};

// One work-queue message held by this daemon.
class FarmDelivery {
 public:
  FarmDelivery(void* message, std::string job_id, std::uint64_t sequence, std::uint64_t delivered);
  ~FarmDelivery();  // a message neither acked nor termed comes back after AckWait
  FarmDelivery(const FarmDelivery&) = delete;
  FarmDelivery& operator=(const FarmDelivery&) = delete;
  const std::string& job_id() const { return job_id_; }
  // The stream's sequence: the same on every redelivery of one message.
  std::uint64_t sequence() const { return sequence_; }
  std::uint64_t delivered() const { return delivered_; }  // 1 on the first delivery
  void in_progress();  // "still baking": AckWait starts again (never throws)
  void ack();          // the job has its final state, or there is nothing to do
  void term();         // never deliver again (the job failed for good)

 private:
  void* message_;  // natsMsg*
  std::string job_id_;
  std::uint64_t sequence_, delivered_;
};

class Farm {
 public:
  // Connects and creates the stream, the consumer and the buckets where they are missing.
  // Throws FarmError naming the URL when NATS cannot be reached or has no JetStream.
  explicit Farm(FarmOptions options);
  ~Farm();
  Farm(const Farm&) = delete;
  Farm& operator=(const Farm&) = delete;

  const FarmOptions& options() const { return options_; }
  const std::string& daemon_name() const { return options_.daemon_name; }

  // The queue. `message_id` is JetStream's de-duplication id: the same id published again
  // within two minutes is dropped, so a retried submission queues its job once.
  void enqueue(const std::string& job_id, const std::string& message_id);
  // The next message, waiting up to `wait`; null when none came (or NATS is away).
  std::unique_ptr<FarmDelivery> next(std::chrono::milliseconds wait);

  // Job records (v1::FarmRecord), with their KV revision for compare-and-set.
  struct Versioned {
    v1::FarmRecord record;
    std::uint64_t revision = 0;
  };
  std::optional<Versioned> record(const std::string& job_id);
  void create_record(const v1::FarmRecord& record);
  // Writes `record` if the stored one is still at `revision`: its new revision, or nullopt when
  // another daemon changed it meanwhile (read it again and decide again).
  std::optional<std::uint64_t> update_record(const v1::FarmRecord& record, std::uint64_t revision);
  // Calls `on_change` with every record now in the bucket and every change after, on a thread
  // of the farm's, until the farm is destroyed.
  void watch_records(std::function<void(const v1::FarmRecord&, std::uint64_t revision)> on_change);

  // Idempotency keys: the job that holds `key`, which is `job_id` when the key was free.
  std::string claim_key(const std::string& key, const std::string& job_id);
  // Points `key` at `job_id` whatever it named (a content key whose job failed).
  void replace_key(const std::string& key, const std::string& job_id);

  // Blobs: `name` is "<job>.<what>", e.g. "j-0123.scene" or "j-0123.result.irradiance.exr".
  void put_blob(const std::string& name, std::string_view bytes);
  std::optional<std::string> get_blob(const std::string& name);
  void delete_blob(const std::string& name) noexcept;

  // Events: `kind` is "progress", "frame" or "status".
  void publish_event(const std::string& job_id, std::string_view kind, std::string_view bytes) noexcept;
  void on_events(std::function<void(const std::string& job_id, const std::string& kind, std::string bytes)> handler);
  void nudge_cancel(const std::string& job_id) noexcept;
  void on_cancel(std::function<void(const std::string& job_id)> handler);

  struct Impl;

 private:
  FarmOptions options_;
  std::unique_ptr<Impl> impl_;
};

}  // namespace radbake::service
