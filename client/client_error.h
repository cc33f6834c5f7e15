// The client's exit codes (docs/api.md, "The client") and the error that carries one to main().
#pragma once

#include <stdexcept>
#include <string>

namespace radbake::client {

// Exit status for CI gates; the numbers are part of the API.
enum ExitCode : int {
  kExitOk = 0,           // converged, or the request succeeded
  kExitUsage = 1,        // bad usage or a local error (file not found, cannot write --out)
  kExitBakeFailed = 2,
  kExitCancelled = 3,
  kExitStopped = 4,      // a budget ran out before converging
  kExitUnreachable = 5,  // unreachable, or still refusing after the retries
  kExitRefused = 6,      // the server refused the request (4xx)
};

// Ends the command: main() prints what() on stderr and exits with exit_code.
// what() is the whole line, already naming the URL, file or job at fault.
class ClientError : public std::runtime_error {
 public:
  ClientError(ExitCode exit_code, const std::string& message) : std::runtime_error(message), exit_code_(exit_code) {}
  ExitCode exit_code() const { return exit_code_; }

 private:
  ExitCode exit_code_;
};

}  // namespace radbake::client
