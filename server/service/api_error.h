// The refusals the daemon answers with, apart from the service that raises most of them, so the
// request parsers (http_util.h) and their fuzz targets need nothing else.
#pragma once

#include <stdexcept>
#include <string>

namespace radbake::service {

// A refusal the client should see as it is: HTTP status, stable code, message, field at fault.
class ApiError : public std::runtime_error {
 public:
  ApiError(unsigned status, std::string error_code, const std::string& message, std::string field_at_fault = {},
           int retry_after_seconds = 0)
      : std::runtime_error(message), http_status(status), code(std::move(error_code)), field(std::move(field_at_fault)),
        retry_after_s(retry_after_seconds) {}
  unsigned http_status;
  std::string code;
  std::string field;
  int retry_after_s;
};

}  // namespace radbake::service
