#include "receivers.h"

#include <algorithm>
#include <cstring>
#include <vector>

#include "gpu_shared.h"
#include "shaders/receivers.comp.h"

namespace radbake::gpu {

ReceiverPass::ReceiverPass(const Context& context, const Buffer& shooters, const ElementBuffers& elements,
                           std::uint32_t element_count, std::uint32_t max_shooters, const VisibilityPass& visibility,
                           std::span<const std::uint32_t> receivers, Memory memory, bool light_rays)
    : receiver_count_(static_cast<std::uint32_t>(receivers.size())),
      groups_(std::max<std::uint32_t>((receiver_count_ + RECEIVER_GROUP_SIZE * RECEIVER_TEXELS - 1) / (RECEIVER_GROUP_SIZE * RECEIVER_TEXELS), 1)),
      partial_rows_(groups_ * context.subgroups_per_workgroup(RECEIVER_GROUP_SIZE)),
      map_resolution_(visibility.resolution()),
      set_(context, "receivers.comp", {{vk::ShaderStageFlagBits::eCompute, receivers_comp_spv}}) {
  pipeline_layout_ = make_pipeline_layout(context, set_, vk::ShaderStageFlagBits::eCompute, sizeof(ReceiverPush));
  pipeline_ = make_compute_pipeline(context, pipeline_layout_, receivers_comp_spv);
  if (light_rays) {
    const std::uint32_t rays = 1;
    const vk::SpecializationMapEntry entry{.constantID = 0, .offset = 0, .size = sizeof(rays)};
    const vk::SpecializationInfo spec{.mapEntryCount = 1, .pMapEntries = &entry, .dataSize = sizeof(rays), .pData = &rays};
    light_rays_pipeline_ = make_compute_pipeline(context, pipeline_layout_, receivers_comp_spv, &spec);
  }
  // Zeroed once: the factors of elements left out are never written. (Those of shooters an
  // element cannot receive from are not written either; receiver_slots says which they are.)
  const std::size_t factor_bytes = std::max<std::size_t>(std::size_t{element_count} * max_shooters, 1) * sizeof(float);
  const auto storage = vk::BufferUsageFlagBits::eStorageBuffer;
  shot_factor_ = context.create_buffer(factor_bytes, storage, memory);
  context.fill(shot_factor_, 0);
  gather_index_ = context.create_buffer(std::max<std::size_t>(receivers.size_bytes(), 4), storage, memory);
  context.upload(gather_index_, receivers);
  // The apply pass reads the receivers in element order. In the order given here (gpu_solver.cpp
  // chart_order) it took 20-30% longer on lavapipe (docs/performance.md, 2026-12-24), so it
  // gets its own list, and the reachable slots are kept per element, not per list position.
  std::vector<std::uint32_t> ascending(receivers.begin(), receivers.end());
  std::sort(ascending.begin(), ascending.end());
  receiver_index_ = context.create_buffer(std::max<std::size_t>(receivers.size_bytes(), 4), storage, memory);
  context.upload(receiver_index_, std::span<const std::uint32_t>(ascending));
  group_gathered_ = context.create_buffer(std::size_t{partial_rows_} * GPU_MAX_BATCH * sizeof(float), storage, memory);
  namespace binding = receivers_comp_binding;
  set_.write_buffer(binding::shooters, shooters);
  set_.write_buffer(binding::position_area, elements.position_area);
  set_.write_buffer(binding::normal_sided, elements.normal_sided);
  set_.write_buffer(binding::element_triangle, elements.triangle);
  set_.write_buffer(binding::visible_mask, visibility.visible_mask());
  set_.write_buffer(binding::id_maps, visibility.id_maps());
  set_.write_buffer(binding::planes, visibility.planes());
  set_.write_buffer(binding::triangle_width, elements.triangle_width);
  set_.write_buffer(binding::triangle_corners, elements.triangle_corners);
  set_.write_buffer(binding::triangle_neighbours, elements.triangle_neighbours);
  set_.write_buffer(binding::shot_factor, shot_factor_);
  set_.write_buffer(binding::GroupGathered, group_gathered_);
  set_.write_buffer(binding::receiver_index, gather_index_);
  receiver_slots_ = context.create_buffer(std::max<std::size_t>(element_count, 1) * sizeof(std::uint32_t), storage, memory);
  set_.write_buffer(binding::receiver_slots, receiver_slots_);
}

void ReceiverPass::record(const vk::raii::CommandBuffer& cmd, ReceiverPush push, bool light_rays) const {
  if (light_rays && !light_rays_pipeline_) throw VulkanError("receivers: a batch asks for light rays, but the pass was made without them");
  push.receiver_count = receiver_count_;
  push.map_resolution = map_resolution_;
  cmd.bindPipeline(vk::PipelineBindPoint::eCompute, light_rays ? light_rays_pipeline_ : pipeline_);
  cmd.bindDescriptorSets(vk::PipelineBindPoint::eCompute, pipeline_layout_, 0, set_.set(), nullptr);
  cmd.pushConstants<ReceiverPush>(pipeline_layout_, vk::ShaderStageFlagBits::eCompute, 0, push);
  cmd.dispatch(groups_, 1, 1);
}

}  // namespace radbake::gpu
