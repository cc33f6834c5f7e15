// GPU passes on the default device (lavapipe in CI) with the Khronos validation layer on: any
// validation message fails the test.
#include <gtest/gtest.h>

#include <random>

#include "context.h"
#include "descriptors.h"
#include "gpu_support.h"
#include "reflection.h"
#include "shaders/receivers.comp.h"
#include "shaders/visibility.frag.h"
#include "shaders/visibility.vert.h"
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

// The passes' layouts come from their SPIR-V (descriptors.h): what the GLSL declares is what the
// layout gets, and a broken module or an unwritten binding fails with the pass's name.
TEST_F(GpuTest, BindingsAreReflectedFromTheShaders) {
  const auto receivers = reflect_bindings(receivers_comp_spv, "receivers.comp");
  ASSERT_EQ(receivers.size(), 12u) << "receivers.comp.glsl declares bindings 0 to 11";
  for (std::uint32_t b = 0; b < receivers.size(); ++b) {
    EXPECT_EQ(receivers[b].binding, b);
    const vk::DescriptorType expected = b == 0   ? vk::DescriptorType::eUniformBuffer          // the shooters
                                        : b == 5 ? vk::DescriptorType::eCombinedImageSampler  // the id maps
                                                 : vk::DescriptorType::eStorageBuffer;
    EXPECT_EQ(receivers[b].type, expected) << "binding " << b;
  }
  EXPECT_TRUE(reflect_bindings(visibility_vert_spv, "visibility.vert").empty()) << "the vertex stage reads no resources";
  const auto fragment = reflect_bindings(visibility_frag_spv, "visibility.frag");
  ASSERT_EQ(fragment.size(), 3u) << "the shooters, the visible-triangle mask and the planes";
  EXPECT_EQ(fragment[0].type, vk::DescriptorType::eUniformBuffer);

  const std::vector<std::uint32_t> truncated(receivers_comp_spv, receivers_comp_spv + 40);
  try {
    reflect_bindings(truncated, "receivers.comp");
    ADD_FAILURE() << "a truncated module was accepted";
  } catch (const VulkanError& e) {
    EXPECT_NE(std::string(e.what()).find("receivers.comp"), std::string::npos) << e.what();
  }
  EXPECT_THROW(reflect_bindings(std::vector<std::uint32_t>{1, 2, 3, 4, 5}, "garbage"), VulkanError);
}

TEST_F(GpuTest, AnUnwrittenBindingFailsWithThePassAndBindingNamed) {
  Context& context = validated_context();
  const DescriptorSet set(context, "receivers.comp", {{vk::ShaderStageFlagBits::eCompute, receivers_comp_spv}});
  Buffer buffer = context.create_buffer(256, vk::BufferUsageFlagBits::eStorageBuffer | vk::BufferUsageFlagBits::eUniformBuffer);
  for (std::uint32_t b : {0u, 1u, 2u, 3u, 4u, 6u, 8u, 9u, 10u, 11u}) set.write_buffer(b, buffer);
  try {
    (void)set.set();
    ADD_FAILURE() << "a set with bindings 5 and 7 unwritten was handed out";
  } catch (const VulkanError& e) {
    EXPECT_NE(std::string(e.what()).find("receivers.comp: binding 5"), std::string::npos) << e.what();
  }
  EXPECT_THROW(set.write_buffer(5, buffer), VulkanError) << "binding 5 is an image";
  EXPECT_THROW(set.write_buffer(12, buffer), VulkanError) << "no stage declares binding 12";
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
    EXPECT_NEAR(pass.total_power(), total, 1e-5 * total);
    const auto top = pass.brightest_groups(8);
    ASSERT_EQ(top.size(), std::min<std::size_t>(count, 8));  // spans shrink so there are 8 candidates
    EXPECT_EQ(top[0].element, expected) << count << " elements";
    EXPECT_FLOAT_EQ(top[0].power, best);
    for (std::size_t k = 1; k < top.size(); ++k) EXPECT_GE(top[k - 1].power, top[k].power);
  }
}

}  // namespace
}  // namespace radbake::gpu
