// Requests to the daemon's HTTP API with the client's retry policy (docs/api.md, "The client").
#pragma once

#include <filesystem>
#include <string>
#include <string_view>
#include <utility>
#include <vector>

#include <boost/beast/http/verb.hpp>

#include "server_url.h"

namespace radbake::client {

struct HttpRequest {
  boost::beast::http::verb method = boost::beast::http::verb::get;
  std::string path;          // API path and query without the server's prefix: "/v1/jobs?page_size=100"
  std::string content_type;  // empty when there is no body
  std::string body;
  std::vector<std::pair<std::string, std::string>> headers;  // more fields, e.g. Idempotency-Key
};

struct HttpResponse {
  unsigned status = 0;
  std::string body;
};

class HttpClient {
 public:
  explicit HttpClient(ServerUrl server) : server_(std::move(server)) {}

  const ServerUrl& server() const { return server_; }

  // Sends `request` until it gets a 2xx answer, which it returns. 429, 503 and connection
  // failures (refused, reset, timed out) are retried with the same request (so the same
  // Idempotency-Key) under the retry policy (retry.h). Throws ClientError: kExitRefused with the
  // server's error for any other 4xx; kExitUnreachable when the retries are spent, the host
  // does not resolve, or for another 5xx.
  HttpResponse send(const HttpRequest& request) const;

  // GETs `path` into `destination` as it arrives (the file is truncated at each attempt); retries
  // and errors as send(). Throws ClientError(kExitUsage) when `destination` cannot be written.
  void download(const std::string& path, const std::filesystem::path& destination) const;

 private:
  HttpResponse send_with_retries(const HttpRequest& request, const std::filesystem::path* download_to) const;

  ServerUrl server_;
};

// "error: <code>: <message>" from an ErrorResponse body, or the status and the start of the body
// when the body is not one (a proxy's HTML page, say).
std::string error_text(unsigned status, std::string_view body);

}  // namespace radbake::client
