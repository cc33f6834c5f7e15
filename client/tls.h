// The client's side of https:// and wss://: the daemon's certificate is checked against --ca-file
// (or the system's trusted roots) and against the host name in the URL, which is also sent as
// SNI so that a proxy serving several names picks the right certificate.
#pragma once

#include <memory>

#include <boost/asio/ssl/context.hpp>
#include <boost/beast/core/tcp_stream.hpp>
#include <boost/beast/ssl/ssl_stream.hpp>

#include "server_url.h"

namespace radbake::client {

using TlsStream = boost::beast::ssl_stream<boost::beast::tcp_stream>;

// Throws ClientError(kExitUsage) naming --ca-file when it cannot be loaded.
std::shared_ptr<boost::asio::ssl::context> client_tls_context(const ServerUrl& server);

// SNI and the host name check on a stream not yet handshaken.
void prepare_tls_stream(TlsStream& stream, const ServerUrl& server);

// Why a TLS handshake failed, for a message: OpenSSL's reason and, for an untrusted certificate,
// what to give.
std::string tls_failure_text(const boost::system::error_code& ec, const ServerUrl& server);

}  // namespace radbake::client
