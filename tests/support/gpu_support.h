// The validated GPU context every test shares, and fixtures that run a test on each backend:
// any Vulkan validation-layer message during a test fails it.
#pragma once

#include <gtest/gtest.h>

#include <string>
#include <tuple>
#include <vector>

#include "bake_helpers.h"
#include "context.h"

namespace radbake::test {

// Never destroyed: destroying the instance at exit unloads the driver, and LeakSanitizer then
// reports the driver's internal allocations from an unknown module.
inline gpu::Context& validated_context() {
  static gpu::Context* context =
      new gpu::Context(gpu::ContextOptions{.device = "", .validation = true, .synchronization_validation = true});
  return *context;
}

// Bakes on `backend` ("reference" or "vulkan", the latter on the validated context) with the
// plain defaults for the keys `settings` does not give (quality=custom; a job with no accuracy key
// would get the preview preset, which the closed forms these tests check are not about), unless
// `settings` names a preset itself.
inline BakeResult bake_on(const std::string& backend, const SceneBuilder& builder, std::vector<std::string> settings) {
  settings.insert(settings.begin(), "quality=custom");
  settings.push_back("solver.backend=" + backend);
  return bake(builder.load(), parse_settings(settings), {}, backend == "vulkan" ? &validated_context() : nullptr);
}

// Fails the test for every validation message that arrived while it ran.
template <typename Param>
class ValidatedTest : public ::testing::TestWithParam<Param> {
 protected:
  void SetUp() override { messages_before_ = validated_context().validation_messages().size(); }
  void TearDown() override {
    const auto messages = validated_context().validation_messages();
    for (std::size_t i = messages_before_; i < messages.size(); ++i) ADD_FAILURE() << "Vulkan validation: " << messages[i];
  }

 private:
  std::size_t messages_before_ = 0;
};

// Parameterized by the backend name.
class BackendTest : public ValidatedTest<std::string> {
 protected:
  const std::string& backend() const { return GetParam(); }
  BakeResult bake_scene(const SceneBuilder& builder, const std::vector<std::string>& settings) const {
    return bake_on(backend(), builder, settings);
  }
};

inline const std::vector<std::string> kBackends = {"reference", "vulkan"};

}  // namespace radbake::test
