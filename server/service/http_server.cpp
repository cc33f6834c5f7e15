#include "http_server.h"

#include <algorithm>
#include <array>
#include <atomic>
#include <cstdio>
#include <deque>
#include <iostream>

#include <fcntl.h>
#include <sys/mman.h>
#include <sys/stat.h>
#include <unistd.h>

#include <cerrno>
#include <cstring>
#include <filesystem>

#include <boost/asio/post.hpp>
#include <boost/asio/steady_timer.hpp>
#include <boost/asio/strand.hpp>
#include <boost/asio/thread_pool.hpp>
#include <boost/asio/write.hpp>
#include <boost/beast/core.hpp>
#include <boost/beast/http.hpp>
#include <boost/beast/ssl.hpp>
#include <boost/beast/websocket.hpp>

#include "http_util.h"
#include "wire.h"

namespace radbake::service {
namespace {

namespace asio = boost::asio;
namespace beast = boost::beast;
namespace http = beast::http;
namespace websocket = beast::websocket;
using tcp = asio::ip::tcp;
namespace ssl = asio::ssl;
using TlsStream = beast::ssl_stream<beast::tcp_stream>;
using StringResponse = http::response<http::string_body>;
using Request = http::request<http::string_body>;

constexpr const char* kServerName = "radbake/" RADBAKE_VERSION;

StringResponse make_response(const Request& req, http::status status, std::string body, const char* content_type) {
  StringResponse res{status, req.version()};
  res.set(http::field::server, kServerName);
  res.set(http::field::content_type, content_type);
  res.keep_alive(req.keep_alive());
  res.body() = std::move(body);
  res.prepare_payload();
  if (req.method() == http::verb::head) res.body().clear();  // the length of the GET's body, and no body
  return res;
}

StringResponse json_response(const Request& req, http::status status, const google::protobuf::Message& message) {
  return make_response(req, status, wire::to_json(message) + "\n", "application/json");
}

StringResponse error_response(const Request& req, const ApiError& e) {
  v1::ErrorResponse body;
  body.mutable_error()->set_code(e.code);
  body.mutable_error()->set_message(e.what());
  if (!e.field.empty()) body.mutable_error()->set_field(e.field);
  StringResponse res = json_response(req, static_cast<http::status>(e.http_status), body);
  if (e.retry_after_s > 0) res.set(http::field::retry_after, std::to_string(e.retry_after_s));
  return res;
}

const char* content_type_for(const std::string& name) {
  if (name.ends_with(".exr")) return "image/x-exr";
  if (name.ends_with(".png")) return "image/png";
  if (name.ends_with(".html")) return "text/html; charset=utf-8";
  if (name.ends_with(".js")) return "text/javascript; charset=utf-8";
  if (name.ends_with(".css")) return "text/css; charset=utf-8";
  if (name.ends_with(".map")) return "application/json";
  if (name.ends_with(".svg")) return "image/svg+xml";
  if (name.ends_with(".json")) return "application/json";
  if (name.ends_with(".glb")) return "model/gltf-binary";
  return "application/octet-stream";
}

bool valid_idempotency_key(std::string_view key) {
  return !key.empty() && key.size() <= 128 &&
         key.find_first_not_of("ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789-_.:") == std::string_view::npos;
}

// A submission's body on its way to the job store: a file of its own, removed with this.
struct Upload {
  explicit Upload(const std::filesystem::path& dir) {
    static std::atomic<std::uint64_t> counter{0};
    path = dir / ("upload-" + std::to_string(::getpid()) + "-" + std::to_string(++counter) + ".part");
  }
  ~Upload() {
    std::error_code ignored;
    std::filesystem::remove(path, ignored);
  }
  Upload(const Upload&) = delete;
  Upload& operator=(const Upload&) = delete;
  std::filesystem::path path;
};

// A file mapped read-only for as long as this lives: the upload's bytes as a view, in the page
// cache rather than on the heap.
class MappedFile {
 public:
  MappedFile() = default;
  explicit MappedFile(const std::filesystem::path& path) {
    const int fd = ::open(path.c_str(), O_RDONLY | O_CLOEXEC);
    if (fd < 0) throw ApiError(500, "storage", std::string("the upload cannot be read back: ") + std::strerror(errno));
    struct stat st {};
    if (::fstat(fd, &st) == 0 && st.st_size > 0) {
      void* at = ::mmap(nullptr, static_cast<std::size_t>(st.st_size), PROT_READ, MAP_PRIVATE, fd, 0);
      if (at != MAP_FAILED) {
        data_ = static_cast<const char*>(at);
        size_ = static_cast<std::size_t>(st.st_size);
      }
    }
    ::close(fd);
    if (st.st_size > 0 && !data_) throw ApiError(500, "storage", std::string("the upload cannot be mapped: ") + std::strerror(errno));
  }
  ~MappedFile() {
    if (data_) ::munmap(const_cast<char*>(data_), size_);
  }
  MappedFile(const MappedFile&) = delete;
  MappedFile& operator=(const MappedFile&) = delete;
  std::string_view view() const { return {data_, size_}; }

