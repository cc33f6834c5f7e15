// GPU passes on the default device (lavapipe in CI) with the Khronos validation layer on: any
// validation message fails the test.
#include <gtest/gtest.h>

#include <random>

#include "context.h"
#include "unshot_power.h"

namespace radbake::gpu {
namespace {

Context& validated_context() {
  static Context context(ContextOptions{.device = "", .validation = true});
  return context;
}

class GpuTest : public ::testing::Test {
 protected:
  void TearDown() override {
    for (const std::string& message : validated_context().validation_messages()) ADD_FAILURE() << "Vulkan validation: " << message;
  }
};

TEST_F(GpuTest, ContextIsHeadlessAndNamesItsDevice) {
  EXPECT_FALSE(validated_context().device_name().empty());
  EXPECT_THROW(Context(ContextOptions{.device = "no such device anywhere", .validation = false}), VulkanError);
}

TEST_F(GpuTest, UnshotPowerPassFindsTheSameShooterAsTheCpu) {
  Context& context = validated_context();
  UnshotPowerPass pass(context);
  std::mt19937 random(42);
  std::uniform_real_distribution<float> unit(0.0f, 1.0f);
  for (std::uint32_t count : {1u, 255u, 256u, 257u, 10000u, 70001u}) {
    Buffer unshot = context.create_buffer(count * 3 * sizeof(float));
    Buffer area = context.create_buffer(count * sizeof(float));
    auto u = unshot.as<float>();
    auto a = area.as<float>();
    std::uint32_t expected = 0;
    float best = -1;
    for (std::uint32_t i = 0; i < count; ++i) {
      for (int c = 0; c < 3; ++c) u[3 * i + c] = unit(random);
      a[i] = unit(random) * 1e-3f;
      const float power = (u[3 * i] + u[3 * i + 1] + u[3 * i + 2]) * a[i];
      if (power > best) best = power, expected = i;
    }
    const Brightest found = pass.run(unshot, area, count);
    EXPECT_EQ(found.element, expected) << count << " elements";
    EXPECT_FLOAT_EQ(found.power, best);
  }
}

}  // namespace
}  // namespace radbake::gpu
