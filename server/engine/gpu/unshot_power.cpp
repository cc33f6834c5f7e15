#include "unshot_power.h"

#include <bit>

#include "gpu_shared.h"
#include "shaders/unshot_power.comp.h"

namespace radbake::gpu {

UnshotPowerPass::UnshotPowerPass(const Context& context) : context_(context) {
  const auto& device = context.device();
  std::array<vk::DescriptorSetLayoutBinding, 3> bindings;
  for (std::uint32_t b = 0; b < bindings.size(); ++b)
    bindings[b] = {.binding = b, .descriptorType = vk::DescriptorType::eStorageBuffer, .descriptorCount = 1,
                   .stageFlags = vk::ShaderStageFlagBits::eCompute};
  set_layout_ = vk::raii::DescriptorSetLayout(
      device, vk::DescriptorSetLayoutCreateInfo{.bindingCount = bindings.size(), .pBindings = bindings.data()});
  const vk::PushConstantRange push{.stageFlags = vk::ShaderStageFlagBits::eCompute, .offset = 0, .size = sizeof(UnshotPowerPush)};
  const vk::DescriptorSetLayout set_layout = *set_layout_;
  pipeline_layout_ = vk::raii::PipelineLayout(device, vk::PipelineLayoutCreateInfo{.setLayoutCount = 1, .pSetLayouts = &set_layout,
                                                                                  .pushConstantRangeCount = 1,
                                                                                  .pPushConstantRanges = &push});
  const vk::raii::ShaderModule module = context.create_shader(unshot_power_comp_spv);
  pipeline_ = vk::raii::Pipeline(
      device, nullptr,
      vk::ComputePipelineCreateInfo{.stage = {.stage = vk::ShaderStageFlagBits::eCompute, .module = *module, .pName = "main"},
                                    .layout = *pipeline_layout_});
  const vk::DescriptorPoolSize pool_size{.type = vk::DescriptorType::eStorageBuffer, .descriptorCount = 3};
  descriptor_pool_ = vk::raii::DescriptorPool(
      device, vk::DescriptorPoolCreateInfo{.flags = vk::DescriptorPoolCreateFlagBits::eFreeDescriptorSet, .maxSets = 1,
                                           .poolSizeCount = 1, .pPoolSizes = &pool_size});
}

Brightest UnshotPowerPass::run(const Buffer& unshot, const Buffer& area, std::uint32_t element_count) {
  if (element_count == 0) throw VulkanError("unshot_power: no elements");
  const std::uint32_t groups = (element_count + UNSHOT_POWER_GROUP_SIZE - 1) / UNSHOT_POWER_GROUP_SIZE;
  if (group_max_.size < groups * sizeof(std::uint32_t) * 2) group_max_ = context_.create_buffer(groups * sizeof(std::uint32_t) * 2);

  const vk::DescriptorSetLayout layout = *set_layout_;
  vk::raii::DescriptorSets sets(context_.device(), vk::DescriptorSetAllocateInfo{.descriptorPool = *descriptor_pool_,
                                                                                 .descriptorSetCount = 1, .pSetLayouts = &layout});
  const std::array<vk::DescriptorBufferInfo, 3> infos = {
      vk::DescriptorBufferInfo{.buffer = *unshot.buffer, .offset = 0, .range = VK_WHOLE_SIZE},
      vk::DescriptorBufferInfo{.buffer = *area.buffer, .offset = 0, .range = VK_WHOLE_SIZE},
      vk::DescriptorBufferInfo{.buffer = *group_max_.buffer, .offset = 0, .range = VK_WHOLE_SIZE}};
  std::array<vk::WriteDescriptorSet, 3> writes;
  for (std::uint32_t b = 0; b < writes.size(); ++b)
    writes[b] = {.dstSet = *sets[0], .dstBinding = b, .descriptorCount = 1, .descriptorType = vk::DescriptorType::eStorageBuffer,
                 .pBufferInfo = &infos[b]};
  context_.device().updateDescriptorSets(writes, nullptr);

  const UnshotPowerPush push{.element_count = element_count, .pad0 = 0, .pad1 = 0, .pad2 = 0};
  context_.submit_and_wait([&](const vk::raii::CommandBuffer& cmd) {
    cmd.bindPipeline(vk::PipelineBindPoint::eCompute, *pipeline_);
    cmd.bindDescriptorSets(vk::PipelineBindPoint::eCompute, *pipeline_layout_, 0, *sets[0], nullptr);
    cmd.pushConstants<UnshotPowerPush>(*pipeline_layout_, vk::ShaderStageFlagBits::eCompute, 0, push);
    cmd.dispatch(groups, 1, 1);
    // Make the shader's writes visible to the host read below.
    const vk::MemoryBarrier to_host{.srcAccessMask = vk::AccessFlagBits::eShaderWrite, .dstAccessMask = vk::AccessFlagBits::eHostRead};
    cmd.pipelineBarrier(vk::PipelineStageFlagBits::eComputeShader, vk::PipelineStageFlagBits::eHost, {}, to_host, nullptr, nullptr);
  });

  // Few groups (elements / 256): the last step of the reduction is cheaper on the host.
  const auto results = group_max_.as<std::uint32_t>();
  Brightest best{results[1], std::bit_cast<float>(results[0])};
  for (std::uint32_t g = 1; g < groups; ++g) {
    const float power = std::bit_cast<float>(results[2 * g]);
    if (power > best.power) best = {results[2 * g + 1], power};
  }
  return best;
}

}  // namespace radbake::gpu
