// Who may use the job API (docs/api.md, "Authentication"). With --auth-token-file, every /v1
// request must carry "Authorization: Bearer TOKEN" for one of the file's tokens. Browsers cannot
// set that header on a WebSocket, so an event stream may instead carry a ticket: short-lived,
// single-use, bound to one job, and signed with a key derived from the token file, so that any
// daemon of a farm that shares the file accepts a ticket another one issued.
#pragma once

#include <array>
#include <cstdint>
#include <chrono>
#include <filesystem>
#include <map>
#include <memory>
#include <mutex>
#include <string>
#include <string_view>
#include <vector>

namespace radbake::service {

class Authenticator {
 public:
  using Digest = std::array<unsigned char, 32>;
  using Clock = std::chrono::system_clock;
  static constexpr std::chrono::seconds kTicketLifetime{60};

  // Reads FILE: one token per line, or "sha256:<64 hex digits>" of one, so that the file need not
  // hold the secret itself; blank lines and lines starting with '#' are skipped, and spaces around
  // a token are not part of it. Throws std::runtime_error naming the file and line of anything
  // else, and for a file without tokens (a daemon that accepts no token is a mistake).
  static std::shared_ptr<const Authenticator> from_file(const std::filesystem::path& file);
  // The same from the file's text; `source` names it in errors.
  static std::shared_ptr<const Authenticator> from_text(std::string_view text, const std::string& source);

  // Whether `token` is one of the file's. Every digest is compared, in constant time, so the
  // time taken tells nothing of how close a guess came.
  bool accepts(std::string_view token) const;
  // The value of an Authorization header: "Bearer TOKEN" (the scheme in any case).
  bool accepts_authorization(std::string_view header) const;

  // A ticket for `job_id`'s event stream: "<expiry>.<nonce>.<mac>", hex and digits only, so it
  // goes in a query string as it is.
  std::string issue_ticket(std::string_view job_id, Clock::time_point now = Clock::now()) const;
  // True once for a ticket this file's key signed for `job_id` that has not expired; a second
  // use on this daemon is refused (another daemon of the farm does not know of the first use, so
  // a ticket lives a minute at most).
  bool redeem_ticket(std::string_view ticket, std::string_view job_id, Clock::time_point now = Clock::now()) const;

  std::size_t token_count() const { return digests_.size(); }

 private:
  explicit Authenticator(std::vector<Digest> digests);
  std::string ticket_mac(std::string_view job_id, std::string_view expiry_and_nonce) const;

  std::vector<Digest> digests_;
  Digest ticket_key_{};
  mutable std::mutex used_mutex_;
  mutable std::multimap<std::int64_t, std::string> used_;  // expiry (s) -> nonce of a redeemed ticket
};

}  // namespace radbake::service
