#include "retry.h"

#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <string>

#include "client_error.h"

namespace radbake::client {
namespace {

constexpr Clock::duration kFirstStep = std::chrono::milliseconds(500);
constexpr Clock::duration kLongestStep = std::chrono::seconds(8);
constexpr Clock::duration kDefaultBudget = std::chrono::seconds(120);

}  // namespace

Clock::duration retry_budget() {
  const char* text = std::getenv("RADBAKE_RETRY_SECONDS");
  if (text == nullptr || *text == '\0') return kDefaultBudget;
  char* end = nullptr;
  const double seconds = std::strtod(text, &end);
  if (*end != '\0' || !std::isfinite(seconds) || seconds < 0)
    throw ClientError(kExitUsage, std::string("radbake: RADBAKE_RETRY_SECONDS='") + text +
                                      "' is not a number of seconds >= 0");
  return std::chrono::duration_cast<Clock::duration>(std::chrono::duration<double>(seconds));
}

Backoff::Backoff(Clock::duration budget)
    : budget_(budget), start_(Clock::now()), deadline_(start_ + budget), step_(kFirstStep) {}

std::optional<Clock::duration> Backoff::next_delay(std::optional<Clock::duration> retry_after) {
  const Clock::duration delay = retry_after.value_or(step_);
  step_ = std::min(step_ * 2, kLongestStep);
  if (Clock::now() + delay > deadline_) return std::nullopt;
  ++attempts_;
  return delay;
}

void Backoff::reset() {
  start_ = Clock::now();
  deadline_ = start_ + budget_;
  attempts_ = 1;
  step_ = kFirstStep;
}

std::string seconds_text(Clock::duration duration) {
  char text[32];
  std::snprintf(text, sizeof text, "%.3g s", std::chrono::duration<double>(duration).count());
  return text;
}

std::string attempts_text(const Backoff& backoff) {
  return "after " + std::to_string(backoff.attempts()) + (backoff.attempts() == 1 ? " attempt" : " attempts") + " in " +
         seconds_text(backoff.elapsed());
}

}  // namespace radbake::client
