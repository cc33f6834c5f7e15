// Checkpoints (server/engine/checkpoint.h, bake_session.h): a bake stopped part way, saved, and
// resumed in a new session ends exactly where one that never stopped ends, on both backends.
#include <gtest/gtest.h>

#include <cstring>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "bake_helpers.h"
#include "atlas.h"
#include "bake_session.h"
#include "checkpoint.h"
#include "elements.h"
#include "settings.h"

namespace radbake::test {
namespace {

// Never destroyed, like the shared validated context (tests/support/gpu_support.h): unloading the
// driver at exit would leave LeakSanitizer its internal allocations to report.
Baker& validated_baker() {
  static Baker* baker = new Baker({.device = "", .validation = true, .slots = 1});
  return *baker;
}

class CheckpointTest : public ::testing::TestWithParam<std::string> {
 protected:
  void TearDown() override {
    for (const std::string& m : validated_baker().take_validation_messages(0)) ADD_FAILURE() << "Vulkan validation: " << m;
  }
  // Patches, the chart-residual stop and the extrapolated tail: every piece of state a resume
  // must carry (the stop test's schedule and the tail's checkpoints among them).
  Settings settings(std::vector<std::string> extra = {}) const {
    std::vector<std::string> kv = {"solver.backend=" + GetParam(), "lightmap.resolution=32", "solver.patch_size=2",
                                   "solver.stop_chart_residual=0.02", "solver.extrapolate=on"};
    kv.insert(kv.end(), extra.begin(), extra.end());
    return parse_settings(kv);
  }
  std::unique_ptr<BakeSession> begin(const Settings& s, const std::string& checkpoint = {}) {
    return validated_baker().begin(0, load_scene_file(cornell_box_path()), s, checkpoint);
  }
};

TEST_P(CheckpointTest, AResumedBakeEndsWithTheUninterruptedAnswer) {
  const auto straight = begin(settings());
  straight->run({});
  const std::int64_t iterations = straight->last().iteration;
  ASSERT_GT(iterations, 8) << "too short a bake to stop half way";

  const auto first = begin(settings());
  first->run([&](const SolverProgress& p) { return p.iteration < iterations / 2; });
  ASSERT_EQ(first->stop_reason(), StopReason::cancelled);
  const std::string checkpoint = first->checkpoint();

  const auto resumed = begin(settings(), checkpoint);
  EXPECT_EQ(resumed->result().resume.times, 1);
  EXPECT_EQ(resumed->result().resume.from_iteration, iterations / 2);
  std::int64_t first_iteration_seen = -1;
  resumed->run([&](const SolverProgress& p) {
    if (first_iteration_seen < 0) first_iteration_seen = p.iteration;
    return true;
  });
  EXPECT_EQ(first_iteration_seen, iterations / 2 + 1) << "it went on from the checkpoint, not from the start";
  EXPECT_EQ(resumed->stop_reason(), straight->stop_reason());
  EXPECT_EQ(resumed->last().iteration, straight->last().iteration);
  EXPECT_EQ(resumed->last().shots, straight->last().shots);
  // The same shots in the same order from the same state: the same numbers, to the bit.
  EXPECT_EQ(resumed->result().solution.irradiance, straight->result().solution.irradiance);
  EXPECT_EQ(resumed->result().solution.radiosity, straight->result().solution.radiosity);
  EXPECT_EQ(resumed->result().solution.energy.absorbed, straight->result().solution.energy.absorbed);
  EXPECT_EQ(resumed->result().solution.tail_power, straight->result().solution.tail_power);
  EXPECT_EQ(resumed->result().solution.history.size(), straight->result().solution.history.size());

  // A second resume counts on.
  const auto again = begin(settings(), resumed->checkpoint());
  EXPECT_EQ(again->result().resume.times, 2);
}

// Checkpoints written before the GPU solver derived B from H (B = E + rho H) hold five GPU
// buffers: H, its compensation, B, B's compensation, U. They still resume, to the same answer.
TEST_P(CheckpointTest, AFiveBufferCheckpointStillResumes) {
  if (GetParam() != "vulkan") GTEST_SKIP() << "only the GPU solver keeps buffers";
  const auto straight = begin(settings());
  straight->run({});
  const std::int64_t iterations = straight->last().iteration;
  const auto first = begin(settings());
  first->run([&](const SolverProgress& p) { return p.iteration < iterations / 2; });
  const std::string checkpoint = first->checkpoint();

  // The old layout, from the new: the same bytes with a B pair (any values: B is not read) put
  // in at the third place. The identity is in the metadata after the magic and its size.
  constexpr std::size_t kMetaAt = std::string_view("radbake checkpoint 1\n").size();
  std::uint64_t meta_size = 0;
  std::memcpy(&meta_size, checkpoint.data() + kMetaAt, sizeof meta_size);
  const nlohmann::json identity = nlohmann::json::parse(checkpoint.substr(kMetaAt + sizeof meta_size, meta_size)).at("identity");
  Checkpoint old = decode_checkpoint(checkpoint, identity);
  ASSERT_EQ(old.state.buffers.size(), 3u);
  const std::vector<float> stale(old.state.buffers[0].size(), 123.0f);
  old.state.buffers.insert(old.state.buffers.begin() + 2, {stale, stale});

  const auto resumed = begin(settings(), encode_checkpoint(identity, old));
  EXPECT_EQ(resumed->result().resume.times, 1);
  resumed->run({});
  EXPECT_EQ(resumed->last().iteration, straight->last().iteration);
  EXPECT_EQ(resumed->result().solution.irradiance, straight->result().solution.irradiance);
  EXPECT_EQ(resumed->result().solution.radiosity, straight->result().solution.radiosity);
}

// A checkpoint that is not this bake's, or is damaged, is not used: the bake starts afresh and
// says why.
TEST_P(CheckpointTest, AForeignOrDamagedCheckpointIsRefusedWithAWarning) {
  const auto first = begin(settings());
  first->run([](const SolverProgress& p) { return p.iteration < 3; });
  std::string checkpoint = first->checkpoint();
  ASSERT_FALSE(checkpoint.empty());

  const auto warning_of = [](const BakeSession& s) {
    for (const std::string& w : s.warnings())
      if (w.starts_with("not resumed")) return w;
    return std::string();
  };
  const auto other = begin(settings({"solver.subdisks=3"}), checkpoint);
  EXPECT_EQ(other->result().resume.times, 0);
  EXPECT_NE(warning_of(*other).find("another bake"), std::string::npos) << warning_of(*other);

  checkpoint[checkpoint.size() - 5] ^= 0x40;
  const auto damaged = begin(settings(), checkpoint);
  EXPECT_EQ(damaged->result().resume.times, 0);
  EXPECT_NE(warning_of(*damaged).find("damaged"), std::string::npos) << warning_of(*damaged);

  const auto truncated = begin(settings(), checkpoint.substr(0, checkpoint.size() / 2));
  EXPECT_EQ(truncated->result().resume.times, 0);
  EXPECT_FALSE(warning_of(*truncated).empty());
  truncated->run([](const SolverProgress& p) { return p.iteration < 2; });
  EXPECT_EQ(truncated->last().iteration, 2) << "baked from the start";
}

// Issue 19: DELETE during set-up did nothing until the set-up was done and a shot taken. Baker::
// begin asks keep_going between its steps and inside the long ones, and stops at the first false.
TEST_P(CheckpointTest, ACancelledSetUpStopsWhereItIsAsked) {
  int asks = 0;
  const auto session = validated_baker().begin(0, load_scene_file(cornell_box_path()), settings(), {}, [&] { return ++asks > 0; });
  session->run({});
  EXPECT_EQ(session->stop_reason(), StopReason::converged);
  ASSERT_GT(asks, 4) << "asked only between the four steps";
  // The first ask is before the atlas, the second inside it (every packing asks per chart), the
  // last inside the vulkan solver's set-up (its uploads), or before the reference solver.
  const std::string last = GetParam() == "vulkan" ? "in the solver" : "before the solver";
  for (const auto& [stop_at, where] : std::vector<std::pair<int, std::string>>{{1, "before the atlas"}, {2, "in the atlas"}, {asks, last}}) {
    int asked = 0;
    try {
      validated_baker().begin(0, load_scene_file(cornell_box_path()), settings(), {}, [&] { return ++asked < stop_at; });
      ADD_FAILURE() << "set-up went on past a false keep_going at ask " << stop_at;
    } catch (const SetupCancelled& e) {
      EXPECT_EQ(asked, stop_at);
      EXPECT_NE(std::string(e.what()).find(where), std::string::npos) << e.what();
    }
  }
}

INSTANTIATE_TEST_SUITE_P(Backends, CheckpointTest, ::testing::Values("vulkan", "reference"));

// The elements of a 1024^2 atlas take a second or more: they ask per row of a triangle's texels,
// so a cancel is seen within a row's work, not at the end of the step.
TEST(SetupStopTest, TheElementsAskPerRowAndStopInside) {
  const Scene scene = load_scene_file(cornell_box_path());
  const Atlas atlas = build_atlas(scene, parse_settings({"lightmap.resolution=1024"}));
  int asks = 0;
  const Elements all = build_elements(scene, atlas, Faces::separate, SetupStop([&] { return ++asks > 0; }));
  EXPECT_GE(asks, 1024) << "fewer asks than the atlas has rows";
  EXPECT_GE(asks, static_cast<int>(all.size() / 65536)) << "the merge asks per 64k texels";
  SetupStop stop([&, asked = 0]() mutable { return ++asked < asks / 2; });
  stop.begin("the elements");
  try {
    build_elements(scene, atlas, Faces::separate, stop);
    ADD_FAILURE() << "build_elements went on past a false keep_going";
  } catch (const SetupCancelled& e) {
    EXPECT_EQ(std::string(e.what()), "cancelled during set-up, in the elements");
  }
}


}  // namespace
}  // namespace radbake::test