 private:
  const char* data_ = nullptr;
  std::size_t size_ = 0;
};

// ---------------------------------------------------------------------------------------------
// One event stream, over `Stream` (beast::tcp_stream, or TlsStream with --tls-cert). The hub
// calls send_* from the bake and preview threads; everything else happens on this session's strand.
template <typename Stream>
class WebSocketSession final : public Subscriber, public std::enable_shared_from_this<WebSocketSession<Stream>> {
 public:
  WebSocketSession(Stream stream, std::shared_ptr<EventHub> hub, Subscription subscription, Metrics& metrics,
                   const HttpOptions& options)
      : ws_(std::move(stream)), timer_(ws_.get_executor()), hub_(std::move(hub)), subscription_(std::move(subscription)),
        metrics_(metrics), max_pending_(options.websocket_max_pending_bytes), idle_ping_(options.websocket_idle_ping) {}

  ~WebSocketSession() override {
    if (accepted_) --metrics_.websocket_clients;
  }

  // The connection's place under --max-connections, kept until this session ends.
  void hold(std::shared_ptr<void> connection_slot) { connection_slot_ = std::move(connection_slot); }

  void start(Request req) {
    beast::get_lowest_layer(ws_).expires_never();  // the websocket's own timeouts take over
    websocket::stream_base::timeout timeouts{};
    timeouts.handshake_timeout = std::chrono::seconds(30);
    timeouts.idle_timeout = idle_ping_ * 2;  // a ping at half of it; no answer at all closes
    timeouts.keep_alive_pings = true;
    ws_.set_option(timeouts);
    ws_.set_option(websocket::stream_base::decorator(
        [](websocket::response_type& res) { res.set(http::field::server, kServerName); }));
    ws_.async_accept(req, beast::bind_front_handler(&WebSocketSession::on_accept, this->shared_from_this()));
  }

  void send_text(std::shared_ptr<const std::string> json) override {
    asio::post(ws_.get_executor(), [self = this->shared_from_this(), json = std::move(json)] { self->enqueue_text(json); });
  }
  void send_frame(std::shared_ptr<const std::string> frame) override {
    asio::post(ws_.get_executor(), [self = this->shared_from_this(), frame = std::move(frame)] { self->enqueue_frame(frame); });
  }
  void finish() override {
    asio::post(ws_.get_executor(), [self = this->shared_from_this()] {
      self->finishing_ = true;
      self->write_next();
    });
  }

 private:
  void on_accept(beast::error_code ec) {
    if (ec) return;
    accepted_ = true;
    ++metrics_.websocket_clients;
    subscription_.subscriber = this->weak_from_this();
    hub_->subscribe(subscription_);
    read_next();
  }

  // Reading keeps pings, pongs and the client's close flowing; what a client sends is ignored.
  void read_next() {
    ws_.async_read(incoming_, [self = this->shared_from_this()](beast::error_code ec, std::size_t) {
      if (ec) {
        self->closed_ = true;
        self->timer_.cancel();
        return;
      }
      self->incoming_.consume(self->incoming_.size());
      self->read_next();
    });
  }

  void enqueue_text(const std::shared_ptr<const std::string>& json) {
    if (closed_) return;
    texts_.push_back(json);
    backlog_bytes_ += json->size();
    // What goes out at once is not behind: only events queued behind a write in flight count
    // (else an event larger than --ws-max-pending-kb could never be sent).
    write_next();
    check_backlog();
  }

  void enqueue_frame(const std::shared_ptr<const std::string>& frame) {
    if (closed_) return;
    // Coalesced: the newer frame replaces one not yet sent, so frames never pile up.
    if (frame_) ++metrics_.preview_frames_dropped;
    frame_ = frame;
    write_next();
  }

  // Events cannot be coalesced like frames: a subscriber this far behind will not catch up, so it
  // is closed rather than buffered without bound.
  bool check_backlog() {
    if (backlog_bytes_ <= max_pending_) return true;
    closed_ = true;
    ++metrics_.websocket_closed_slow;
    texts_.clear();
    frame_.reset();
    // The close frame waits behind the write in flight, which may never finish for a client
    // that does not read: the timer drops the connection if the close has not gone out.
    ws_.async_close(websocket::close_reason(websocket::close_code::policy_error, "subscriber too slow"),
                    [self = this->shared_from_this()](beast::error_code) { self->timer_.cancel(); });
    timer_.expires_after(std::chrono::seconds(5));
    timer_.async_wait([self = this->shared_from_this()](beast::error_code ec) {
      if (!ec) beast::get_lowest_layer(self->ws_).close();
    });
    return false;
  }

  void write_next() {
    if (writing_ || closed_) return;
    std::shared_ptr<const std::string> message;
    if (!texts_.empty()) {
      message = texts_.front();
      texts_.pop_front();
      backlog_bytes_ -= message->size();
      ws_.text(true);
    } else if (frame_) {
      message = std::move(frame_);
      frame_.reset();
      ws_.binary(true);
      ++metrics_.preview_frames_sent;
    } else if (finishing_) {
      closed_ = true;
      ws_.async_close(websocket::close_code::normal, [self = this->shared_from_this()](beast::error_code) {});
      return;
    } else {
      return;
    }
    writing_ = true;
    ws_.async_write(asio::buffer(*message), [self = this->shared_from_this(), message](beast::error_code ec, std::size_t) {
      self->writing_ = false;
      if (ec) {
        self->closed_ = true;
        return;
      }
      self->write_next();
    });
  }

