// radbake_load: the daemon under load and after it (issue 19 item 5). A bench, not a test: it runs
// minutes and its numbers are the machine's.
//   radbake_load [--clients 50] [--jobs 10] [--pollers 200] [--subscribers 100] [--resolution 32]
//                [--limit-seconds 1200]
// Starts a daemon on loopback (as the service tests do: a fresh data directory, validation on),
// bakes one job to warm it up, and reads its RSS. Then at once: `clients` threads each submit
// `jobs` small Cornell box jobs (each its own Idempotency-Key, and each submitted twice, so the
// second must replay the first), retrying a 429/503 after its Retry-After; `pollers` threads GET
// a random known job's status in a loop; `subscribers` threads each watch a job's WebSocket to its
// end, at a preview size of their own (16 + 8 i pixels: distinct previews the hub must keep and
// free). When every job has finished it checks that nothing was lost (every job CONVERGED, each
// baked once: attempts 1, the list holds exactly the jobs submitted), waits for the daemon to go
// idle, reads its RSS again (it must lie within 10 MiB of before), and prints p50/p99 of submit
// and status latency. Exit 1 when a check fails or the run passes its time limit.
#include <sys/types.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cstdio>
#include <fstream>
#include <mutex>
#include <random>
#include <set>
#include <string>
#include <thread>
#include <vector>

#include <CLI/CLI.hpp>

#include "daemon.h"
#include "wire.h"

