// Where the daemon is, http[s]://HOST[:PORT][/prefix] (parsed by hand: Boost 1.74 has no
// Boost.URL), and what the client shows it: a token, and the certificate authority it trusts.
#pragma once

#include <string>
#include <string_view>

namespace radbake::client {

struct ServerUrl {
  std::string host;         // for the resolver: "127.0.0.1", "::1" (no brackets), "bake.example"
  std::string port;         // "8765"; 80 (443 for https) when the URL names none
  std::string host_header;  // for the Host header: "HOST:PORT", IPv6 in brackets
  std::string prefix;       // "" or "/radbake": prepended to every API path, no trailing '/'
  // Sent as "Authorization: Bearer TOKEN" with every request, event streams included; empty:
  // none (--token-file or RADBAKE_TOKEN).
  std::string bearer_token;
  bool tls = false;     // https:// (and wss:// for event streams)
  std::string ca_file;  // PEM certificates to trust for tls (--ca-file); empty: the system's roots

  // "http[s]://HOST:PORT/prefix" + path_and_query, for messages.
  std::string http_url(std::string_view path_and_query) const;
  // "ws[s]://HOST:PORT/prefix" + path_and_query, for messages.
  std::string ws_url(std::string_view path_and_query) const;
  // The request target for an API path: prefix + path_and_query.
  std::string target(std::string_view path_and_query) const;
};

// Throws ClientError(kExitUsage) naming the URL when it is not http[s]://HOST[:PORT][/prefix].
ServerUrl parse_server_url(std::string_view url);

// The API token: RADBAKE_TOKEN's value when `token_file` is empty, else the file's first line that
// is neither blank nor a '#' comment, without the spaces around it. Empty when neither is given.
// Throws ClientError(kExitUsage) naming the file when it cannot be read or holds no token.
std::string read_bearer_token(const std::string& token_file);

// Percent-encodes everything but RFC 3986's unreserved characters, for a path segment or a
// query value (a job id, a state filter).
std::string percent_encode(std::string_view text);

}  // namespace radbake::client