  websocket::stream<Stream> ws_;
  asio::steady_timer timer_;
  std::shared_ptr<EventHub> hub_;
  Subscription subscription_;
  Metrics& metrics_;
  std::size_t max_pending_;
  std::chrono::seconds idle_ping_;
  beast::flat_buffer incoming_;
  std::deque<std::shared_ptr<const std::string>> texts_;
  std::shared_ptr<const std::string> frame_;
  std::size_t backlog_bytes_ = 0;  // text events queued, not yet handed to the socket
  bool writing_ = false, finishing_ = false, closed_ = false, accepted_ = false;
  std::shared_ptr<void> connection_slot_;  // counts this connection open (--max-connections)
};

// ---------------------------------------------------------------------------------------------
// Where submissions are read, off the network threads (HttpOptions::setup_threads).
struct SubmissionPool {
  explicit SubmissionPool(int threads) : pool(static_cast<std::size_t>(std::max(threads, 1))) {}
  asio::thread_pool pool;  // how many are posted and not yet answered: Metrics::submissions_pending
};

// One HTTP connection over `Stream` (beast::tcp_stream, or TlsStream with --tls-cert).
template <typename Stream>
class HttpSession final : public std::enable_shared_from_this<HttpSession<Stream>> {
  static constexpr bool kTls = std::is_same_v<Stream, TlsStream>;

 public:
  HttpSession(Stream stream, JobService& jobs, Metrics& metrics, const HttpOptions& options, std::shared_ptr<SubmissionPool> submissions,
              std::shared_ptr<void> connection_slot)
      : stream_(std::move(stream)),
        jobs_(jobs),
        metrics_(metrics),
        options_(options),
        submissions_(std::move(submissions)),
        connection_slot_(std::move(connection_slot)) {}

  void start() {
    if constexpr (kTls) {
      // The handshake counts against the read timeout, so a client that connects and never
      // speaks TLS is dropped like one that never sends a request.
      beast::get_lowest_layer(stream_).expires_after(options_.read_timeout);
      stream_.async_handshake(ssl::stream_base::server, [self = this->shared_from_this()](beast::error_code ec) {
        if (ec) {
          ++self->metrics_.tls_handshake_failures;
          return;
        }
        self->read_next();
      });
    } else {
      asio::dispatch(stream_.get_executor(), beast::bind_front_handler(&HttpSession::read_next, this->shared_from_this()));
    }
  }

 private:
  // The header first: a request from a foreign page, or without credentials, is answered before
  // its body is read, so an unauthenticated client cannot make the daemon take in an upload.
  void read_next() {
    parser_.emplace();
    parser_->body_limit(options_.max_body_bytes);
    beast::get_lowest_layer(stream_).expires_after(options_.read_timeout);
    http::async_read_header(stream_, buffer_, *parser_, beast::bind_front_handler(&HttpSession::on_header, this->shared_from_this()));
  }

  void on_header(beast::error_code ec, std::size_t) {
    if (ec) return on_read(ec, 0);
    const auto& header = parser_->get();
    Request req;  // the header alone, for an answer shaped like the request
    req.method(header.method());
    req.target(header.target());
    req.version(header.version());
    const bool has_body = !parser_->is_done();
    std::string refusal_header;
    if (auto refusal = refuse_before_body(header, refusal_header)) {
      req.keep_alive(false);
      discard_before_close_ = has_body;
      StringResponse res = error_response(req, *refusal);
      if (!refusal_header.empty()) res.set(http::field::www_authenticate, refusal_header);
      return send(std::move(res));
    }
    if (!has_body) return on_read({}, 0);
    if (!options_.upload_dir.empty() && is_submission(header)) return read_upload(std::move(req));
    http::async_read(stream_, buffer_, *parser_, beast::bind_front_handler(&HttpSession::on_read, this->shared_from_this()));
  }

  template <typename Header>
  static bool is_submission(const Header& header) {
    return header.method() == http::verb::post &&
           parse_target(std::string_view(header.target().data(), header.target().size())).segments == std::vector<std::string>{"v1", "jobs"};
  }

  // A submission's body goes to a file of its own under --data-dir/uploads, not into memory: the
  // submission thread maps it, and the job store copies the scene from the mapping. Its place
  // among --max-pending-submissions is taken before a byte of it is read.
  void read_upload(Request header_only) {
    if (!take_submission_slot()) {
      header_only.keep_alive(false);
      discard_before_close_ = true;
      return send(busy_response(header_only));
    }
    upload_ = std::make_shared<Upload>(options_.upload_dir);
    upload_parser_.emplace(std::move(*parser_));
    upload_parser_->body_limit(options_.max_body_bytes);
    beast::error_code ec;
    upload_parser_->get().body().open(upload_->path.c_str(), beast::file_mode::write_new, ec);
    if (ec) return upload_failed(std::move(header_only), ec);
    http::async_read(stream_, buffer_, *upload_parser_, beast::bind_front_handler(&HttpSession::on_upload, this->shared_from_this()));
  }