namespace {

using Clock = std::chrono::steady_clock;
using namespace radbake;
using namespace radbake::test;

long rss_kib(pid_t pid) {
  std::ifstream status("/proc/" + std::to_string(pid) + "/status");
  for (std::string line; std::getline(status, line);)
    if (line.rfind("VmRSS:", 0) == 0) return std::stol(line.substr(6));
  return -1;
}

double quantile(std::vector<double> values, double q) {
  if (values.empty()) return 0;
  std::sort(values.begin(), values.end());
  return values[std::min(values.size() - 1, static_cast<std::size_t>(q * static_cast<double>(values.size())))];
}

v1::JobStatus parse_status(const std::string& body) {
  v1::JobStatus status;
  wire::from_json(body, status, wire::UnknownFields::ignore);
  return status;
}

// Latencies in milliseconds, from many threads.
struct Latencies {
  std::mutex mutex;
  std::vector<double> ms;
  void add(Clock::duration d) {
    std::lock_guard lock(mutex);
    ms.push_back(std::chrono::duration<double, std::milli>(d).count());
  }
};

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"radbake_load: the daemon under load, and its memory after"};
  int clients = 50, jobs_each = 10, pollers = 200, subscribers = 100, resolution = 32;
  double limit_seconds = 1200;
  int rounds = 1;
  std::string smaps_prefix;
  double hold_seconds = 0;
  app.add_option("--clients", clients)->capture_default_str();
  app.add_option("--jobs", jobs_each, "jobs per client")->capture_default_str();
  app.add_option("--pollers", pollers)->capture_default_str();
  app.add_option("--subscribers", subscribers)->capture_default_str();
  app.add_option("--resolution", resolution, "lightmap.resolution of every job")->capture_default_str();
  app.add_option("--rounds", rounds, "the load again on the same daemon, RSS read after each: a leak grows every round")
      ->capture_default_str();
  app.add_option("--smaps", smaps_prefix, "copy the daemon's /proc/PID/smaps to PREFIX-before and PREFIX-after-ROUND, to see which mappings grew");
  app.add_option("--hold-seconds", hold_seconds,
                 "wait this long after the warm-up and after the last round, the daemon's pid printed, to attach a profiler "
                 "(heaptrack -p PID) or a debugger");
  app.add_option("--limit-seconds", limit_seconds, "give up (exit 1) after this long")->capture_default_str();
  CLI11_PARSE(app, argc, argv);

  const std::string scene = read_file(std::string(RADBAKE_SOURCE_DIR) + "/scenes/cornell_box.glb");
  const std::string query = "/v1/jobs?lightmap.resolution=" + std::to_string(resolution) + "&solver.patch_size=4&solver.stop_residual=0.05";
  TempDir dir("radbake-load");
  Daemon daemon(dir.path() / "data", {"--max-queue", std::to_string(2 * clients * jobs_each + 10)});
  const unsigned short port = daemon.port();
  const auto post = [&](const std::string& key) {
    return http_request(port, "POST", query, scene, {{"Content-Type", "model/gltf-binary"}, {"Idempotency-Key", key}});
  };
  const auto wait_finished = [&](const std::string& id) {
    for (;;) {
      const v1::JobStatus st = parse_status(http_request(port, "GET", "/v1/jobs/" + id).body);
      if (wire::is_finished(st.state())) return st;
      std::this_thread::sleep_for(std::chrono::milliseconds(50));
    }
  };

  // Warm-up: one job baked, so the GPU context, shaders and allocator pools exist before "before".
  const v1::JobStatus warm = wait_finished(parse_status(post("warm-up").body).id());
  std::this_thread::sleep_for(std::chrono::seconds(2));
  const long rss_before = rss_kib(daemon.pid());
  const auto copy_smaps = [&](const std::string& suffix) {
    if (smaps_prefix.empty()) return;
    std::ofstream(smaps_prefix + "-" + suffix) << read_file("/proc/" + std::to_string(daemon.pid()) + "/smaps");
  };
  copy_smaps("before");
  const auto hold = [&](const char* when) {
    if (!(hold_seconds > 0)) return;
    std::printf("holding %.0f s %s: daemon pid %d\n", hold_seconds, when, static_cast<int>(daemon.pid()));
    std::fflush(stdout);
    std::this_thread::sleep_for(std::chrono::duration<double>(hold_seconds));
  };
  std::printf("warm-up job %s; daemon RSS %.1f MiB\n", v1::JobStatus::State_Name(warm.state()).c_str(), rss_before / 1024.0);
  hold("before the load");

  bool all_ok = true;
  for (int round = 1; round <= rounds; ++round) {
    const auto started = Clock::now();
    Latencies submit_latency, status_latency;
    std::mutex ids_mutex;
    std::vector<std::string> ids;
    std::atomic<int> retries{0}, failures{0}, replay_mismatches{0}, finished_streams{0};
    std::atomic<bool> submitting{true}, polling{true};

    std::vector<std::thread> threads;
    for (int c = 0; c < clients; ++c)
      threads.emplace_back([&, c] {
        for (int j = 0; j < jobs_each; ++j) {
          const std::string key = "load-" + std::to_string(round) + "-" + std::to_string(c) + "-" + std::to_string(j);
          std::string first_id;
          for (int copy = 0; copy < 2; ++copy) {
            for (;;) {
              const auto t0 = Clock::now();
              const HttpReply reply = post(key);
              submit_latency.add(Clock::now() - t0);
              if (reply.status == 202 || reply.status == 200) {
                const std::string id = parse_status(reply.body).id();
                if (copy == 0) {
                  first_id = id;
                  std::lock_guard lock(ids_mutex);
                  ids.push_back(id);
                } else if (id != first_id || reply.status != 200) {
                  ++replay_mismatches;
                }
                break;
              }
              if (reply.status == 429 || reply.status == 503) {
                ++retries;
                const auto retry_after = reply.headers.find("retry-after");
                std::this_thread::sleep_for(std::chrono::seconds(retry_after != reply.headers.end() ? std::stoi(retry_after->second) : 1));
                continue;
              }
              std::fprintf(stderr, "submit %s: %u %s\n", key.c_str(), reply.status, reply.body.c_str());
              ++failures;
              break;
            }
          }
        }
      });
    for (int p = 0; p < pollers; ++p)
      threads.emplace_back([&, p] {
        std::mt19937 random(static_cast<unsigned>(p));
        while (polling) {
          std::string id;
          {
            std::lock_guard lock(ids_mutex);
            if (!ids.empty()) id = ids[std::uniform_int_distribution<std::size_t>(0, ids.size() - 1)(random)];
          }
          if (id.empty()) {
            std::this_thread::sleep_for(std::chrono::milliseconds(20));
            continue;
          }
          const auto t0 = Clock::now();
          const HttpReply reply = http_request(port, "GET", "/v1/jobs/" + id);
          status_latency.add(Clock::now() - t0);
          if (reply.status != 200) ++failures;
          std::this_thread::sleep_for(std::chrono::milliseconds(100));
        }
      });
    for (int s = 0; s < subscribers; ++s)
      threads.emplace_back([&, s] {
        std::string id;
        while (id.empty() && submitting) {
          {
            std::lock_guard lock(ids_mutex);
            if (static_cast<int>(ids.size()) > s) id = ids[static_cast<std::size_t>(s) * ids.size() / static_cast<std::size_t>(subscribers + 1)];
          }
          if (id.empty()) std::this_thread::sleep_for(std::chrono::milliseconds(20));
        }
        if (id.empty()) return;
        WebSocketClient ws(port, "/v1/jobs/" + id + "/events?preview=png&preview_hz=10&preview_size=" + std::to_string(16 + 8 * (s % 126)));
        while (ws.read(std::chrono::seconds(300))) {
        }
        if (ws.close_code() == 1000) ++finished_streams;
        else ++failures;
      });

    for (int c = 0; c < clients; ++c) threads[static_cast<std::size_t>(c)].join();
    submitting = false;
    const double submit_seconds = std::chrono::duration<double>(Clock::now() - started).count();
    bool all_converged = true, baked_once = true;
    for (const std::string& id : ids) {
      const v1::JobStatus st = wait_finished(id);
      all_converged = all_converged && st.state() == v1::JobStatus::CONVERGED;
      baked_once = baked_once && st.attempts() == 1;
      if (std::chrono::duration<double>(Clock::now() - started).count() > limit_seconds) break;
    }
    const double bake_seconds = std::chrono::duration<double>(Clock::now() - started).count();
    polling = false;
    for (std::thread& t : threads)
      if (t.joinable()) t.join();

    // Every job once: the listing holds the warm-up and exactly the jobs submitted.
    std::set<std::string> listed;
    for (std::string token;;) {
      v1::JobList page;
      wire::from_json(http_request(port, "GET", "/v1/jobs?page_size=500" + (token.empty() ? "" : "&page_token=" + token)).body, page,
                      wire::UnknownFields::ignore);
      for (const auto& job : page.jobs()) listed.insert(job.id());
      token = page.next_page_token();
      if (token.empty()) break;
    }
    const std::set<std::string> submitted(ids.begin(), ids.end());
    // Idle: sessions closed, hubs released, and the daemon's idle trim (every 10 s) has run.
    std::this_thread::sleep_for(std::chrono::seconds(15));
    const long rss_after = rss_kib(daemon.pid());
    copy_smaps("after-" + std::to_string(round));

    const int expected = clients * jobs_each;
    std::printf("round %d of %d: %d jobs by %d clients (each submitted twice), %d pollers, %d subscribers, Cornell box at %d^2\n", round, rounds, expected, clients,
                pollers, subscribers, resolution);
    std::printf("submitted in %.1f s (%d retries after 429/503), all finished after %.1f s\n", submit_seconds, retries.load(), bake_seconds);
    std::printf("submit latency ms: p50 %.1f p99 %.1f (%zu requests); status latency ms: p50 %.1f p99 %.1f (%zu requests)\n",
                quantile(submit_latency.ms, 0.5), quantile(submit_latency.ms, 0.99), submit_latency.ms.size(), quantile(status_latency.ms, 0.5),
                quantile(status_latency.ms, 0.99), status_latency.ms.size());
    std::printf("daemon RSS before %.1f MiB, after %.1f MiB (%+.1f MiB)\n", rss_before / 1024.0, rss_after / 1024.0,
                (rss_after - rss_before) / 1024.0);
    const bool lost = static_cast<int>(submitted.size()) != expected || listed.size() != static_cast<std::size_t>(expected * round) + 1;
    std::printf("jobs: %zu distinct of %d, %zu listed (with the warm-up); all converged: %s; each baked once: %s; replays that were not the "
                "same job: %d; streams ended with 1000: %d of %d; failed requests: %d\n",
                submitted.size(), expected, listed.size(), all_converged ? "yes" : "NO", baked_once ? "yes" : "NO", replay_mismatches.load(),
                finished_streams.load(), subscribers, failures.load());
    const bool flat = rss_after - rss_before <= 10 * 1024;
    std::printf("RSS after within 10 MiB of before: %s\n", flat ? "yes" : "NO");
    all_ok = all_ok && flat && !lost && all_converged && baked_once && replay_mismatches == 0 && failures == 0 && finished_streams == subscribers &&
                    bake_seconds < limit_seconds && daemon.running();
  }
  hold("after the load");
  const bool ok = all_ok;
  std::printf("%s\n", ok ? "PASS" : "FAIL");
  return ok ? 0 : 1;
}
