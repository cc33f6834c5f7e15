// Shooter selection on the GPU (shaders/unshot_power.comp.glsl): per span of consecutive
// elements the brightest element and the span's total unshot power; the host finishes the
// reduction. Spans are as long as possible (up to 256) while leaving `candidates` spans.
#pragma once

#include <vector>

#include "context.h"
#include "descriptors.h"

namespace radbake::gpu {

struct Brightest {
  std::uint32_t element = 0;
  float power = 0;  // (U_r + U_g + U_b) * area, W
};

class UnshotPowerPass {
 public:
  // unshot: a vec4 (rgb, unused) per element; area: a float per element. element_count > 0.
  UnshotPowerPass(const Context& context, const Buffer& unshot, const Buffer& area, std::uint32_t element_count,
                  std::uint32_t candidates = 1);

  // Records the dispatch and a barrier that makes its results visible to the host.
  void record(const vk::raii::CommandBuffer& cmd) const;
  // What record() reads and writes, for the barriers the orchestrator places (pass_sequence.h).
  std::vector<BufferUse> uses() const { return set_.buffer_uses(); }

  // After the submission: the brightest element of each of the `count` brightest spans,
  // brightest first (the K shooters of a batch), skipping spans with no unshot power.
  std::vector<Brightest> brightest_groups(std::size_t count) const;
  double total_power() const;  // W, summed in double over the groups

 private:
  std::uint32_t element_count_ = 0, span_ = 0, spans_ = 0, groups_ = 0;
  DescriptorSet set_;
  vk::PipelineLayout pipeline_layout_;  // kept by the context
  vk::Pipeline pipeline_;
  Buffer group_max_;
};

}  // namespace radbake::gpu
