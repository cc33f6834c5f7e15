// Checkpoints: a solver's whole state between iterations, as bytes a job directory can hold
// (docs/outputs.md "Checkpoints"). A bake resumed from one goes on exactly as if it had never
// stopped: the same shots in the same order, the same answer.
#pragma once

#include <stdexcept>
#include <string>
#include <string_view>

#include <nlohmann/json.hpp>

#include "solver.h"

namespace radbake {

// A checkpoint that cannot be used: truncated, corrupted, or made by another bake (its identity
// differs). The message says which.
class CheckpointError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

struct Checkpoint {
  SolverState state;
  int resumes = 0;  // how many times the bake had been resumed when it was written
};

// `identity`: what the bake is (settings, element and triangle counts, backend); a checkpoint is
// only ever restored into a bake with the same identity.
std::string encode_checkpoint(const nlohmann::json& identity, const Checkpoint& checkpoint);
Checkpoint decode_checkpoint(std::string_view bytes, const nlohmann::json& identity);

}  // namespace radbake
