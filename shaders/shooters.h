// GLSL only: the batch's shooters (gpu_shared.h's Shooter), binding 0 of every pass that reads
// them. A uniform block: every invocation reads the same shooter, and a uniform read is one load
// for all of them (lavapipe reads a storage buffer lane by lane).
#ifndef RADBAKE_SHOOTERS_H
#define RADBAKE_SHOOTERS_H

layout(std140, binding = 0) uniform Shooters { Shooter shooters[GPU_MAX_BATCH]; };

#endif
