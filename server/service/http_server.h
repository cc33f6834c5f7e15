// The network side of the daemon: an asynchronous Boost.Beast HTTP/1.1 + WebSocket server on a
// thread pool, every connection on its own strand. It turns requests into JobService calls and
// ApiErrors into JSON error responses; it never runs a bake.
#pragma once

#include <chrono>
#include <cstddef>
#include <filesystem>
#include <memory>
#include <string>

#include <boost/asio/io_context.hpp>
#include <boost/asio/ip/tcp.hpp>
#include <boost/asio/ssl/context.hpp>

#include "auth.h"
#include "http_util.h"
#include "job_service.h"

namespace radbake::service {

struct HttpOptions {
  std::size_t max_body_bytes = 256u << 20;
  std::chrono::seconds read_timeout{60};  // a whole request, headers and body, and keep-alive idle time
  std::size_t websocket_max_pending_bytes = 4u << 20;  // a subscriber further behind is closed (1008)
  std::chrono::seconds websocket_idle_ping{15};
  // The built web page (web/, docs/web.md) served at /; empty: the page is absent and / says why.
  std::filesystem::path web_dir;
  std::string web_missing_reason = "the daemon was started without a web page";
  // Submissions are read (multipart, settings, the scene parsed to refuse a bad one with 422) on
  // a pool of their own, so a large upload never holds a network thread; beyond this many
  // waiting or being read, a submission is answered 503 with Retry-After.
  int setup_threads = 2;
  int max_pending_submissions = 16;
  // Open connections (HTTP and WebSocket) beyond which a new one is answered 503 and closed, so
  // idle clients cannot take every file descriptor; keep it under the descriptor limit.
  int max_connections = 512;
  // Origin and Host checks (http_util.h); `loopback` is set by listen() from the address bound.
  CrossSitePolicy cross_site;
  // --auth-token-file: every /v1 request needs a token (or, for an event stream, a ticket);
  // null: the API is open. /livez, /readyz and the web page are always open, /metrics unless
  // `public_metrics` is false.
  std::shared_ptr<const Authenticator> auth;
  bool public_metrics = false;
  // Where submissions' bodies are written while they are read (--data-dir/uploads, emptied at
  // start); empty: held in memory.
  std::filesystem::path upload_dir;
  // --tls-cert/--tls-key: every connection is TLS (https, wss); null: plain HTTP.
  std::shared_ptr<boost::asio::ssl::context> tls;
};

// A server context for TLS 1.2 and newer from a PEM certificate chain and its private key; throws
// std::runtime_error naming the file and what OpenSSL said of it (a key that is not the
// certificate's is refused here, not at the first handshake).
std::shared_ptr<boost::asio::ssl::context> make_tls_context(const std::filesystem::path& certificate_chain,
                                                            const std::filesystem::path& private_key);

class HttpServer {
 public:
  HttpServer(boost::asio::io_context& io, JobService& jobs, Metrics& metrics, HttpOptions options);
  ~HttpServer();
  // Binds and starts accepting; returns the bound endpoint (port 0 picks a free one).
  boost::asio::ip::tcp::endpoint listen(const boost::asio::ip::tcp::endpoint& endpoint);
  void stop_accepting();

 private:
  struct Listener;
  boost::asio::io_context& io_;
  JobService& jobs_;
  Metrics& metrics_;
  HttpOptions options_;
  std::shared_ptr<Listener> listener_;
};

}  // namespace radbake::service