  void on_upload(beast::error_code ec, std::size_t) {
    Request req(std::move(upload_parser_->get().base()));
    upload_parser_->get().body().close();
    upload_parser_.reset();
    if (ec == http::error::body_limit || is_disk_full(ec)) return upload_failed(std::move(req), ec);
    if (ec) {  // the client went away, or sent garbage: nobody to answer
      release_submission_slot();
      upload_.reset();
      return close();
    }
    submit_off_thread(std::move(req));
  }

  static bool is_disk_full(const beast::error_code& ec) {
    return ec == beast::errc::no_space_on_device || ec == beast::errc::file_too_large || ec.value() == EDQUOT;
  }

  // The upload cannot be kept: answered (413, 507, 500), the rest of the body discarded.
  void upload_failed(Request req, const beast::error_code& ec) {
    release_submission_slot();
    upload_.reset();
    req.keep_alive(false);
    discard_before_close_ = true;
    if (ec == http::error::body_limit) return send(error_response(req, body_too_large()));
    if (is_disk_full(ec))
      return send(error_response(req, ApiError(507, "disk_full",
                                               "the daemon's data disk is full, so the upload was not accepted; retry later or submit "
                                               "to another daemon",
                                               "", 60)));
    std::cerr << "error: an upload could not be written under " << options_.upload_dir.string() << ": " << ec.message() << std::endl;
    send(error_response(req, ApiError(500, "storage", "the upload could not be stored: " + ec.message())));
  }

  ApiError body_too_large() const {
    return ApiError(413, "body_too_large", "request body over the limit of " + std::to_string(options_.max_body_bytes) + " bytes (--max-body-mb)");
  }

  bool take_submission_slot() {
    if (metrics_.submissions_pending.fetch_add(1) < options_.max_pending_submissions) return true;
    --metrics_.submissions_pending;
    return false;
  }
  void release_submission_slot() { --metrics_.submissions_pending; }
  StringResponse busy_response(const Request& req) {
    return error_response(req, ApiError(503, "busy",
                                        std::to_string(options_.max_pending_submissions) + " submissions are already being read; retry shortly",
                                        "", 1));
  }

  // Why the request must be refused before its body is read (403 cross-site, 401 credentials),
  // or null. A 401's WWW-Authenticate value goes to `authenticate`.
  template <typename Header>
  std::optional<ApiError> refuse_before_body(const Header& header, std::string& authenticate) {
    const http::verb method = header.method();
    const bool is_upgrade = websocket::is_upgrade(header);
    const bool state_changing = is_upgrade || method == http::verb::post || method == http::verb::put ||
                                method == http::verb::patch || method == http::verb::delete_;
    const auto field = [&](http::field f) {
      const auto value = header[f];
      return std::string_view(value.data(), value.size());
    };
    const std::string refusal = cross_site_refusal(options_.cross_site, field(http::field::host), field(http::field::origin), state_changing);
    if (!refusal.empty()) return ApiError(403, "forbidden", refusal, refusal.starts_with("Host") ? "Host" : "Origin");
    if (!options_.auth) return std::nullopt;
    Target t;
    try {
      t = parse_target(std::string_view(header.target().data(), header.target().size()));
    } catch (const ApiError& e) {
      return e;
    }
    const auto& s = t.segments;
    const bool needs_token = (!s.empty() && s[0] == "v1") || (s.size() == 1 && s[0] == "metrics" && !options_.public_metrics);
    if (!needs_token) return std::nullopt;
    const std::string_view authorization = field(http::field::authorization);
    if (!authorization.empty()) {
      if (options_.auth->accepts_authorization(authorization)) return std::nullopt;
      authenticate = "Bearer realm=\"radbake\", error=\"invalid_token\"";
      return ApiError(401, "unauthorized", "the Authorization header names no token this daemon accepts", "Authorization");
    }
    // A browser's event stream: a ticket from POST /v1/jobs/{id}/tickets, good once.
    const bool event_stream = is_upgrade && s.size() == 4 && s[1] == "jobs" && s[3] == "events";
    if (const std::string* ticket = query_value(t, "ticket"); ticket && event_stream) {
      if (options_.auth->redeem_ticket(*ticket, s[2])) return std::nullopt;
      authenticate = "Bearer realm=\"radbake\", error=\"invalid_token\"";
      return ApiError(401, "unauthorized",
                      "the ticket is not one for job " + s[2] + ", has expired or was used: POST /v1/jobs/" + s[2] +
                          "/tickets for a new one",
                      "ticket");
    }
    authenticate = "Bearer realm=\"radbake\"";
    return ApiError(401, "unauthorized",
                    "this daemon needs an API token: send Authorization: Bearer TOKEN (the radbake client: --token-file or "
                    "RADBAKE_TOKEN)",
                    "Authorization");
  }

  void on_read(beast::error_code ec, std::size_t) {
    if (ec == http::error::end_of_stream || ec == beast::error::timeout || ec == asio::error::connection_reset) return close();
    if (ec == http::error::body_limit) {
      // The rest of the body is never parsed: answer, then read and discard what the client is
      // still sending before closing, so that it sees the 413 rather than a reset.
      Request req = parser_->release();
      req.keep_alive(false);
      discard_before_close_ = true;
      return send(error_response(req, body_too_large()));
    }
    if (ec) {
      Request req;
      req.version(11);
      req.keep_alive(false);
      return send(error_response(req, ApiError(400, "bad_request", "malformed HTTP request: " + ec.message())));
    }
    Request req = parser_->release();
    if (websocket::is_upgrade(req)) return upgrade(std::move(req));
    if (is_submission(req)) return submit_off_thread(std::move(req));
    send(handle(req));
  }

