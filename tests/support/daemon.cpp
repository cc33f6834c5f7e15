#include "daemon.h"

#include <arpa/inet.h>
#include <fcntl.h>
#include <netinet/in.h>
#include <signal.h>
#include <sys/socket.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <cstdio>
#include <fstream>
#include <random>
#include <sstream>
#include <stdexcept>
#include <thread>

#include <gtest/gtest.h>

#include <boost/asio/connect.hpp>
#include <boost/asio/io_context.hpp>
#include <boost/asio/ip/tcp.hpp>
#include <boost/beast/core.hpp>
#include <boost/beast/http.hpp>
#include <boost/beast/websocket.hpp>

#ifndef RADBAKE_SERVER_BINARY
#error "RADBAKE_SERVER_BINARY must name the radbake-server binary"
#endif
#ifndef RADBAKE_CLIENT_BINARY
#error "RADBAKE_CLIENT_BINARY must name the radbake binary"
#endif

namespace radbake::test {
namespace fs = std::filesystem;
namespace asio = boost::asio;
namespace beast = boost::beast;
namespace http = beast::http;
namespace websocket = beast::websocket;
using tcp = asio::ip::tcp;

std::string read_file(const fs::path& path) {
  std::ifstream in(path, std::ios::binary);
  std::ostringstream bytes;
  bytes << in.rdbuf();
  return bytes.str();
}

void write_file(const fs::path& path, const std::string& bytes) {
  std::ofstream out(path, std::ios::binary);
  out << bytes;
  if (!out) throw std::runtime_error("cannot write " + path.string());
}

void print_log_tail(const std::string& heading, const fs::path& log, std::size_t bytes) {
  const std::string text = read_file(log);
  std::fprintf(stderr, "--- %s:\n%s\n--- end\n", heading.c_str(), text.substr(text.size() > bytes ? text.size() - bytes : 0).c_str());
}

TempDir::TempDir(const std::string& prefix) {
  std::random_device random;
  path_ = fs::temp_directory_path() / (prefix + "-" + std::to_string(::getpid()) + "-" + std::to_string(random()));
  fs::create_directories(path_);
}

TempDir::~TempDir() {
  std::error_code ec;
  fs::remove_all(path_, ec);
}

pid_t spawn_process(const std::vector<std::string>& argv, const fs::path& out, const fs::path& err,
                    const std::map<std::string, std::string>& env) {
  const pid_t pid = ::fork();
  if (pid < 0) throw std::runtime_error("fork failed");
  if (pid == 0) {
    const int out_fd = ::open(out.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
    const int err_fd = ::open(err.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
    ::dup2(out_fd, 1);
    ::dup2(err_fd, 2);
    for (const auto& [k, v] : env) ::setenv(k.c_str(), v.c_str(), 1);
    std::vector<char*> args;
    for (const std::string& a : argv) args.push_back(const_cast<char*>(a.c_str()));
    args.push_back(nullptr);
    ::execv(args[0], args.data());
    ::_exit(127);
  }
  return pid;
}

unsigned short free_port() {
  unsigned ephemeral_first = 32768;
  std::ifstream range("/proc/sys/net/ipv4/ip_local_port_range");
  range >> ephemeral_first;
  // Ports 10000 and up: below them sit the well-known and registered services a machine may run.
  const unsigned lowest = 10000, highest = std::max(ephemeral_first, lowest + 1000) - 1;
  std::mt19937 pick(std::random_device{}());
  std::uniform_int_distribution<unsigned> port(lowest, highest);
  asio::io_context io;
  for (int attempt = 0; attempt < 200; ++attempt) {
    const auto candidate = static_cast<unsigned short>(port(pick));
    tcp::acceptor acceptor(io);
    boost::system::error_code error;
    acceptor.open(tcp::v4(), error);
    if (!error) acceptor.bind(tcp::endpoint(asio::ip::make_address("127.0.0.1"), candidate), error);
    if (!error) return candidate;
  }
  throw std::runtime_error("free_port: no free loopback port between " + std::to_string(lowest) + " and " + std::to_string(highest));
}

namespace {

int exit_code_of(int status) {
  if (WIFEXITED(status)) return WEXITSTATUS(status);
  if (WIFSIGNALED(status)) return 128 + WTERMSIG(status);
  return -1;
}

}  // namespace

Daemon::Daemon(const fs::path& data_dir, std::vector<std::string> extra_args, unsigned short port) {
  log_dir_ = data_dir.parent_path() / (data_dir.filename().string() + "-log-" + std::to_string(std::random_device{}()));
  fs::create_directories(log_dir_);
  std::vector<std::string> argv = {RADBAKE_SERVER_BINARY, "serve", "--listen", "127.0.0.1:" + std::to_string(port),
                                   "--data-dir", data_dir.string(), "--vulkan-validation"};
  argv.insert(argv.end(), extra_args.begin(), extra_args.end());
  pid_ = spawn_process(argv, log_dir_ / "stdout", log_dir_ / "stderr", {});
  // The daemon prints its bound address once the socket listens (after recovering its jobs).
  const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(120);
  while (std::chrono::steady_clock::now() < deadline) {
    const std::string out = read_file(log_dir_ / "stdout");
    // http:// or https:// (--tls-cert)
    const std::size_t at = out.find("://127.0.0.1:", out.find("listening on "));
    if (out.find("listening on ") != std::string::npos && at != std::string::npos && out.find('\n', at) != std::string::npos) {
      port_ = static_cast<unsigned short>(std::stoi(out.substr(at + 13)));
      return;
    }
    int status = 0;
    if (::waitpid(pid_, &status, WNOHANG) == pid_) {
      pid_ = -1;
      throw std::runtime_error("radbake-server exited before listening:\n" + read_file(log_dir_ / "stderr"));
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
  }
  throw std::runtime_error("radbake-server did not start listening within 120 s:\n" + read_file(log_dir_ / "stderr"));
}

Daemon::~Daemon() {
  // A daemon that ended on its own, or one in a failed test, says why on the test's output before
  // its log goes: a reset connection alone does not tell a crash from a dropped request.
  std::string ended_on_its_own;
  if (pid_ > 0) {
    int status = 0;
    if (::waitpid(pid_, &status, WNOHANG) == pid_) {
      ended_on_its_own = "it had exited with " + std::to_string(exit_code_of(status));
    } else {
      ::kill(pid_, SIGKILL);
      ::waitpid(pid_, &status, 0);
    }
  }
  if (!ended_on_its_own.empty() || ::testing::Test::HasFailure())
    print_log_tail("radbake-server on port " + std::to_string(port_) + " (" +
                       (ended_on_its_own.empty() ? "killed by the test" : ended_on_its_own) + "), the end of its stderr",
                   log_dir_ / "stderr");
  std::error_code ec;
  fs::remove_all(log_dir_, ec);
}

bool Daemon::running() {
  if (pid_ <= 0) return false;
  int status = 0;
  if (::waitpid(pid_, &status, WNOHANG) == pid_) {
    pid_ = -1;
    return false;
  }
  return true;
}

int Daemon::stop(int signal, std::chrono::seconds timeout) {
  if (pid_ <= 0) return -1;
  ::kill(pid_, signal);
  const auto deadline = std::chrono::steady_clock::now() + timeout;
  while (std::chrono::steady_clock::now() < deadline) {
    int status = 0;
    if (::waitpid(pid_, &status, WNOHANG) == pid_) {
      pid_ = -1;
      return exit_code_of(status);
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
  }
  ::kill(pid_, SIGKILL);
  int status = 0;
  ::waitpid(pid_, &status, 0);
  pid_ = -1;
  return -2;  // did not exit in time
}

std::string Daemon::stderr_text() const { return read_file(log_dir_ / "stderr"); }

HttpReply http_request(unsigned short port, const std::string& method, const std::string& target, const std::string& body,
                       const std::map<std::string, std::string>& headers) {
  asio::io_context io;
  beast::tcp_stream stream(io);
  stream.expires_after(std::chrono::seconds(120));
  stream.connect(tcp::endpoint(asio::ip::make_address("127.0.0.1"), port));
  http::request<http::string_body> req{http::string_to_verb(method), target, 11};
  req.set(http::field::host, "127.0.0.1");
  for (const auto& [k, v] : headers) req.set(k, v);
  req.body() = body;
  if (!body.empty() || method == "POST") req.prepare_payload();
  beast::error_code ec;
  // A server may answer before it has read the whole body (413): the answer still counts.
  beast::error_code write_error;
  http::write(stream, req, write_error);
  beast::flat_buffer buffer;
  http::response_parser<http::string_body> parser;
  parser.body_limit(1u << 30);
  http::read(stream, buffer, parser, ec);
  if (ec)
    throw std::runtime_error(method + " " + target + ": " + ec.message() +
                             (write_error ? " (writing the request: " + write_error.message() + ")" : ""));
  HttpReply reply;
  const auto& res = parser.get();
  reply.status = res.result_int();
  for (const auto& field : res) {
    std::string name(field.name_string());
    for (char& c : name) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
    reply.headers[name] = std::string(field.value());
  }
  reply.body = res.body();
  stream.socket().shutdown(tcp::socket::shutdown_both, ec);
  return reply;
}

struct WebSocketClient::Impl {
  asio::io_context io;
  websocket::stream<beast::tcp_stream> ws{io};
  beast::flat_buffer buffer;
};

WebSocketClient::WebSocketClient(unsigned short port, const std::string& target, int receive_buffer_bytes) : impl_(new Impl) {
  if (receive_buffer_bytes > 0) {
    auto& socket = beast::get_lowest_layer(impl_->ws).socket();
    socket.open(tcp::v4());
    socket.set_option(asio::socket_base::receive_buffer_size(receive_buffer_bytes));
  }
  beast::get_lowest_layer(impl_->ws).connect(tcp::endpoint(asio::ip::make_address("127.0.0.1"), port));
  impl_->ws.handshake("127.0.0.1", target);
  impl_->ws.read_message_max(64u << 20);
}

WebSocketClient::~WebSocketClient() { delete impl_; }

std::optional<WebSocketClient::Message> WebSocketClient::read(std::chrono::seconds timeout) {
  std::optional<Message> message;
  bool done = false;
  impl_->buffer.clear();
  impl_->ws.async_read(impl_->buffer, [&](beast::error_code ec, std::size_t) {
    done = true;
    if (ec) {
      close_code_ = ec == websocket::error::closed ? static_cast<int>(impl_->ws.reason().code) : -2;
      return;
    }
    message = Message{impl_->ws.got_binary(), beast::buffers_to_string(impl_->buffer.data())};
  });
  impl_->io.restart();
  impl_->io.run_for(timeout);
  if (!done) {
    beast::get_lowest_layer(impl_->ws).close();
    impl_->io.restart();
    impl_->io.run();
    close_code_ = -3;  // timed out
  }
  return message;
}

StalledSubscriber::StalledSubscriber(unsigned short port, const std::string& target) {
  fd_ = ::socket(AF_INET, SOCK_STREAM, 0);
  // A small receive window, so the server's side fills quickly.
  const int window = 4096;
  ::setsockopt(fd_, SOL_SOCKET, SO_RCVBUF, &window, sizeof window);
  sockaddr_in address{};
  address.sin_family = AF_INET;
  address.sin_port = htons(port);
  address.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  if (::connect(fd_, reinterpret_cast<sockaddr*>(&address), sizeof address) != 0) throw std::runtime_error("connect failed");
  const std::string handshake = "GET " + target +
                                " HTTP/1.1\r\nHost: 127.0.0.1\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n"
                                "Sec-WebSocket-Key: c3RhbGxlZCBzdWJzY3JpYg==\r\nSec-WebSocket-Version: 13\r\n\r\n";
  if (::write(fd_, handshake.data(), handshake.size()) != static_cast<ssize_t>(handshake.size()))
    throw std::runtime_error("handshake write failed");
}

StalledSubscriber::~StalledSubscriber() {
  if (fd_ >= 0) ::close(fd_);
}

CommandResult run_command(const std::vector<std::string>& argv, const std::map<std::string, std::string>& env) {
  TempDir logs("radbake-cmd");
  const pid_t pid = spawn_process(argv, logs.path() / "out", logs.path() / "err", env);
  int status = 0;
  ::waitpid(pid, &status, 0);
  return {exit_code_of(status), read_file(logs.path() / "out"), read_file(logs.path() / "err")};
}

CommandResult run_client(const std::string& server_url, const std::vector<std::string>& args,
                         const std::map<std::string, std::string>& env) {
  std::vector<std::string> argv = {RADBAKE_CLIENT_BINARY};
  argv.insert(argv.end(), args.begin(), args.end());
  std::map<std::string, std::string> all_env = env;
  all_env["RADBAKE_SERVER"] = server_url;
  return run_command(argv, all_env);
}

}  // namespace radbake::test
