// The receiver pass (shaders/receivers.comp.glsl): every texel element computes the form factor
// (or Lambert's law) of each of the batch's shooters and tests itself against the shooter's
// visibility map. The factors, and per subgroup their area-weighted sums, go to buffers that
// ShotScalePass and ShotApplyPass read.
#pragma once

#include <span>

#include "context.h"
#include "descriptors.h"
#include "element_buffers.h"
#include "visibility.h"

namespace radbake::gpu {

struct ReceiverPush;

class ReceiverPass {
 public:
  // Room for `max_shooters` factors per element. `receivers`: the elements that compute factors
  // (the effect plan's receivers rule, docs/effects.md), in the order the pass reads them; the
  // others' factors stay zero. The order changes only the rounding of the workgroups' sums.
  // `light_rays`: also make the pipeline whose light shooters marked SHOOTER_LIGHT_RAYS test
  // their receivers' own rays (gpu.light_shadows=rays on a scene with lights of its own).
  ReceiverPass(const Context& context, const Buffer& shooters, const ElementBuffers& elements, std::uint32_t element_count,
               std::uint32_t max_shooters, const VisibilityPass& visibility, std::span<const std::uint32_t> receivers,
               Memory memory = Memory::host, bool light_rays = false);

  // Records the dispatch and a barrier making its writes visible to the next compute pass;
  // fills in push.receiver_count. `light_rays`: the batch holds such a light (needs the pipeline).
  void record(const vk::raii::CommandBuffer& cmd, ReceiverPush push, bool light_rays = false) const;
  // What record() reads and writes, for the barriers the orchestrator places (pass_sequence.h).
  std::vector<BufferUse> uses() const { return set_.buffer_uses(); }

  const Buffer& shot_factor() const { return shot_factor_; }        // float [slot * element_count + j]
  // float [slot * partial_rows() + row]: per slot, one partial sum of f A per subgroup of the
  // pass (row = workgroup * subgroups per workgroup + subgroup).
  const Buffer& group_gathered() const { return group_gathered_; }
  // uint per receiver: its element, ascending (ShotApplyPass reads the receivers in this order,
  // not in the pass's own: see receivers.cpp).
  const Buffer& receiver_index() const { return receiver_index_; }
  // uint per element: bit `slot` set when shot_factor holds this batch's factor from that shooter
  // (the others were not written and are zero). Only receivers' entries are written.
  const Buffer& receiver_slots() const { return receiver_slots_; }
  std::uint32_t receiver_count() const { return receiver_count_; }
  std::uint32_t partial_rows() const { return partial_rows_; }

 private:
  std::uint32_t receiver_count_, groups_, partial_rows_;
  std::uint32_t map_resolution_;  // the visibility maps' row stride
  DescriptorSet set_;
  vk::PipelineLayout pipeline_layout_;  // kept by the context
  vk::Pipeline pipeline_, light_rays_pipeline_;
  Buffer shot_factor_, group_gathered_, gather_index_, receiver_index_, receiver_slots_;
};

}  // namespace radbake::gpu
