#include "shot_apply.h"

#include <algorithm>
#include <array>

#include "gpu_shared.h"
#include "shaders/shot_apply.comp.h"

namespace radbake::gpu {

ShotApplyPass::ShotApplyPass(const Context& context, const Buffer& shooters, const ElementBuffers& elements, std::uint32_t element_count,
                             const ReceiverPass& receivers, const ShotScalePass& scales)
    : element_count_(element_count),
      receiver_count_(receivers.receiver_count()),
      groups_(std::max<std::uint32_t>((receiver_count_ + SHOT_APPLY_GROUP_SIZE - 1) / SHOT_APPLY_GROUP_SIZE, 1)),
      set_(context, "shot_apply.comp", {{vk::ShaderStageFlagBits::eCompute, shot_apply_comp_spv}}) {
  pipeline_layout_ = make_pipeline_layout(context, set_, vk::ShaderStageFlagBits::eCompute, sizeof(ShotApplyPush));
  pipeline_ = make_compute_pipeline(context, pipeline_layout_, shot_apply_comp_spv);
  group_delivered_ = context.create_buffer(std::max<std::uint32_t>(groups_, 1) * sizeof(float));
  const std::array<const Buffer*, 13> buffers = {&shooters,          &scales.scales(),      &receivers.shot_factor(),
                                                 &elements.position_area, &elements.reflectance, &elements.irradiance,
                                                 &elements.irradiance_compensation, &elements.radiosity,
                                                 &elements.radiosity_compensation, &elements.unshot, &group_delivered_,
                                                 &receivers.receiver_index(), &receivers.receiver_slots()};
  for (std::uint32_t b = 0; b < buffers.size(); ++b) set_.write_buffer(b, *buffers[b]);
}

void ShotApplyPass::record(const vk::raii::CommandBuffer& cmd, std::uint32_t shooter_count, bool reflect_onward, bool grey) const {
  const ShotApplyPush push{.element_count = element_count_,
                           .shooter_count = shooter_count,
                           .reflect_onward = reflect_onward ? 1u : 0u,
                           .receiver_count = receiver_count_,
                           .grey = grey ? 1u : 0u,
                           .pad0 = 0,
                           .pad1 = 0,
                           .pad2 = 0};
  cmd.bindPipeline(vk::PipelineBindPoint::eCompute, *pipeline_);
  cmd.bindDescriptorSets(vk::PipelineBindPoint::eCompute, *pipeline_layout_, 0, set_.set(), nullptr);
  cmd.pushConstants<ShotApplyPush>(*pipeline_layout_, vk::ShaderStageFlagBits::eCompute, 0, push);
  cmd.dispatch(groups_, 1, 1);
  const vk::MemoryBarrier done{.srcAccessMask = vk::AccessFlagBits::eShaderWrite,
                               .dstAccessMask = vk::AccessFlagBits::eShaderRead | vk::AccessFlagBits::eHostRead};
  cmd.pipelineBarrier(vk::PipelineStageFlagBits::eComputeShader,
                      vk::PipelineStageFlagBits::eComputeShader | vk::PipelineStageFlagBits::eHost, {}, done, nullptr, nullptr);
}

double ShotApplyPass::delivered_power() const {
  double sum = 0;
  for (float g : group_delivered_.as<const float>().first(groups_)) sum += g;
  return sum;
}

}  // namespace radbake::gpu
