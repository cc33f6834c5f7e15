// GLSL only: the batch's shooters (gpu_shared.h's Shooter, eight 16-byte words each), binding 0
// of every pass that reads them. A storage texel buffer, not a uniform block: lavapipe (Mesa
// 22.3) proves a slot the same in every invocation only where it is a constant (not a loop's
// slot, nor a push constant), and otherwise reads each component of a uniform block at each
// lane's slot, as if the slots differed; a texel load fetches a lane's whole vec4 at once. On
// the Cornell box the receivers took 7% less time and apply 16% (docs/performance.md "The
// shooters as a texel buffer"). Read as words and bit-cast, as the corners are
// (visibility_corners.h): info's small integers are denormal as floats.
#ifndef RADBAKE_SHOOTERS_H
#define RADBAKE_SHOOTERS_H

layout(binding = 0, rgba32ui) uniform readonly uimageBuffer shooters;

const int kShooterWords = 8;  // uvec4s per Shooter

// Only the fields a pass needs, where it needs one or two; shooter_at reads them the same way.
vec4 shooter_power(uint slot) { return uintBitsToFloat(imageLoad(shooters, int(slot) * kShooterWords + 4)); }
uvec4 shooter_info(uint slot) { return imageLoad(shooters, int(slot) * kShooterWords + 7); }
uint shooter_type(uint slot) { return shooter_info(slot).x; }

Shooter shooter_at(uint slot) {
  const int at = int(slot) * kShooterWords;
  Shooter s;
  s.origin = uintBitsToFloat(imageLoad(shooters, at));
  s.axis_z = uintBitsToFloat(imageLoad(shooters, at + 1));
  s.axis_x = uintBitsToFloat(imageLoad(shooters, at + 2));
  s.axis_y = uintBitsToFloat(imageLoad(shooters, at + 3));
  s.power = shooter_power(slot);
  s.spot = uintBitsToFloat(imageLoad(shooters, at + 5));
  s.shape = uintBitsToFloat(imageLoad(shooters, at + 6));
  s.info = shooter_info(slot);
  return s;
}

#endif
