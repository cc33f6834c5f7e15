#version 450
// Kernels for radbake_construct_costs (tests/bench/construct_costs.cpp): each invocation runs one
// GLSL construct `n` times, chained through `acc` so that nothing is left out. Compiled once per
// construct with -DCONSTRUCT=<number> (the table in construct_costs.cpp names them).
#extension GL_KHR_shader_subgroup_basic : require
#extension GL_KHR_shader_subgroup_ballot : require
#extension GL_KHR_shader_subgroup_arithmetic : require
#extension GL_EXT_shader_explicit_arithmetic_types_int64 : require
#extension GL_EXT_shader_atomic_int64 : require
layout(local_size_x = 64) in;
layout(std140, binding = 0) uniform Table { vec4 table[256]; };  // all ones
#if CONSTRUCT < 13
layout(std430, binding = 1) buffer Scattered { float scattered[]; };  // 16 MiB of ones
#else
layout(std430, binding = 1) buffer Packed { uint64_t packed_values[]; };  // the same, as a map of 64-bit pixels
#endif
layout(std430, binding = 2) buffer Results { vec4 results[]; };  // one per invocation
// The same 16 MiB as storage texel buffers: one float or one vec4 per texel.
#if CONSTRUCT == 16 || CONSTRUCT == 17
layout(binding = 3, r32f) uniform imageBuffer scattered_texels;
#elif CONSTRUCT == 18
layout(binding = 3, rgba32f) uniform readonly imageBuffer scattered_vec4_texels;
#endif
layout(push_constant) uniform Push { uint n; uint slot; uint pad0, pad1; } push;
shared float shared_values[64];

// A shooter-like record: 8 vec4s, read whole for a slot taken from a loop over 32 (as the
// receivers read a shooter), from a constant slot, or one vec4 per invocation and broadcast.
struct Record { vec4 f[8]; };
Record record_at(uint slot) { Record r; for (uint q = 0u; q < 8u; ++q) r.f[q] = table[slot * 8u + q]; return r; }
Record record_broadcast(uint slot) {
  const vec4 mine = table[slot * 8u + (gl_SubgroupInvocationID & 7u)];
  Record r;
  r.f[0] = subgroupBroadcast(mine, 0u), r.f[1] = subgroupBroadcast(mine, 1u), r.f[2] = subgroupBroadcast(mine, 2u);
  r.f[3] = subgroupBroadcast(mine, 3u), r.f[4] = subgroupBroadcast(mine, 4u), r.f[5] = subgroupBroadcast(mine, 5u);
  r.f[6] = subgroupBroadcast(mine, 6u), r.f[7] = subgroupBroadcast(mine, 7u);
  return r;
}
float use_record(const Record r, vec3 p) {
  const vec3 d = r.f[0].xyz - p;
  const float c1 = dot(r.f[1].xyz, d), c2 = dot(r.f[2].xyz, d), c3 = dot(r.f[3].xyz, d);
  return (c1 * r.f[4].x + c2 * r.f[5].y + c3 * r.f[6].z) / (dot(d, d) + r.f[7].w) + r.f[1].w * r.f[2].w;
}

void main() {
  const uint k = gl_GlobalInvocationID.x;
  const vec3 p = vec3(float(k), float(k) * 0.5, 1.0);
  float acc = float(k);
#if CONSTRUCT == 9
  shared_values[gl_LocalInvocationID.x] = 1.0;
  barrier();
#endif
#if CONSTRUCT >= 10 && CONSTRUCT <= 12
  // Per slot of a batch of 32, as the receivers loop (n / 32 batches).
  for (uint batch = 0u; batch < push.n / 32u; ++batch)
    for (uint todo = 0xffffffffu; todo != 0u; todo &= todo - 1u) {
      const uint slot = findLSB(todo);
#if CONSTRUCT == 10
      acc += use_record(record_at(slot), p);
#elif CONSTRUCT == 11
      acc += use_record(record_at(3u), p);
#elif CONSTRUCT == 12
      acc += use_record(record_broadcast(slot), p);
#endif
    }
#else
  for (uint i = 0u; i < push.n; ++i) {
#if CONSTRUCT == 0
    acc = acc * 0.999 + float(i);
#elif CONSTRUCT == 1
    acc = acc * 0.999 + dot(table[i & 255u], vec4(1.0));
#elif CONSTRUCT == 2
    acc = acc * 0.999 + dot(table[7], vec4(float(i)));
#elif CONSTRUCT == 3
    acc = acc * 0.999 + scattered[(k * 17u + i * 64u) & 0xffffu];
#elif CONSTRUCT == 4
    acc = acc * 0.999 + dot(results[(k * 17u + i * 64u) % 46976u], vec4(1.0));
#elif CONSTRUCT == 5
    scattered[(k + i * 65536u) & 0x3fffffu] = acc;
    acc = acc * 0.999 + 1.0;
#elif CONSTRUCT == 6
    if (acc == 12345.0) scattered[(k + i * 65536u) & 0x3fffffu] = acc;
    acc = acc * 0.999 + 1.0;
#elif CONSTRUCT == 7
    acc = acc * 0.999 + subgroupBroadcast(acc, 3u);
#elif CONSTRUCT == 8
    acc = acc * 0.999 + subgroupAdd(acc);
#elif CONSTRUCT == 9
    acc = acc * 0.999 + shared_values[gl_LocalInvocationID.x ^ (i & 63u)];
#elif CONSTRUCT == 13
    // As the visibility maps are written: a 64-bit atomicMin per pixel, consecutive pixels.
    atomicMin(packed_values[(k + i * 46976u) & 0x1fffffu], uint64_t(floatBitsToUint(acc)) << 32 | uint64_t(i));
    acc = acc * 0.999 + 1.0;
#elif CONSTRUCT == 14
    // The same behind a read (visibility_cast.comp's "read first"), where the read finds the
    // pixel nearer (the map is all ones: every read passes, so every atomic runs).
    const uint pixel = (k + i * 46976u) & 0x1fffffu;
    const uint64_t value = uint64_t(floatBitsToUint(acc)) << 32 | uint64_t(i);
    if (value < packed_values[pixel]) atomicMin(packed_values[pixel], value);
    acc = acc * 0.999 + 1.0;
#elif CONSTRUCT == 16
    imageStore(scattered_texels, int((k + i * 65536u) & 0x3fffffu), vec4(acc));
    acc = acc * 0.999 + 1.0;
#elif CONSTRUCT == 17
    acc = acc * 0.999 + imageLoad(scattered_texels, int((k * 17u + i * 64u) & 0xffffu)).x;
#elif CONSTRUCT == 18
    acc = acc * 0.999 + dot(imageLoad(scattered_vec4_texels, int((k * 17u + i * 64u) % 46976u)), vec4(1.0));
#elif CONSTRUCT == 15
    // A plain 64-bit store to the same pixels.
    packed_values[(k + i * 46976u) & 0x1fffffu] = uint64_t(floatBitsToUint(acc)) << 32 | uint64_t(i);
    acc = acc * 0.999 + 1.0;
#endif
  }
#endif
  results[k] = vec4(acc);
}
