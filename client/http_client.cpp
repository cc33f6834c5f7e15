#include "http_client.h"

#include <charconv>
#include <chrono>
#include <cstdint>
#include <cstdio>
#include <limits>
#include <optional>
#include <thread>

#include <boost/asio/connect.hpp>
#include <boost/asio/error.hpp>
#include <boost/asio/ip/tcp.hpp>
#include <boost/beast/core/error.hpp>
#include <boost/beast/core/file.hpp>
#include <boost/beast/core/flat_buffer.hpp>
#include <boost/beast/core/tcp_stream.hpp>
#include <boost/asio/ssl/error.hpp>
#include <boost/beast/ssl.hpp>
#include <boost/beast/http/empty_body.hpp>
#include <boost/beast/http/error.hpp>
#include <boost/beast/http/file_body.hpp>
#include <boost/beast/http/parser.hpp>
#include <boost/beast/http/read.hpp>
#include <boost/beast/http/serializer.hpp>
#include <boost/beast/http/string_body.hpp>
#include <boost/beast/http/write.hpp>

#include "client_error.h"
#include "retry.h"
#include "sync_io.h"
#include "tls.h"
#include "wire.h"

namespace radbake::client {
namespace {

namespace asio = boost::asio;
namespace beast = boost::beast;
namespace http = beast::http;
using tcp = asio::ip::tcp;

constexpr auto kConnectTimeout = std::chrono::seconds(5);
// Without progress: a large upload or download may take longer in all, as long as bytes move.
constexpr auto kIoTimeout = std::chrono::seconds(30);
// After a failed upload, how long to wait for the answer the server may have sent first (a 413).
constexpr auto kEarlyAnswerTimeout = std::chrono::seconds(2);

#ifndef RADBAKE_VERSION
#define RADBAKE_VERSION "dev"
#endif
constexpr const char* kUserAgent = "radbake/" RADBAKE_VERSION;

// One try: either an answer (status != 0) or the network error that prevented one.
struct Attempt {
  unsigned status = 0;
  std::string body;  // empty when a 200's body went to the download file
  std::optional<Clock::duration> retry_after;
  beast::error_code network_error;
  const char* failed_step = "";  // "connect", "send", "receive": what network_error interrupted
};

std::string_view std_view(boost::beast::string_view view) { return {view.data(), view.size()}; }

// Retry-After in seconds; the HTTP-date form is rare enough to fall back to the backoff step.
std::optional<Clock::duration> parse_retry_after(std::string_view value) {
  unsigned seconds = 0;
  const auto [end, ec] = std::from_chars(value.data(), value.data() + value.size(), seconds);
  if (ec != std::errc() || end != value.data() + value.size()) return std::nullopt;
  return std::chrono::seconds(seconds);
}

// A malformed answer will not get better by asking again; a cut-off one may.
bool is_retryable(const beast::error_code& ec) {
  if (ec.category() == http::make_error_code(http::error::end_of_stream).category())
    return ec == http::error::end_of_stream || ec == http::error::partial_message;
  return true;
}

std::string describe(const beast::error_code& ec) {
  if (ec == beast::error::timeout) return "timed out";
  if (ec == asio::error::eof || ec == http::error::end_of_stream) return "the server closed the connection";
  return ec.message();
}

template <typename Stream, typename Parser>
beast::error_code read_body(asio::io_context& io, Stream& stream, beast::flat_buffer& buffer, Parser& parser) {
  while (!parser.is_done()) {
    beast::get_lowest_layer(stream).expires_after(kIoTimeout);
    const auto ec = run_to_completion(
        io, [&](auto handler) { http::async_read_some(stream, buffer, parser, std::move(handler)); });
    if (ec) return ec;
  }
  return {};
}

// The request and its answer on a connected stream (plain or TLS).
template <typename Stream>
Attempt exchange(asio::io_context& io, Stream& stream, const ServerUrl& server, const HttpRequest& request,
                 const std::filesystem::path* download_to) {
  Attempt attempt;
  http::request<http::string_body> message{request.method, server.target(request.path), 11};
  message.set(http::field::host, server.host_header);
  message.set(http::field::user_agent, kUserAgent);
  if (!server.bearer_token.empty()) message.set(http::field::authorization, "Bearer " + server.bearer_token);
  for (const auto& [name, value] : request.headers) message.set(name, value);
  if (!request.content_type.empty()) {
    message.set(http::field::content_type, request.content_type);
    message.body() = request.body;
  }
  message.keep_alive(false);
  message.prepare_payload();

  http::request_serializer<http::string_body> serializer{message};
  beast::error_code send_error;
  while (!serializer.is_done()) {
    beast::get_lowest_layer(stream).expires_after(kIoTimeout);
    send_error = run_to_completion(
        io, [&](auto handler) { http::async_write_some(stream, serializer, std::move(handler)); });
    if (send_error) break;
  }

  beast::flat_buffer buffer;
  http::response_parser<http::empty_body> header_parser;
  // Results are as large as the atlas makes them. Not boost::none: Boost 1.74 compares a length
  // against an empty limit as exceeding it.
  header_parser.body_limit(std::numeric_limits<std::uint64_t>::max());
  // A server may answer before it has read the whole body (413) and then close; that answer
  // says more than the broken pipe.
  beast::get_lowest_layer(stream).expires_after(send_error ? kEarlyAnswerTimeout : kIoTimeout);
  const auto header_error = run_to_completion(
      io, [&](auto handler) { http::async_read_header(stream, buffer, header_parser, std::move(handler)); });
  if (header_error) {
    attempt.network_error = send_error ? send_error : header_error;
    attempt.failed_step = send_error ? "send" : "receive";
    return attempt;
  }

  attempt.status = header_parser.get().result_int();
  if (const auto field = header_parser.get().find(http::field::retry_after); field != header_parser.get().end())
    attempt.retry_after = parse_retry_after(std_view(field->value()));

  beast::error_code body_error;
  if (download_to != nullptr && attempt.status / 100 == 2) {
    http::response_parser<http::file_body> parser{std::move(header_parser)};
    beast::error_code open_error;
    parser.get().body().open(download_to->c_str(), beast::file_mode::write, open_error);
    if (open_error)
      throw ClientError(kExitUsage, "radbake: cannot write " + download_to->string() + ": " + open_error.message());
    body_error = read_body(io, stream, buffer, parser);
  } else {
    http::response_parser<http::string_body> parser{std::move(header_parser)};
    body_error = read_body(io, stream, buffer, parser);
    attempt.body = std::move(parser.get().body());
  }
  if (body_error) {
    attempt.status = 0;
    attempt.network_error = body_error;
    attempt.failed_step = "receive";
    return attempt;
  }

  beast::error_code ignored;
  beast::get_lowest_layer(stream).socket().shutdown(tcp::socket::shutdown_both, ignored);
  return attempt;
}

Attempt attempt_once(const ServerUrl& server, const HttpRequest& request, const tcp::resolver::results_type& endpoints,
                     const std::filesystem::path* download_to) {
  asio::io_context io;
  beast::tcp_stream stream(io);
  Attempt attempt;
  stream.expires_after(kConnectTimeout);
  attempt.network_error =
      run_to_completion(io, [&](auto handler) { stream.async_connect(endpoints, std::move(handler)); });
  if (attempt.network_error) {
    attempt.failed_step = "connect";
    return attempt;
  }
  if (!server.tls) return exchange(io, stream, server, request, download_to);

  const auto context = client_tls_context(server);
  TlsStream tls(std::move(stream), *context);
  prepare_tls_stream(tls, server);
  beast::get_lowest_layer(tls).expires_after(kConnectTimeout);
  attempt.network_error = run_to_completion(io, [&](auto handler) { tls.async_handshake(asio::ssl::stream_base::client, std::move(handler)); });
  if (attempt.network_error) {
    attempt.failed_step = "TLS handshake";
    return attempt;
  }
  return exchange(io, tls, server, request, download_to);
}

}  // namespace

std::string error_text(unsigned status, std::string_view body) {
  v1::ErrorResponse response;
  try {
    wire::from_json(body, response, wire::UnknownFields::ignore);
    if (!response.error().code().empty())
      return "error: " + response.error().code() + ": " + response.error().message();
  } catch (const wire::WireError&) {
    // Not ours (a proxy's page, say): show its start below.
  }
  std::string text = "error: HTTP " + std::to_string(status);
  const auto reason = http::obsolete_reason(static_cast<http::status>(status));
  if (!reason.empty()) text += " " + std::string(std_view(reason));
  std::string excerpt(body.substr(0, 200));
  for (char& c : excerpt)
    if (c == '\n' || c == '\r') c = ' ';
  if (!excerpt.empty()) text += ": " + excerpt;
  return text;
}

HttpResponse HttpClient::send(const HttpRequest& request) const { return send_with_retries(request, nullptr); }

void HttpClient::download(const std::string& path, const std::filesystem::path& destination) const {
  HttpRequest request;
  request.path = path;
  send_with_retries(request, &destination);
}

HttpResponse HttpClient::send_with_retries(const HttpRequest& request, const std::filesystem::path* download_to) const {
  const std::string what = std::string(std_view(http::to_string(request.method))) + " " + server_.http_url(request.path);

  asio::io_context resolver_io;
  tcp::resolver resolver(resolver_io);
  beast::error_code resolve_error;
  const auto endpoints = resolver.resolve(server_.host, server_.port, resolve_error);
  if (resolve_error)
    throw ClientError(kExitUnreachable,
                      "radbake: cannot resolve " + server_.host + " (" + what + "): " + resolve_error.message());

  Backoff backoff(retry_budget());
  bool said_retrying = false;
  while (true) {
    Attempt attempt = attempt_once(server_, request, endpoints, download_to);

    std::string failure;  // why this attempt is worth another one
    if (attempt.status == 0) {
      // An untrusted certificate, or a daemon that speaks plain HTTP, will not change on a retry.
      if (attempt.network_error.category() == asio::error::get_ssl_category() ||
          attempt.network_error.category() == asio::ssl::error::get_stream_category())
        throw ClientError(kExitUnreachable, "radbake: " + what + ": " + tls_failure_text(attempt.network_error, server_));
      if (!is_retryable(attempt.network_error))
        throw ClientError(kExitUnreachable, "radbake: " + what + ": bad HTTP answer: " + attempt.network_error.message());
      failure = std::string(attempt.failed_step) + " failed: " + describe(attempt.network_error);
    } else if (attempt.status >= 200 && attempt.status < 300) {
      return HttpResponse{attempt.status, std::move(attempt.body)};
    } else if (attempt.status == 429 || attempt.status == 503) {
      failure = "HTTP " + std::to_string(attempt.status) + ", " + error_text(attempt.status, attempt.body);
    } else {
      const auto code = attempt.status >= 400 && attempt.status < 500 ? kExitRefused : kExitUnreachable;
      throw ClientError(code, error_text(attempt.status, attempt.body) + " (" + what + ": HTTP " +
                                  std::to_string(attempt.status) + ")");
    }

    const auto delay = backoff.next_delay(attempt.retry_after);
    if (!delay) {
      std::string message = "radbake: giving up on " + what + " " + attempts_text(backoff) + ": " + failure;
      if (attempt.retry_after) message += " (it asked to retry after " + seconds_text(*attempt.retry_after) + ")";
      throw ClientError(kExitUnreachable, message);
    }
    if (!said_retrying) {
      std::fprintf(stderr, "radbake: %s: %s; retrying for up to %s\n", what.c_str(), failure.c_str(),
                   seconds_text(backoff.budget()).c_str());
      said_retrying = true;
    }
    std::this_thread::sleep_for(*delay);
  }
}

}  // namespace radbake::client