  // The submission is handled on the submission pool; its answer is sent from this session's
  // strand. The session reads nothing more until then, so nothing else touches it meanwhile.
  // An upload (upload_) holds its slot already.
  void submit_off_thread(Request req) {
    if (!upload_ && !take_submission_slot()) return send(busy_response(req));
    asio::post(submissions_->pool, [self = this->shared_from_this(), req = std::move(req)] {
      StringResponse res = self->handle(req);
      self->upload_.reset();  // the job store has its copy, or the submission was refused
      self->release_submission_slot();
      asio::post(self->stream_.get_executor(), [self, res = std::move(res)]() mutable { self->send(std::move(res)); });
    });
  }

  void upgrade(Request req) {
    try {
      const Target t = parse_target(std::string_view(req.target().data(), req.target().size()));
      if (t.segments.size() != 4 || t.segments[0] != "v1" || t.segments[1] != "jobs" || t.segments[3] != "events")
        throw ApiError(404, "not_found", "no WebSocket endpoint at " + std::string(req.target()));
      auto hub = jobs_.events(t.segments[2]);
      Subscription sub;
      sub.current_status = std::make_shared<const std::string>("{\"status\":" + wire::to_json(jobs_.status(t.segments[2])) + "}");
      const PreviewRequest preview = parse_preview_request(t);
      sub.wants_preview = preview.format != PreviewRequest::Format::none;
      sub.kind.encoding = preview.format == PreviewRequest::Format::half ? PreviewEncoding::rgba16f : PreviewEncoding::png;
      sub.kind.max_size = preview.max_size;
      sub.interval = std::chrono::duration_cast<std::chrono::steady_clock::duration>(std::chrono::duration<double>(1.0 / preview.hz));
      metrics_.count_http_response(101);
      auto ws = std::make_shared<WebSocketSession<Stream>>(std::move(stream_), std::move(hub), std::move(sub), metrics_, options_);
      ws->hold(std::move(connection_slot_));
      ws->start(std::move(req));
    } catch (const ApiError& e) {
      send(error_response(req, e));
    }
  }

  StringResponse handle(const Request& req) {
    try {
      return route(req);
    } catch (const ApiError& e) {
      return error_response(req, e);
    } catch (const std::exception& e) {
      std::cerr << "error: " << req.method_string() << " " << req.target() << ": " << e.what() << std::endl;
      return error_response(req, ApiError(500, "internal", std::string("internal error: ") + e.what()));
    }
  }

  StringResponse route(const Request& req) {
    const Target t = parse_target(std::string_view(req.target().data(), req.target().size()));
    const auto& s = t.segments;
    const http::verb method = req.method();
    auto only = [&](std::initializer_list<http::verb> allowed) {
      for (http::verb v : allowed)
        if (v == method) return;
      throw ApiError(405, "method_not_allowed", std::string(req.method_string()) + " is not allowed on " + std::string(req.target()));
    };
    if (s.size() == 1 && s[0] == "livez") {
      only({http::verb::get});
      return make_response(req, http::status::ok, "ok\n", "text/plain");
    }
    if (s.size() == 1 && s[0] == "readyz") {
      only({http::verb::get});
      if (auto why = jobs_.not_ready()) throw *why;
      return make_response(req, http::status::ok, "ready\n", "text/plain");
    }
    if (s.size() == 1 && s[0] == "metrics") {
      only({http::verb::get});
      return make_response(req, http::status::ok, jobs_.metrics_text(), "text/plain; version=0.0.4");
    }
    if (s.size() >= 2 && s[0] == "v1" && s[1] == "jobs") {
      if (s.size() == 2) {
        only({http::verb::get, http::verb::post});
        if (method == http::verb::post) return submit(req, t);
        const std::string* state = query_value(t, "state");
        const std::string* token = query_value(t, "page_token");
        const int page_size = static_cast<int>(query_number(t, "page_size", 50, 1, 500));
        return json_response(req, http::status::ok, jobs_.list(state ? *state : "", page_size, token ? *token : ""));
      }
      const std::string& id = s[2];
      if (s.size() == 3) {
        only({http::verb::get, http::verb::delete_});
        if (method == http::verb::get) return json_response(req, http::status::ok, jobs_.status(id));
        const JobService::Cancelled c = jobs_.cancel(id);
        return json_response(req, c.pending ? http::status::accepted : http::status::ok, c.status);
      }
      if (s.size() == 4 && s[3] == "layout.glb") {
        only({http::verb::get, http::verb::head});
        return file_response(req, jobs_.layout_file(id), "layout.glb");
      }
      if (s.size() == 4 && s[3] == "events")
        throw ApiError(400, "bad_request", "/v1/jobs/" + id + "/events is a WebSocket: send an Upgrade request");
      if (s.size() == 4 && s[3] == "tickets") {
        only({http::verb::post});
        if (!options_.auth)
          throw ApiError(404, "not_found", "this daemon has no --auth-token-file: its event streams need no ticket");
        jobs_.status(id);  // 404 for an unknown job
        v1::EventTicket ticket;
        ticket.set_ticket(options_.auth->issue_ticket(id));
        ticket.set_expires_in_s(static_cast<std::int32_t>(Authenticator::kTicketLifetime.count()));
        ticket.set_events("/v1/jobs/" + id + "/events?ticket=" + ticket.ticket());
        return json_response(req, http::status::created, ticket);
      }
      if (s.size() == 5 && s[3] == "result") {
        only({http::verb::get, http::verb::head});
        return file_response(req, jobs_.result_file(id, s[4]), s[4]);
      }
    }
    // The web page: index.html at /, and the bundle's files by name (no directories: nothing
    // outside the page's folder can be asked for).
    if (s.empty()) return web_file(req, "index.html");
    if (s.size() == 1 && s[0] != "v1") return web_file(req, s[0]);
    throw ApiError(404, "not_found", "no endpoint " + std::string(req.method_string()) + " " + std::string(req.target()));
  }

