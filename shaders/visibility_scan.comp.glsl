#version 450
// Visibility, scan: per shooter (one workgroup each), the sort pass's workgroup counts turned
// into each workgroup's first place in the shooter's list (WHOLE pieces from the front, CUT
// pieces after all of them), and the indirect draws that read the two lists. A few thousand
// workgroups at most: one invocation walks them, which costs microseconds.
#extension GL_GOOGLE_include_directive : require
#include "gpu_shared.h"

layout(local_size_x = 1) in;

layout(std430, binding = 5) readonly buffer GroupCounts { uvec2 group_counts[]; };
layout(std430, binding = 6) writeonly buffer GroupOffsets { uvec2 group_offsets[]; };
// Per slot: draws_per_list VkDrawIndirectCommand (vertex count, instance count, first vertex,
// first instance) for the WHOLE list, then as many for the CUT list.
layout(std430, binding = 7) writeonly buffer Draws { uvec4 draws[]; };

layout(push_constant) uniform Push { VisibilitySortPush params; };

void main() {
  const uint slot = gl_WorkGroupID.x, first = slot * params.group_count;
  uint whole = 0u;
  for (uint g = 0u; g < params.group_count; ++g) whole += group_counts[first + g].x;
  uvec2 next = uvec2(0u, whole);
  for (uint g = 0u; g < params.group_count; ++g) {
    group_offsets[first + g] = next;
    next += group_counts[first + g];
  }
  const uvec2 start = uvec2(0u, whole), count = next - start;
  for (uint list = 0u; list < 2u; ++list)
    for (uint d = 0u; d < params.draws_per_list; ++d) {
      const uint skip = d * params.pieces_per_draw;
      const uint n = count[list] > skip ? min(count[list] - skip, params.pieces_per_draw) : 0u;
      draws[(slot * 2u + list) * params.draws_per_list + d] = uvec4(3u * n, 1u, 3u * (start[list] + skip), 0u);
    }
}
