#include "shot_scale.h"

#include "gpu_shared.h"
#include "shaders/shot_scale.comp.h"

namespace radbake::gpu {

static_assert(sizeof(ShotScale) == sizeof(vec4));

ShotScalePass::ShotScalePass(const Context& context, const Buffer& shooters, const ReceiverPass& receivers,
                             const VisibilityPass& visibility, const Buffer& triangle_two_sided, std::uint32_t max_shooters,
                             bool normalize)
    : group_count_(receivers.partial_rows()),
      map_resolution_(visibility.resolution()),
      normalize_(normalize),
      set_(context, "shot_scale.comp", {{vk::ShaderStageFlagBits::eCompute, shot_scale_comp_spv}}) {
  pipeline_layout_ = make_pipeline_layout(context, set_, vk::ShaderStageFlagBits::eCompute, sizeof(ShotScalePush));
  pipeline_ = make_compute_pipeline(context, pipeline_layout_, shot_scale_comp_spv);
  // Written here as a storage buffer, read by shot_apply.comp as a uniform block (all GPU_MAX_BATCH
  // slots of it): at a slot from a loop lavapipe reads a uniform block in straight-line code, a
  // storage buffer lane by lane in a loop (docs/performance.md, 2026-12-24).
  scales_ = context.create_buffer(std::max<std::uint32_t>(max_shooters, GPU_MAX_BATCH) * sizeof(ShotScale),
                                  vk::BufferUsageFlagBits::eStorageBuffer | vk::BufferUsageFlagBits::eUniformBuffer);
  namespace binding = shot_scale_comp_binding;
  set_.write_buffer(binding::shooters, shooters);
  set_.write_buffer(binding::group_gathered, receivers.group_gathered());
  set_.write_buffer(binding::id_maps, visibility.id_maps());
  set_.write_buffer(binding::ShotScales, scales_);
  set_.write_buffer(binding::planes, visibility.planes());
  set_.write_buffer(binding::triangle_two_sided, triangle_two_sided);
}

void ShotScalePass::record(const vk::raii::CommandBuffer& cmd, std::uint32_t shooter_count, std::uint32_t closed_override) const {
  const ShotScalePush push{.group_count = group_count_,
                           .normalize = normalize_ ? 1u : 0u,
                           .closed_override = closed_override,
                           .map_resolution = map_resolution_};
  cmd.bindPipeline(vk::PipelineBindPoint::eCompute, pipeline_);
  cmd.bindDescriptorSets(vk::PipelineBindPoint::eCompute, pipeline_layout_, 0, set_.set(), nullptr);
  cmd.pushConstants<ShotScalePush>(pipeline_layout_, vk::ShaderStageFlagBits::eCompute, 0, push);
  cmd.dispatch(shooter_count, 1, 1);
}

}  // namespace radbake::gpu