  StringResponse web_file(const Request& req, const std::string& name) {
    if (req.method() != http::verb::get && req.method() != http::verb::head)
      throw ApiError(405, "method_not_allowed", std::string(req.method_string()) + " is not allowed on " + std::string(req.target()));
    if (options_.web_dir.empty()) {
      if (name != "index.html") throw ApiError(404, "not_found", "no endpoint GET " + std::string(req.target()));
      return make_response(req, http::status::not_found,
                           "radbake: no web page here: " + options_.web_missing_reason + ".\nThe job API is at /v1/jobs (docs/api.md).\n",
                           "text/plain; charset=utf-8");
    }
    const bool plain = !name.empty() && name[0] != '.' && name.find_first_of("/\\") == std::string::npos;
    std::error_code ec;
    if (!plain || !std::filesystem::is_regular_file(options_.web_dir / name, ec))
      throw ApiError(404, "not_found", "no endpoint GET " + std::string(req.target()));
    return file_response(req, options_.web_dir / name, name);
  }

  // A file answer: send() streams `path` in a response shaped like `req` asks (its HTTP version,
  // Connection: close or keep-alive, and for HEAD the headers alone).
  StringResponse file_response(const Request& req, std::filesystem::path path, const std::string& name) {
    result_path_ = std::move(path);
    result_name_ = name;
    head_only_ = req.method() == http::verb::head;
    StringResponse shell{http::status::ok, req.version()};
    shell.keep_alive(req.keep_alive());
    return shell;
  }

  StringResponse submit(const Request& req, const Target& t) {
    // The body: the upload's file, mapped, or (without --data-dir uploads) the request's own.
    const MappedFile mapped = upload_ ? MappedFile(upload_->path) : MappedFile();
    const std::string_view body = upload_ ? mapped.view() : std::string_view(req.body());
    v1::JobSpec spec;
    // The query carries the spec of a raw-GLB upload; for multipart it is the default the spec
    // part overrides.
    for (const auto& [key, value] : t.query) {
      if (key == "priority") {
        spec.set_priority(static_cast<std::int32_t>(query_number(t, "priority", 0, -100, 100)));
      } else if (key == "name") {
        spec.set_name(value);
      } else {
        (*spec.mutable_settings())[key] = value;
      }
    }
    const std::string content_type(req[http::field::content_type]);
    std::string_view scene, environment;
    if (content_type.starts_with("multipart/form-data")) {
      bool have_scene = false;
      for (const MultipartPart& part : parse_multipart(content_type, body)) {
        if (part.name == "scene") {
          scene = part.body;
          have_scene = true;
        } else if (part.name == "environment") {
          if (part.body.empty()) throw ApiError(400, "bad_request", "multipart: the 'environment' part is empty", "environment");
          environment = part.body;
        } else if (part.name == "spec") {
          v1::JobSpec from_part;
          try {
            wire::from_json(part.body, from_part);
          } catch (const wire::WireError& e) {
            throw ApiError(400, "bad_request", std::string("spec part: ") + e.what(), "spec");
          }
          for (const auto& [key, value] : from_part.settings()) (*spec.mutable_settings())[key] = value;
          if (from_part.priority() != 0) spec.set_priority(from_part.priority());
          if (!from_part.name().empty()) spec.set_name(from_part.name());
        } else {
          throw ApiError(400, "bad_request", "multipart: unexpected part '" + part.name + "' (expected 'scene', 'spec' and an optional 'environment')", part.name);
        }
      }
      if (!have_scene) throw ApiError(400, "bad_request", "multipart: no part named 'scene' (the GLB)", "scene");
    } else if (content_type.empty() || content_type.starts_with("model/gltf-binary") ||
               content_type.starts_with("application/octet-stream")) {
      scene = body;
    } else {
      throw ApiError(415, "unsupported_media_type",
                     "Content-Type '" + content_type + "': send the GLB as model/gltf-binary, or multipart/form-data", "Content-Type");
    }
    if (scene.empty()) throw ApiError(400, "bad_request", "no scene: the body (or the 'scene' part) is empty", "scene");
    const std::string key(req["Idempotency-Key"]);
    if (req.count("Idempotency-Key") && !valid_idempotency_key(key))
      throw ApiError(400, "bad_request", "Idempotency-Key: 1 to 128 of A-Z a-z 0-9 - _ . :", "Idempotency-Key");
    const JobService::Submitted submitted = jobs_.submit(scene, std::move(spec), key, environment);
    StringResponse res = json_response(req, submitted.replayed ? http::status::ok : http::status::accepted, submitted.status);
    res.set(http::field::location, submitted.status.links().self());
    if (submitted.replayed) res.set("Idempotent-Replayed", "true");
    return res;
  }

