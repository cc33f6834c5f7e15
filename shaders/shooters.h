// GLSL only: the batch's shooters (gpu_shared.h's Shooter), binding 0 of every pass that reads
// them. A uniform block: every invocation reads the same shooter. Where the compiler can prove
// the slot uniform that is one load for all of them; lavapipe proves it only for a constant, and
// otherwise reads the block lane by lane, as it reads a storage buffer (docs/gpu.md).
#ifndef RADBAKE_SHOOTERS_H
#define RADBAKE_SHOOTERS_H

layout(std140, binding = 0) uniform Shooters { Shooter shooters[GPU_MAX_BATCH]; };

#endif
