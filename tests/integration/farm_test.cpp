// Issue 18: a farm of daemons on one NATS JetStream queue, as real processes on loopback: a
// nats-server started by the test with JetStream on a temporary directory, and three daemons,
// each with its own --data-dir, that share nothing but NATS.
#include <gtest/gtest.h>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <filesystem>
#include <functional>
#include <map>
#include <memory>
#include <set>
#include <string>
#include <thread>
#include <vector>

#include "daemon.h"
#include "image_io.h"
#include "wire.h"

namespace radbake::test {
namespace {

namespace fs = std::filesystem;
using namespace std::chrono_literals;
using v1::JobStatus;

const fs::path kCornell = fs::path(RADBAKE_SOURCE_DIR) / "scenes" / "cornell_box.glb";
const char* kNatsServer = "/usr/sbin/nats-server";
const std::string kQuickQuery = "lightmap.resolution=48&solver.patch_size=4&solver.stop_residual=0.01";

// nats-server -js on a fixed port and store directory, so that a restart finds its streams.
class NatsServer {
 public:
  explicit NatsServer(const fs::path& dir) : dir_(dir), port_(free_port()) { start(); }
  ~NatsServer() { stop(SIGKILL); }
  std::string url() const { return "nats://127.0.0.1:" + std::to_string(port_); }

  void start() {
    pid_ = spawn_process({kNatsServer, "-js", "-sd", (dir_ / "store").string(), "-a", "127.0.0.1", "-p", std::to_string(port_)},
                         dir_ / "nats.out", dir_ / "nats.err");
    // Ready when it says so (JetStream recovered from the store, client port open).
    const auto deadline = std::chrono::steady_clock::now() + 30s;
    while (std::chrono::steady_clock::now() < deadline) {
      if (read_file(dir_ / "nats.err").find("Server is ready") != std::string::npos) return;
      std::this_thread::sleep_for(20ms);
    }
    throw std::runtime_error("nats-server did not start: " + read_file(dir_ / "nats.err"));
  }
  void stop(int signal) {
    if (pid_ <= 0) return;
    ::kill(pid_, signal);
    int status = 0;
    ::waitpid(pid_, &status, 0);
    pid_ = -1;
  }

 private:
  fs::path dir_;
  unsigned short port_;
  pid_t pid_ = -1;
};

JobStatus parse_status(const std::string& json) {
  JobStatus status;
  wire::from_json(json, status);
  return status;
}

class FarmTest : public ::testing::Test {
 protected:
  void SetUp() override {
    if (!fs::exists(kNatsServer)) GTEST_SKIP() << kNatsServer << " is not installed (Debian's nats-server; deploy/setup-debian.sh)";
    nats_ = std::make_unique<NatsServer>(dir_.path());
  }
  void TearDown() override {
    // A failure's NATS side too (a daemon's reconnection shows there as a closed client).
    if (HasFailure() && nats_) print_log_tail("nats-server, the end of its log", dir_.path() / "nats.err", 8192);
    for (auto& d : daemons_)
      if (d) {
        EXPECT_EQ(d->stderr_text().find("vulkan validation"), std::string::npos) << d->stderr_text();
      }
  }
  Daemon& start_daemon(const std::string& name, std::vector<std::string> more = {}) {
    std::vector<std::string> args = {"--queue", nats_->url(), "--daemon-name", name, "--farm-ack-wait", "4"};
    args.insert(args.end(), more.begin(), more.end());
    daemons_.push_back(std::make_unique<Daemon>(dir_.path() / name, std::move(args)));
    return *daemons_.back();
  }
  Daemon& by_name(const std::string& name) {
    for (auto& d : daemons_)
      if (d && d->running() && d->stderr_text().find("farm: daemon " + name + " ") != std::string::npos) return *d;
    throw std::runtime_error("no running daemon " + name);
  }
  JobStatus status_on(const Daemon& d, const std::string& id) {
    const HttpReply reply = http_request(d.port(), "GET", "/v1/jobs/" + id);
    EXPECT_EQ(reply.status, 200u) << d.port() << " " << id << ": " << reply.body;
    return reply.status == 200 ? parse_status(reply.body) : JobStatus{};
  }
  std::string submit_on(const Daemon& d, const std::string& key) {
    const HttpReply reply = http_request(d.port(), "POST", "/v1/jobs?" + kQuickQuery, read_file(kCornell),
                                         {{"Content-Type", "model/gltf-binary"}, {"Idempotency-Key", key}});
    EXPECT_TRUE(reply.status == 202u || reply.status == 200u) << reply.body;  // 200: the key named a job already
    return parse_status(reply.body).id();
  }
  // Polls `d` until `done` holds for the job or `timeout` passes.
  JobStatus wait_on(const Daemon& d, const std::string& id, const std::function<bool(const JobStatus&)>& done, std::chrono::seconds timeout) {
    const auto deadline = std::chrono::steady_clock::now() + timeout;
    JobStatus st;
    while (std::chrono::steady_clock::now() < deadline) {
      const HttpReply reply = http_request(d.port(), "GET", "/v1/jobs/" + id);
      if (reply.status == 200) {
        st = parse_status(reply.body);
        if (done(st)) return st;
      }
      std::this_thread::sleep_for(100ms);
    }
    ADD_FAILURE() << "job " << id << " still " << JobStatus::State_Name(st.state()) << " after " << timeout.count() << " s";
    return st;
  }

