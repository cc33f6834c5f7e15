// Small helpers for descriptor sets: a pass lists its bindings once (type and stages, numbered
// from 0) and gets its layout, a pool for one set, and the set; then writes buffers and images.
#pragma once

#include <initializer_list>

#include "context.h"

namespace radbake::gpu {

struct Binding {
  vk::DescriptorType type = vk::DescriptorType::eStorageBuffer;
  vk::ShaderStageFlags stages = vk::ShaderStageFlagBits::eCompute;
};

// One descriptor set with its own layout and pool; bindings are numbered in list order.
class DescriptorSet {
 public:
  DescriptorSet(const Context& context, std::initializer_list<Binding> bindings);

  const vk::raii::DescriptorSetLayout& layout() const { return layout_; }
  vk::DescriptorSet set() const { return *set_; }

  void write_buffer(std::uint32_t binding, const Buffer& buffer) const;
  void write_image(std::uint32_t binding, vk::ImageView view, vk::Sampler sampler, vk::ImageLayout layout) const;

 private:
  const Context& context_;
  std::vector<Binding> bindings_;
  vk::raii::DescriptorSetLayout layout_ = nullptr;
  vk::raii::DescriptorPool pool_ = nullptr;
  vk::raii::DescriptorSet set_ = nullptr;
};

// A pipeline layout of one set and one push-constant range of `push_size` bytes.
vk::raii::PipelineLayout make_pipeline_layout(const Context& context, const DescriptorSet& set, vk::ShaderStageFlags push_stages,
                                              std::uint32_t push_size);

// A compute pipeline from embedded SPIR-V.
vk::raii::Pipeline make_compute_pipeline(const Context& context, const vk::raii::PipelineLayout& layout,
                                         std::span<const std::uint32_t> spirv);

}  // namespace radbake::gpu
