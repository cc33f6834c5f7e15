// The daemon's parts that need no process: request parsing, queue order, event fan-out, metrics.
#include <gtest/gtest.h>

#include "auth.h"
#include "event_hub.h"
#include "http_util.h"
#include "job_queue.h"
#include "job_service.h"
#include "metrics.h"
#include "sha256.h"
#include "wire.h"

namespace radbake::service {
namespace {

TEST(HttpUtilTest, TargetSegmentsAndQueryAreDecoded) {
  const Target t = parse_target("/v1/jobs/j%2D1/result/a%2Fb?x=1&name=two+words&flag&k=%3D");
  ASSERT_EQ(t.segments.size(), 5u);
  EXPECT_EQ(t.segments[2], "j-1");
  EXPECT_EQ(t.segments[4], "a/b") << "a decoded slash stays inside its segment";
  ASSERT_EQ(t.query.size(), 4u);
  EXPECT_EQ(t.query[1].second, "two words");
  EXPECT_EQ(t.query[2].first, "flag");
  EXPECT_EQ(t.query[3].second, "=");
  EXPECT_THROW(parse_target("/v1/jobs/%zz"), ApiError);
  EXPECT_THROW(parse_target("/v1/jobs/%4"), ApiError);
}

TEST(HttpUtilTest, PreviewRequestsHaveDefaultsAndBounds) {
  const PreviewRequest plain = parse_preview_request(parse_target("/v1/jobs/j-1/events"));
  EXPECT_EQ(plain.format, PreviewRequest::Format::png);
  EXPECT_EQ(plain.max_size, 256);
  EXPECT_EQ(plain.hz, 2);
  const PreviewRequest half = parse_preview_request(parse_target("/v1/jobs/j-1/events?preview=half&preview_size=16&preview_hz=30"));
  EXPECT_EQ(half.format, PreviewRequest::Format::half);
  EXPECT_EQ(half.max_size, 16);
  EXPECT_EQ(half.hz, 30);
  EXPECT_EQ(parse_preview_request(parse_target("/e?preview=none")).format, PreviewRequest::Format::none);
  for (const char* bad : {"/e?preview=jpg", "/e?preview_size=15", "/e?preview_size=1025", "/e?preview_hz=0.05", "/e?preview_hz=nan",
                          "/e?preview_hz=2x", "/e?preview_size="}) {
    try {
      parse_preview_request(parse_target(bad));
      ADD_FAILURE() << bad << " was accepted";
    } catch (const ApiError& e) {
      EXPECT_EQ(e.http_status, 400u) << bad;
      EXPECT_EQ(std::string(bad).find(e.field), 3u) << bad << ": the error names " << e.field;
    }
  }
}

TEST(HttpUtilTest, MultipartPartsKeepBinaryBodies) {
  const std::string binary("glTF\0\r\n--notboundary\xff", 21);
  const std::string body = "preamble\r\n--XyZ\r\nContent-Disposition: form-data; name=\"scene\"; filename=\"a;b.glb\"\r\n"
                           "Content-Type: model/gltf-binary\r\n\r\n" + binary +
                           "\r\n--XyZ\r\ncontent-disposition: form-data; name=spec\r\n\r\n{\"priority\": 2}\r\n--XyZ--\r\n";
  const auto parts = parse_multipart("multipart/form-data; boundary=\"XyZ\"", body);
  ASSERT_EQ(parts.size(), 2u);
  EXPECT_EQ(parts[0].name, "scene");
  EXPECT_EQ(parts[0].filename, "a;b.glb");
  EXPECT_EQ(parts[0].content_type, "model/gltf-binary");
  EXPECT_EQ(parts[0].body, binary);
  EXPECT_EQ(parts[1].name, "spec");
  EXPECT_EQ(parts[1].body, "{\"priority\": 2}");
}

TEST(HttpUtilTest, MalformedMultipartIsABadRequest) {
  const char* type = "multipart/form-data; boundary=b";
  EXPECT_THROW(parse_multipart("multipart/form-data", "--b--"), ApiError);               // no boundary
  EXPECT_THROW(parse_multipart(type, "no delimiter at all"), ApiError);
  EXPECT_THROW(parse_multipart(type, "--b\r\nContent-Disposition: form-data; name=x\r\n"), ApiError);  // headers never end
  EXPECT_THROW(parse_multipart(type, "--b\r\nContent-Disposition: form-data; name=x\r\n\r\ntruncated"), ApiError);
  try {
    parse_multipart(type, "--b\r\nContent-Disposition: form-data; name=x\r\n\r\ntruncated");
  } catch (const ApiError& e) {
    EXPECT_EQ(e.http_status, 400u);
    EXPECT_NE(std::string(e.what()).find("'x'"), std::string::npos) << "names the part";
  }
}

// Issue 19: a foreign page may not drive a developer's daemon, and a rebound DNS name may not
// reach one on loopback; clients without an Origin (radbake, curl) are served as before.
TEST(HttpUtilTest, CrossSiteRequestsAreRefusedAndTheOwnPageIsNot) {
  CrossSitePolicy local{.loopback = true};
  EXPECT_EQ(cross_site_refusal(local, "127.0.0.1:8080", "", true), "") << "no Origin: not a browser";
  EXPECT_EQ(cross_site_refusal(local, "127.0.0.1:8080", "http://127.0.0.1:8080", true), "") << "the daemon's own page";
  EXPECT_EQ(cross_site_refusal(local, "localhost:8080", "http://LOCALHOST:8080", true), "");
  EXPECT_EQ(cross_site_refusal(local, "[::1]:8080", "", true), "");
  EXPECT_EQ(cross_site_refusal(local, "", "", true), "") << "HTTP/1.0 sends no Host";
  EXPECT_EQ(cross_site_refusal(local, "127.0.0.1:8080", "https://evil.example", false), "") << "a GET is readable only with CORS, never sent";

  const std::string foreign = cross_site_refusal(local, "127.0.0.1:8080", "https://evil.example", true);
  EXPECT_NE(foreign.find("Origin: 'https://evil.example'"), std::string::npos) << foreign;
  EXPECT_NE(cross_site_refusal(local, "127.0.0.1:8080", "http://127.0.0.1:9999", true), "") << "another port is another origin";
  EXPECT_NE(cross_site_refusal(local, "127.0.0.1:8080", "null", true), "") << "a sandboxed or file: page";

  const std::string rebound = cross_site_refusal(local, "evil.example:8080", "http://evil.example:8080", true);
  EXPECT_NE(rebound.find("Host: 'evil.example:8080'"), std::string::npos) << "DNS rebinding: same-origin, wrong host";
  EXPECT_NE(cross_site_refusal(local, "evil.example", "", false), "") << "the Host check holds for reads too";
  EXPECT_NE(cross_site_refusal(local, "127.0.0.1.evil.example", "", false), "");

  CrossSitePolicy farm{.loopback = false, .allowed_origins = {"https://bake.example.com"}, .allowed_hosts = {}};
  EXPECT_EQ(cross_site_refusal(farm, "baker-3:8080", "", false), "") << "not on loopback: any Host";
  EXPECT_EQ(cross_site_refusal(farm, "baker-3:8080", "https://bake.example.com", true), "");
  EXPECT_NE(cross_site_refusal(farm, "baker-3:8080", "https://other.example.com", true), "");
  CrossSitePolicy dev{.loopback = true, .allowed_origins = {"*"}, .allowed_hosts = {"radbake.test"}};
  EXPECT_EQ(cross_site_refusal(dev, "radbake.test:8080", "http://localhost:5173", true), "");
}

TEST(AuthTest, TokenFilesAreReadWithTheirDigestsAndRefuseWhatIsNoToken) {
  const std::string plain = "correct-horse-battery-staple", hashed = "a-second-token-kept-only-by-its-digest";
  const auto auth = Authenticator::from_text("# the farm's tokens\n\n  " + plain + "  \r\nsha256:" + sha256_hex(hashed) + "\n", "tokens");
  EXPECT_EQ(auth->token_count(), 2u);
  EXPECT_TRUE(auth->accepts(plain));
  EXPECT_TRUE(auth->accepts(hashed)) << "a token given by its SHA-256";
  EXPECT_FALSE(auth->accepts(sha256_hex(hashed))) << "the digest itself is no token";
  EXPECT_FALSE(auth->accepts(plain.substr(1)));
  EXPECT_FALSE(auth->accepts(""));
  EXPECT_TRUE(auth->accepts_authorization("Bearer " + plain));
  EXPECT_TRUE(auth->accepts_authorization("bearer " + hashed)) << "the scheme is case-insensitive";
  EXPECT_FALSE(auth->accepts_authorization("Basic " + plain));
  EXPECT_FALSE(auth->accepts_authorization(plain)) << "no scheme";
  EXPECT_FALSE(auth->accepts_authorization("Bearer "));

  auto refusal = [](const std::string& text) {
    try {
      Authenticator::from_text(text, "tokens");
    } catch (const std::runtime_error& e) {
      return std::string(e.what());
    }
    return std::string();
  };
  EXPECT_EQ(refusal("# only a comment\n\n"), "tokens: no tokens (one per line, or sha256:<hex> of one)");
  EXPECT_EQ(refusal(plain + "\nshort\n"), "tokens:2: a token of 5 characters; use 16 or more");
  EXPECT_EQ(refusal("sha256:abc\n"), "tokens:1: sha256: must be followed by 64 hex digits");
  EXPECT_EQ(refusal("two words-of-a-long-token\n"), "tokens:1: a token is one word (no spaces inside)");
}

TEST(AuthTest, TicketsAreSingleUseBoundToAJobShortLivedAndGoodOnEveryDaemonOfTheFile) {
  const std::string a = "first-token-0123456789", b = "second-token-0123456789";
  const auto daemon_1 = Authenticator::from_text(a + "\n" + b + "\n", "tokens");
  const auto daemon_2 = Authenticator::from_text(b + "\n" + a + "\n", "tokens");  // the same file, lines in another order
  const auto other_farm = Authenticator::from_text(a + "\n", "tokens");
  const auto now = Authenticator::Clock::now();

  const std::string ticket = daemon_1->issue_ticket("j-1", now);
  EXPECT_EQ(ticket.find_first_not_of("0123456789abcdef."), std::string::npos) << ticket;
  EXPECT_FALSE(daemon_1->redeem_ticket(ticket, "j-2", now)) << "bound to its job";
  EXPECT_FALSE(other_farm->redeem_ticket(ticket, "j-1", now)) << "signed with another file's key";
  EXPECT_TRUE(daemon_2->redeem_ticket(ticket, "j-1", now)) << "any daemon given the same tokens";
  EXPECT_TRUE(daemon_1->redeem_ticket(ticket, "j-1", now));
  EXPECT_FALSE(daemon_1->redeem_ticket(ticket, "j-1", now)) << "used once on this daemon";

  const std::string late = daemon_1->issue_ticket("j-1", now);
  EXPECT_FALSE(daemon_1->redeem_ticket(late, "j-1", now + Authenticator::kTicketLifetime)) << "expired";
  EXPECT_TRUE(daemon_1->redeem_ticket(late, "j-1", now + Authenticator::kTicketLifetime - std::chrono::seconds(1)));

  // A changed expiry, nonce or signature is refused.
  std::string forged = daemon_1->issue_ticket("j-1", now);
  forged[0] = forged[0] == '9' ? '8' : '9';
  EXPECT_FALSE(daemon_1->redeem_ticket(forged, "j-1", now));
  std::string flipped = daemon_1->issue_ticket("j-1", now);
  flipped.back() = flipped.back() == '0' ? '1' : '0';
  EXPECT_FALSE(daemon_1->redeem_ticket(flipped, "j-1", now));
  for (const std::string& junk : std::vector<std::string>{"", ".", "..", "1.2.3", "x.y.z", std::string(200, '.')})
    EXPECT_FALSE(daemon_1->redeem_ticket(junk, "j-1", now)) << "'" << junk << "'";
}

TEST(JobQueueTest, PriorityThenSubmissionOrder) {
  PriorityJobQueue queue;
  queue.push({"a", 0, 1});
  queue.push({"b", 5, 2});
  queue.push({"c", 0, 3});
  queue.push({"d", 5, 4});
  queue.push({"e", -1, 5});
  EXPECT_EQ(queue.position("b"), 1u);
  EXPECT_EQ(queue.position("c"), 4u);
  EXPECT_EQ(queue.position("zz"), 0u);
  EXPECT_TRUE(queue.remove("a"));
  EXPECT_FALSE(queue.remove("a"));
  std::string order;
  for (int i = 0; i < 4; ++i) order += queue.pop()->id;
  EXPECT_EQ(order, "bdce");
  queue.close();
  EXPECT_FALSE(queue.pop()) << "a closed queue wakes its workers with nothing";
}

struct RecordingSubscriber : Subscriber {
  std::vector<std::string> texts, frames;
  bool finished = false;
  void send_text(std::shared_ptr<const std::string> json) override { texts.push_back(*json); }
  void send_frame(std::shared_ptr<const std::string> frame) override { frames.push_back(*frame); }
  void finish() override { finished = true; }
};

TEST(EventHubTest, LateSubscriberStartsFromTheCurrentStateAndFramesAreThrottled) {
  EventHub hub;
  hub.publish_status("{\"state\":\"RUNNING\"}");
  hub.publish_progress("{\"progress\":{}}");  // nobody subscribed: not kept
  auto early = std::make_shared<RecordingSubscriber>();
  Subscription sub;
  sub.subscriber = early;
  sub.interval = std::chrono::hours(1);
  hub.subscribe(sub);
  ASSERT_EQ(early->texts.size(), 1u);
  EXPECT_EQ(early->texts[0], "{\"status\":{\"state\":\"RUNNING\"}}");
  const auto now = std::chrono::steady_clock::now();
  ASSERT_EQ(hub.due_previews(now).size(), 1u) << "never sent a frame: due at once";
  EXPECT_TRUE(hub.due_previews(now).empty()) << "promised a frame already";
  hub.publish_frame(PreviewKind{}, std::make_shared<const std::string>("f1"), false);
  hub.publish_frame(PreviewKind{}, std::make_shared<const std::string>("f2"), false);
  EXPECT_EQ(early->frames, std::vector<std::string>{"f1"}) << "one frame per promise";
  EXPECT_TRUE(hub.due_previews(now + std::chrono::minutes(1)).empty()) << "throttled to its interval";

  auto late = std::make_shared<RecordingSubscriber>();
  sub.subscriber = late;
  hub.subscribe(sub);
  EXPECT_EQ(late->frames, std::vector<std::string>{"f2"}) << "the latest frame, at once";
  hub.publish_frame(PreviewKind{}, std::make_shared<const std::string>("final"), true);
  EXPECT_EQ(early->frames.back(), "final");
  EXPECT_EQ(late->frames.back(), "final");
  hub.finish();
  EXPECT_TRUE(early->finished && late->finished);
  auto after = std::make_shared<RecordingSubscriber>();
  sub.subscriber = after;
  hub.subscribe(sub);
  EXPECT_TRUE(after->finished);
  EXPECT_EQ(after->frames, std::vector<std::string>{"final"});
}

// Issue 19: 400 subscribers asking for distinct preview sizes left their frames behind (148 MB)
// after they went and after the job ended. A kind's frame now goes with its last subscriber; the
// default kind's stays, for a finished job's late subscribers.
TEST(EventHubTest, AKindsFrameGoesWithItsLastSubscriber) {
  EventHub hub;
  std::vector<std::shared_ptr<RecordingSubscriber>> subscribers;
  for (int size = 16; size < 16 + 40; ++size) {
    subscribers.push_back(std::make_shared<RecordingSubscriber>());
    Subscription sub;
    sub.subscriber = subscribers.back();
    sub.kind.max_size = size;
    hub.subscribe(sub);
  }
  Subscription standard;
  auto watcher = std::make_shared<RecordingSubscriber>();
  standard.subscriber = watcher;
  hub.subscribe(standard);
  for (const PreviewKind& kind : hub.due_previews(std::chrono::steady_clock::now()))
    hub.publish_frame(kind, std::make_shared<const std::string>(std::string(1000, 'x')), false);
  EXPECT_EQ(hub.frames_kept(), 41u);
  subscribers.resize(10);  // 30 go
  EXPECT_EQ(hub.frames_kept(), 11u);
  subscribers.clear();
  EXPECT_EQ(hub.frames_kept(), 1u) << "the default kind's, which one subscriber still watches";
  hub.publish_frame(PreviewKind{.encoding = PreviewEncoding::rgba16f, .max_size = 512}, std::make_shared<const std::string>("f"), true);
  EXPECT_EQ(hub.frames_kept(), 1u) << "a frame nobody asked for is not kept";
  hub.finish();
  watcher.reset();
  EXPECT_EQ(hub.frames_kept(), 1u) << "kept for the late subscribers of the finished job";
  // Once the job is no longer among the recently finished (JobService::kKeptFinalFrames), its
  // late subscribers get the final status and the end, and no frame.
  hub.publish_status("{\"state\":\"CONVERGED\"}");
  hub.forget_frames();
  EXPECT_EQ(hub.frames_kept(), 0u);
  auto late = std::make_shared<RecordingSubscriber>();
  Subscription late_sub;
  late_sub.subscriber = late;
  hub.subscribe(late_sub);
  EXPECT_EQ(late->texts, std::vector<std::string>{"{\"status\":{\"state\":\"CONVERGED\"}}"});
  EXPECT_TRUE(late->frames.empty());
  EXPECT_TRUE(late->finished);
}

TEST(WireTest, PreviewHeaderRoundTripsAndRejectsGarbage) {
  wire::PreviewHeader h;
  h.format = wire::PreviewFormat::rgba16f;
  h.width = 640;
  h.height = 480;
  h.iteration = 1ull << 40;
  h.residual = 0.25f;
  h.exposure = 3;
  const std::string bytes = wire::encode_preview_header(h);
  ASSERT_EQ(bytes.size(), wire::kPreviewHeaderBytes);
  const auto back = wire::decode_preview_header(bytes + "payload");
  ASSERT_TRUE(back);
  EXPECT_EQ(back->format, h.format);
  EXPECT_EQ(back->width, 640u);
  EXPECT_EQ(back->iteration, h.iteration);
  EXPECT_EQ(back->residual, 0.25f);
  EXPECT_FALSE(wire::decode_preview_header(bytes.substr(0, 31)));
  EXPECT_FALSE(wire::decode_preview_header("XXXX" + bytes.substr(4)));
  v1::JobSpec spec;
  EXPECT_THROW(wire::from_json("{\"setings\": {}}", spec), wire::WireError) << "a misspelt field is an error";
}

TEST(MetricsTest, HistogramBucketsAreCumulative) {
  Histogram h({1, 10});
  h.observe(0.5);
  h.observe(5);
  h.observe(50);
  std::string out;
  h.render(out, "x");
  EXPECT_NE(out.find("x_bucket{le=\"1\"} 1\n"), std::string::npos) << out;
  EXPECT_NE(out.find("x_bucket{le=\"10\"} 2\n"), std::string::npos) << out;
  EXPECT_NE(out.find("x_bucket{le=\"+Inf\"} 3\n"), std::string::npos) << out;
  EXPECT_NE(out.find("x_sum 55.5\n"), std::string::npos) << out;
}

}  // namespace
}  // namespace radbake::service
