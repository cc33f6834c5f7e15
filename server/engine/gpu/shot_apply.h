// The apply pass (shaders/shot_apply.comp.glsl): the batch's scaled light added to every
// receiver's irradiance and unshot radiosity, and the power delivered.
#pragma once

#include "context.h"
#include "descriptors.h"
#include "receivers.h"
#include "shot_scale.h"

namespace radbake::gpu {

class ShotApplyPass {
 public:
  ShotApplyPass(const Context& context, const Buffer& shooters, const ElementBuffers& elements, std::uint32_t element_count,
                const ReceiverPass& receivers, const ShotScalePass& scales);

  // Records the dispatch and a barrier making its writes visible to the selection pass and the host.
  // reflect_onward false: direct light only, U does not grow; grey: one channel is computed
  // and copied to three (docs/effects.md).
  void record(const vk::raii::CommandBuffer& cmd, std::uint32_t shooter_count, bool reflect_onward = true, bool grey = false) const;
  // What record() reads and writes, for the barriers the orchestrator places (pass_sequence.h).
  std::vector<BufferUse> uses() const { return set_.buffer_uses(); }

  // After the submission: the power the batch delivered to all receivers, W.
  double delivered_power() const;

 private:
  std::uint32_t element_count_, receiver_count_, groups_, partial_count_;
  DescriptorSet set_;
  vk::PipelineLayout pipeline_layout_;  // kept by the context
  vk::Pipeline pipeline_;
  Buffer group_delivered_;
};

}  // namespace radbake::gpu
