#include "tls.h"

#include <openssl/ssl.h>
#include <openssl/x509v3.h>

#include <boost/asio/ip/address.hpp>
#include <boost/asio/ssl/host_name_verification.hpp>
#include <boost/asio/ssl/error.hpp>

#include "client_error.h"

namespace radbake::client {

namespace ssl = boost::asio::ssl;

std::shared_ptr<ssl::context> client_tls_context(const ServerUrl& server) {
  auto context = std::make_shared<ssl::context>(ssl::context::tls_client);
  context->set_options(ssl::context::default_workarounds | ssl::context::no_sslv2 | ssl::context::no_sslv3 | ssl::context::no_tlsv1 |
                       ssl::context::no_tlsv1_1);
  boost::system::error_code ec;
  if (server.ca_file.empty()) {
    context->set_default_verify_paths(ec);
    if (ec) throw ClientError(kExitUsage, "radbake: the system's trusted certificates cannot be loaded: " + ec.message() + "; give --ca-file");
  } else {
    context->load_verify_file(server.ca_file, ec);
    if (ec) throw ClientError(kExitUsage, "radbake: --ca-file " + server.ca_file + ": " + ec.message());
  }
  context->set_verify_mode(ssl::verify_peer);
  return context;
}

void prepare_tls_stream(TlsStream& stream, const ServerUrl& server) {
  boost::system::error_code not_an_address;
  boost::asio::ip::make_address(server.host, not_an_address);
  // SNI carries names only (RFC 6066); an IP address is checked against the certificate's
  // IP entries by the verification below.
  if (not_an_address) SSL_set_tlsext_host_name(stream.native_handle(), server.host.c_str());
  stream.set_verify_callback(ssl::host_name_verification(server.host));
}

std::string tls_failure_text(const boost::system::error_code& ec, const ServerUrl& server) {
  std::string text = "TLS handshake failed: " + ec.message();
  if (ec.category() == boost::asio::error::get_ssl_category() &&
      ERR_GET_REASON(static_cast<unsigned long>(ec.value())) == SSL_R_CERTIFICATE_VERIFY_FAILED)
    text += server.ca_file.empty() ? " (the daemon's certificate is not trusted here: give --ca-file with its CA)"
                                   : " (the daemon's certificate is not signed by --ca-file " + server.ca_file + ", or not for " + server.host + ")";
  return text;
}

}  // namespace radbake::client
