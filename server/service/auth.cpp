#include "auth.h"

#include <openssl/crypto.h>
#include <openssl/evp.h>
#include <openssl/hmac.h>
#include <openssl/rand.h>

#include <algorithm>
#include <cctype>
#include <charconv>
#include <fstream>
#include <sstream>
#include <stdexcept>

namespace radbake::service {
namespace {

Authenticator::Digest sha256(std::string_view bytes) {
  Authenticator::Digest digest{};
  unsigned length = 0;
  if (EVP_Digest(bytes.data(), bytes.size(), digest.data(), &length, EVP_sha256(), nullptr) != 1 || length != digest.size())
    throw std::runtime_error("SHA-256 failed (OpenSSL EVP_Digest)");
  return digest;
}

std::string hex(const unsigned char* bytes, std::size_t length) {
  static const char* digits = "0123456789abcdef";
  std::string out;
  out.reserve(length * 2);
  for (std::size_t i = 0; i < length; ++i) {
    out += digits[bytes[i] >> 4];
    out += digits[bytes[i] & 15];
  }
  return out;
}

bool parse_hex(std::string_view text, unsigned char* out, std::size_t length) {
  if (text.size() != length * 2) return false;
  auto nibble = [](char c) -> int {
    if (c >= '0' && c <= '9') return c - '0';
    if (c >= 'a' && c <= 'f') return c - 'a' + 10;
    if (c >= 'A' && c <= 'F') return c - 'A' + 10;
    return -1;
  };
  for (std::size_t i = 0; i < length; ++i) {
    const int hi = nibble(text[2 * i]), lo = nibble(text[2 * i + 1]);
    if (hi < 0 || lo < 0) return false;
    out[i] = static_cast<unsigned char>(hi << 4 | lo);
  }
  return true;
}

std::string_view trim(std::string_view s) {
  while (!s.empty() && std::isspace(static_cast<unsigned char>(s.front()))) s.remove_prefix(1);
  while (!s.empty() && std::isspace(static_cast<unsigned char>(s.back()))) s.remove_suffix(1);
  return s;
}

std::int64_t unix_seconds(Authenticator::Clock::time_point t) {
  return std::chrono::duration_cast<std::chrono::seconds>(t.time_since_epoch()).count();
}

}  // namespace

std::shared_ptr<const Authenticator> Authenticator::from_file(const std::filesystem::path& file) {
  std::ifstream in(file, std::ios::binary);
  if (!in) throw std::runtime_error("--auth-token-file " + file.string() + ": cannot be read");
  std::ostringstream text;
  text << in.rdbuf();
  return from_text(text.str(), file.string());
}

std::shared_ptr<const Authenticator> Authenticator::from_text(std::string_view text, const std::string& source) {
  std::vector<Digest> digests;
  int line_number = 0;
  while (!text.empty()) {
    const std::size_t end = text.find('\n');
    const std::string_view line = trim(text.substr(0, end));
    text.remove_prefix(end == std::string_view::npos ? text.size() : end + 1);
    ++line_number;
    if (line.empty() || line.front() == '#') continue;
    const std::string where = source + ":" + std::to_string(line_number);
    if (line.find_first_of(" \t") != std::string_view::npos)
      throw std::runtime_error(where + ": a token is one word (no spaces inside)");
    if (line.starts_with("sha256:")) {
      Digest digest{};
      if (!parse_hex(line.substr(7), digest.data(), digest.size()))
        throw std::runtime_error(where + ": sha256: must be followed by 64 hex digits");
      digests.push_back(digest);
      continue;
    }
    // A token short enough to guess is refused: a farm's API is reachable by many.
    if (line.size() < 16) throw std::runtime_error(where + ": a token of " + std::to_string(line.size()) + " characters; use 16 or more");
    digests.push_back(sha256(line));
  }
  if (digests.empty()) throw std::runtime_error(source + ": no tokens (one per line, or sha256:<hex> of one)");
  return std::shared_ptr<const Authenticator>(new Authenticator(std::move(digests)));
}

Authenticator::Authenticator(std::vector<Digest> digests) : digests_(std::move(digests)) {
  // Every daemon given the same file derives the same key; the order of its lines does not count.
  std::vector<Digest> sorted = digests_;
  std::sort(sorted.begin(), sorted.end());
  std::string material = "radbake event-stream ticket key v1";
  for (const Digest& d : sorted) material.append(reinterpret_cast<const char*>(d.data()), d.size());
  ticket_key_ = sha256(material);
}

bool Authenticator::accepts(std::string_view token) const {
  const Digest presented = sha256(token);
  int matched = 0;
  for (const Digest& d : digests_) matched |= CRYPTO_memcmp(presented.data(), d.data(), d.size()) == 0;
  return matched != 0;
}

bool Authenticator::accepts_authorization(std::string_view header) const {
  header = trim(header);
  constexpr std::string_view kScheme = "bearer ";
  if (header.size() <= kScheme.size()) return false;
  for (std::size_t i = 0; i < kScheme.size(); ++i)
    if (std::tolower(static_cast<unsigned char>(header[i])) != kScheme[i]) return false;
  return accepts(trim(header.substr(kScheme.size())));
}

std::string Authenticator::ticket_mac(std::string_view job_id, std::string_view expiry_and_nonce) const {
  std::string message(job_id);
  message += '\n';
  message += expiry_and_nonce;
  unsigned char mac[EVP_MAX_MD_SIZE];
  unsigned length = 0;
  if (!HMAC(EVP_sha256(), ticket_key_.data(), static_cast<int>(ticket_key_.size()), reinterpret_cast<const unsigned char*>(message.data()),
            message.size(), mac, &length))
    throw std::runtime_error("HMAC-SHA256 failed (OpenSSL)");
  return hex(mac, length);
}

std::string Authenticator::issue_ticket(std::string_view job_id, Clock::time_point now) const {
  unsigned char nonce[16];
  if (RAND_bytes(nonce, sizeof nonce) != 1) throw std::runtime_error("no random bytes for a ticket (OpenSSL RAND_bytes)");
  const std::string body = std::to_string(unix_seconds(now + kTicketLifetime)) + "." + hex(nonce, sizeof nonce);
  return body + "." + ticket_mac(job_id, body);
}

bool Authenticator::redeem_ticket(std::string_view ticket, std::string_view job_id, Clock::time_point now) const {
  const std::size_t last_dot = ticket.rfind('.');
  if (last_dot == std::string_view::npos || ticket.size() - last_dot - 1 != 64) return false;
  const std::string_view body = ticket.substr(0, last_dot);
  const std::size_t dot = body.find('.');
  if (dot == std::string_view::npos || body.size() - dot - 1 != 32) return false;
  std::int64_t expiry = 0;
  const auto [end, ec] = std::from_chars(body.data(), body.data() + dot, expiry);
  if (ec != std::errc() || end != body.data() + dot) return false;
  const std::string expected = ticket_mac(job_id, body);
  if (CRYPTO_memcmp(expected.data(), ticket.data() + last_dot + 1, expected.size()) != 0) return false;
  const std::int64_t now_s = unix_seconds(now);
  if (now_s >= expiry) return false;
  const std::string nonce(body.substr(dot + 1));
  const std::lock_guard lock(used_mutex_);
  used_.erase(used_.begin(), used_.upper_bound(now_s));  // expired ones can no longer be replayed anyway
  for (auto [it, last] = used_.equal_range(expiry); it != last; ++it)
    if (it->second == nonce) return false;
  used_.emplace(expiry, nonce);
  return true;
}

}  // namespace radbake::service
