#include "descriptors.h"

#include <map>

namespace radbake::gpu {

DescriptorSet::DescriptorSet(const Context& context, std::initializer_list<Binding> bindings)
    : context_(context), bindings_(bindings) {
  std::vector<vk::DescriptorSetLayoutBinding> layout_bindings;
  std::map<vk::DescriptorType, std::uint32_t> counts;
  for (std::uint32_t b = 0; b < bindings_.size(); ++b) {
    layout_bindings.push_back({.binding = b, .descriptorType = bindings_[b].type, .descriptorCount = 1,
                               .stageFlags = bindings_[b].stages});
    ++counts[bindings_[b].type];
  }
  const auto& device = context.device();
  layout_ = vk::raii::DescriptorSetLayout(
      device, vk::DescriptorSetLayoutCreateInfo{.bindingCount = static_cast<std::uint32_t>(layout_bindings.size()),
                                                .pBindings = layout_bindings.data()});
  std::vector<vk::DescriptorPoolSize> sizes;
  for (const auto& [type, count] : counts) sizes.push_back({.type = type, .descriptorCount = count});
  pool_ = vk::raii::DescriptorPool(device, vk::DescriptorPoolCreateInfo{.flags = vk::DescriptorPoolCreateFlagBits::eFreeDescriptorSet,
                                                                        .maxSets = 1,
                                                                        .poolSizeCount = static_cast<std::uint32_t>(sizes.size()),
                                                                        .pPoolSizes = sizes.data()});
  const vk::DescriptorSetLayout handle = *layout_;
  set_ = std::move(vk::raii::DescriptorSets(device, vk::DescriptorSetAllocateInfo{.descriptorPool = *pool_,
                                                                                  .descriptorSetCount = 1,
                                                                                  .pSetLayouts = &handle})[0]);
}

void DescriptorSet::write_buffer(std::uint32_t binding, const Buffer& buffer) const {
  const vk::DescriptorBufferInfo info{.buffer = *buffer.buffer, .offset = 0, .range = VK_WHOLE_SIZE};
  context_.device().updateDescriptorSets(vk::WriteDescriptorSet{.dstSet = *set_, .dstBinding = binding, .descriptorCount = 1,
                                                                .descriptorType = bindings_.at(binding).type,
                                                                .pBufferInfo = &info},
                                         nullptr);
}

void DescriptorSet::write_image(std::uint32_t binding, vk::ImageView view, vk::Sampler sampler, vk::ImageLayout layout) const {
  const vk::DescriptorImageInfo info{.sampler = sampler, .imageView = view, .imageLayout = layout};
  context_.device().updateDescriptorSets(vk::WriteDescriptorSet{.dstSet = *set_, .dstBinding = binding, .descriptorCount = 1,
                                                                .descriptorType = bindings_.at(binding).type,
                                                                .pImageInfo = &info},
                                         nullptr);
}

vk::raii::PipelineLayout make_pipeline_layout(const Context& context, const DescriptorSet& set, vk::ShaderStageFlags push_stages,
                                              std::uint32_t push_size) {
  const vk::PushConstantRange push{.stageFlags = push_stages, .offset = 0, .size = push_size};
  const vk::DescriptorSetLayout layout = *set.layout();
  return vk::raii::PipelineLayout(context.device(), vk::PipelineLayoutCreateInfo{.setLayoutCount = 1, .pSetLayouts = &layout,
                                                                                 .pushConstantRangeCount = 1,
                                                                                 .pPushConstantRanges = &push});
}

vk::raii::Pipeline make_compute_pipeline(const Context& context, const vk::raii::PipelineLayout& layout,
                                         std::span<const std::uint32_t> spirv) {
  const vk::raii::ShaderModule module = context.create_shader(spirv);
  return vk::raii::Pipeline(
      context.device(), nullptr,
      vk::ComputePipelineCreateInfo{.stage = {.stage = vk::ShaderStageFlagBits::eCompute, .module = *module, .pName = "main"},
                                    .layout = *layout});
}

}  // namespace radbake::gpu
