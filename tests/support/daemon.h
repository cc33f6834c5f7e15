// Real processes on loopback for the service tests: the daemon started on an ephemeral port with
// a temporary data directory, a small synchronous HTTP client, a raw WebSocket client, and a
// runner for the `radbake` client binary.
#pragma once

#include <sys/types.h>

#include <chrono>
#include <filesystem>
#include <map>
#include <optional>
#include <string>
#include <vector>

namespace radbake::test {

// A fresh directory under the system temp dir, removed with the object.
class TempDir {
 public:
  explicit TempDir(const std::string& prefix);
  ~TempDir();
  TempDir(const TempDir&) = delete;
  TempDir& operator=(const TempDir&) = delete;
  const std::filesystem::path& path() const { return path_; }

 private:
  std::filesystem::path path_;
};

class Daemon {
 public:
  // Starts `radbake-server serve --listen 127.0.0.1:0 --data-dir DIR --vulkan-validation ARGS...`
  // and waits for its "listening on" line. `port` 0: any free port (a restart passes the old one).
  Daemon(const std::filesystem::path& data_dir, std::vector<std::string> extra_args = {}, unsigned short port = 0);
  ~Daemon();  // SIGKILL if still running
  Daemon(const Daemon&) = delete;
  Daemon& operator=(const Daemon&) = delete;

  unsigned short port() const { return port_; }
  std::string url() const { return "http://127.0.0.1:" + std::to_string(port_); }
  pid_t pid() const { return pid_; }
  // Sends `signal` and waits for the exit; returns the exit status (or 128 + signal).
  int stop(int signal, std::chrono::seconds timeout = std::chrono::seconds(120));
  bool running();
  std::string stderr_text() const;

 private:
  pid_t pid_ = -1;
  unsigned short port_ = 0;
  std::filesystem::path log_dir_;
};

struct HttpReply {
  unsigned status = 0;
  std::map<std::string, std::string> headers;  // lower-cased names
  std::string body;
};

// One request on a fresh connection. `target` is sent exactly as given (no normalisation).
HttpReply http_request(unsigned short port, const std::string& method, const std::string& target, const std::string& body = {},
                       const std::map<std::string, std::string>& headers = {});

// A raw WebSocket subscriber.
class WebSocketClient {
 public:
  // `receive_buffer_bytes` > 0: the socket's SO_RCVBUF, set before connecting, so that a client
  // that stops reading fills the TCP window after a few KiB instead of megabytes.
  WebSocketClient(unsigned short port, const std::string& target, int receive_buffer_bytes = 0);
  ~WebSocketClient();
  struct Message {
    bool binary = false;
    std::string data;
  };
  // The next message, or nullopt when the server closed the stream (close_code() says how).
  std::optional<Message> read(std::chrono::seconds timeout = std::chrono::seconds(120));
  int close_code() const { return close_code_; }

 private:
  struct Impl;
  Impl* impl_;
  int close_code_ = -1;
};

// A connection that completes the WebSocket handshake and then never reads: the slowest
// possible subscriber.
class StalledSubscriber {
 public:
  StalledSubscriber(unsigned short port, const std::string& target);
  ~StalledSubscriber();

 private:
  int fd_ = -1;
};

// fork + exec of `argv` (argv[0] a path) with stdout and stderr to files and `env` on top of
// ours; the caller waits for it (Daemon does, for the daemon).
pid_t spawn_process(const std::vector<std::string>& argv, const std::filesystem::path& out, const std::filesystem::path& err,
                    const std::map<std::string, std::string>& env = {});
// A loopback TCP port nobody listened on a moment ago, for a server that cannot pick its own.
// It lies below the kernel's ephemeral range (ip_local_port_range), where no outgoing
// connection is given a local port: a port taken from that range (bind to port 0) could be
// handed to a client socket of a test running beside this one while the server restarts, and a
// NATS server restarted on the same port then failed to bind.
unsigned short free_port();

struct CommandResult {
  int exit_code = -1;
  std::string out, err;
};
// Runs the `radbake` client binary with `args`, RADBAKE_SERVER set to `server_url`.
CommandResult run_client(const std::string& server_url, const std::vector<std::string>& args,
                         const std::map<std::string, std::string>& env = {});
// Runs any command (argv[0] a path), capturing its output.
CommandResult run_command(const std::vector<std::string>& argv, const std::map<std::string, std::string>& env = {});

std::string read_file(const std::filesystem::path& path);
void write_file(const std::filesystem::path& path, const std::string& bytes);
// The last `bytes` of a log, on the test's stderr between "--- HEADING:" and "--- end", so that
// a failure says what the process behind it said before its directory goes.
void print_log_tail(const std::string& heading, const std::filesystem::path& log, std::size_t bytes = 16384);

}  // namespace radbake::test
