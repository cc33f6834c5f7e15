// GPU-visible structs, declared once for GLSL and C++ (C++ static_asserts their sizes).
// std430 / push-constant layout: every member 4 bytes, structs padded to 16.
#ifndef RADBAKE_GPU_SHARED_H
#define RADBAKE_GPU_SHARED_H

#ifdef __cplusplus
#include <cstdint>
namespace radbake::gpu {
using uint = std::uint32_t;
#endif

// shaders/unshot_power.comp.glsl: per-element unshot power and its per-workgroup maximum.
struct UnshotPowerPush {
  uint element_count;
  uint pad0, pad1, pad2;
};

#define UNSHOT_POWER_GROUP_SIZE 256

#ifdef __cplusplus
static_assert(sizeof(UnshotPowerPush) == 16);
}  // namespace radbake::gpu
#endif

#endif
