#include "metrics.h"

#include <cstdio>

namespace radbake::service {
namespace {

std::string number(double value, int digits = 17) {
  char text[64];
  std::snprintf(text, sizeof text, "%.*g", digits, value);
  return text;
}

void header(std::string& out, const char* name, const char* type, const char* help) {
  out += std::string("# HELP ") + name + " " + help + "\n# TYPE " + name + " " + type + "\n";
}

// A metric with one unlabelled sample.
template <typename T>
void single(std::string& out, const char* name, const char* type, const char* help, T value) {
  header(out, name, type, help);
  out += std::string(name) + " " + std::to_string(value) + "\n";
}

}  // namespace

Histogram::Histogram(std::vector<double> upper_bounds) : bounds_(std::move(upper_bounds)), counts_(bounds_.size() + 1) {}

void Histogram::observe(double value) {
  std::size_t bucket = 0;
  while (bucket < bounds_.size() && value > bounds_[bucket]) ++bucket;
  counts_[bucket].fetch_add(1, std::memory_order_relaxed);
  count_.fetch_add(1, std::memory_order_relaxed);
  double sum = sum_.load(std::memory_order_relaxed);
  while (!sum_.compare_exchange_weak(sum, sum + value, std::memory_order_relaxed)) {
  }
}

void Histogram::render(std::string& out, const std::string& name) const {
  std::uint64_t cumulative = 0;
  for (std::size_t b = 0; b < bounds_.size(); ++b) {
    cumulative += counts_[b].load(std::memory_order_relaxed);
    out += name + "_bucket{le=\"" + number(bounds_[b], 6) + "\"} " + std::to_string(cumulative) + "\n";
  }
  cumulative += counts_.back().load(std::memory_order_relaxed);
  out += name + "_bucket{le=\"+Inf\"} " + std::to_string(cumulative) + "\n";
  out += name + "_sum " + number(sum_.load(std::memory_order_relaxed)) + "\n";
  out += name + "_count " + std::to_string(count_.load(std::memory_order_relaxed)) + "\n";
}

void Metrics::count_finished(const std::string& state) {
  std::lock_guard lock(labelled_mutex_);
  ++finished_by_state_[state];
}

void Metrics::count_http_response(unsigned status) {
  std::lock_guard lock(labelled_mutex_);
  ++http_responses_by_code_[status];
}

std::string Metrics::render(const std::map<std::string, std::size_t>& jobs_by_state) const {
  std::string out;
  header(out, "radbake_build_info", "gauge", "Build of the running daemon.");
  out += "radbake_build_info{version=\"" RADBAKE_VERSION "\"} 1\n";
  header(out, "radbake_jobs", "gauge", "Jobs known to the daemon, by state.");
  for (const auto& [state, count] : jobs_by_state) out += "radbake_jobs{state=\"" + state + "\"} " + std::to_string(count) + "\n";
  single(out, "radbake_jobs_submitted_total", "counter", "Jobs accepted by POST /v1/jobs (idempotent replays not counted).", jobs_submitted.load());
  header(out, "radbake_jobs_finished_total", "counter", "Bakes that ended, by final state.");
  {
    std::lock_guard lock(labelled_mutex_);
    for (const auto& [state, count] : finished_by_state_)
      out += "radbake_jobs_finished_total{state=\"" + state + "\"} " + std::to_string(count) + "\n";
  }
  header(out, "radbake_queue_wait_seconds", "histogram", "Time from submission (or re-queueing) to the start of the bake.");
  queue_wait_seconds.render(out, "radbake_queue_wait_seconds");
  header(out, "radbake_bake_duration_seconds", "histogram", "Wall time of each bake, loading to results written.");
  bake_duration_seconds.render(out, "radbake_bake_duration_seconds");
  single(out, "radbake_iterations_total", "counter", "Solver iterations over all bakes.", iterations.load());
  single(out, "radbake_websocket_clients", "gauge", "Open event streams.", websocket_clients.load());
  single(out, "radbake_preview_frames_sent_total", "counter", "Preview frames written to subscribers.", preview_frames_sent.load());
  single(out, "radbake_preview_frames_dropped_total", "counter", "Preview frames replaced by a newer one before they were sent.", preview_frames_dropped.load());
  single(out, "radbake_websocket_closed_slow_total", "counter", "Event streams closed because the subscriber fell too far behind.", websocket_closed_slow.load());
  header(out, "radbake_gpu_contexts", "gauge", "GPU contexts, idle or leased by a bake.");
  out += "radbake_gpu_contexts{state=\"idle\"} " + std::to_string(gpu_contexts_idle.load()) + "\n";
  out += "radbake_gpu_contexts{state=\"busy\"} " + std::to_string(gpu_contexts_busy.load()) + "\n";
  header(out, "radbake_submissions_pending", "gauge", "Submissions being read off the network threads, or waiting for a thread.");
  out += "radbake_submissions_pending " + std::to_string(submissions_pending.load()) + "\n";
  header(out, "radbake_connections_open", "gauge", "Open HTTP and WebSocket connections.");
  out += "radbake_connections_open " + std::to_string(connections_open.load()) + "\n";
  single(out, "radbake_connections_refused_total", "counter", "Connections answered 503 because --max-connections were open.",
         connections_refused.load());
  single(out, "radbake_accept_errors_total", "counter", "accept() failures (out of file descriptors or memory); the daemon backs off.",
         accept_errors.load());
  single(out, "radbake_tls_handshake_failures_total", "counter",
         "Connections closed because the TLS handshake failed (plain HTTP to a TLS port, an untrusted or expired certificate, a timeout).",
         tls_handshake_failures.load());
  header(out, "radbake_http_requests_total", "counter", "HTTP responses, by status code.");
  {
    std::lock_guard lock(labelled_mutex_);
    for (const auto& [code, count] : http_responses_by_code_)
      out += "radbake_http_requests_total{code=\"" + std::to_string(code) + "\"} " + std::to_string(count) + "\n";
  }
  return out;
}

}  // namespace radbake::service
