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
      partial_count_(groups_ * context.subgroups_per_workgroup(SHOT_APPLY_GROUP_SIZE)),  // one sum per subgroup
      set_(context, "shot_apply.comp", {{vk::ShaderStageFlagBits::eCompute, shot_apply_comp_spv}}) {
  pipeline_layout_ = make_pipeline_layout(context, set_, vk::ShaderStageFlagBits::eCompute, sizeof(ShotApplyPush));
  pipeline_ = make_compute_pipeline(context, pipeline_layout_, shot_apply_comp_spv);
  group_delivered_ = context.create_buffer(std::size_t{partial_count_} * sizeof(float));
  namespace binding = shot_apply_comp_binding;
  set_.write_buffer(binding::shooters, shooters);
  set_.write_buffer(binding::ShotScales, scales.scales());
  set_.write_buffer(binding::shot_factor, receivers.shot_factor());
  set_.write_buffer(binding::position_area, elements.position_area);
  set_.write_buffer(binding::reflectance, elements.reflectance);
  set_.write_buffer(binding::irradiance, elements.irradiance);
  set_.write_buffer(binding::irradiance_compensation, elements.irradiance_compensation);
  set_.write_buffer(binding::unshot, elements.unshot);
  set_.write_buffer(binding::GroupDelivered, group_delivered_);
  set_.write_buffer(binding::receiver_index, receivers.receiver_index());
  set_.write_buffer(binding::receiver_slots, receivers.receiver_slots());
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
  cmd.bindPipeline(vk::PipelineBindPoint::eCompute, pipeline_);
  cmd.bindDescriptorSets(vk::PipelineBindPoint::eCompute, pipeline_layout_, 0, set_.set(), nullptr);
  cmd.pushConstants<ShotApplyPush>(pipeline_layout_, vk::ShaderStageFlagBits::eCompute, 0, push);
  cmd.dispatch(groups_, 1, 1);
}

double ShotApplyPass::delivered_power() const {
  double sum = 0;
  for (float g : group_delivered_.as<const float>().first(partial_count_)) sum += g;
  return sum;
}

}  // namespace radbake::gpu
