#include "event_stream.h"

#include <chrono>
#include <cstdio>

#include <boost/asio/connect.hpp>
#include <boost/asio/error.hpp>
#include <boost/asio/ip/tcp.hpp>
#include <boost/beast/core/flat_buffer.hpp>
#include <boost/beast/core/tcp_stream.hpp>
#include <boost/beast/http/string_body.hpp>
#include <boost/beast/websocket/error.hpp>
#include <boost/beast/websocket/stream.hpp>
#include <boost/asio/ssl/error.hpp>
#include <boost/beast/ssl.hpp>
#include <boost/beast/websocket/ssl.hpp>

#include "client_error.h"
#include "http_client.h"
#include "sync_io.h"
#include "tls.h"
#include "wire.h"

namespace radbake::client {
namespace {

namespace asio = boost::asio;
namespace beast = boost::beast;
namespace http = beast::http;
namespace websocket = beast::websocket;
using tcp = asio::ip::tcp;

constexpr auto kConnectTimeout = std::chrono::seconds(5);
constexpr auto kHandshakeTimeout = std::chrono::seconds(30);
// The server pings every 15 s, so 40 s of silence means the connection is gone; Beast also pings
// the server after half of it.
constexpr auto kIdleTimeout = std::chrono::seconds(40);

std::string describe(const beast::error_code& ec) {
  if (ec == beast::error::timeout) return "timed out";
  if (ec == asio::error::eof) return "the server closed the connection without a close frame";
  return ec.message();
}

// The upgrade and the events on a connected stream (plain, or TLS after its handshake).
template <typename Stream>
StreamEnd follow(asio::io_context& io, websocket::stream<Stream>& ws, const ServerUrl& server, const std::string& path,
                 const EventHandler& on_event) {
  const std::string url = server.ws_url(path);
  StreamEnd end;
  beast::error_code ec;
  // From here the websocket's own timeouts apply, not the TCP stream's.
  beast::get_lowest_layer(ws).expires_never();
  websocket::stream_base::timeout timeouts{};
  timeouts.handshake_timeout = kHandshakeTimeout;
  timeouts.idle_timeout = kIdleTimeout;
  timeouts.keep_alive_pings = true;
  ws.set_option(timeouts);
  if (!server.bearer_token.empty())
    ws.set_option(websocket::stream_base::decorator([token = server.bearer_token](websocket::request_type& req) {
      req.set(http::field::authorization, "Bearer " + token);
    }));

  websocket::response_type upgrade_answer;
  ec = run_to_completion(io, [&](auto handler) {
    ws.async_handshake(upgrade_answer, server.host_header, server.target(path), std::move(handler));
  });
  if (ec == websocket::error::upgrade_declined) {
    const unsigned status = upgrade_answer.result_int();
    const std::string error = error_text(status, upgrade_answer.body());
    if (status >= 400 && status < 500 && status != 429)
      throw ClientError(kExitRefused, error + " (GET " + url + ": HTTP " + std::to_string(status) + ")");
    if (const auto field = upgrade_answer.find(http::field::retry_after); field != upgrade_answer.end()) {
      unsigned seconds = 0;
      if (std::sscanf(std::string(field->value()).c_str(), "%u", &seconds) == 1)
        end.retry_after = std::chrono::seconds(seconds);
    }
    end.why = "upgrade refused with HTTP " + std::to_string(status) + ", " + error;
    return end;
  }
  if (ec) {
    end.why = "handshake failed: " + describe(ec);
    return end;
  }

  beast::flat_buffer frame;
  while (true) {
    frame.clear();
    ec = run_to_completion(io, [&](auto handler) { ws.async_read(frame, std::move(handler)); });
    if (ec == websocket::error::closed) {
      const auto& close = ws.reason();
      end.why = "closed by the server (" + std::to_string(close.code) +
                (close.reason.empty() ? "" : " " + std::string(close.reason.data(), close.reason.size())) + ")";
      return end;
    }
    if (ec) {
      end.why = "connection lost: " + describe(ec);
      return end;
    }
    if (!ws.got_text()) continue;  // a preview; this client asked for none

    const auto data = frame.cdata();
    v1::Event event;
    try {
      wire::from_json(std::string_view(static_cast<const char*>(data.data()), data.size()), event, wire::UnknownFields::ignore);
    } catch (const wire::WireError& error) {
      std::fprintf(stderr, "radbake: ignoring a frame from %s that is not an Event: %s\n", url.c_str(), error.what());
      continue;
    }
    end.saw_event = true;
    if (!on_event(event)) {
      // Sends our close and waits for the server's; the stream is done either way.
      run_to_completion(io, [&](auto handler) { ws.async_close(websocket::close_code::normal, std::move(handler)); });
      end.why = "closed by the client";
      return end;
    }
  }
}

}  // namespace

StreamEnd stream_events(const ServerUrl& server, std::string_view job_id, const EventHandler& on_event) {
  const std::string path = "/v1/jobs/" + percent_encode(job_id) + "/events?preview=none";
  StreamEnd end;

  asio::io_context io;
  tcp::resolver resolver(io);
  beast::error_code ec;
  const auto endpoints = resolver.resolve(server.host, server.port, ec);
  if (ec) {
    end.why = "cannot resolve " + server.host + ": " + ec.message();
    return end;
  }
  beast::tcp_stream tcp(io);
  tcp.expires_after(kConnectTimeout);
  ec = run_to_completion(io, [&](auto handler) { tcp.async_connect(endpoints, std::move(handler)); });
  if (ec) {
    end.why = "connect failed: " + describe(ec);
    return end;
  }
  if (!server.tls) {
    websocket::stream<beast::tcp_stream> ws(std::move(tcp));
    return follow(io, ws, server, path, on_event);
  }
  const auto context = client_tls_context(server);
  websocket::stream<TlsStream> ws(std::move(tcp), *context);
  prepare_tls_stream(ws.next_layer(), server);
  beast::get_lowest_layer(ws).expires_after(kConnectTimeout);
  ec = run_to_completion(io, [&](auto handler) { ws.next_layer().async_handshake(asio::ssl::stream_base::client, std::move(handler)); });
  if (ec) {
    // An untrusted certificate will not become trusted on a reconnection.
    if (ec.category() == asio::error::get_ssl_category() || ec.category() == asio::ssl::error::get_stream_category())
      throw ClientError(kExitUnreachable, "radbake: " + server.ws_url(path) + ": " + tls_failure_text(ec, server));
    end.why = "TLS handshake failed: " + describe(ec);
    return end;
  }
  return follow(io, ws, server, path, on_event);
}

}  // namespace radbake::client
