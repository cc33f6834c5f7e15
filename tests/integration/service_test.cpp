// The service end to end: the real daemon on an ephemeral loopback port with a temporary data
// directory, driven by the real `radbake` client binary, raw HTTP and raw WebSocket clients.
#include <gtest/gtest.h>
#include <signal.h>
#include <sys/mount.h>
#include <sys/resource.h>
#include <sys/socket.h>
#include <netinet/in.h>
#include <arpa/inet.h>
#include <unistd.h>

#include "image_io.h"
#include "wire.h"

#include <nlohmann/json.hpp>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cstring>
#include <cstdlib>
#include <ctime>
#include <fstream>
#include <functional>
#include <future>
#include <iostream>
#include <iterator>
#include <memory>
#include <sstream>
#include <thread>
#include <vector>

#include "daemon.h"
#include "gltf_builder.h"
#include "job_service.h"
#include "sha256.h"

namespace radbake::test {
namespace {

namespace fs = std::filesystem;
using v1::JobStatus;
using namespace std::chrono_literals;

const fs::path kCornell = fs::path(RADBAKE_SOURCE_DIR) / "scenes" / "cornell_box.glb";
// Small enough for a debug build with sanitizers: 48 x 48 atlas, 4 x 4 patches, 1% residual.
const std::string kQuickQuery = "lightmap.resolution=48&solver.patch_size=4&solver.stop_residual=0.01";
const std::vector<std::string> kQuickSettings = {"lightmap.resolution=48", "solver.patch_size=4", "solver.stop_residual=0.01"};
// A bake that runs until it is stopped: a tiny residual target and many iterations.
const std::string kEndlessQuery = "lightmap.resolution=64&solver.stop_residual=1e-12&solver.max_iterations=100000000";

JobStatus parse_status(const std::string& json) {
  JobStatus status;
  wire::from_json(json, status);
  return status;
}

v1::ErrorResponse parse_error(const HttpReply& reply) {
  v1::ErrorResponse error;
  wire::from_json(reply.body, error);
  return error;
}

HttpReply submit(const Daemon& d, const std::string& query, const std::string& scene,
                 const std::map<std::string, std::string>& headers = {}) {
  std::map<std::string, std::string> all = headers;
  all.emplace("Content-Type", "model/gltf-binary");
  return http_request(d.port(), "POST", "/v1/jobs?" + query, scene, all);
}

std::string submit_ok(const Daemon& d, const std::string& query, const std::string& key = {}) {
  std::map<std::string, std::string> headers;
  if (!key.empty()) headers["Idempotency-Key"] = key;
  const HttpReply reply = submit(d, query, read_file(kCornell), headers);
  EXPECT_EQ(reply.status, 202u) << reply.body;
  return parse_status(reply.body).id();
}

JobStatus status_of(const Daemon& d, const std::string& id) {
  const HttpReply reply = http_request(d.port(), "GET", "/v1/jobs/" + id);
  EXPECT_EQ(reply.status, 200u) << reply.body;
  return parse_status(reply.body);
}

JobStatus wait_until(const Daemon& d, const std::string& id, const std::function<bool(const JobStatus&)>& done,
                     std::chrono::seconds timeout = 300s) {
  const auto deadline = std::chrono::steady_clock::now() + timeout;
  JobStatus st;
  while (std::chrono::steady_clock::now() < deadline) {
    st = status_of(d, id);
    if (done(st)) return st;
    std::this_thread::sleep_for(50ms);
  }
  ADD_FAILURE() << "job " << id << " still " << JobStatus::State_Name(st.state()) << " after " << timeout.count() << " s";
  return st;
}

JobStatus wait_finished(const Daemon& d, const std::string& id) {
  return wait_until(d, id, [](const JobStatus& s) { return wire::is_finished(s.state()); });
}

// Milliseconds since the epoch of "YYYY-MM-DDTHH:MM:SS.mmmZ".
std::int64_t epoch_ms(const std::string& rfc3339) {
  std::tm utc{};
  std::istringstream in(rfc3339);
  in >> std::get_time(&utc, "%Y-%m-%dT%H:%M:%S");
  int ms = 0;
  if (rfc3339.size() > 20 && rfc3339[19] == '.') ms = std::stoi(rfc3339.substr(20, 3));
  return static_cast<std::int64_t>(timegm(&utc)) * 1000 + ms;
}

std::vector<float> read_exr(const fs::path& path, int* resolution) {
  image::RgbaImage exr = image::read_exr(path);
  *resolution = exr.width;
  return std::move(exr.pixels);
}

class ServiceTest : public ::testing::Test {
 protected:
  void TearDown() override {
    // Every daemon ran with the validation layer: any message is a failure.
    for (Daemon* d : daemons_)
      if (d) {
        EXPECT_EQ(d->stderr_text().find("vulkan validation"), std::string::npos) << d->stderr_text();
      }
  }
  Daemon& start(std::vector<std::string> args = {}, unsigned short port = 0) {
    owned_.push_back(std::make_unique<Daemon>(data_.path() / "data", std::move(args), port));
    daemons_.push_back(owned_.back().get());
    return *owned_.back();
  }
  TempDir data_{"radbake-service"};
  std::vector<std::unique_ptr<Daemon>> owned_;
  std::vector<Daemon*> daemons_;
};

// The raw WebSocket stream: the current status first, progress in order with a falling
// residual, PNG previews with a valid header, the final status, then a normal close.
TEST_F(ServiceTest, EventStreamShowsProgressInOrderAndEndsWithTheFinalStatus) {
  Daemon& d = start();
  // The one context is busy until the subscriber is in place, so it sees the bake from its start.
  const std::string blocker = submit_ok(d, kEndlessQuery);
  const std::string id = submit_ok(d, kQuickQuery);
  WebSocketClient ws(d.port(), "/v1/jobs/" + id + "/events?preview=png&preview_hz=30");
  EXPECT_EQ(http_request(d.port(), "DELETE", "/v1/jobs/" + blocker).status, 202u);
  std::vector<v1::Progress> progress;
  std::vector<JobStatus> statuses;
  int frames = 0;
  while (auto message = ws.read()) {
    if (message->binary) {
      const auto header = wire::decode_preview_header(message->data);
      ASSERT_TRUE(header);
      EXPECT_EQ(header->format, wire::PreviewFormat::png);
      EXPECT_EQ(header->width, 48u);
      EXPECT_EQ(message->data.substr(wire::kPreviewHeaderBytes + 1, 3), "PNG");
      ++frames;
      continue;
    }
    v1::Event event;
    wire::from_json(message->data, event);
    if (event.has_progress()) progress.push_back(event.progress());
    if (event.has_status()) statuses.push_back(event.status());
  }
  EXPECT_EQ(ws.close_code(), 1000);
  ASSERT_FALSE(statuses.empty());
  EXPECT_EQ(statuses.back().state(), JobStatus::CONVERGED);
  EXPECT_GE(frames, 1) << "the final preview is sent to every subscriber";
  ASSERT_GE(progress.size(), 2u);
  for (std::size_t i = 1; i < progress.size(); ++i) {
    EXPECT_EQ(progress[i].iteration(), progress[i - 1].iteration() + 1) << "one event per iteration, in order";
    EXPECT_LE(progress[i].residual(), progress[i - 1].residual() * (1 + 1e-9));
  }
  EXPECT_LE(progress.back().residual(), 0.01);
  EXPECT_EQ(statuses.back().iteration(), progress.back().iteration());
  // The effect plan, in the status from the moment the bake has decided it (docs/effects.md).
  const std::vector<std::string> kEffects = {"light", "visibility", "interreflection", "colour", "receivers"};
  ASSERT_EQ(statuses.back().effects_size(), static_cast<int>(kEffects.size()));
  for (int e = 0; e < statuses.back().effects_size(); ++e) {
    EXPECT_EQ(statuses.back().effects(e).effect(), kEffects[static_cast<std::size_t>(e)]);
    EXPECT_FALSE(statuses.back().effects(e).reason().empty()) << kEffects[static_cast<std::size_t>(e)];
  }
  EXPECT_TRUE(statuses.back().effects(0).simulated());
  EXPECT_TRUE(statuses.back().effects(3).simulated()) << "the Cornell box has red and green walls";
  const bool planned_before_progress = std::any_of(statuses.begin(), statuses.end(), [&](const JobStatus& st) {
    return st.state() == JobStatus::RUNNING && st.effects_size() == static_cast<int>(kEffects.size()) && st.iteration() == 0;
  });
  EXPECT_TRUE(planned_before_progress) << "a status with the plan is published before the first iteration";

  // A late subscriber to the finished job gets the final status and the final preview, then the close.
  WebSocketClient late(d.port(), "/v1/jobs/" + id + "/events");
  auto first = late.read();
  ASSERT_TRUE(first && !first->binary);
  v1::Event event;
  wire::from_json(first->data, event);
  EXPECT_EQ(event.status().state(), JobStatus::CONVERGED);
  auto second = late.read();
  ASSERT_TRUE(second && second->binary);
  EXPECT_FALSE(late.read());
  EXPECT_EQ(late.close_code(), 1000);
}

// The client submits, shows every event as a JSON line, fetches the results; they match a local
// in-process bake of the same scene and settings.
TEST_F(ServiceTest, ClientBakeMatchesLocalBake) {
  Daemon& d = start();
  TempDir out("radbake-client-out");
  std::vector<std::string> args = {"submit", kCornell.string(), "--wait", "--out", (out.path() / "served").string(), "--json"};
  for (const std::string& s : kQuickSettings) args.insert(args.end(), {"--set", s});
  const CommandResult client = run_client(d.url(), args);
  ASSERT_EQ(client.exit_code, 0) << client.err;
  // Every stdout line is one JSON message; progress iterations count up with a falling residual.
  std::istringstream lines(client.out);
  std::string line;
  std::int64_t last_iteration = 0;
  double last_residual = 2;
  int progress_events = 0;
  while (std::getline(lines, line)) {
    if (line.empty()) continue;
    v1::Event event;
    try {
      wire::from_json(line, event);
    } catch (const wire::WireError&) {
      parse_status(line);  // the submission's own status line
      continue;
    }
    if (!event.has_progress()) continue;
    EXPECT_GT(event.progress().iteration(), last_iteration);
    EXPECT_LE(event.progress().residual(), last_residual * (1 + 1e-9));
    last_iteration = event.progress().iteration();
    last_residual = event.progress().residual();
    ++progress_events;
  }
  EXPECT_GE(progress_events, 2);

  const CommandResult local = run_command({RADBAKE_SERVER_BINARY, "bake", kCornell.string(), "--out", (out.path() / "local").string(),
                                           "--quiet", "--set", kQuickSettings[0], "--set", kQuickSettings[1], "--set", kQuickSettings[2]});
  ASSERT_EQ(local.exit_code, 0) << local.err;
  for (const char* name : {"irradiance.exr", "radiosity.exr"}) {
    int res_served = 0, res_local = 0;
    const std::vector<float> served = read_exr(out.path() / "served" / name, &res_served);
    const std::vector<float> baked = read_exr(out.path() / "local" / name, &res_local);
    ASSERT_EQ(res_served, 48);
    ASSERT_EQ(served.size(), baked.size());
    double peak = 0, worst = 0;
    for (std::size_t i = 0; i < served.size(); ++i) {
      peak = std::max(peak, double(baked[i]));
      worst = std::max(worst, std::abs(double(served[i]) - baked[i]));
    }
    EXPECT_GT(peak, 0);
    // The same solver on the same device: the same numbers.
    EXPECT_LE(worst, 1e-6 * peak) << name;
  }
  for (const char* name : {"preview.png", "report.json", "scene.glb"}) EXPECT_TRUE(fs::exists(out.path() / "served" / name)) << name;
}

// A .gltf with its buffer beside it, as Blender's "glTF Separate" writes it: the client packs it
// into a GLB and the daemon bakes what it would bake from the GLB. `radbake pack` writes the same
// GLB to a file.
TEST_F(ServiceTest, TheClientPacksAGltfWithTheFilesBesideIt) {
  Daemon& d = start();
  TempDir out("radbake-client-gltf");
  std::ifstream in(kCornell, std::ios::binary);
  const std::vector<std::uint8_t> glb((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  const fs::path gltf = out.path() / "scene" / "cornell box.gltf";
  write_separate_gltf(glb, gltf, "cornell%20box.bin", "cornell box.bin");

  std::vector<std::string> args = {"submit", gltf.string(), "--wait", "--out", (out.path() / "served").string()};
  for (const std::string& s : kQuickSettings) args.insert(args.end(), {"--set", s});
  const CommandResult client = run_client(d.url(), args);
  ASSERT_EQ(client.exit_code, 0) << client.err;
  const CommandResult local = run_command({RADBAKE_SERVER_BINARY, "bake", kCornell.string(), "--out", (out.path() / "local").string(),
                                           "--quiet", "--set", kQuickSettings[0], "--set", kQuickSettings[1], "--set", kQuickSettings[2]});
  ASSERT_EQ(local.exit_code, 0) << local.err;
  int resolution = 0;
  const std::vector<float> served = read_exr(out.path() / "served" / "irradiance.exr", &resolution);
  const std::vector<float> baked = read_exr(out.path() / "local" / "irradiance.exr", &resolution);
  ASSERT_EQ(served.size(), baked.size());
  EXPECT_EQ(served, baked) << "the packed .gltf and its GLB baked alike";

  const CommandResult packed = run_client(d.url(), {"pack", gltf.string(), (out.path() / "packed.glb").string()});
  ASSERT_EQ(packed.exit_code, 0) << packed.err;
  EXPECT_EQ(load_scene_file(out.path() / "packed.glb").triangles.size(), 32u);
  // A URI reaching out of the folder is the client's usage error (exit 1), named, and nothing is sent.
  std::ofstream(out.path() / "scene" / "bad.gltf") << R"({"asset":{"version":"2.0"},"buffers":[{"uri":"../secret.bin","byteLength":4}]})";
  const CommandResult refused = run_client(d.url(), {"submit", (out.path() / "scene" / "bad.gltf").string()});
  EXPECT_EQ(refused.exit_code, 1);
  EXPECT_NE(refused.err.find("buffers[0].uri '../secret.bin' refused: it reaches above the .gltf's folder"), std::string::npos)
      << refused.err;
}

// An equirectangular sky, `radiance` above the horizon and black below, as an EXR file.
std::string sky_exr(int width, int height, float radiance) {
  std::vector<float> pixels(static_cast<std::size_t>(width) * height * 4, 1.0f);
  for (int y = 0; y < height; ++y)
    for (int x = 0; x < width; ++x)
      for (int c = 0; c < 3; ++c) pixels[(static_cast<std::size_t>(y) * width + x) * 4 + c] = y < height / 2 ? radiance : 0.0f;
  return image::encode_exr(width, height, pixels.data());
}

HttpReply submit_with_sky(const Daemon& d, const std::string& settings_json, const std::string& scene, const std::string& sky) {
  const std::string boundary = "sky-test-boundary-4f1c";
  std::string body = "--" + boundary + "\r\nContent-Disposition: form-data; name=\"spec\"\r\n\r\n{\"settings\": " + settings_json + "}\r\n";
  body += "--" + boundary + "\r\nContent-Disposition: form-data; name=\"scene\"\r\n\r\n" + scene + "\r\n";
  body += "--" + boundary + "\r\nContent-Disposition: form-data; name=\"environment\"\r\n\r\n" + sky + "\r\n--" + boundary + "--\r\n";
  return http_request(d.port(), "POST", "/v1/jobs", body, {{"Content-Type", "multipart/form-data; boundary=" + boundary}});
}

// environment.map through the daemon: `radbake submit --set environment.map=FILE` uploads the map
// with the scene (a job never names a file on the daemon's machine), and the served lightmap is
// the local bake's under the same sky. Another sky is another job; a part the bake could not use
// is a 422 naming it.
TEST_F(ServiceTest, AnUploadedSkyMapBakesAsTheLocalBakeDoes) {
  Daemon& d = start({"--max-environment-pixels", "20000"});
  TempDir out("radbake-client-sky");
  const fs::path sky = out.path() / "sky.exr";
  std::ofstream(sky, std::ios::binary) << sky_exr(128, 64, 50);
  std::vector<std::string> args = {"submit", kCornell.string(), "--wait", "--out", (out.path() / "served").string(), "--set",
                                   "environment.map=" + sky.string()};
  std::vector<std::string> local_args = {RADBAKE_SERVER_BINARY, "bake", kCornell.string(), "--quiet"};
  for (const std::string& s : kQuickSettings) args.insert(args.end(), {"--set", s}), local_args.insert(local_args.end(), {"--set", s});
  const CommandResult client = run_client(d.url(), args);
  ASSERT_EQ(client.exit_code, 0) << client.err;
  std::vector<std::string> with_sky = local_args, without_sky = local_args;
  with_sky.insert(with_sky.end(), {"--out", (out.path() / "local").string(), "--set", "environment.map=" + sky.string()});
  without_sky.insert(without_sky.end(), {"--out", (out.path() / "dark").string()});
  ASSERT_EQ(run_command(with_sky).exit_code, 0);
  ASSERT_EQ(run_command(without_sky).exit_code, 0);
  int resolution = 0;
  const std::vector<float> served = read_exr(out.path() / "served" / "irradiance.exr", &resolution);
  const std::vector<float> local = read_exr(out.path() / "local" / "irradiance.exr", &resolution);
  const std::vector<float> dark = read_exr(out.path() / "dark" / "irradiance.exr", &resolution);
  ASSERT_EQ(served.size(), local.size());
  double peak = 0, worst = 0, served_sum = 0, dark_sum = 0;
  for (std::size_t i = 0; i < served.size(); ++i) {
    peak = std::max(peak, double(local[i]));
    worst = std::max(worst, std::abs(double(served[i]) - local[i]));
    if (i % 4 < 3) served_sum += served[i], dark_sum += dark[i];
  }
  EXPECT_LE(worst, 1e-6 * peak) << "the served bake is the local one under the same sky";
  EXPECT_GT(served_sum, 1.01 * dark_sum) << "the sky came in through the box's open side";

  // Raw uploads: another sky is another job, the same sky the same job.
  const std::string scene = read_file(kCornell);
  const std::string settings = R"({"lightmap.resolution": "48", "solver.patch_size": "4", "solver.stop_residual": "0.01"})";
  const HttpReply first = submit_with_sky(d, settings, scene, sky_exr(128, 64, 50));
  const HttpReply again = submit_with_sky(d, settings, scene, sky_exr(128, 64, 50));
  const HttpReply other = submit_with_sky(d, settings, scene, sky_exr(128, 64, 20));
  ASSERT_EQ(first.status, 202u) << first.body;
  EXPECT_EQ(again.status, 200u) << again.body;
  EXPECT_EQ(parse_status(again.body).id(), parse_status(first.body).id());
  ASSERT_EQ(other.status, 202u) << other.body;
  EXPECT_NE(parse_status(other.body).id(), parse_status(first.body).id());
  // What the bake could not use is refused now, naming the part.
  const auto refused = [&](const HttpReply& reply, const std::string& code, const std::string& words) {
    EXPECT_EQ(reply.status, 422u) << reply.body;
    const v1::ErrorResponse error = parse_error(reply);
    EXPECT_EQ(error.error().code(), code) << reply.body;
    EXPECT_EQ(error.error().field(), "environment") << reply.body;
    EXPECT_NE(error.error().message().find(words), std::string::npos) << reply.body;
  };
  refused(submit_with_sky(d, settings, scene, "not an image at all"), "bad_environment", "not an OpenEXR file");
  refused(submit_with_sky(d, settings, scene, sky_exr(256, 128, 1)), "bad_environment", "256 x 128 pixels, more than the limit of 20000");
  refused(submit_with_sky(d, settings, scene, sky_exr(128, 64, -1)), "bad_environment", "negative or not finite");
  refused(submit_with_sky(d, R"({"environment": "1"})", scene, sky_exr(128, 64, 1)), "bad_settings", "not both");
  EXPECT_EQ(http_request(d.port(), "GET", "/livez").status, 200u);
  for (const HttpReply* job : {&first, &other}) EXPECT_EQ(wait_finished(d, parse_status(job->body).id()).state(), JobStatus::CONVERGED);
}

TEST_F(ServiceTest, EightJobsOnTwoContextsAllCompleteInPriorityOrder) {
  Daemon& d = start({"--gpu-contexts", "2"});
  // Two first, to occupy both contexts, then six that queue behind them.
  std::vector<std::string> ids = {submit_ok(d, kQuickQuery, "first-0"), submit_ok(d, kQuickQuery, "first-1")};
  const std::vector<int> priorities = {0, 3, 0, 3, 1, 0};
  for (std::size_t i = 0; i < priorities.size(); ++i)
    ids.push_back(submit_ok(d, kQuickQuery + "&priority=" + std::to_string(priorities[i]), "queued-" + std::to_string(i)));
  std::vector<JobStatus> finished;
  for (const std::string& id : ids) finished.push_back(wait_finished(d, id));
  for (const JobStatus& st : finished) {
    EXPECT_EQ(st.state(), JobStatus::CONVERGED) << st.id() << " " << st.error().message();
    EXPECT_EQ(st.attempts(), 1);
  }
  const HttpReply list = http_request(d.port(), "GET", "/v1/jobs?page_size=3");
  v1::JobList page;
  wire::from_json(list.body, page);
  EXPECT_EQ(page.jobs_size(), 3);
  EXPECT_EQ(page.jobs(0).id(), ids.back()) << "newest first";
  std::size_t listed = 0;
  std::string token;
  do {
    wire::from_json(http_request(d.port(), "GET", "/v1/jobs?page_size=3" + (token.empty() ? "" : "&page_token=" + token)).body, page);
    listed += static_cast<std::size_t>(page.jobs_size());
    token = page.next_page_token();
  } while (!token.empty());
  EXPECT_EQ(listed, ids.size()) << "paging lists every job once";

  // The six queued ones start by priority, then submission order.
  std::vector<std::size_t> expected = {0, 1, 2, 3, 4, 5};
  std::stable_sort(expected.begin(), expected.end(), [&](std::size_t a, std::size_t b) { return priorities[a] > priorities[b]; });
  for (std::size_t k = 1; k < expected.size(); ++k) {
    const JobStatus& before = finished[2 + expected[k - 1]];
    const JobStatus& after = finished[2 + expected[k]];
    // 50 ms of slack: two workers popping together may stamp their start times either way round.
    EXPECT_LE(epoch_ms(before.started_at()), epoch_ms(after.started_at()) + 50)
        << "priority " << priorities[expected[k - 1]] << " job started after a priority " << priorities[expected[k]] << " one";
  }
}

TEST_F(ServiceTest, CancelRunningKeepsPartialResultAndCancelQueuedHasNone) {
  Daemon& d = start();
  const std::string running = submit_ok(d, kEndlessQuery);
  const std::string queued = submit_ok(d, kQuickQuery);
  wait_until(d, running, [](const JobStatus& s) { return s.state() == JobStatus::RUNNING && s.iteration() >= 2; });
  EXPECT_EQ(status_of(d, queued).queue_position(), 1);

  const HttpReply cancel_queued = http_request(d.port(), "DELETE", "/v1/jobs/" + queued);
  EXPECT_EQ(cancel_queued.status, 200u) << cancel_queued.body;
  EXPECT_EQ(parse_status(cancel_queued.body).state(), JobStatus::CANCELLED);
  EXPECT_EQ(http_request(d.port(), "GET", "/v1/jobs/" + queued + "/result/report.json").status, 404u);

  const CommandResult cancel = run_client(d.url(), {"cancel", running});
  EXPECT_EQ(cancel.exit_code, 0) << cancel.err;
  const JobStatus st = wait_finished(d, running);
  EXPECT_EQ(st.state(), JobStatus::CANCELLED);
  EXPECT_TRUE(st.partial());
  EXPECT_EQ(st.stop_reason(), "cancelled");
  const HttpReply report = http_request(d.port(), "GET", "/v1/jobs/" + running + "/result/report.json");
  ASSERT_EQ(report.status, 200u);
  EXPECT_NE(report.body.find("\"stop_reason\": \"cancelled\""), std::string::npos);
  // Watching a cancelled job ends at once with the client's "cancelled" exit status.
  EXPECT_EQ(run_client(d.url(), {"watch", running}).exit_code, 3);
  EXPECT_EQ(http_request(d.port(), "DELETE", "/v1/jobs/" + running).status, 200u) << "cancelling again is harmless";
}

// Issue 19: any web page could POST a job to a developer's local daemon or open its event stream,
// and a DNS name rebound to 127.0.0.1 made a foreign page same-origin with it. Refused with 403,
// nothing changed; the daemon's own page and clients without an Origin are served as before.
TEST_F(ServiceTest, ForeignPagesCannotDriveALocalDaemon) {
  Daemon& d = start();
  const std::string own = "127.0.0.1:" + std::to_string(d.port());
  const std::string scene = read_file(kCornell);
  const HttpReply foreign = submit(d, kQuickQuery, scene, {{"Origin", "https://evil.example"}});
  EXPECT_EQ(foreign.status, 403u) << foreign.body;
  EXPECT_NE(foreign.body.find("Origin: 'https://evil.example'"), std::string::npos) << foreign.body;
  EXPECT_EQ(http_request(d.port(), "GET", "/v1/jobs").body.find("\"id\""), std::string::npos) << "no job was made";

  const HttpReply same = submit(d, kQuickQuery, scene, {{"Host", own}, {"Origin", "http://" + own}});
  ASSERT_EQ(same.status, 202u) << "the daemon's own page: " << same.body;
  const std::string id = parse_status(same.body).id();
  const HttpReply cancel = http_request(d.port(), "DELETE", "/v1/jobs/" + id, {}, {{"Origin", "http://localhost:1"}});
  EXPECT_EQ(cancel.status, 403u) << cancel.body;
  const HttpReply upgrade = http_request(d.port(), "GET", "/v1/jobs/" + id + "/events", {},
                                         {{"Origin", "https://evil.example"}, {"Connection", "Upgrade"}, {"Upgrade", "websocket"},
                                          {"Sec-WebSocket-Key", "dGhlIHNhbXBsZSBub25jZQ=="}, {"Sec-WebSocket-Version", "13"}});
  EXPECT_EQ(upgrade.status, 403u) << "a foreign page's WebSocket: " << upgrade.body;
  const HttpReply rebound = http_request(d.port(), "GET", "/v1/jobs/" + id, {}, {{"Host", "evil.example:" + std::to_string(d.port())}});
  EXPECT_EQ(rebound.status, 403u) << rebound.body;
  EXPECT_NE(rebound.body.find("Host"), std::string::npos) << rebound.body;
  // Untouched by all of it: the job bakes to the end.
  EXPECT_EQ(wait_finished(d, id).state(), JobStatus::CONVERGED);
}

// Issue 19: a 30 MB name was stored, rewritten at every status change and returned in every list;
// a newline in a value could forge a content key's boundary. Spec strings are bounded and plain.
TEST_F(ServiceTest, SpecStringsAreBoundedAndPlain) {
  Daemon& d = start();
  const std::string scene = read_file(kCornell);
  const HttpReply long_name = submit(d, kQuickQuery + "&name=" + std::string(300, 'n'), scene);
  EXPECT_EQ(long_name.status, 400u) << long_name.body;
  EXPECT_NE(long_name.body.find("\"field\":\"name\""), std::string::npos) << long_name.body;
  const HttpReply newline = submit(d, kQuickQuery + "&gpu.device=llvmpipe%0Asolver.subdisks%3D3", scene);
  EXPECT_EQ(newline.status, 422u) << newline.body;
  EXPECT_NE(newline.body.find("gpu.device: holds a control character"), std::string::npos) << newline.body;
  const HttpReply huge_value = submit(d, kQuickQuery + "&gpu.device=" + std::string(2000, 'x'), scene);
  EXPECT_EQ(huge_value.status, 422u) << huge_value.body;
  EXPECT_NE(huge_value.body.find("more than 1024"), std::string::npos) << huge_value.body;
  EXPECT_EQ(http_request(d.port(), "GET", "/v1/jobs").body.find("\"id\""), std::string::npos) << "nothing was kept";
}

// A socket connected to the daemon on loopback; throws naming the error.
int connect_loopback(unsigned short port) {
  const int fd = ::socket(AF_INET, SOCK_STREAM, 0);
  sockaddr_in address{};
  address.sin_family = AF_INET;
  address.sin_port = htons(port);
  address.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  if (fd < 0 || ::connect(fd, reinterpret_cast<sockaddr*>(&address), sizeof address) != 0) {
    const std::string why = std::strerror(errno);
    if (fd >= 0) ::close(fd);
    throw std::runtime_error("connect: " + why);
  }
  return fd;
}

// A TCP connection to the daemon that sends nothing (closed with the object).
class IdleConnection {
 public:
  explicit IdleConnection(unsigned short port) : fd_(connect_loopback(port)) {}
  ~IdleConnection() { ::close(fd_); }
  IdleConnection(const IdleConnection&) = delete;
  IdleConnection& operator=(const IdleConnection&) = delete;

 private:
  int fd_;
};

// The daemon's CPU time so far (user + system), from /proc.
double cpu_seconds(pid_t pid) {
  std::ifstream in("/proc/" + std::to_string(pid) + "/stat");
  std::string text((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  std::istringstream fields(text.substr(text.rfind(')') + 2));  // after "pid (comm) "
  std::vector<std::string> f((std::istream_iterator<std::string>(fields)), std::istream_iterator<std::string>());
  return (std::stod(f.at(11)) + std::stod(f.at(12))) / static_cast<double>(::sysconf(_SC_CLK_TCK));  // utime, stime
}

// Issue 19: 1,100 idle connections under `ulimit -n 1024` made the accept loop spin at 99% CPU and
// /livez stop answering. Beyond --max-connections a connection is answered 503 and closed, and
// when accept() fails for want of descriptors the loop backs off; the daemon serves again as soon
// as connections go.
TEST_F(ServiceTest, IdleConnectionsCannotTakeTheDaemon) {
  {
    Daemon& d = start({"--max-connections", "8"});
    std::vector<std::unique_ptr<IdleConnection>> idle;
    for (int i = 0; i < 8; ++i) idle.push_back(std::make_unique<IdleConnection>(d.port()));
    // The daemon accepts them in its own time: once it holds all eight, a ninth is refused.
    HttpReply refused;
    for (int tries = 0; tries < 100 && refused.status != 503; ++tries, std::this_thread::sleep_for(50ms))
      refused = http_request(d.port(), "GET", "/livez");
    EXPECT_EQ(refused.status, 503u) << refused.body;
    EXPECT_NE(refused.body.find("--max-connections"), std::string::npos) << refused.body;
    EXPECT_EQ(refused.headers["retry-after"], "1");
    idle.clear();
    HttpReply live;
    for (int tries = 0; tries < 100 && live.status != 200; ++tries, std::this_thread::sleep_for(50ms)) live = http_request(d.port(), "GET", "/livez");
    EXPECT_EQ(live.status, 200u) << "the daemon serves again once they go";
    const std::string metrics = http_request(d.port(), "GET", "/metrics").body;
    EXPECT_NE(metrics.find("radbake_connections_refused_total "), std::string::npos) << metrics;
    EXPECT_EQ(metrics.find("radbake_connections_refused_total 0\n"), std::string::npos) << metrics;
  }
  // Out of descriptors: the daemon inherits a limit of 256 and is sent more idle connections
  // than that; the ones it cannot accept wait in the kernel's backlog.
#if defined(__SANITIZE_ADDRESS__)
  // Not in a sanitizer build: out of descriptors, UBSan's vptr check cannot probe memory (it
  // needs a pipe) and stops the daemon on a false report at its first virtual call. The release
  // suite runs this half (docs/reliability.md).
  std::cout << "out-of-descriptors half skipped in the sanitizer build\n";
  return;
#endif
  rlimit saved{};
  ASSERT_EQ(::getrlimit(RLIMIT_NOFILE, &saved), 0);
  rlimit low = saved;
  low.rlim_cur = 256;
  ASSERT_EQ(::setrlimit(RLIMIT_NOFILE, &low), 0);
  Daemon* started = nullptr;
  try {
    started = &start();
  } catch (...) {
    ::setrlimit(RLIMIT_NOFILE, &saved);
    throw;
  }
  ASSERT_EQ(::setrlimit(RLIMIT_NOFILE, &saved), 0);
  Daemon& d = *started;
  std::vector<std::unique_ptr<IdleConnection>> idle;
  for (int i = 0; i < 300; ++i) idle.push_back(std::make_unique<IdleConnection>(d.port()));
  std::this_thread::sleep_for(1s);  // it has accepted what it can and hit the limit
  const double before = cpu_seconds(d.pid());
  std::this_thread::sleep_for(2s);
  const double busy = cpu_seconds(d.pid()) - before;
  EXPECT_LT(busy, 0.5) << "seconds of CPU in 2 s with accept() failing: the loop spins";
  idle.clear();
  HttpReply live;
  for (int tries = 0; tries < 100 && live.status != 200; ++tries, std::this_thread::sleep_for(50ms)) live = http_request(d.port(), "GET", "/livez");
  EXPECT_EQ(live.status, 200u) << "the daemon serves again once the idle connections go";
  const std::string metrics = http_request(d.port(), "GET", "/metrics").body;
  EXPECT_EQ(metrics.find("radbake_accept_errors_total 0\n"), std::string::npos) << "accept() never failed: the test did not reach the limit";
  EXPECT_TRUE(d.running());
}

// Issue 19: `lightmap.resolution=16384` in an 8 KB request was accepted and took 5 GB of set-up
// before anything could refuse it. The budgets are checked at submission, from the scene and the
// settings, and a refusal names the number and the limit.
TEST_F(ServiceTest, BudgetsRefuseAJobBeforeAnyWork) {
  Daemon& d = start({"--max-job-memory-mb", "600", "--max-triangles", "20"});
  const std::string scene = read_file(kCornell);
  const HttpReply huge = submit(d, "lightmap.resolution=16384", scene);
  EXPECT_EQ(huge.status, 422u) << huge.body;
  EXPECT_EQ(parse_error(huge).error().code(), "over_budget");
  EXPECT_NE(huge.body.find("268435456"), std::string::npos) << "the texels it may take: " << huge.body;
  EXPECT_NE(huge.body.find("--max-texels"), std::string::npos) << huge.body;
  const HttpReply memory = submit(d, "lightmap.resolution=1024", scene);
  EXPECT_EQ(memory.status, 422u) << memory.body;
  EXPECT_NE(memory.body.find("--max-job-memory-mb"), std::string::npos) << memory.body;
  EXPECT_NE(memory.body.find("limit of 600"), std::string::npos) << memory.body;
  EXPECT_EQ(parse_error(memory).error().field(), "lightmap.resolution");
  const HttpReply triangles = submit(d, "lightmap.resolution=64", scene);
  EXPECT_EQ(triangles.status, 422u) << "the Cornell box's 32 triangles, over 20: " << triangles.body;
  EXPECT_NE(triangles.body.find("triangles: 32"), std::string::npos) << triangles.body;
  EXPECT_EQ(http_request(d.port(), "GET", "/v1/jobs").body.find("\"id\""), std::string::npos) << "nothing was kept";
}

// Issue 19: a job had no wall-time budget but its own solver.max_seconds. --max-job-seconds
// refuses a longer one at submission and stops a job that gave none, with its results.
TEST_F(ServiceTest, AJobWithoutATimeBudgetStopsAtTheDaemons) {
  Daemon& d = start({"--max-job-seconds", "1.5"});
  const HttpReply longer = submit(d, kEndlessQuery + "&solver.max_seconds=60", read_file(kCornell));
  EXPECT_EQ(longer.status, 422u) << longer.body;
  EXPECT_EQ(parse_error(longer).error().code(), "over_budget");
  EXPECT_EQ(parse_error(longer).error().field(), "solver.max_seconds");
  EXPECT_NE(longer.body.find("limit of 1.5 (--max-job-seconds)"), std::string::npos) << longer.body;
  const auto started = std::chrono::steady_clock::now();
  const std::string endless = submit_ok(d, kEndlessQuery, "endless");
  const JobStatus st = wait_finished(d, endless);
  EXPECT_EQ(st.state(), JobStatus::STOPPED);
  EXPECT_EQ(st.stop_reason(), "max_seconds");
  EXPECT_LT(std::chrono::steady_clock::now() - started, 60s) << "it would run for ever";
  EXPECT_EQ(http_request(d.port(), "GET", "/v1/jobs/" + endless + "/result/irradiance.exr").status, 200u) << "its results are kept";
  // A job's own shorter budget is its own.
  const std::string own = submit_ok(d, kEndlessQuery + "&solver.max_seconds=0.5", "own");
  const JobStatus own_status = wait_finished(d, own);
  EXPECT_EQ(own_status.stop_reason(), "max_seconds");
}

// Issue 19: a job directory whose status.json or spec.json no longer parses was skipped at start,
// so its intact results became a bare 404. It is listed as CORRUPT, saying which file is
// damaged, its results are served, and it is never run again; the other jobs are untouched.
TEST_F(ServiceTest, ACorruptJobDirectoryIsReportedAndItsResultsServed) {
  std::string damaged, intact;
  unsigned short port = 0;
  {
    Daemon& d = start();
    port = d.port();
    damaged = submit_ok(d, kQuickQuery, "damaged");
    intact = submit_ok(d, kQuickQuery + "&solver.subdisks=3", "intact");
    ASSERT_EQ(wait_finished(d, damaged).state(), JobStatus::CONVERGED);
    ASSERT_EQ(wait_finished(d, intact).state(), JobStatus::CONVERGED);
    EXPECT_EQ(d.stop(SIGTERM), 0) << d.stderr_text();
  }
  {
    std::ofstream garbage(data_.path() / "data" / "jobs" / damaged / "status.json", std::ios::trunc);
    garbage << "{\"id\": \"" << damaged << "\", \"state\": ";  // cut off mid-write
  }
  Daemon& d = start({}, port);
  const JobStatus st = status_of(d, damaged);
  EXPECT_EQ(st.state(), JobStatus::CORRUPT);
  EXPECT_EQ(st.error().code(), "corrupt");
  EXPECT_NE(st.error().message().find("status.json does not parse"), std::string::npos) << st.error().message();
  EXPECT_EQ(st.error().message().find(data_.path().string()), std::string::npos) << "the server's path: " << st.error().message();
  EXPECT_EQ(st.spec().settings().at("lightmap.resolution"), "48") << "the spec survived in spec.json";
  EXPECT_EQ(http_request(d.port(), "GET", "/v1/jobs/" + damaged + "/result/irradiance.exr").status, 200u) << "its intact results";
  EXPECT_EQ(http_request(d.port(), "GET", "/v1/jobs?state=CORRUPT").body.find(damaged) != std::string::npos, true);
  EXPECT_EQ(status_of(d, intact).state(), JobStatus::CONVERGED);
  EXPECT_EQ(run_client(d.url(), {"watch", damaged}).exit_code, 2) << "the client reports it as failed";
}

TEST_F(ServiceTest, ResubmissionReturnsTheSameJob) {
  Daemon& d = start();
  const std::string scene = read_file(kCornell);
  const HttpReply first = submit(d, kQuickQuery, scene, {{"Idempotency-Key", "retry-me"}});
  ASSERT_EQ(first.status, 202u);
  const HttpReply again = submit(d, kQuickQuery, scene, {{"Idempotency-Key", "retry-me"}});
  EXPECT_EQ(again.status, 200u);
  EXPECT_EQ(again.headers.at("idempotent-replayed"), "true");
  EXPECT_EQ(parse_status(again.body).id(), parse_status(first.body).id());
  // Without a key the content is the key: the same scene and settings are the same job...
  const HttpReply by_content_1 = submit(d, kQuickQuery + "&priority=2", scene);
  const HttpReply by_content_2 = submit(d, kQuickQuery + "&priority=2", scene);
  EXPECT_EQ(by_content_1.status, 202u);
  EXPECT_EQ(by_content_2.status, 200u);
  EXPECT_EQ(parse_status(by_content_1.body).id(), parse_status(by_content_2.body).id());
  // ...and other settings another job.
  const HttpReply other = submit(d, kQuickQuery + "&priority=2&solver.subdisks=3", scene);
  EXPECT_EQ(other.status, 202u);
  EXPECT_NE(parse_status(other.body).id(), parse_status(by_content_1.body).id());
  for (const HttpReply* r : {&first, &by_content_1, &other}) EXPECT_EQ(wait_finished(d, parse_status(r->body).id()).state(), JobStatus::CONVERGED);
}

// A client's Idempotency-Key and the daemon's own content key live apart: a key written in the
// content key's form ("sha256:<hex>" of another submission's scene and settings) names only the
// job it came with, and cannot capture that later keyless submission (it once replayed the
// attacker's job, with its settings, to the victim).
TEST_F(ServiceTest, AClientKeyCannotCaptureAnotherSubmissionsContentKey) {
  Daemon& d = start();
  const std::string scene = read_file(kCornell);
  const std::string attacker_query = kQuickQuery + "&solver.subdisks=3";
  const HttpReply probe = submit(d, attacker_query, scene);
  ASSERT_EQ(probe.status, 202u) << probe.body;
  const std::string scene_sha = parse_status(probe.body).scene_sha256();
  // The victim's content key: kQuickQuery's settings, sorted, at priority 0.
  const std::string victims_key = service::JobService::content_key(
      scene_sha, 0, {"lightmap.resolution=48", "solver.patch_size=4", "solver.stop_residual=0.01"});
  const HttpReply attack = submit(d, attacker_query + "&priority=1", scene, {{"Idempotency-Key", victims_key}});
  ASSERT_EQ(attack.status, 202u) << attack.body;
  const HttpReply victim = submit(d, kQuickQuery, scene);
  EXPECT_EQ(victim.status, 202u) << "the keyless submission was answered with another job";
  EXPECT_NE(parse_status(victim.body).id(), parse_status(attack.body).id());
  EXPECT_EQ(parse_status(victim.body).spec().settings().count("solver.subdisks"), 0u);
  // The attacker's key still names the attacker's own job.
  const HttpReply again = submit(d, attacker_query + "&priority=1", scene, {{"Idempotency-Key", victims_key}});
  EXPECT_EQ(again.status, 200u);
  EXPECT_EQ(parse_status(again.body).id(), parse_status(attack.body).id());
  // And the victim's content key is the victim's: a second keyless submission replays it.
  const HttpReply victim_again = submit(d, kQuickQuery, scene);
  EXPECT_EQ(victim_again.status, 200u);
  EXPECT_EQ(parse_status(victim_again.body).id(), parse_status(victim.body).id());
  for (const HttpReply* r : {&probe, &attack, &victim}) wait_finished(d, parse_status(r->body).id());
}

// A job during whose bake the daemon dies is baked again at the next start, but only until it
// has ended the daemon --max-attempts times: then it is FAILED ("crashed") and stays so. A
// drain (SIGTERM), which re-queues the job itself, is not counted.
TEST_F(ServiceTest, AJobTheDaemonKeepsDyingDuringEndsFailed) {
  const std::string slow = "lightmap.resolution=48&solver.patch_size=2&solver.stop_residual=0.005";
  const std::vector<std::string> args = {"--max-attempts", "2"};
  std::string doomed;
  unsigned short port = 0;
  const auto until_running = [&](const Daemon& d) {
    return wait_until(d, doomed, [](const JobStatus& s) { return s.state() == JobStatus::RUNNING && s.iteration() >= 1; });
  };
  {
    Daemon& d = start(args);
    port = d.port();
    doomed = submit_ok(d, slow, "doomed");
    until_running(d);
    EXPECT_EQ(d.stop(SIGKILL), 128 + SIGKILL);
  }
  {
    Daemon& d = start(args, port);
    EXPECT_EQ(until_running(d).crashed_attempts(), 1);
    EXPECT_EQ(d.stop(SIGTERM), 0) << "a drain";
  }
  {
    Daemon& d = start(args, port);
    const JobStatus st = until_running(d);
    EXPECT_EQ(st.crashed_attempts(), 1) << "the drain was counted as a crash";
    EXPECT_EQ(st.attempts(), 3);
    EXPECT_EQ(d.stop(SIGKILL), 128 + SIGKILL);
  }
  Daemon& d = start(args, port);
  const JobStatus st = status_of(d, doomed);
  EXPECT_EQ(st.state(), JobStatus::FAILED);
  EXPECT_EQ(st.error().code(), "crashed");
  EXPECT_NE(st.error().message().find("--max-attempts 2"), std::string::npos) << st.error().message();
  EXPECT_EQ(st.crashed_attempts(), 2);
  EXPECT_EQ(st.attempts(), 3) << "not started again";
  // The daemon goes on serving: a new job bakes.
  EXPECT_EQ(wait_finished(d, submit_ok(d, kQuickQuery)).state(), JobStatus::CONVERGED);
  EXPECT_EQ(status_of(d, doomed).state(), JobStatus::FAILED);
}

// Submissions are read on a thread of their own (--setup-threads): with one network thread, the
// daemon answers /metrics while it reads a large scene (radbake_submissions_pending 1 is seen),
// refuses a submission beyond --max-pending-submissions with 503 busy meanwhile, and then accepts
// the large one as before.
TEST_F(ServiceTest, ALargeSceneIsReadOffTheNetworkThread) {
  Daemon& d = start({"--threads", "1", "--setup-threads", "1", "--max-pending-submissions", "1"});
  SceneBuilder builder;
  builder.add_quad({0, 0, 0}, {10, 0, 0}, {0, 0, 10}, builder.add_material({}), 400);  // 320k triangles
  const std::vector<std::uint8_t> glb = builder.glb();
  const std::string scene(glb.begin(), glb.end());
  std::atomic<bool> answered{false};
  HttpReply reply;
  std::thread submitter([&] {
    reply = submit(d, "lightmap.resolution=16", scene);
    answered = true;
  });
  bool seen_reading = false;
  while (!answered) {
    if (http_request(d.port(), "GET", "/metrics").body.find("\nradbake_submissions_pending 1\n") != std::string::npos && !seen_reading) {
      seen_reading = true;
      const bool still_reading = !answered;  // (it takes ~1 s; this request a few ms)
      const HttpReply busy = submit(d, kQuickQuery, read_file(kCornell));
      if (still_reading) {
        EXPECT_EQ(busy.status, 503u) << busy.body;
        EXPECT_EQ(parse_error(busy).error().code(), "busy");
        EXPECT_EQ(busy.headers.count("retry-after"), 1u);
      }
    }
    std::this_thread::sleep_for(1ms);
  }
  submitter.join();
  ASSERT_EQ(reply.status, 202u) << reply.body;
  EXPECT_TRUE(seen_reading) << "the network thread answered nothing while the scene was read";
  EXPECT_NE(http_request(d.port(), "GET", "/metrics").body.find("\nradbake_submissions_pending 0\n"), std::string::npos);
  http_request(d.port(), "DELETE", "/v1/jobs/" + parse_status(reply.body).id());
}

// A small tmpfs as the data disk (the tests run as root; elsewhere this one is skipped).
class SmallDisk {
 public:
  SmallDisk(const std::filesystem::path& at, const std::string& size) : path_(at) {
    std::filesystem::create_directories(at);
    mounted_ = ::mount("tmpfs", at.c_str(), "tmpfs", 0, ("size=" + size).c_str()) == 0;
  }
  ~SmallDisk() {
    if (mounted_) ::umount2(path_.c_str(), MNT_DETACH);
  }
  bool mounted() const { return mounted_; }
  // Writes until the disk refuses: nothing more fits.
  void fill() const {
    std::ofstream out(path_ / "filler", std::ios::binary | std::ios::app);
    const std::string block(64 * 1024, 'x');
    while (out.write(block.data(), static_cast<std::streamsize>(block.size()))) out.flush();
  }
  void empty() const { std::filesystem::remove(path_ / "filler"); }

 private:
  std::filesystem::path path_;
  bool mounted_ = false;
};

// A full data disk fails what needs it and nothing else: a submission is answered 507
// disk_full (with no server path in the message), a running bake whose results cannot be
// written ends FAILED disk_full, and the daemon keeps serving, starts on a full disk, and takes
// jobs again once there is room.
TEST_F(ServiceTest, AFullDiskFailsTheJobNotTheDaemon) {
  // The data directory is the small disk itself (the daemon's logs go beside it, not on it).
  const std::filesystem::path data = data_.path() / "small";
  const SmallDisk disk(data, "6m");
  if (!disk.mounted()) GTEST_SKIP() << "mounting a tmpfs needs root: " << std::strerror(errno);
  unsigned short port = 0;
  std::string doomed;
  {
    owned_.push_back(std::make_unique<Daemon>(data));
    Daemon& d = *owned_.back();
    daemons_.push_back(&d);
    port = d.port();
    disk.fill();
    const HttpReply refused = submit(d, kQuickQuery, read_file(kCornell));
    EXPECT_EQ(refused.status, 507u) << refused.body;
    EXPECT_EQ(parse_error(refused).error().code(), "disk_full");
    EXPECT_EQ(refused.body.find(data.string()), std::string::npos) << "the server's path in an answer: " << refused.body;
    EXPECT_EQ(http_request(d.port(), "GET", "/livez").status, 200u);
    disk.empty();
    doomed = submit_ok(d, "lightmap.resolution=48&solver.patch_size=2&solver.stop_residual=0.005");
    wait_until(d, doomed, [](const JobStatus& st) { return st.state() == JobStatus::RUNNING && st.iteration() >= 1; });
    disk.fill();
    const JobStatus st = wait_finished(d, doomed);
    EXPECT_EQ(st.state(), JobStatus::FAILED);
    EXPECT_EQ(st.error().code(), "disk_full") << st.error().message();
    EXPECT_EQ(st.error().message().find(data.string()), std::string::npos) << "the server's path in a job's error: " << st.error().message();
    EXPECT_EQ(http_request(d.port(), "GET", "/livez").status, 200u) << "the daemon keeps serving";
    EXPECT_EQ(http_request(d.port(), "GET", "/v1/jobs").status, 200u);
    EXPECT_EQ(d.stop(SIGKILL), 128 + SIGKILL);
  }
  // Started again on the full disk: it comes up and answers.
  owned_.push_back(std::make_unique<Daemon>(data, std::vector<std::string>{}, port));
  Daemon& d = *owned_.back();
  daemons_.push_back(&d);
  EXPECT_EQ(http_request(d.port(), "GET", "/livez").status, 200u);
  EXPECT_EQ(http_request(d.port(), "GET", "/v1/jobs/" + doomed).status, 200u);
  disk.empty();
  EXPECT_EQ(wait_finished(d, submit_ok(d, kQuickQuery)).state(), JobStatus::CONVERGED) << "room again: jobs bake";
}

// Issue 19: a 200 MB upload was held in memory several times over. A submission's body goes to a
// file under --data-dir/uploads as it arrives, is read from there mapped, and the file is gone once
// the submission is answered, or once its client has gone.
TEST_F(ServiceTest, AnUploadGoesToDiskAsItArrivesAndIsGoneOnceAnswered) {
  Daemon& d = start();
  const std::string scene = read_file(kCornell);
  const fs::path uploads = data_.path() / "data" / "uploads";
  auto part_sizes = [&] {
    std::vector<std::uintmax_t> sizes;
    std::error_code ec;
    for (const auto& entry : fs::directory_iterator(uploads, ec)) sizes.push_back(entry.file_size());
    return sizes;
  };
  auto wait_for = [](const std::function<bool()>& done) {
    for (int i = 0; i < 200; ++i, std::this_thread::sleep_for(50ms))
      if (done()) return true;
    return false;
  };
  const std::string header = "POST /v1/jobs?" + kQuickQuery + " HTTP/1.1\r\nHost: 127.0.0.1\r\nContent-Type: model/gltf-binary\r\n" +
                             "Content-Length: " + std::to_string(scene.size()) + "\r\n\r\n";
  const std::size_t half = scene.size() / 2;
  {
    const int fd = connect_loopback(d.port());
    const std::string first = header + scene.substr(0, half);
    ASSERT_EQ(::send(fd, first.data(), first.size(), 0), static_cast<ssize_t>(first.size()));
    EXPECT_TRUE(wait_for([&] { return part_sizes() == std::vector<std::uintmax_t>{half}; })) << "half the body on disk";
    const std::string rest = scene.substr(half);
    ASSERT_EQ(::send(fd, rest.data(), rest.size(), 0), static_cast<ssize_t>(rest.size()));
    std::string answer;
    char chunk[4096];
    timeval timeout{.tv_sec = 30, .tv_usec = 0};
    ::setsockopt(fd, SOL_SOCKET, SO_RCVTIMEO, &timeout, sizeof timeout);
    while (answer.find("\"links\"") == std::string::npos) {
      const ssize_t n = ::recv(fd, chunk, sizeof chunk, 0);
      if (n <= 0) break;
      answer.append(chunk, static_cast<std::size_t>(n));
    }
    ::close(fd);
    ASSERT_TRUE(answer.starts_with("HTTP/1.1 202")) << answer;
    const std::string id = parse_status(answer.substr(answer.find("\r\n\r\n") + 4)).id();
    EXPECT_TRUE(wait_for([&] { return part_sizes().empty(); })) << "the upload's file removed once answered";
    EXPECT_EQ(wait_finished(d, id).state(), JobStatus::CONVERGED) << "baked from the copy the store made";
  }
  {
    const int fd = connect_loopback(d.port());
    const std::string first = header + scene.substr(0, half);
    ASSERT_EQ(::send(fd, first.data(), first.size(), 0), static_cast<ssize_t>(first.size()));
    EXPECT_TRUE(wait_for([&] { return part_sizes().size() == 1; }));
    ::close(fd);
    EXPECT_TRUE(wait_for([&] { return part_sizes().empty(); })) << "a client gone mid-upload leaves nothing";
  }
  EXPECT_EQ(http_request(d.port(), "GET", "/livez").status, 200u);
}

TEST_F(ServiceTest, KillNineLosesNoJob) {
  std::string done, running, queued_1, queued_2, done_bytes;
  unsigned short port = 0;
  {
    Daemon& d = start();
    port = d.port();
    done = submit_ok(d, kQuickQuery, "done");
    ASSERT_EQ(wait_finished(d, done).state(), JobStatus::CONVERGED);
    done_bytes = http_request(d.port(), "GET", "/v1/jobs/" + done + "/result/irradiance.exr").body;
    running = submit_ok(d, "lightmap.resolution=48&solver.patch_size=2&solver.stop_residual=0.005", "running");
    queued_1 = submit_ok(d, kQuickQuery, "queued-1");
    queued_2 = submit_ok(d, kQuickQuery, "queued-2");
    wait_until(d, running, [](const JobStatus& s) { return s.state() == JobStatus::RUNNING && s.iteration() >= 1; });
    EXPECT_EQ(d.stop(SIGKILL), 128 + SIGKILL);
  }
  Daemon& d = start({}, port);
  EXPECT_EQ(status_of(d, done).state(), JobStatus::CONVERGED);
  EXPECT_EQ(http_request(d.port(), "GET", "/v1/jobs/" + done + "/result/irradiance.exr").body, done_bytes) << "finished results intact";
  for (const std::string& id : {running, queued_1, queued_2}) {
    const JobStatus st = wait_finished(d, id);
    EXPECT_EQ(st.state(), JobStatus::CONVERGED) << id;
    EXPECT_EQ(http_request(d.port(), "GET", "/v1/jobs/" + id + "/result/scene.glb").status, 200u);
  }
  EXPECT_EQ(status_of(d, running).attempts(), 2) << "the interrupted bake ran again";
  EXPECT_EQ(status_of(d, queued_1).attempts(), 1);
}

TEST_F(ServiceTest, SigtermDrainsAndRequeuesTheRunningBake) {
  std::string running;
  unsigned short port = 0;
  {
    Daemon& d = start();
    port = d.port();
    running = submit_ok(d, "lightmap.resolution=48&solver.patch_size=2&solver.stop_residual=0.005");
    wait_until(d, running, [](const JobStatus& s) { return s.state() == JobStatus::RUNNING && s.iteration() >= 1; });
    EXPECT_EQ(d.stop(SIGTERM), 0) << d.stderr_text();
  }
  const std::string saved = read_file(data_.path() / "data" / "jobs" / running / "status.json");
  EXPECT_EQ(parse_status(saved).state(), JobStatus::QUEUED) << saved;
  EXPECT_TRUE(fs::exists(data_.path() / "data" / "jobs" / running / "checkpoint.bin")) << "the drain saved where it was";
  Daemon& d = start({}, port);
  const JobStatus st = wait_finished(d, running);
  EXPECT_EQ(st.state(), JobStatus::CONVERGED);
  EXPECT_EQ(st.attempts(), 2);
  EXPECT_EQ(st.crashed_attempts(), 0);
  const auto report = nlohmann::json::parse(http_request(d.port(), "GET", "/v1/jobs/" + running + "/result/report.json").body);
  EXPECT_EQ(report["resumed"]["times"], 1) << "the drained bake went on from its checkpoint";
  EXPECT_GE(report["resumed"]["from_iteration"].get<int>(), 1);
}

// kill -9 after a checkpoint past half the bake: the next start resumes from it (report.json
// says from which iteration) and ends with exactly the answer of the same job baked without a
// break, in as many shots; the finished job keeps no checkpoint.
TEST_F(ServiceTest, AKilledBakeResumesFromItsCheckpointWithTheSameAnswer) {
  const std::string query = "lightmap.resolution=48&solver.patch_size=2&solver.stop_residual=0.002&solver.checkpoint_s=0.05";
  unsigned short port = 0;
  std::string straight, killed;
  JobStatus whole;
  {
    Daemon& d = start();
    port = d.port();
    straight = submit_ok(d, query, "straight");
    whole = wait_finished(d, straight);
    ASSERT_EQ(whole.state(), JobStatus::CONVERGED);
    ASSERT_GE(whole.iteration(), 20) << "too short a bake to stop past half way";
    killed = submit_ok(d, query, "killed");
    const fs::path file = data_.path() / "data" / "jobs" / killed / "checkpoint.bin";
    wait_until(d, killed, [&](const JobStatus& s) { return s.state() == JobStatus::RUNNING && s.iteration() >= whole.iteration() * 6 / 10; });
    // A checkpoint written after that point: past half the bake.
    const auto reached = fs::file_time_type::clock::now();
    const auto deadline = std::chrono::steady_clock::now() + 60s;
    std::error_code ec;
    while (!(fs::exists(file, ec) && fs::last_write_time(file, ec) > reached) && std::chrono::steady_clock::now() < deadline)
      std::this_thread::sleep_for(5ms);
    ASSERT_TRUE(fs::exists(file, ec) && fs::last_write_time(file, ec) > reached) << "no checkpoint after iteration " << whole.iteration() * 6 / 10;
    EXPECT_EQ(d.stop(SIGKILL), 128 + SIGKILL);
  }
  Daemon& d = start({}, port);
  const JobStatus st = wait_finished(d, killed);
  EXPECT_EQ(st.state(), JobStatus::CONVERGED);
  EXPECT_EQ(st.crashed_attempts(), 1);
  EXPECT_EQ(st.iteration(), whole.iteration());
  EXPECT_EQ(st.shots(), whole.shots());
  const auto report_of = [&](const std::string& id) {
    return nlohmann::json::parse(http_request(d.port(), "GET", "/v1/jobs/" + id + "/result/report.json").body);
  };
  const auto report = report_of(killed);
  EXPECT_EQ(report["resumed"]["times"], 1);
  EXPECT_GE(report["resumed"]["from_iteration"].get<int>(), whole.iteration() / 2) << report["resumed"];
  EXPECT_EQ(report_of(straight)["resumed"]["times"], 0);
  EXPECT_EQ(report["energy_w"], report_of(straight)["energy_w"]);
  int resolution = 0;
  const fs::path jobs = data_.path() / "data" / "jobs";
  EXPECT_EQ(read_exr(jobs / killed / "results" / "irradiance.exr", &resolution),
            read_exr(jobs / straight / "results" / "irradiance.exr", &resolution))
      << "the resumed bake's answer differs from the uninterrupted one";
  EXPECT_FALSE(fs::exists(jobs / killed / "checkpoint.bin")) << "a finished job keeps no checkpoint";
}

// The bake does not wait for a subscriber that never reads: the same bake (a fixed number of
// iterations) takes about as long with one as without, and the subscriber is cut off or its
// frames coalesced. A ratio within one run, with a wide margin: a 2-core machine is noisy. ctest
// runs it on its own (RUN_SERIAL, tests/CMakeLists.txt), so no other test's load falls on one bake
// and not the other.
TEST_F(ServiceTest, StalledSubscriberDoesNotSlowTheBake) {
  if (!std::getenv("RADBAKE_TIMING_TEST")) GTEST_SKIP() << "ctest runs it alone, as ServiceTimingTest";
  // 128 KiB frames at 30 Hz fill the socket buffers, then 8 KiB of progress events (~30
  // iterations) is as far behind as the subscriber may fall.
  Daemon& d = start({"--ws-max-pending-kb", "8"});
  const std::string fixed = "lightmap.resolution=128&solver.patch_size=4&solver.stop_residual=1e-12&solver.max_iterations=60";
  const std::string alone = submit_ok(d, fixed, "alone");
  const JobStatus alone_done = wait_finished(d, alone);
  ASSERT_EQ(alone_done.state(), JobStatus::STOPPED);
  const std::string watched = submit_ok(d, fixed, "watched");
  StalledSubscriber stalled(d.port(), "/v1/jobs/" + watched + "/events?preview=half&preview_hz=30&preview_size=1024");
  const JobStatus watched_done = wait_finished(d, watched);
  ASSERT_EQ(watched_done.state(), JobStatus::STOPPED);
  EXPECT_EQ(watched_done.iteration(), alone_done.iteration());
  std::cout << "bake alone " << alone_done.elapsed_s() << " s, with a stalled subscriber " << watched_done.elapsed_s() << " s\n";
  EXPECT_LT(watched_done.elapsed_s(), 1.5 * alone_done.elapsed_s())
      << "alone " << alone_done.elapsed_s() << " s, with a stalled subscriber " << watched_done.elapsed_s() << " s";
  const std::string metrics = http_request(d.port(), "GET", "/metrics").body;
  auto value = [&](const std::string& name) {
    const std::size_t at = metrics.find("\n" + name + " ");
    return at == std::string::npos ? -1.0 : std::stod(metrics.substr(at + name.size() + 2));
  };
  std::cout << "frames dropped " << value("radbake_preview_frames_dropped_total") << ", subscribers closed as too slow "
            << value("radbake_websocket_closed_slow_total") << "\n";
  EXPECT_GE(value("radbake_preview_frames_dropped_total") + value("radbake_websocket_closed_slow_total"), 1) << metrics;
}

// A subscriber that falls too far behind is told so: once it reads again it gets what was
// already on its way and then a close with 1008 (policy violation), while the bake goes on.
TEST_F(ServiceTest, ASlowSubscriberIsClosedWith1008) {
  Daemon& d = start({"--ws-max-pending-kb", "1"});
  // A 256^2 atlas: each half-float preview is 512 KiB, so a few fill the kernel's socket buffers
  // even from a sanitizer build's slow iterations.
  const std::string id = submit_ok(d, "lightmap.resolution=256&solver.stop_residual=1e-12&solver.max_iterations=100000000");
  wait_until(d, id, [](const JobStatus& s) { return s.state() == JobStatus::RUNNING && s.iteration() > 0; });
  // Half-float previews at 30 Hz fill the kernel's socket buffers (the small window keeps the
  // client's small); then 1 KiB of events piles up in the daemon and it decides to close.
  WebSocketClient slow(d.port(), "/v1/jobs/" + id + "/events?preview=half&preview_hz=30&preview_size=1024", 4096);
  auto closed_as_slow = [&] {
    const std::string metrics = http_request(d.port(), "GET", "/metrics").body;
    const std::string name = "\nradbake_websocket_closed_slow_total ";
    const std::size_t at = metrics.find(name);
    return at != std::string::npos && std::stod(metrics.substr(at + name.size())) >= 1;
  };
  // Not reading until then; the daemon drops the connection if the close frame has not gone out
  // 5 s after that, so reading starts at once.
  const auto deadline = std::chrono::steady_clock::now() + 180s;
  while (!closed_as_slow() && std::chrono::steady_clock::now() < deadline) std::this_thread::sleep_for(20ms);
  ASSERT_TRUE(closed_as_slow()) << "the daemon never found the subscriber too slow";
  std::size_t messages = 0;
  while (slow.read(10s)) ++messages;
  EXPECT_EQ(slow.close_code(), 1008) << "after " << messages << " messages";
  EXPECT_GT(messages, 0u);
  const JobStatus still = status_of(d, id);
  EXPECT_EQ(still.state(), JobStatus::RUNNING) << "the bake goes on without its subscriber";
  EXPECT_EQ(http_request(d.port(), "DELETE", "/v1/jobs/" + id).status, 202u);
}

TEST_F(ServiceTest, BadRequestsGetTheirStatusAndTheDaemonKeepsServing) {
  Daemon& d = start({"--max-body-mb", "1"});
  const std::string scene = read_file(kCornell);
  const std::string good = submit_ok(d, kQuickQuery);
  auto expect_error = [&](const HttpReply& reply, unsigned status, const std::string& code, const std::string& field = {}) {
    EXPECT_EQ(reply.status, status) << reply.body;
    const v1::ErrorResponse error = parse_error(reply);
    EXPECT_EQ(error.error().code(), code) << reply.body;
    EXPECT_FALSE(error.error().message().empty());
    if (!field.empty()) {
      EXPECT_EQ(error.error().field(), field) << reply.body;
    }
    EXPECT_EQ(http_request(d.port(), "GET", "/livez").status, 200u) << "the daemon keeps serving";
  };
  expect_error(submit(d, "", std::string(2u << 20, 'x')), 413, "body_too_large");
  expect_error(submit(d, "", "certainly not a GLB"), 422, "bad_scene", "scene");
  expect_error(submit(d, "", scene.substr(0, scene.size() / 2)), 422, "bad_scene", "scene");
  expect_error(submit(d, "solver.patch_size=0", scene), 422, "bad_settings", "solver.patch_size");
  expect_error(submit(d, "no.such.setting=1", scene), 422, "bad_settings", "no.such.setting");
  expect_error(submit(d, "gpu.device=no-such-device", scene), 422, "bad_settings", "gpu.device");
  // A job may not name a file on the daemon's machine.
  expect_error(submit(d, "environment.map=/etc/sky.exr", scene), 422, "bad_settings", "environment.map");
  expect_error(submit(d, "priority=many", scene), 400, "bad_request", "priority");
  expect_error(submit(d, "", ""), 400, "bad_request");
  expect_error(http_request(d.port(), "POST", "/v1/jobs", "x", {{"Content-Type", "multipart/form-data; boundary=b"}}), 400, "bad_request");
  expect_error(http_request(d.port(), "POST", "/v1/jobs", "--b\r\nContent-Disposition: form-data; name=\"spec\"\r\n\r\n{\"bogus\": 1}\r\n--b--\r\n",
                            {{"Content-Type", "multipart/form-data; boundary=b"}}),
               400, "bad_request", "spec");
  expect_error(http_request(d.port(), "POST", "/v1/jobs", "{}", {{"Content-Type", "application/json"}}), 415, "unsupported_media_type");
  expect_error(http_request(d.port(), "GET", "/v1/jobs/j-0000"), 404, "not_found");
  expect_error(http_request(d.port(), "PUT", "/v1/jobs"), 405, "method_not_allowed");
  expect_error(http_request(d.port(), "GET", "/v1/jobs?page_size=0"), 400, "bad_request", "page_size");
  ASSERT_EQ(wait_finished(d, good).state(), JobStatus::CONVERGED);
  for (const std::string& target : {"/v1/jobs/" + good + "/result/../spec.json", "/v1/jobs/" + good + "/result/..%2Fspec.json",
                                    "/v1/jobs/" + good + "/result/%2e%2e%2f%2e%2e%2f" + good + "%2fspec.json",
                                    "/v1/jobs/..%2F" + good + "/result/preview.png", "/v1/jobs/" + good + "/result/results"}) {
    const HttpReply reply = http_request(d.port(), "GET", target);
    expect_error(reply, 404, "not_found");
    EXPECT_EQ(reply.body.find("idempotency_key"), std::string::npos) << target;
  }
  EXPECT_EQ(http_request(d.port(), "GET", "/v1/jobs/" + good + "/result/preview.png").status, 200u);
  EXPECT_EQ(http_request(d.port(), "GET", "/readyz").status, 200u);
}

TEST_F(ServiceTest, ServesThePageAndTheLayoutForIt) {
  // The page's files by name from --web-dir, and nothing outside it.
  TempDir root("radbake-web");
  const fs::path page = root.path() / "page";
  fs::create_directory(page);
  write_file(page / "index.html", "<!doctype html><title>radbake</title>");
  write_file(page / "app.js", "console.log('radbake');");
  write_file(root.path() / "outside.js", "secret");
  Daemon& d = start({"--web-dir", page.string()});
  const HttpReply index = http_request(d.port(), "GET", "/");
  EXPECT_EQ(index.status, 200u);
  EXPECT_EQ(index.body, "<!doctype html><title>radbake</title>");
  EXPECT_EQ(index.headers.at("content-type"), "text/html; charset=utf-8");
  const HttpReply app = http_request(d.port(), "GET", "/app.js");
  EXPECT_EQ(app.status, 200u);
  EXPECT_EQ(app.headers.at("content-type"), "text/javascript; charset=utf-8");
  for (const char* target : {"/missing.js", "/..%2Foutside.js", "/%2e%2e/outside.js", "/.hidden", "/v1"})
    EXPECT_EQ(http_request(d.port(), "GET", target).status, 404u) << target;
  EXPECT_EQ(http_request(d.port(), "POST", "/app.js", "x").status, 405u);

  // The layout: geometry and lightmap UVs, from when the bake has its atlas until after it ends.
  EXPECT_EQ(http_request(d.port(), "GET", "/v1/jobs/j-0000/layout.glb").status, 404u);
  const std::string id = submit_ok(d, kQuickQuery);
  const JobStatus done = wait_finished(d, id);
  ASSERT_EQ(done.state(), JobStatus::CONVERGED);
  EXPECT_EQ(done.links().layout(), "/v1/jobs/" + id + "/layout.glb");
  const HttpReply layout = http_request(d.port(), "GET", done.links().layout());
  ASSERT_EQ(layout.status, 200u) << layout.body;
  EXPECT_EQ(layout.headers.at("content-type"), "model/gltf-binary");
  ASSERT_GT(layout.body.size(), 20u);
  EXPECT_EQ(layout.body.substr(0, 4), "glTF");
  std::uint32_t json_length = 0;
  std::memcpy(&json_length, layout.body.data() + 12, 4);
  const std::string json = layout.body.substr(20, json_length);
  EXPECT_NE(json.find("TEXCOORD_1"), std::string::npos) << json;
  EXPECT_EQ(json.find("MOZ_lightmap"), std::string::npos) << "the layout carries no lightmap";

  // Without a page, / says why and the API is unchanged.
  Daemon& bare = start({"--web-dir", ""});
  const HttpReply none = http_request(bare.port(), "GET", "/");
  EXPECT_EQ(none.status, 404u);
  EXPECT_NE(none.body.find("no web page here"), std::string::npos) << none.body;
  EXPECT_EQ(http_request(bare.port(), "GET", "/v1/jobs").status, 200u);
}

TEST_F(ServiceTest, FullQueueIsA429WithRetryAfter) {
  Daemon& d = start({"--max-queue", "1"});
  const std::string running = submit_ok(d, kEndlessQuery, "endless");
  wait_until(d, running, [](const JobStatus& s) { return s.state() == JobStatus::RUNNING; });
  submit_ok(d, kQuickQuery, "waits");
  const HttpReply full = submit(d, kQuickQuery, read_file(kCornell), {{"Idempotency-Key", "one-too-many"}});
  EXPECT_EQ(full.status, 429u) << full.body;
  EXPECT_EQ(parse_error(full).error().code(), "queue_full");
  EXPECT_GT(std::stoi(full.headers.at("retry-after")), 0);
  // The client retries a 429 with the same key until its budget runs out, then exits 5.
  const CommandResult client = run_client(d.url(), {"submit", kCornell.string()}, {{"RADBAKE_RETRY_SECONDS", "1"}});
  EXPECT_EQ(client.exit_code, 5) << client.err;
  EXPECT_EQ(http_request(d.port(), "DELETE", "/v1/jobs/" + running).status, 202u);
}

// Without a GPU context the daemon is alive but not ready, refuses vulkan bakes with 503, and
// still runs reference bakes.
TEST_F(ServiceTest, NoGpuContextMeansNotReadyButReferenceBakesRun) {
  Daemon& d = start({"--device", "no-such-gpu"});
  EXPECT_EQ(http_request(d.port(), "GET", "/livez").status, 200u);
  const HttpReply ready = http_request(d.port(), "GET", "/readyz");
  EXPECT_EQ(ready.status, 503u);
  EXPECT_EQ(parse_error(ready).error().code(), "no_gpu");
  EXPECT_NE(parse_error(ready).error().message().find("no-such-gpu"), std::string::npos) << ready.body;
  const HttpReply vulkan = submit(d, kQuickQuery, read_file(kCornell));
  EXPECT_EQ(vulkan.status, 503u) << vulkan.body;
  EXPECT_TRUE(vulkan.headers.count("retry-after"));
  const std::string id = submit_ok(d, "lightmap.resolution=24&solver.stop_residual=0.05&solver.backend=reference");
  EXPECT_EQ(wait_finished(d, id).state(), JobStatus::CONVERGED);
}

// Issue 19 item 6: `radbake watch` (and `submit --wait`) whose daemon goes away reconnects with
// a backoff, then gives up with exit 5 once the retry budget is spent, saying why.
TEST_F(ServiceTest, AWatchWhoseDaemonDiesGivesUpWithExitFive) {
  Daemon& d = start();
  const std::string id = submit_ok(d, "lightmap.resolution=48&solver.stop_residual=1e-9&solver.max_seconds=120");
  wait_until(d, id, [](const JobStatus& s) { return s.state() == JobStatus::RUNNING && s.iteration() >= 1; });
  auto watch = std::async(std::launch::async, [&] { return run_client(d.url(), {"watch", id}, {{"RADBAKE_RETRY_SECONDS", "2"}}); });
  std::this_thread::sleep_for(1500ms);  // the client is following the stream
  EXPECT_EQ(d.stop(SIGKILL), 128 + SIGKILL);
  const CommandResult given_up = watch.get();
  EXPECT_EQ(given_up.exit_code, 5) << given_up.err;
  EXPECT_NE(given_up.err.find("giving up"), std::string::npos) << given_up.err;
}

// `request` sent as it is on a fresh connection; everything the daemon sends until it closes
// the connection. `closed` is false when it kept the connection open for 10 s instead.
struct RawExchange {
  std::string bytes;
  bool closed = false;
};
RawExchange raw_exchange(unsigned short port, const std::string& request) {
  const int fd = connect_loopback(port);
  timeval timeout{.tv_sec = 10, .tv_usec = 0};
  ::setsockopt(fd, SOL_SOCKET, SO_RCVTIMEO, &timeout, sizeof timeout);
  RawExchange out;
  if (::send(fd, request.data(), request.size(), 0) == static_cast<ssize_t>(request.size())) {
    char chunk[65536];
    for (;;) {
      const ssize_t n = ::recv(fd, chunk, sizeof chunk, 0);
      if (n > 0) out.bytes.append(chunk, static_cast<std::size_t>(n));
      if (n == 0) out.closed = true;
      if (n <= 0) break;
    }
  }
  ::close(fd);
  return out;
}

// Issue 19: file responses ignored `Connection: close` and HTTP/1.0 (the connection stayed open),
// HEAD sent the body, and a truncated result was served with 200. Now they answer as the request
// asks, and a result whose size or SHA-256 is not the one written is refused.
TEST_F(ServiceTest, FileResponsesHonourHttp10CloseAndHeadAndAreChecked) {
  Daemon& d = start();
  const std::string id = submit_ok(d, kQuickQuery);
  ASSERT_EQ(wait_finished(d, id).state(), JobStatus::CONVERGED);
  const std::string target = "/v1/jobs/" + id + "/result/report.json";
  const std::string report = http_request(d.port(), "GET", target).body;
  ASSERT_FALSE(report.empty());
  const std::string length = "Content-Length: " + std::to_string(report.size()) + "\r\n";

  const RawExchange http10 = raw_exchange(d.port(), "GET " + target + " HTTP/1.0\r\n\r\n");
  EXPECT_TRUE(http10.closed) << "an HTTP/1.0 request without keep-alive left open";
  EXPECT_TRUE(http10.bytes.starts_with("HTTP/1.0 200")) << http10.bytes.substr(0, 200);
  EXPECT_TRUE(http10.bytes.ends_with("\r\n\r\n" + report)) << "the whole file, then the end";

  const RawExchange close = raw_exchange(d.port(), "GET " + target + " HTTP/1.1\r\nHost: 127.0.0.1\r\nConnection: close\r\n\r\n");
  EXPECT_TRUE(close.closed) << "Connection: close left open";
  EXPECT_NE(close.bytes.find(length), std::string::npos) << close.bytes.substr(0, 300);

  const RawExchange head = raw_exchange(d.port(), "HEAD " + target + " HTTP/1.1\r\nHost: 127.0.0.1\r\nConnection: close\r\n\r\n");
  EXPECT_TRUE(head.bytes.starts_with("HTTP/1.1 200")) << head.bytes.substr(0, 200);
  EXPECT_NE(head.bytes.find(length), std::string::npos) << "the GET's length: " << head.bytes;
  EXPECT_TRUE(head.bytes.ends_with("\r\n\r\n")) << "HEAD sent a body: " << head.bytes.size() << " bytes";

  // A result truncated on disk after it was written (was: served with 200) is refused, naming
  // the file and not the server's path; the intact ones are still served.
  fs::resize_file(data_.path() / "data" / "jobs" / id / "results" / "report.json", report.size() / 2);
  const HttpReply damaged = http_request(d.port(), "GET", target);
  EXPECT_EQ(damaged.status, 500u) << damaged.body;
  EXPECT_EQ(parse_error(damaged).error().code(), "result_damaged");
  EXPECT_NE(damaged.body.find(id + "/report.json"), std::string::npos) << damaged.body;
  EXPECT_EQ(damaged.body.find(data_.path().string()), std::string::npos) << "the server's path: " << damaged.body;
  EXPECT_EQ(http_request(d.port(), "GET", "/v1/jobs/" + id + "/result/irradiance.exr").status, 200u);

  // One byte changed in place, the size the same (was: served, since only sizes were kept): its
  // SHA-256 no longer matches the one stored at commit. Served once first, so the check is not
  // only the first serve's.
  const std::string preview_target = "/v1/jobs/" + id + "/result/preview.png";
  const std::string preview = http_request(d.port(), "GET", preview_target).body;
  ASSERT_GT(preview.size(), 100u);
  {
    std::fstream file(data_.path() / "data" / "jobs" / id / "results" / "preview.png", std::ios::in | std::ios::out | std::ios::binary);
    file.seekp(static_cast<std::streamoff>(preview.size() / 2));
    file.put(static_cast<char>(preview[preview.size() / 2] ^ 0x55));
  }
  const HttpReply flipped = http_request(d.port(), "GET", preview_target);
  EXPECT_EQ(flipped.status, 500u) << "a corrupted result served";
  EXPECT_EQ(parse_error(flipped).error().code(), "result_damaged");
  EXPECT_NE(flipped.body.find("SHA-256"), std::string::npos) << flipped.body;
}

TEST_F(ServiceTest, ClientExitStatusGatesCi) {
  Daemon& d = start();
  // A budget that ends the bake early: "stopped", exit 4.
  const CommandResult stopped =
      run_client(d.url(), {"submit", kCornell.string(), "--wait", "--set", "lightmap.resolution=32", "--set", "solver.max_iterations=3"});
  EXPECT_EQ(stopped.exit_code, 4) << stopped.err;
  // A refused submission: exit 6 with the server's message.
  const CommandResult refused = run_client(d.url(), {"submit", kCornell.string(), "--set", "solver.patch_size=0"});
  EXPECT_EQ(refused.exit_code, 6);
  EXPECT_NE(refused.err.find("solver.patch_size"), std::string::npos) << refused.err;
  // Nobody listening: exit 5 once the retries run out.
  const CommandResult unreachable = run_client("http://127.0.0.1:1", {"status", "j-0"}, {{"RADBAKE_RETRY_SECONDS", "1"}});
  EXPECT_EQ(unreachable.exit_code, 5) << unreachable.err;
  // status / list / fetch on a finished job.
  const CommandResult submitted = run_client(d.url(), {"submit", kCornell.string(), "--set", "lightmap.resolution=32"});
  ASSERT_EQ(submitted.exit_code, 0) << submitted.err;
  std::string id = submitted.out.substr(0, submitted.out.find('\n'));
  EXPECT_EQ(run_client(d.url(), {"watch", id}).exit_code, 0);
  const CommandResult status = run_client(d.url(), {"status", id, "--json"});
  EXPECT_EQ(status.exit_code, 0);
  EXPECT_EQ(parse_status(status.out.substr(0, status.out.find('\n'))).state(), JobStatus::CONVERGED);
  const CommandResult list = run_client(d.url(), {"list", "--json"});
  EXPECT_EQ(list.exit_code, 0);
  EXPECT_NE(list.out.find(id), std::string::npos);
  TempDir out("radbake-fetch");
  EXPECT_EQ(run_client(d.url(), {"fetch", id, "--out", out.path().string()}).exit_code, 0);
  EXPECT_TRUE(fs::exists(out.path() / "irradiance.exr"));
  EXPECT_EQ(run_client(d.url(), {"status", "j-nope"}).exit_code, 6);
}

// Issue 18: with --auth-token-file every /v1 request needs a token, checked before the body is
// read; the probes stay open; a browser's event stream takes a single-use ticket instead.
TEST_F(ServiceTest, TokensGuardTheApiAndTicketsTheEventStreams) {
  const std::string token = "farm-token-0123456789abcdef", second = "kept-as-a-digest-0123456789";
  const fs::path tokens = data_.path() / "tokens";
  write_file(tokens, "# radbake API tokens\n" + token + "\nsha256:" + service::sha256_hex(second) + "\n");
  Daemon& d = start({"--auth-token-file", tokens.string()});
  const std::map<std::string, std::string> bearer = {{"Authorization", "Bearer " + token}};

  EXPECT_EQ(http_request(d.port(), "GET", "/livez").status, 200u);
  EXPECT_EQ(http_request(d.port(), "GET", "/readyz").status, 200u);
  for (const std::string target : {"/v1/jobs", "/v1/jobs/j-1", "/metrics"}) {
    const HttpReply open = http_request(d.port(), "GET", target);
    EXPECT_EQ(open.status, 401u) << target << ": " << open.body;
    EXPECT_EQ(parse_error(open).error().code(), "unauthorized") << target;
    EXPECT_EQ(open.headers.at("www-authenticate"), "Bearer realm=\"radbake\"") << target;
  }
  const HttpReply wrong = http_request(d.port(), "GET", "/v1/jobs", {}, {{"Authorization", "Bearer not-" + token}});
  EXPECT_EQ(wrong.status, 401u);
  EXPECT_NE(wrong.headers.at("www-authenticate").find("invalid_token"), std::string::npos);
  EXPECT_EQ(http_request(d.port(), "GET", "/v1/jobs", {}, bearer).status, 200u);
  EXPECT_EQ(http_request(d.port(), "GET", "/v1/jobs", {}, {{"Authorization", "bearer " + second}}).status, 200u) << "a digest line";
  EXPECT_EQ(http_request(d.port(), "GET", "/metrics", {}, bearer).status, 200u);

  // A submission without a token is refused, and made no job.
  const std::string scene = read_file(kCornell);
  const HttpReply anonymous = submit(d, kQuickQuery, scene);
  EXPECT_EQ(anonymous.status, 401u) << anonymous.body;
  EXPECT_EQ(http_request(d.port(), "GET", "/v1/jobs", {}, bearer).body.find("\"id\""), std::string::npos);
  const HttpReply accepted = submit(d, kQuickQuery, scene, bearer);
  ASSERT_EQ(accepted.status, 202u) << accepted.body;
  const std::string id = parse_status(accepted.body).id();
  EXPECT_EQ(http_request(d.port(), "DELETE", "/v1/jobs/" + id).status, 401u) << "no cancel without a token";

  // The event stream: an upgrade without credentials is refused; a ticket opens it once.
  const std::map<std::string, std::string> upgrade = {{"Connection", "Upgrade"}, {"Upgrade", "websocket"},
                                                      {"Sec-WebSocket-Key", "dGhlIHNhbXBsZSBub25jZQ=="}, {"Sec-WebSocket-Version", "13"}};
  EXPECT_EQ(http_request(d.port(), "GET", "/v1/jobs/" + id + "/events", {}, upgrade).status, 401u);
  EXPECT_EQ(http_request(d.port(), "POST", "/v1/jobs/" + id + "/tickets").status, 401u) << "a ticket needs a token";
  const HttpReply issued = http_request(d.port(), "POST", "/v1/jobs/" + id + "/tickets", {}, bearer);
  ASSERT_EQ(issued.status, 201u) << issued.body;
  v1::EventTicket ticket;
  wire::from_json(issued.body, ticket);
  EXPECT_EQ(ticket.expires_in_s(), 60);
  EXPECT_EQ(ticket.events(), "/v1/jobs/" + id + "/events?ticket=" + ticket.ticket());
  {
    WebSocketClient ws(d.port(), ticket.events() + "&preview=none");
    const auto first = ws.read();
    ASSERT_TRUE(first.has_value()) << "the ticket opened the stream";
    EXPECT_NE(first->data.find("\"status\""), std::string::npos) << first->data;
  }
  EXPECT_EQ(http_request(d.port(), "GET", ticket.events(), {}, upgrade).status, 401u) << "a ticket is good once";
  const HttpReply other = http_request(d.port(), "POST", "/v1/jobs/" + id + "/tickets", {}, bearer);
  wire::from_json(other.body, ticket);
  EXPECT_EQ(http_request(d.port(), "GET", "/v1/jobs/j-other/events?ticket=" + ticket.ticket(), {}, upgrade).status, 401u)
      << "a ticket names its job";
  EXPECT_EQ(http_request(d.port(), "GET", "/v1/jobs?ticket=" + ticket.ticket()).status, 401u) << "tickets open event streams only";

  // The client: refused without a token (exit 6, naming what to give), served with either form.
  const CommandResult refused = run_client(d.url(), {"status", id});
  EXPECT_EQ(refused.exit_code, 6) << refused.err;
  EXPECT_NE(refused.err.find("--token-file or RADBAKE_TOKEN"), std::string::npos) << refused.err;
  EXPECT_EQ(run_client(d.url(), {"watch", id}, {{"RADBAKE_TOKEN", token}}).exit_code, 0) << "the event stream with a header";
  const fs::path token_file = data_.path() / "client-token";
  write_file(token_file, token + "\n");
  const CommandResult status = run_client(d.url(), {"status", id, "--json", "--token-file", token_file.string()});
  EXPECT_EQ(status.exit_code, 0) << status.err;
  EXPECT_EQ(parse_status(status.out.substr(0, status.out.find('\n'))).state(), JobStatus::CONVERGED);
}

// Without tokens the daemon listens on loopback only, unless told the network is trusted; a token
// file that holds a guessable token, or none, is refused at start naming the line.
TEST_F(ServiceTest, NoTokensMeansLoopbackOnly) {
  const CommandResult wide = run_command({RADBAKE_SERVER_BINARY, "serve", "--listen", "0.0.0.0:0", "--data-dir", (data_.path() / "d").string()});
  EXPECT_EQ(wide.exit_code, 1);
  EXPECT_NE(wide.err.find("give --auth-token-file"), std::string::npos) << wide.err;
  const fs::path weak = data_.path() / "weak-tokens";
  write_file(weak, "# ops\nhunter2\n");
  const CommandResult short_token =
      run_command({RADBAKE_SERVER_BINARY, "serve", "--listen", "127.0.0.1:0", "--data-dir", (data_.path() / "d").string(), "--auth-token-file", weak.string()});
  EXPECT_EQ(short_token.exit_code, 1);
  EXPECT_NE(short_token.err.find(weak.string() + ":2: a token of 7 characters"), std::string::npos) << short_token.err;
}

// A self-signed certificate for 127.0.0.1 and its key, made by Debian's openssl for the test.
struct TestCertificate {
  fs::path cert, key;
  TestCertificate(const fs::path& dir, const std::string& name) : cert(dir / (name + ".pem")), key(dir / (name + ".key")) {
    const CommandResult made = run_command({"/usr/bin/openssl", "req", "-x509", "-newkey", "ec", "-pkeyopt", "ec_paramgen_curve:prime256v1",
                                            "-nodes", "-keyout", key.string(), "-out", cert.string(), "-days", "2", "-subj",
                                            "/CN=radbake test " + name, "-addext", "subjectAltName=IP:127.0.0.1,DNS:localhost"});
    if (made.exit_code != 0) throw std::runtime_error("openssl req: " + made.err);
  }
};

// Issue 18: --tls-cert/--tls-key serve https and wss; the client checks the certificate against
// --ca-file and refuses one it cannot trust without retrying; a plain client gets no answer and
// the daemon keeps serving.
TEST_F(ServiceTest, TlsCarriesTheWholeApiAndAnUntrustedCertificateIsRefused) {
  const TestCertificate daemon_cert(data_.path(), "daemon"), stranger(data_.path(), "stranger");
  const std::string token = "tls-farm-token-0123456789";
  write_file(data_.path() / "tokens", token + "\n");
  Daemon& d = start({"--tls-cert", daemon_cert.cert.string(), "--tls-key", daemon_cert.key.string(), "--auth-token-file",
                     (data_.path() / "tokens").string()});
  const std::string url = "https://127.0.0.1:" + std::to_string(d.port());
  const std::map<std::string, std::string> env = {{"RADBAKE_TOKEN", token}, {"RADBAKE_RETRY_SECONDS", "2"}};

  TempDir out("radbake-tls-fetch");
  std::vector<std::string> args = {"submit", kCornell.string(), "--out", out.path().string(), "--ca-file", daemon_cert.cert.string()};
  for (const std::string& kv : kQuickSettings) args.insert(args.end(), {"--set", kv});
  const CommandResult baked = run_client(url, args, env);
  ASSERT_EQ(baked.exit_code, 0) << "upload, wss event stream and downloads over TLS: " << baked.err;
  int resolution = 0;
  EXPECT_FALSE(read_exr(out.path() / "irradiance.exr", &resolution).empty());
  EXPECT_EQ(resolution, 48);

  const CommandResult untrusted = run_client(url, {"list"}, env);
  EXPECT_EQ(untrusted.exit_code, 5) << untrusted.err;
  EXPECT_NE(untrusted.err.find("give --ca-file"), std::string::npos) << untrusted.err;
  EXPECT_EQ(untrusted.err.find("retrying"), std::string::npos) << "a certificate is not retried: " << untrusted.err;
  const CommandResult wrong_ca = run_client(url, {"list", "--ca-file", stranger.cert.string()}, env);
  EXPECT_EQ(wrong_ca.exit_code, 5) << wrong_ca.err;
  EXPECT_NE(wrong_ca.err.find("not signed by --ca-file"), std::string::npos) << wrong_ca.err;
  const CommandResult plain_to_tls = run_client("http://127.0.0.1:" + std::to_string(d.port()), {"list"}, env);
  EXPECT_NE(plain_to_tls.exit_code, 0) << "plain HTTP to a TLS port gets no answer";
  const CommandResult tls_to_plain = run_client(start().url().replace(0, 4, "https"), {"list", "--ca-file", daemon_cert.cert.string()}, env);
  EXPECT_EQ(tls_to_plain.exit_code, 5) << tls_to_plain.err;
  EXPECT_NE(tls_to_plain.err.find("TLS handshake failed"), std::string::npos) << tls_to_plain.err;

  const CommandResult listed = run_client(url, {"list", "--ca-file", daemon_cert.cert.string()}, env);
  EXPECT_EQ(listed.exit_code, 0) << "still serving after the refused handshakes: " << listed.err;
  EXPECT_NE(listed.out.find("CONVERGED"), std::string::npos) << listed.out;

  // A key that is not the certificate's is refused at start, naming both files.
  const CommandResult mismatched = run_command({RADBAKE_SERVER_BINARY, "serve", "--listen", "127.0.0.1:0", "--data-dir",
                                                (data_.path() / "m").string(), "--tls-cert", daemon_cert.cert.string(), "--tls-key",
                                                stranger.key.string()});
  EXPECT_EQ(mismatched.exit_code, 1);
  EXPECT_NE(mismatched.err.find("is not the key of --tls-cert"), std::string::npos) << mismatched.err;
}

}  // namespace
}  // namespace radbake::test
