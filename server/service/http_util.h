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

struct MultipartPart {
  std::string name, filename, content_type;
  std::string_view body;  // into the request body
};
// `content_type`: the request's header, which carries the boundary.
std::vector<MultipartPart> parse_multipart(std::string_view content_type, std::string_view body);

}  // namespace radbake::service
