// Request parsing the job API needs and Beast does not provide: query strings, percent-decoding,
// path segments and multipart/form-data bodies. Errors are ApiErrors (400) naming the fault.
#pragma once

#include <map>
#include <string>
#include <string_view>
#include <vector>

namespace radbake::service {

std::string percent_decode(std::string_view text, bool plus_is_space);

struct Target {
  std::vector<std::string> segments;  // "/v1/jobs/j-1" -> {"v1", "jobs", "j-1"}, each percent-decoded
  std::vector<std::pair<std::string, std::string>> query;  // in order; keys may repeat
};
Target parse_target(std::string_view target);

// The first value of `key` in the query, or null.
const std::string* query_value(const Target& t, std::string_view key);
// `key` as a number in [lo, hi], `fallback` when absent; anything else is a 400 naming the key.
double query_number(const Target& t, std::string_view key, double fallback, double lo, double hi);

// What a WebSocket subscriber asks of previews (docs/api.md "Events"): preview=png|half|none
// (default png), preview_size 16..1024 (default 256), preview_hz 0.1..30 (default 2).
struct PreviewRequest {
  enum class Format { png, half, none };
  Format format = Format::png;
  int max_size = 256;
  double hz = 2;
};
PreviewRequest parse_preview_request(const Target& t);

struct MultipartPart {
  std::string name, filename, content_type;
  std::string_view body;  // into the request body
};
// `content_type`: the request's header, which carries the boundary.
std::vector<MultipartPart> parse_multipart(std::string_view content_type, std::string_view body);

// Which browsers may drive the daemon. A page on another site must not submit or cancel jobs on a
// developer's local daemon, nor open its event streams, and a name that resolves to 127.0.0.1
// (DNS rebinding) must not make a foreign page same-origin with it.
struct CrossSitePolicy {
  bool loopback = false;                     // the listener is bound to a loopback address
  std::vector<std::string> allowed_origins;  // --allow-origin: "scheme://host[:port]", or "*"
  std::vector<std::string> allowed_hosts;    // --allow-host: more Host names a loopback daemon answers to
};

// Why a request must be refused, or "" to serve it. `host` and `origin` are the headers (empty:
// absent); `state_changing`: POST, PUT, PATCH, DELETE or a WebSocket upgrade.
//   - Bound to loopback, the Host must name this machine (localhost, 127.0.0.1, [::1]) or an
//     allowed host; a request without Host (HTTP/1.0) is served.
//   - A state-changing request that carries an Origin (browsers always send one for these) must
//     come from the page's own origin (http:// or https:// plus the Host) or an allowed one.
//     Clients that send no Origin (radbake, curl) are not browsers and are served.
std::string cross_site_refusal(const CrossSitePolicy& policy, std::string_view host, std::string_view origin, bool state_changing);

}  // namespace radbake::service
