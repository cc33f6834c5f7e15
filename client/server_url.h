// Where the daemon is: http://HOST[:PORT][/prefix], parsed by hand (Boost 1.74 has no Boost.URL).
#pragma once

#include <string>
#include <string_view>

namespace radbake::client {

struct ServerUrl {
  std::string host;         // for the resolver: "127.0.0.1", "::1" (no brackets), "bake.example"
  std::string port;         // "8765"; 80 when the URL names none
  std::string host_header;  // for the Host header: "HOST:PORT", IPv6 in brackets
  std::string prefix;       // "" or "/radbake": prepended to every API path, no trailing '/'

  // "http://HOST:PORT/prefix" + path_and_query, for messages.
  std::string http_url(std::string_view path_and_query) const;
  // "ws://HOST:PORT/prefix" + path_and_query, for messages.
  std::string ws_url(std::string_view path_and_query) const;
  // The request target for an API path: prefix + path_and_query.
  std::string target(std::string_view path_and_query) const;
};

// Throws ClientError(kExitUsage) naming the URL when it is not http://HOST[:PORT][/prefix].
ServerUrl parse_server_url(std::string_view url);

// Percent-encodes everything but RFC 3986's unreserved characters, for a path segment or a
// query value (a job id, a state filter).
std::string percent_encode(std::string_view text);

}  // namespace radbake::client