  void send(StringResponse res) {
    if (result_path_) return send_file(res);
    metrics_.count_http_response(res.result_int());
    write(std::make_shared<StringResponse>(std::move(res)));
  }

  void send_file(const StringResponse& shell) {
    const std::filesystem::path path = *result_path_;
    result_path_.reset();
    beast::error_code ec;
    http::file_body::value_type file;
    file.open(path.c_str(), beast::file_mode::scan, ec);
    if (ec) {
      Request req;
      req.version(shell.version());
      req.keep_alive(shell.keep_alive());
      return send(error_response(req, ApiError(404, "not_found", result_name_ + ": " + ec.message())));
    }
    metrics_.count_http_response(200);
    if (head_only_) {
      auto res = std::make_shared<http::response<http::empty_body>>(http::status::ok, shell.version());
      res->set(http::field::server, kServerName);
      res->set(http::field::content_type, content_type_for(result_name_));
      res->keep_alive(shell.keep_alive());
      res->content_length(file.size());
      return write(res);
    }
    auto res = std::make_shared<http::response<http::file_body>>(http::status::ok, shell.version());
    res->set(http::field::server, kServerName);
    res->set(http::field::content_type, content_type_for(result_name_));
    res->keep_alive(shell.keep_alive());
    res->body() = std::move(file);
    res->prepare_payload();
    write(res);
  }

  template <typename Response>
  void write(std::shared_ptr<Response> res) {
    const bool keep_alive = res->keep_alive();
    http::async_write(stream_, *res, [self = this->shared_from_this(), res, keep_alive](beast::error_code ec, std::size_t) {
      if (ec || !keep_alive) return self->close();
      self->read_next();
    });
  }

  // Plain TCP sends its end of stream first and then reads what the client is still sending;
  // TLS has no half-close, so it reads that first and then says close_notify.
  void close() {
    if (discard_before_close_) {
      discard_before_close_ = false;
      beast::get_lowest_layer(stream_).expires_after(std::chrono::seconds(5));
      if constexpr (!kTls) {
        beast::error_code ec;
        beast::get_lowest_layer(stream_).socket().shutdown(tcp::socket::shutdown_send, ec);
      }
      return discard_rest();
    }
    shut_down();
  }

  void shut_down() {
    if constexpr (kTls) {
      beast::get_lowest_layer(stream_).expires_after(std::chrono::seconds(5));
      stream_.async_shutdown([self = this->shared_from_this()](beast::error_code) {});
    } else {
      beast::error_code ec;
      stream_.socket().shutdown(tcp::socket::shutdown_send, ec);
    }
  }

  void discard_rest() {
    stream_.async_read_some(asio::buffer(scratch_), [self = this->shared_from_this()](beast::error_code ec, std::size_t) {
      if (!ec) return self->discard_rest();
      if constexpr (kTls) {
        if (ec != beast::error::timeout) self->shut_down();
      }
    });
  }

  Stream stream_;
  beast::flat_buffer buffer_;
  std::optional<http::request_parser<http::string_body>> parser_;
  std::optional<http::request_parser<http::file_body>> upload_parser_;
  std::shared_ptr<Upload> upload_;  // the submission's body on disk, from its header to its answer
  JobService& jobs_;
  Metrics& metrics_;
  const HttpOptions& options_;
  std::shared_ptr<SubmissionPool> submissions_;
  std::optional<std::filesystem::path> result_path_;
  std::string result_name_;
  bool head_only_ = false;  // the file answer is to a HEAD: headers only
  bool discard_before_close_ = false;
  std::array<char, 65536> scratch_{};
  std::shared_ptr<void> connection_slot_;  // counts this connection open while held (passed on to a WebSocket)
};

}  // namespace

// ---------------------------------------------------------------------------------------------
struct HttpServer::Listener : std::enable_shared_from_this<Listener> {
  Listener(asio::io_context& io_context, JobService& job_service, Metrics& server_metrics, const HttpOptions& http_options)
      : io(io_context),
        acceptor(asio::make_strand(io_context)),
        jobs(job_service),
        metrics(server_metrics),
        options(http_options),
        submissions(std::make_shared<SubmissionPool>(http_options.setup_threads)) {}

  void accept_next() {
    acceptor.async_accept(asio::make_strand(io), [self = shared_from_this()](beast::error_code ec, tcp::socket socket) {
      if (ec == asio::error::operation_aborted || !self->acceptor.is_open()) return;
      if (ec) return self->back_off(ec);
      self->backoff = kFirstBackoff;
      if (self->metrics.connections_open.load() >= self->options.max_connections) {
        self->refuse(std::move(socket));
      } else {
        ++self->metrics.connections_open;
        std::shared_ptr<void> slot(nullptr, [metrics = &self->metrics](void*) { --metrics->connections_open; });
        if (self->options.tls)
          std::make_shared<HttpSession<TlsStream>>(TlsStream(std::move(socket), *self->options.tls), self->jobs, self->metrics, self->options,
                                                   self->submissions, std::move(slot))
              ->start();
        else
          std::make_shared<HttpSession<beast::tcp_stream>>(beast::tcp_stream(std::move(socket)), self->jobs, self->metrics, self->options,
                                                           self->submissions, std::move(slot))
              ->start();
      }
      self->accept_next();
    });
  }

