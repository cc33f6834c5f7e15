// libFuzzer target: the request parsing the daemon does itself, before any job exists (issue 19
// item 4). The input is three fields split at the first two newlines: a request target (path
// and query), a Content-Type header, and a body. Through parse_target, the query numbers and the
// WebSocket subscriber's preview request, parse_multipart, percent_decode and the cross-site
// check. What they cannot take is an ApiError (400), never a crash; and every multipart part
// they return lies inside the body it came from, which this target checks.
#include <cstddef>
#include <cstdint>
#include <cstdlib>
#include <string>
#include <string_view>

#include "api_error.h"
#include "http_util.h"

namespace {

void check(bool holds) {
  if (!holds) std::abort();
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  using namespace radbake::service;
  const std::string input(reinterpret_cast<const char*>(data), size);
  const std::size_t first = input.find('\n');
  const std::size_t second = first == std::string::npos ? std::string::npos : input.find('\n', first + 1);
  const std::string_view all(input);
  const std::string_view target = all.substr(0, first);
  const std::string_view content_type = first == std::string::npos ? std::string_view{} : all.substr(first + 1, second - first - 1);
  const std::string_view body = second == std::string::npos ? std::string_view{} : all.substr(second + 1);

  try {
    const Target t = parse_target(target);
    try {
      const PreviewRequest preview = parse_preview_request(t);
      check(preview.max_size >= 16 && preview.max_size <= 1024 && preview.hz >= 0.1 && preview.hz <= 30);
    } catch (const ApiError& e) {
      check(e.http_status == 400 && !e.field.empty());
    }
    try {
      const double page_size = query_number(t, "page_size", 50, 1, 500);
      check(page_size >= 1 && page_size <= 500);
    } catch (const ApiError& e) {
      check(e.http_status == 400 && e.field == "page_size");
    }
  } catch (const ApiError& e) {
    check(e.http_status == 400);
  }
  try {
    for (const MultipartPart& part : parse_multipart(content_type, body))
      check(part.body.data() >= body.data() && part.body.data() + part.body.size() <= body.data() + body.size());
  } catch (const ApiError& e) {
    check(e.http_status == 400 || e.http_status == 415);
  }
  try {
    (void)percent_decode(target, true);
    (void)percent_decode(content_type, false);
  } catch (const ApiError& e) {
    check(e.http_status == 400);
  }
  CrossSitePolicy policy;
  policy.loopback = true;
  policy.allowed_origins = {"https://farm.example:8443"};
  policy.allowed_hosts = {"baker.local"};
  (void)cross_site_refusal(policy, target, content_type, true);
  policy.allowed_origins = {"*"};
  policy.loopback = false;
  (void)cross_site_refusal(policy, content_type, target, false);
  return 0;
}
