#include "unshot_power.h"

#include <algorithm>
#include <bit>

#include "gpu_shared.h"
#include "shaders/unshot_power.comp.h"

namespace radbake::gpu {

UnshotPowerPass::UnshotPowerPass(const Context& context, const Buffer& unshot, const Buffer& area, std::uint32_t element_count,
                                 std::uint32_t candidates)
    : element_count_(element_count),
      groups_((element_count + UNSHOT_POWER_GROUP_SIZE - 1) / UNSHOT_POWER_GROUP_SIZE),
      set_(context, "unshot_power.comp", {{vk::ShaderStageFlagBits::eCompute, unshot_power_comp_spv}}) {
  if (element_count == 0) throw VulkanError("unshot_power: no elements");
  // Four candidates per wanted shooter, so a batch rarely runs short.
  span_ = UNSHOT_POWER_GROUP_SIZE;
  while (span_ > 1 && element_count / span_ < 4 * candidates) span_ /= 2;
  spans_ = (element_count + span_ - 1) / span_;
  pipeline_layout_ = make_pipeline_layout(context, set_, vk::ShaderStageFlagBits::eCompute, sizeof(UnshotPowerPush));
  pipeline_ = make_compute_pipeline(context, pipeline_layout_, unshot_power_comp_spv);
  group_max_ = context.create_buffer(spans_ * sizeof(uvec4));
  namespace binding = unshot_power_comp_binding;
  set_.write_buffer(binding::unshot, unshot);
  set_.write_buffer(binding::area, area);
  set_.write_buffer(binding::SpanMax, group_max_);
}

void UnshotPowerPass::record(const vk::raii::CommandBuffer& cmd) const {
  const UnshotPowerPush push{.element_count = element_count_, .span = span_, .pad0 = 0, .pad1 = 0};
  cmd.bindPipeline(vk::PipelineBindPoint::eCompute, pipeline_);
  cmd.bindDescriptorSets(vk::PipelineBindPoint::eCompute, pipeline_layout_, 0, set_.set(), nullptr);
  cmd.pushConstants<UnshotPowerPush>(pipeline_layout_, vk::ShaderStageFlagBits::eCompute, 0, push);
  cmd.dispatch(groups_, 1, 1);
}

std::vector<Brightest> UnshotPowerPass::brightest_groups(std::size_t count) const {
  const auto groups = group_max_.as<const uvec4>();
  std::vector<Brightest> best;
  best.reserve(spans_);
  for (std::uint32_t g = 0; g < spans_; ++g) {
    const float power = std::bit_cast<float>(groups[g].x);
    if (power > 0) best.push_back({groups[g].y, power});
  }
  // Brightest first; ties to the lower element, as the CPU reference's first maximum.
  const auto brighter = [](const Brightest& a, const Brightest& b) {
    return a.power > b.power || (a.power == b.power && a.element < b.element);
  };
  count = std::min(count, best.size());
  std::partial_sort(best.begin(), best.begin() + static_cast<std::ptrdiff_t>(count), best.end(), brighter);
  best.resize(count);
  return best;
}

double UnshotPowerPass::total_power() const {
  const auto groups = group_max_.as<const uvec4>();
  double sum = 0;
  for (std::uint32_t g = 0; g < spans_; ++g) sum += std::bit_cast<float>(groups[g].z);
  return sum;
}

}  // namespace radbake::gpu
