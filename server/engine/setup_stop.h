// A bake's set-up (atlas, elements, effect plan, solver) runs for seconds on a large atlas: at
// 4096^2 the Cornell box's atlas takes ~25 s and its elements ~14. A job cancelled then must not
// wait for the step to end, so the steps' long loops ask a SetupStop as they go.
#pragma once

#include <functional>
#include <stdexcept>
#include <string>
#include <utility>

namespace radbake {

// Thrown where a SetupStop finds its job no longer wants the set-up: nothing to keep.
class SetupCancelled : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

class SetupStop {
 public:
  SetupStop() = default;  // never stops
  explicit SetupStop(std::function<bool()> keep_going) : keep_going_(std::move(keep_going)) {}

  // Between steps: throws SetupCancelled "... before STEP" if the job is cancelled, else
  // remembers STEP for check() (a string literal: kept by pointer).
  void begin(const char* step) {
    if (keep_going_ && !keep_going_()) throw SetupCancelled(std::string("cancelled during set-up, before ") + step);
    step_ = step;
  }
  // Inside a step, where it loops: throws SetupCancelled "... in STEP". Cheap enough (one
  // call of keep_going) for once per chart or per row of texels.
  void check() const {
    if (keep_going_ && !keep_going_()) throw SetupCancelled(std::string("cancelled during set-up, in ") + step_);
  }

 private:
  std::function<bool()> keep_going_;
  const char* step_ = "the set-up";
};

}  // namespace radbake
