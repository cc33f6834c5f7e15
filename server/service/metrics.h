// The daemon's Prometheus metrics (text exposition format 0.0.4), kept as atomics so the bake
// threads and the network threads update them without locks. No job id is ever a label: the
// label sets are fixed and small.
#pragma once

#include <array>
#include <atomic>
#include <cstdint>
#include <map>
#include <mutex>
#include <string>
#include <vector>

namespace radbake::service {

class Histogram {
 public:
  explicit Histogram(std::vector<double> upper_bounds);
  void observe(double value);
  // `name` with _bucket, _sum and _count lines.
  void render(std::string& out, const std::string& name) const;

 private:
  std::vector<double> bounds_;
  std::vector<std::atomic<std::uint64_t>> counts_;  // per bucket, not cumulative
  std::atomic<std::uint64_t> count_{0};
  std::atomic<double> sum_{0};
};

struct Metrics {
  std::atomic<std::uint64_t> jobs_submitted{0};
  std::atomic<std::uint64_t> iterations{0};
  std::atomic<std::int64_t> websocket_clients{0};
  std::atomic<std::uint64_t> preview_frames_sent{0};
  std::atomic<std::uint64_t> preview_frames_dropped{0};
  std::atomic<std::uint64_t> websocket_closed_slow{0};
  std::atomic<std::int64_t> gpu_contexts_idle{0};
  std::atomic<std::int64_t> gpu_contexts_busy{0};
  std::atomic<std::int64_t> submissions_pending{0};  // being read on the submission threads, or waiting for one
  std::atomic<std::int64_t> connections_open{0};     // HTTP and WebSocket, each holding a descriptor
  std::atomic<std::uint64_t> connections_refused{0};  // answered 503 at --max-connections
  std::atomic<std::uint64_t> accept_errors{0};        // accept() failed (out of descriptors or memory): the loop backs off
  std::atomic<std::uint64_t> tls_handshake_failures{0};  // --tls-cert: a client that did not complete the TLS handshake
  Histogram queue_wait_seconds{{0.01, 0.1, 0.5, 1, 5, 15, 60, 300, 900, 3600}};
  Histogram bake_duration_seconds{{0.5, 1, 5, 15, 30, 60, 120, 300, 900, 3600}};

  void count_finished(const std::string& state);
  void count_http_response(unsigned status);

  // `jobs_by_state`: current number of jobs per state name, filled by the caller.
  std::string render(const std::map<std::string, std::size_t>& jobs_by_state) const;

 private:
  mutable std::mutex labelled_mutex_;
  std::map<std::string, std::uint64_t> finished_by_state_;
  std::map<unsigned, std::uint64_t> http_responses_by_code_;
};

}  // namespace radbake::service
