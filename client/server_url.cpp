#include "server_url.h"

#include <algorithm>
#include <cctype>
#include <cstdlib>
#include <fstream>

#include "client_error.h"

namespace radbake::client {
namespace {

ClientError bad_url(std::string_view url, std::string_view why) {
  return ClientError(kExitUsage, "radbake: bad server URL '" + std::string(url) + "' (--server or RADBAKE_SERVER): " +
                                     std::string(why) + "; expected http[s]://HOST:PORT[/prefix]");
}

bool is_unreserved(char c) {
  return std::isalnum(static_cast<unsigned char>(c)) || c == '-' || c == '.' || c == '_' || c == '~';
}

}  // namespace

std::string read_bearer_token(const std::string& token_file) {
  auto trim = [](std::string text) {
    const auto first = text.find_first_not_of(" \t\r\n");
    if (first == std::string::npos) return std::string();
    return text.substr(first, text.find_last_not_of(" \t\r\n") - first + 1);
  };
  if (token_file.empty()) {
    const char* env = std::getenv("RADBAKE_TOKEN");
    return env ? trim(env) : std::string();
  }
  std::ifstream in(token_file);
  if (!in) throw ClientError(kExitUsage, "radbake: --token-file " + token_file + ": cannot be read");
  for (std::string line; std::getline(in, line);) {
    line = trim(line);
    if (!line.empty() && line.front() != '#') return line;
  }
  throw ClientError(kExitUsage, "radbake: --token-file " + token_file + ": no token in it (one line, the token itself)");
}

std::string ServerUrl::http_url(std::string_view path_and_query) const {
  return (tls ? "https://" : "http://") + host_header + target(path_and_query);
}

std::string ServerUrl::ws_url(std::string_view path_and_query) const {
  return (tls ? "wss://" : "ws://") + host_header + target(path_and_query);
}

std::string ServerUrl::target(std::string_view path_and_query) const { return prefix + std::string(path_and_query); }

ServerUrl parse_server_url(std::string_view url) {
  const bool tls = url.starts_with("https://");
  if (!tls && !url.starts_with("http://")) throw bad_url(url, "it does not start with http:// or https://");
  std::string_view rest = url.substr(tls ? 8 : 7);

  const auto slash = rest.find('/');
  std::string_view authority = rest.substr(0, slash);
  std::string_view path = slash == std::string_view::npos ? std::string_view() : rest.substr(slash);
  if (path.find_first_of("?#") != std::string_view::npos) throw bad_url(url, "a query or fragment has no meaning here");
  if (authority.find('@') != std::string_view::npos) throw bad_url(url, "user info is not supported");

  ServerUrl server;
  server.tls = tls;
  std::string_view port;
  bool port_given = false;
  if (authority.starts_with('[')) {
    // IPv6 literal: [::1]:8765
    const auto close = authority.find(']');
    if (close == std::string_view::npos) throw bad_url(url, "unclosed '[' in the host");
    server.host = std::string(authority.substr(1, close - 1));
    std::string_view after = authority.substr(close + 1);
    if (!after.empty()) {
      if (after.front() != ':') throw bad_url(url, "expected ':' after the IPv6 address");
      port = after.substr(1);
      port_given = true;
    }
  } else {
    const auto colon = authority.rfind(':');
    server.host = std::string(authority.substr(0, colon));
    if (colon != std::string_view::npos) {
      port = authority.substr(colon + 1);
      port_given = true;
    }
    if (server.host.find(':') != std::string::npos) throw bad_url(url, "write an IPv6 host in brackets");
  }
  if (server.host.empty()) throw bad_url(url, "no host");

  if (!port_given) {
    server.port = tls ? "443" : "80";
  } else {
    if (port.empty() || port.size() > 5 || !std::all_of(port.begin(), port.end(), [](char c) { return c >= '0' && c <= '9'; }) ||
        std::stoi(std::string(port)) < 1 || std::stoi(std::string(port)) > 65535)
      throw bad_url(url, "the port must be a number 1..65535");
    server.port = std::string(port);
  }
  const bool is_ipv6 = server.host.find(':') != std::string::npos;
  server.host_header = (is_ipv6 ? "[" + server.host + "]" : server.host) + ":" + server.port;

  while (path.ends_with('/')) path.remove_suffix(1);
  server.prefix = std::string(path);
  return server;
}

std::string percent_encode(std::string_view text) {
  static constexpr char kHex[] = "0123456789ABCDEF";
  std::string encoded;
  encoded.reserve(text.size());
  for (const char c : text) {
    if (is_unreserved(c)) {
      encoded += c;
    } else {
      const auto byte = static_cast<unsigned char>(c);
      encoded += '%';
      encoded += kHex[byte >> 4];
      encoded += kHex[byte & 0xF];
    }
  }
  return encoded;
}

}  // namespace radbake::client
