// The client's retry policy (docs/api.md, "The client"): exponential backoff from 0.5 s doubling
// to 8 s, a server's Retry-After taking the place of a step, for up to 2 minutes in all.
#pragma once

#include <chrono>
#include <optional>
#include <string>

namespace radbake::client {

using Clock = std::chrono::steady_clock;

// RADBAKE_RETRY_SECONDS when set (tests use a short one), else 120 s.
// Throws ClientError(kExitUsage) when the variable is not a number of seconds >= 0.
Clock::duration retry_budget();

class Backoff {
 public:
  // The budget runs from construction, that is from the first attempt.
  explicit Backoff(Clock::duration budget);

  // How long to wait before the next attempt, or nullopt when that attempt would start after the
  // budget is spent. retry_after is the server's Retry-After, when it sent one.
  std::optional<Clock::duration> next_delay(std::optional<Clock::duration> retry_after = std::nullopt);
  // After an attempt that made progress: the next failure starts from 0.5 s and a full budget.
  void reset();

  Clock::duration budget() const { return budget_; }
  // Since construction or the last reset(), for messages.
  Clock::duration elapsed() const { return Clock::now() - start_; }
  int attempts() const { return attempts_; }

 private:
  Clock::duration budget_;
  Clock::time_point start_;
  int attempts_ = 1;
  Clock::time_point deadline_;
  Clock::duration step_;
};

// "2.5 s", for messages.
std::string seconds_text(Clock::duration duration);
// "after 3 attempts in 1.5 s", for messages.
std::string attempts_text(const Backoff& backoff);

}  // namespace radbake::client
