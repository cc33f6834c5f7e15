// Unshot power per patch (shaders/patch_power.comp.glsl), for shooting from a coarser level of
// the atlas as Coombe et al. shoot from a mip level: a patch is the texels of one chart inside
// an aligned p x p block. Its output feeds UnshotPowerPass in place of the per-texel unshot.
#pragma once

#include <span>

#include "context.h"
#include "descriptors.h"

namespace radbake::gpu {

class PatchPowerPass {
 public:
  // first: patch_count + 1 offsets into members (element indices, grouped by patch).
  PatchPowerPass(const Context& context, const Buffer& unshot, const Buffer& area, std::span<const std::uint32_t> first,
                 std::span<const std::uint32_t> members, Memory memory = Memory::host);

  // Records the dispatch and a barrier to the selection pass that reads patch_power().
  void record(const vk::raii::CommandBuffer& cmd) const;
  // What record() reads and writes, for the barriers the orchestrator places (pass_sequence.h).
  std::vector<BufferUse> uses() const { return set_.buffer_uses(); }

  const Buffer& patch_power() const { return patch_power_; }  // vec4 per patch, power in x
  const Buffer& unit_area() const { return unit_area_; }      // 1 per patch, the selection's "area"
  std::uint32_t patch_count() const { return patch_count_; }

 private:
  std::uint32_t patch_count_;
  DescriptorSet set_;
  vk::PipelineLayout pipeline_layout_;  // kept by the context
  vk::Pipeline pipeline_;
  Buffer first_, members_, patch_power_, unit_area_;
};

}  // namespace radbake::gpu