  // accept() failed: out of descriptors (EMFILE, ENFILE) or memory. Retrying at once spins a core
  // and starves every other connection (it did: 99% CPU, /livez unanswered); wait instead,
  // doubling to a second, while open connections finish and free theirs.
  void back_off(const beast::error_code& ec) {
    ++metrics.accept_errors;
    // stdio, not iostreams: out of descriptors, a sanitizer build cannot check a virtual call
    // (its memory probe needs a pipe) and would stop the daemon over it.
    if (backoff == kFirstBackoff) std::fprintf(stderr, "warning: accepting a connection failed (%s); backing off\n", ec.message().c_str());
    timer.expires_after(backoff);
    backoff = std::min(backoff * 2, kLastBackoff);
    timer.async_wait([self = shared_from_this()](beast::error_code wait_ec) {
      if (!wait_ec && self->acceptor.is_open()) self->accept_next();
    });
  }

  // At --max-connections: a short 503 written at once (it fits any socket's send buffer) and the
  // connection closed, so the client knows to retry rather than hang.
  void refuse(tcp::socket socket) {
    ++metrics.connections_refused;
    beast::error_code ignored;
    if (options.tls) {
      // An answer would need a handshake, which is the work being refused: the client sees the
      // connection closed and retries as it would after a reset.
      socket.close(ignored);
      return;
    }
    Request req;  // nothing was read: an HTTP/1.1 answer, and the connection closed after it
    req.version(11);
    req.keep_alive(false);
    const StringResponse res = error_response(
        req, ApiError(503, "busy", std::to_string(options.max_connections) + " connections are open (--max-connections); retry shortly", "", 1));
    socket.non_blocking(true, ignored);
    http::write(socket, res, ignored);
    socket.shutdown(tcp::socket::shutdown_both, ignored);
    socket.close(ignored);
    metrics.count_http_response(503);
  }

  static constexpr std::chrono::milliseconds kFirstBackoff{10}, kLastBackoff{1000};

  asio::io_context& io;
  tcp::acceptor acceptor;
  JobService& jobs;
  Metrics& metrics;
  const HttpOptions& options;
  // Shared with the sessions; its threads are joined with the server (never from one of them).
  std::shared_ptr<SubmissionPool> submissions;
  asio::steady_timer timer{acceptor.get_executor()};
  std::chrono::milliseconds backoff = kFirstBackoff;
};

std::shared_ptr<ssl::context> make_tls_context(const std::filesystem::path& certificate_chain, const std::filesystem::path& private_key) {
  auto context = std::make_shared<ssl::context>(ssl::context::tls_server);
  context->set_options(ssl::context::default_workarounds | ssl::context::no_sslv2 | ssl::context::no_sslv3 | ssl::context::no_tlsv1 |
                       ssl::context::no_tlsv1_1 | ssl::context::single_dh_use);
  beast::error_code cert_error;
  context->use_certificate_chain_file(certificate_chain.string(), cert_error);
  if (cert_error) throw std::runtime_error("--tls-cert " + certificate_chain.string() + ": " + cert_error.message());
  beast::error_code key_error;
  context->use_private_key_file(private_key.string(), ssl::context::pem, key_error);
  // OpenSSL compares the key with the certificate as it loads it.
  if (key_error || SSL_CTX_check_private_key(context->native_handle()) != 1)
    throw std::runtime_error("--tls-key " + private_key.string() +
                             (key_error && key_error.message().find("mismatch") == std::string::npos ? ": " + key_error.message()
                                                                                                      : " is not the key of --tls-cert " + certificate_chain.string()));
  return context;
}

HttpServer::HttpServer(asio::io_context& io, JobService& jobs, Metrics& metrics, HttpOptions options)
    : io_(io), jobs_(jobs), metrics_(metrics), options_(options) {}

HttpServer::~HttpServer() {
  if (listener_) listener_->submissions->pool.join();  // the submissions being read are answered first
}

tcp::endpoint HttpServer::listen(const tcp::endpoint& endpoint) {
  options_.cross_site.loopback = endpoint.address().is_loopback();
  listener_ = std::make_shared<Listener>(io_, jobs_, metrics_, options_);
  auto& acceptor = listener_->acceptor;
  acceptor.open(endpoint.protocol());
  acceptor.set_option(asio::socket_base::reuse_address(true));
  acceptor.bind(endpoint);
  acceptor.listen(asio::socket_base::max_listen_connections);
  listener_->accept_next();
  return acceptor.local_endpoint();
}

void HttpServer::stop_accepting() {
  if (!listener_) return;
  asio::post(listener_->acceptor.get_executor(), [listener = listener_] {
    beast::error_code ec;
    listener->acceptor.close(ec);
  });
}

}  // namespace radbake::service
