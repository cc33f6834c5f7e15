#include "patch_power.h"

#include <algorithm>
#include <vector>

#include "gpu_shared.h"
#include "shaders/patch_power.comp.h"

namespace radbake::gpu {
PatchPowerPass::PatchPowerPass(const Context& context, const Buffer& unshot, const Buffer& area, std::span<const std::uint32_t> first,
                               std::span<const std::uint32_t> members, Memory memory)
    : patch_count_(static_cast<std::uint32_t>(first.size() - 1)),
      set_(context, "patch_power.comp", {{vk::ShaderStageFlagBits::eCompute, patch_power_comp_spv}}) {
  pipeline_layout_ = make_pipeline_layout(context, set_, vk::ShaderStageFlagBits::eCompute, sizeof(PatchPowerPush));
  pipeline_ = make_compute_pipeline(context, pipeline_layout_, patch_power_comp_spv);
  const auto storage = vk::BufferUsageFlagBits::eStorageBuffer;
  first_ = context.create_buffer(std::max<std::size_t>(first.size_bytes(), 4), storage, memory);
  context.upload(first_, first);
  members_ = context.create_buffer(std::max<std::size_t>(members.size_bytes(), 4), storage, memory);
  context.upload(members_, members);
  patch_power_ = context.create_buffer(std::max<std::uint32_t>(patch_count_, 1) * 4 * sizeof(float), storage, memory);
  unit_area_ = context.create_buffer(std::max<std::uint32_t>(patch_count_, 1) * sizeof(float), storage, memory);
  const std::vector<float> ones(patch_count_, 1.0f);
  context.upload(unit_area_, std::span<const float>(ones));
  namespace binding = patch_power_comp_binding;
  set_.write_buffer(binding::unshot, unshot);
  set_.write_buffer(binding::area, area);
  set_.write_buffer(binding::patch_first, first_);
  set_.write_buffer(binding::patch_members, members_);
  set_.write_buffer(binding::patch_power, patch_power_);
}

void PatchPowerPass::record(const vk::raii::CommandBuffer& cmd) const {
  const PatchPowerPush push{.patch_count = patch_count_, .pad0 = 0, .pad1 = 0, .pad2 = 0};
  cmd.bindPipeline(vk::PipelineBindPoint::eCompute, pipeline_);
  cmd.bindDescriptorSets(vk::PipelineBindPoint::eCompute, pipeline_layout_, 0, set_.set(), nullptr);
  cmd.pushConstants<PatchPowerPush>(pipeline_layout_, vk::ShaderStageFlagBits::eCompute, 0, push);
  cmd.dispatch((patch_count_ + PATCH_POWER_GROUP_SIZE - 1) / PATCH_POWER_GROUP_SIZE, 1, 1);
}

}  // namespace radbake::gpu
