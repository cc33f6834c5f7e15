// The conservation pass (shaders/shot_scale.comp.glsl): per shooter of a batch, the receivers'
// gathered sum against the part of its hemisphere its visibility map shows covered, and the
// factor its shot is scaled by (docs/gpu.md "Conservation").
#pragma once

#include "context.h"
#include "descriptors.h"
#include "receivers.h"
#include "visibility.h"

namespace radbake::gpu {

// What one shooter's receivers gathered and may take (one vec4 on the GPU, gpu_shared.h).
struct ShotScale {
  float scale;     // every receiver's factor is multiplied by this
  float gathered;  // sum of factor x area over receivers
  float whole;     // what the shooter sends through this hemisphere, in the same unit
  float closed;    // 1 if the map showed geometry all round
};

class ShotScalePass {
 public:
  // `triangle_two_sided`: a uint per scene triangle, 1 where its back receives light (two-sided,
  // and not inside a solid: EffectPlan::back_receives).
  ShotScalePass(const Context& context, const Buffer& shooters, const ReceiverPass& receivers, const VisibilityPass& visibility,
                const Buffer& triangle_two_sided, std::uint32_t max_shooters, bool normalize);

  // Records one workgroup per shooter and a barrier to ShotApplyPass (and the host).
  // closed_override: SHOT_CLOSED_FROM_MAP, or SHOT_CLOSED / SHOT_OPEN when the effect plan
  // skipped the maps (docs/effects.md).
  void record(const vk::raii::CommandBuffer& cmd, std::uint32_t shooter_count, std::uint32_t closed_override = 0) const;
  // What record() reads and writes, for the barriers the orchestrator places (pass_sequence.h).
  std::vector<BufferUse> uses() const { return set_.buffer_uses(); }

  const Buffer& scales() const { return scales_; }
  // After the submission: slot `slot`'s result.
  ShotScale scale(std::uint32_t slot) const { return scales_.as<const ShotScale>()[slot]; }

 private:
  std::uint32_t group_count_;
  std::uint32_t map_resolution_;  // the maps' row stride
  bool normalize_;
  DescriptorSet set_;
  vk::PipelineLayout pipeline_layout_;  // kept by the context
  vk::Pipeline pipeline_;
  Buffer scales_;
};

}  // namespace radbake::gpu
