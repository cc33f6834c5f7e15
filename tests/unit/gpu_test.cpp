// GPU passes on the default device (lavapipe in CI) with the Khronos validation layer on: any
// validation message fails the test.
#include <gtest/gtest.h>

#include <random>

#include "context.h"
#include "gpu_support.h"
#include "unshot_power.h"

namespace radbake::gpu {
namespace {

using test::validated_context;

// Not parameterized; ValidatedTest's check, as a plain fixture.
class GpuTest : public test::ValidatedTest<int> {};

TEST_F(GpuTest, ContextIsHeadlessAndNamesItsDevice) {
  EXPECT_FALSE(validated_context().device_name().empty());
  EXPECT_THROW(Context(ContextOptions{.device = "no such device anywhere", .validation = false}), VulkanError);
}

TEST_F(GpuTest, UnshotPowerPassFindsTheSameShooterAsTheCpu) {
  Context& context = validated_context();
  std::mt19937 random(42);
  std::uniform_real_distribution<float> unit(0.0f, 1.0f);
  for (std::uint32_t count : {1u, 255u, 256u, 257u, 10000u, 70001u}) {
    Buffer unshot = context.create_buffer(count * 4 * sizeof(float));
    Buffer area = context.create_buffer(count * sizeof(float));
    auto u = unshot.as<float>();
    auto a = area.as<float>();
    std::uint32_t expected = 0;
    float best = -1;
    double total = 0;
    for (std::uint32_t i = 0; i < count; ++i) {
      for (int c = 0; c < 4; ++c) u[4 * i + c] = unit(random);  // the fourth is padding: ignored
      a[i] = unit(random) * 1e-3f;
      const float power = (u[4 * i] + u[4 * i + 1] + u[4 * i + 2]) * a[i];
      total += power;
      if (power > best) best = power, expected = i;
    }
    UnshotPowerPass pass(context, unshot, area, count, 8);
    context.submit_and_wait([&](const vk::raii::CommandBuffer& cmd) { pass.record(cmd); });
    const Brightest found = pass.brightest();
    EXPECT_EQ(found.element, expected) << count << " elements";
    EXPECT_FLOAT_EQ(found.power, best);
    EXPECT_NEAR(pass.total_power(), total, 1e-5 * total);
    const auto top = pass.brightest_groups(8);
    ASSERT_EQ(top.size(), std::min<std::size_t>(count, 8));  // spans shrink so there are 8 candidates
    EXPECT_EQ(top[0].element, expected);
    for (std::size_t k = 1; k < top.size(); ++k) EXPECT_GE(top[k - 1].power, top[k].power);
  }
}

}  // namespace
}  // namespace radbake::gpu
