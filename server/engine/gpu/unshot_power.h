// Shooter selection on the GPU (shaders/unshot_power.comp.glsl): the element with the most
// unshot power, found by a per-workgroup reduction on the GPU and a final pass over the groups.
#pragma once

#include "context.h"

namespace radbake::gpu {

struct Brightest {
  std::uint32_t element = 0;
  float power = 0;  // (U_r + U_g + U_b) * area, W
};

class UnshotPowerPass {
 public:
  explicit UnshotPowerPass(const Context& context);

  // unshot: 3 floats per element; area: 1 float per element. element_count > 0.
  Brightest run(const Buffer& unshot, const Buffer& area, std::uint32_t element_count);

 private:
  const Context& context_;
  vk::raii::DescriptorSetLayout set_layout_ = nullptr;
  vk::raii::PipelineLayout pipeline_layout_ = nullptr;
  vk::raii::Pipeline pipeline_ = nullptr;
  vk::raii::DescriptorPool descriptor_pool_ = nullptr;
  Buffer group_max_;
};

}  // namespace radbake::gpu