  TempDir dir_{"radbake-farm"};
  std::unique_ptr<NatsServer> nats_;
  std::vector<std::unique_ptr<Daemon>> daemons_;
};

// Twenty jobs on three daemons; one daemon killed with -9 while it bakes, the NATS server
// restarted while the rest run. Every job converges exactly once, any daemon answers for any job,
// and every result comes from a daemon that did not bake it.
TEST_F(FarmTest, TwentyJobsOnThreeDaemonsSurviveAKilledBakerAndARestartedNats) {
  std::vector<Daemon*> farm = {&start_daemon("baker-a"), &start_daemon("baker-b"), &start_daemon("baker-c")};
  std::vector<std::string> ids;
  for (int i = 0; i < 20; ++i) ids.push_back(submit_on(*farm[i % 3], "farm-job-" + std::to_string(i)));
  // The same submission on another daemon is the same job (the keys live in NATS).
  EXPECT_EQ(submit_on(*farm[1], "farm-job-0"), ids[0]);
  EXPECT_EQ(http_request(farm[2]->port(), "GET", "/v1/jobs/" + ids[0]).status, 200u) << "a job submitted elsewhere";

  // Kill -9 the daemon baking some job, mid-bake.
  std::string victim_job, victim_name;
  const auto deadline = std::chrono::steady_clock::now() + 120s;
  while (victim_job.empty() && std::chrono::steady_clock::now() < deadline) {
    for (const std::string& id : ids) {
      const JobStatus st = status_on(*farm[0], id);
      if (st.state() == JobStatus::RUNNING && st.daemon() == "baker-b") {
        victim_job = id;
        victim_name = st.daemon();
        break;
      }
    }
    std::this_thread::sleep_for(50ms);
  }
  ASSERT_FALSE(victim_job.empty()) << "no job was seen baking on baker-b";
  farm[1]->stop(SIGKILL);
  farm.erase(farm.begin() + 1);

  // NATS restarted while the others bake: its file store keeps the queue and the records.
  nats_->stop(SIGTERM);
  std::this_thread::sleep_for(500ms);
  nats_->start();

  std::map<std::string, JobStatus> finished;
  for (const std::string& id : ids)
    finished[id] = wait_on(*farm[0], id, [](const JobStatus& s) { return wire::is_finished(s.state()); }, 240s);
  for (const auto& [id, st] : finished) {
    EXPECT_EQ(st.state(), JobStatus::CONVERGED) << id << ": " << st.error().message();
    EXPECT_FALSE(st.daemon().empty()) << id;
    if (id == victim_job) {
      EXPECT_EQ(st.crashed_attempts(), 1) << "its baker died once";
      EXPECT_NE(st.daemon(), victim_name) << "another daemon finished it";
    } else {
      EXPECT_EQ(st.crashed_attempts(), 0) << id;
    }
    // Exactly once: one bake started per delivery that a daemon survived, and one for the crash.
    EXPECT_EQ(st.attempts(), id == victim_job ? 2 : 1) << id << " baked " << st.attempts() << " times";
    // The result from a daemon that did not bake it (the farm's blobs), and it is the bake's.
    const Daemon* other = farm[0];
    if (st.daemon() == "baker-a") other = farm[1];
    const HttpReply result = http_request(other->port(), "GET", "/v1/jobs/" + id + "/result/irradiance.exr");
    ASSERT_EQ(result.status, 200u) << id << ": " << result.body;
    const fs::path file = dir_.path() / (id + ".exr");
    write_file(file, result.body);
    const image::RgbaImage exr = image::read_exr(file);
    EXPECT_EQ(exr.width, 48) << id;
  }
  // Every daemon lists every job.
  for (const Daemon* d : farm) {
    const HttpReply list = http_request(d->port(), "GET", "/v1/jobs?page_size=100");
    for (const std::string& id : ids) EXPECT_NE(list.body.find(id), std::string::npos) << id << " missing on port " << d->port();
  }
}

// A subscriber on one daemon follows a job baking on another, and a cancel sent to a third
// reaches the baker.
TEST_F(FarmTest, ASubscriberAndACancelOnOtherDaemonsReachTheBaker) {
  Daemon& a = start_daemon("baker-a");
  Daemon& b = start_daemon("viewer-b");
  const std::string endless = "lightmap.resolution=64&solver.stop_residual=1e-12&solver.max_iterations=100000000";
  const HttpReply submitted =
      http_request(a.port(), "POST", "/v1/jobs?" + endless, read_file(kCornell), {{"Content-Type", "model/gltf-binary"}});
  ASSERT_EQ(submitted.status, 202u) << submitted.body;
  const std::string id = parse_status(submitted.body).id();
  const JobStatus running = wait_on(b, id, [](const JobStatus& s) { return s.state() == JobStatus::RUNNING && s.iteration() > 0; }, 120s);
  Daemon& baker = running.daemon() == "baker-a" ? a : b;
  Daemon& viewer = running.daemon() == "baker-a" ? b : a;

  WebSocketClient ws(viewer.port(), "/v1/jobs/" + id + "/events?preview=png");
  int progress = 0, frames = 0;
  std::string last_text;
  const auto until = std::chrono::steady_clock::now() + 60s;
  while ((progress < 3 || frames < 1) && std::chrono::steady_clock::now() < until) {
    const auto message = ws.read(30s);
    ASSERT_TRUE(message.has_value()) << "the stream ended early (" << ws.close_code() << ")";
    if (message->binary) ++frames;
    else if (message->data.find("\"progress\"") != std::string::npos) ++progress;
  }
  EXPECT_GE(progress, 3) << "progress relayed from " << running.daemon();
  EXPECT_GE(frames, 1) << "a preview relayed from " << running.daemon();

  const HttpReply cancel = http_request(viewer.port(), "DELETE", "/v1/jobs/" + id);
  EXPECT_EQ(cancel.status, 202u) << cancel.body;
  const JobStatus cancelled = wait_on(baker, id, [](const JobStatus& s) { return wire::is_finished(s.state()); }, 60s);
  EXPECT_EQ(cancelled.state(), JobStatus::CANCELLED);
  EXPECT_TRUE(cancelled.partial()) << "a running bake keeps what it has";
  // The viewer's stream ends with the final status.
  while (auto message = ws.read(30s)) last_text = message->binary ? last_text : message->data;
  EXPECT_NE(last_text.find("CANCELLED"), std::string::npos) << last_text;
  EXPECT_EQ(ws.close_code(), 1000);
  const HttpReply partial = http_request(viewer.port(), "GET", "/v1/jobs/" + id + "/result/preview.png");
  EXPECT_EQ(partial.status, 200u) << "the partial result: " << partial.body;
  // Still served with its baker gone (and never fetched before): the farm holds the results.
  baker.stop(SIGKILL);
  const HttpReply orphan = http_request(viewer.port(), "GET", "/v1/jobs/" + id + "/result/irradiance.exr");
  EXPECT_EQ(orphan.status, 200u) << orphan.body;
  EXPECT_GT(orphan.body.size(), 1000u);
}

// A drain hands the job on without spending an attempt; a crash at --max-attempts ends it FAILED
// (crashed) on the daemon that gets it next, which terms its message: it is never baked again.
TEST_F(FarmTest, ADrainSpendsNoAttemptAndACrashAtTheLimitFailsTheJob) {
  for (const char* name : {"a", "b", "c"}) start_daemon(name, {"--max-attempts", "1"});
  const std::string endless = "lightmap.resolution=64&solver.stop_residual=1e-12&solver.max_iterations=100000000";
  const HttpReply submitted =
      http_request(daemons_[0]->port(), "POST", "/v1/jobs?" + endless, read_file(kCornell), {{"Content-Type", "model/gltf-binary"}});
  ASSERT_EQ(submitted.status, 202u) << submitted.body;
  const std::string id = parse_status(submitted.body).id();
  auto running_off = [](const std::string& not_on) {
    return [not_on](const JobStatus& s) { return s.state() == JobStatus::RUNNING && !s.daemon().empty() && s.daemon() != not_on; };
  };
  const JobStatus first = wait_on(*daemons_[0], id, running_off(""), 120s);
  Daemon& drained = by_name(first.daemon());
  EXPECT_EQ(drained.stop(SIGTERM), 0) << "a drain exits 0";
  Daemon& watcher = by_name(first.daemon() == "a" ? "b" : "a");
  const JobStatus second = wait_on(watcher, id, running_off(first.daemon()), 120s);
  EXPECT_EQ(second.crashed_attempts(), 0) << "a drain is no crash";
  EXPECT_EQ(second.attempts(), 2);
  bool resumed = false;
  for (int i = 0; i < 200 && !resumed; ++i, std::this_thread::sleep_for(50ms))
    resumed = by_name(second.daemon()).stderr_text().find("farm: job " + id + ": resuming from its checkpoint") != std::string::npos;
  EXPECT_TRUE(resumed) << "the drain's checkpoint went through the farm; the drained daemon said:\n"
                       << drained.stderr_text() << "\nthe next:\n" << by_name(second.daemon()).stderr_text();

  by_name(second.daemon()).stop(SIGKILL);
  std::string survivor = "c";
  for (const std::string name : {"a", "b", "c"})
    if (name != first.daemon() && name != second.daemon()) survivor = name;
  const JobStatus failed = wait_on(by_name(survivor), id, [](const JobStatus& s) { return wire::is_finished(s.state()); }, 120s);
  EXPECT_EQ(failed.state(), JobStatus::FAILED);
  EXPECT_EQ(failed.error().code(), "crashed") << failed.error().message();
  EXPECT_EQ(failed.crashed_attempts(), 1);
  // Termed: not delivered again, so the job stays as it ended.
  std::this_thread::sleep_for(6s);
  const JobStatus later = status_on(by_name(survivor), id);
  EXPECT_EQ(later.state(), JobStatus::FAILED);
  EXPECT_EQ(later.attempts(), failed.attempts());
}

// Each daemon mirrors the others' records through a watcher, which libnats mends by itself after
// a reconnection. Three NATS restarts in a row: after each, jobs submitted on one daemon finish on
// both mirrors, and both daemons still run. Whichever daemon bakes a job, the other learns of its
// end only through its watcher (the first GET of a job it does not hold reads NATS directly, so
// each job is asked for on the other daemon at once). (The daemons used to make their watcher anew after
// every reconnection, racing libnats' own mending: a use after free that ASan caught under load.)
TEST_F(FarmTest, MirrorsFollowTheRecordsAcrossThreeNatsRestarts) {
  std::vector<Daemon*> farm = {&start_daemon("baker-a"), &start_daemon("baker-b")};
  for (int round = 0; round < 3; ++round) {
    nats_->stop(SIGTERM);
    std::this_thread::sleep_for(300ms);
    nats_->start();
    std::vector<std::string> ids;
    for (int i = 0; i < 2; ++i) {
      ids.push_back(submit_on(*farm[i], "restart-" + std::to_string(round) + "-" + std::to_string(i)));
      status_on(*farm[1 - i], ids.back());  // the other daemon takes the record now, long before the bake ends
    }
    for (const std::string& id : ids)
      for (Daemon* d : farm) {
        const JobStatus st = wait_on(*d, id, [](const JobStatus& s) { return wire::is_finished(s.state()); }, 120s);
        EXPECT_EQ(st.state(), JobStatus::CONVERGED) << id << " on port " << d->port() << ", round " << round;
      }
    for (Daemon* d : farm) ASSERT_TRUE(d->running()) << "a daemon ended after NATS restart " << round + 1 << ":\n" << d->stderr_text();
  }
}

// A daemon cannot join a farm whose NATS has no JetStream, and says so.
TEST_F(FarmTest, AQueueWithoutJetStreamIsRefusedAtStart) {
  const unsigned short port = free_port();
  const pid_t plain = spawn_process({kNatsServer, "-a", "127.0.0.1", "-p", std::to_string(port)}, dir_.path() / "plain.out", dir_.path() / "plain.err");
  for (int i = 0; i < 1500 && read_file(dir_.path() / "plain.err").find("Server is ready") == std::string::npos; ++i) std::this_thread::sleep_for(20ms);
  const CommandResult refused = run_command({RADBAKE_SERVER_BINARY, "serve", "--listen", "127.0.0.1:0", "--data-dir", (dir_.path() / "x").string(),
                                             "--queue", "nats://127.0.0.1:" + std::to_string(port)});
  ::kill(plain, SIGKILL);
  ::waitpid(plain, nullptr, 0);
  EXPECT_EQ(refused.exit_code, 1);
  EXPECT_NE(refused.err.find("no JetStream (start it with -js)"), std::string::npos) << refused.err;
  const CommandResult nobody = run_command({RADBAKE_SERVER_BINARY, "serve", "--listen", "127.0.0.1:0", "--data-dir", (dir_.path() / "y").string(),
                                            "--queue", "nats://127.0.0.1:1"});
  EXPECT_EQ(nobody.exit_code, 1);
  EXPECT_NE(nobody.err.find("cannot reach NATS"), std::string::npos) << nobody.err;
}

}  // namespace
}  // namespace radbake::test
