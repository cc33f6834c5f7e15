#include "spirv_reflect.h"

#include <algorithm>
#include <unordered_map>

namespace radbake::spirv {
namespace {

// The few SPIR-V opcodes, decorations and storage classes a descriptor layout depends on
// (SPIR-V specification, sections 3.20, 3.7 and 3.32).
constexpr std::uint32_t kMagic = 0x07230203;
constexpr std::uint32_t kOpName = 5, kOpTypeImage = 25, kOpTypeSampler = 26, kOpTypeSampledImage = 27, kOpTypeArray = 28,
                        kOpTypeRuntimeArray = 29, kOpTypeStruct = 30, kOpTypePointer = 32, kOpVariable = 59, kOpDecorate = 71,
                        kOpMemberDecorate = 72;
constexpr std::uint32_t kDecorationBlock = 2, kDecorationBufferBlock = 3, kDecorationNonWritable = 24, kDecorationNonReadable = 25,
                        kDecorationBinding = 33, kDecorationDescriptorSet = 34;
constexpr std::uint32_t kStorageUniformConstant = 0, kStorageUniform = 2, kStorageStorageBuffer = 12;
constexpr std::uint32_t kDimBuffer = 5, kSampledStorage = 2;

struct Id {
  std::uint32_t opcode = 0;
  std::uint32_t storage_class = 0, pointee = 0;  // pointers and variables (a variable's type is its pointer)
  std::uint32_t members = 0;                     // structs
  std::uint32_t dim = 0, sampled = 0, format = 0;  // images: Dim, Sampled (2: storage) and Image Format
  std::int64_t binding = -1, set = -1;
  bool block = false, buffer_block = false;
  bool non_writable = false, non_readable = false;  // decorated on the variable itself
  std::uint32_t non_writable_members = 0, non_readable_members = 0;
  std::string name;
};

std::string literal_string(const std::uint32_t* words, std::size_t count) {
  std::string out;
  for (std::size_t w = 0; w < count; ++w)
    for (int b = 0; b < 4; ++b) {
      const char c = static_cast<char>((words[w] >> (8 * b)) & 0xff);
      if (c == 0) return out;
      out.push_back(c);
    }
  return out;
}

}  // namespace

std::vector<Binding> reflect(std::span<const std::uint32_t> spirv, const std::string& module_name) {
  const auto fail = [&](const std::string& what) { return ReflectError("SPIR-V of " + module_name + ": " + what); };
  if (spirv.size() < 5 || spirv[0] != kMagic) throw fail("not a SPIR-V module");
  std::unordered_map<std::uint32_t, Id> ids;
  std::vector<std::uint32_t> variables;
  for (std::size_t at = 5; at < spirv.size();) {
    const std::uint32_t words = spirv[at] >> 16, opcode = spirv[at] & 0xffff;
    if (words == 0 || at + words > spirv.size()) throw fail("truncated instruction at word " + std::to_string(at));
    const std::uint32_t* op = &spirv[at];
    switch (opcode) {
      case kOpName:
        if (words >= 3) ids[op[1]].name = literal_string(op + 2, words - 2);
        break;
      case kOpDecorate:
        if (words >= 3) {
          Id& target = ids[op[1]];
          if (op[2] == kDecorationBinding && words >= 4) target.binding = op[3];
          if (op[2] == kDecorationDescriptorSet && words >= 4) target.set = op[3];
          if (op[2] == kDecorationBlock) target.block = true;
          if (op[2] == kDecorationBufferBlock) target.buffer_block = true;
          if (op[2] == kDecorationNonWritable) target.non_writable = true;
          if (op[2] == kDecorationNonReadable) target.non_readable = true;
        }
        break;
      case kOpMemberDecorate:
        if (words >= 4) {
          Id& target = ids[op[1]];
          if (op[3] == kDecorationNonWritable) ++target.non_writable_members;
          if (op[3] == kDecorationNonReadable) ++target.non_readable_members;
        }
        break;
      case kOpTypePointer:
        if (words >= 4) ids[op[1]].opcode = opcode, ids[op[1]].storage_class = op[2], ids[op[1]].pointee = op[3];
        break;
      case kOpVariable:
        if (words >= 4) {
          Id& variable = ids[op[2]];
          variable.opcode = opcode, variable.pointee = op[1], variable.storage_class = op[3];
          variables.push_back(op[2]);
        }
        break;
      case kOpTypeStruct:
        if (words >= 2) ids[op[1]].opcode = opcode, ids[op[1]].members = words - 2;
        break;
      case kOpTypeImage:
        if (words >= 9) ids[op[1]].opcode = opcode, ids[op[1]].dim = op[3], ids[op[1]].sampled = op[7], ids[op[1]].format = op[8];
        break;
      case kOpTypeSampler: case kOpTypeSampledImage: case kOpTypeArray: case kOpTypeRuntimeArray:
        if (words >= 2) ids[op[1]].opcode = opcode;
        break;
      default:
        break;
    }
    at += words;
  }
  std::vector<Binding> out;
  for (std::uint32_t v : variables) {
    const Id& variable = ids[v];
    const std::uint32_t storage = variable.storage_class;
    if (storage != kStorageUniformConstant && storage != kStorageUniform && storage != kStorageStorageBuffer) continue;
    if (variable.binding < 0) throw fail("resource variable %" + std::to_string(v) + " has no binding");
    const std::string where = "binding " + std::to_string(variable.binding);
    if (variable.set > 0) throw fail(where + " is in descriptor set " + std::to_string(variable.set) + "; the passes use set 0 only");
    const Id& type = ids[ids[variable.pointee].pointee];
    Binding binding;
    binding.binding = static_cast<std::uint32_t>(variable.binding);
    if (type.opcode == kOpTypeArray || type.opcode == kOpTypeRuntimeArray) throw fail(where + " is an array of descriptors");
    if (storage == kStorageStorageBuffer || (storage == kStorageUniform && type.buffer_block)) binding.kind = ResourceKind::storage_buffer;
    else if (storage == kStorageUniform && type.block) binding.kind = ResourceKind::uniform_buffer;
    else if (storage == kStorageUniformConstant && type.opcode == kOpTypeSampledImage) binding.kind = ResourceKind::sampled_image;
    else if (storage == kStorageUniformConstant && type.opcode == kOpTypeImage && type.dim == kDimBuffer && type.sampled == kSampledStorage) {
      binding.kind = ResourceKind::storage_texel_buffer;
      switch (static_cast<TexelFormat>(type.format)) {
        case TexelFormat::rgba32f: case TexelFormat::r32f: case TexelFormat::rg32f: case TexelFormat::r32i:
        case TexelFormat::rgba32ui: case TexelFormat::r32ui: case TexelFormat::rg32ui:
          binding.format = static_cast<TexelFormat>(type.format);
          break;
        default:
          throw fail(where + " is a texel buffer of image format " + std::to_string(type.format) +
                     "; declare one of rgba32f, r32f, rg32f, r32i, rgba32ui, r32ui, rg32ui");
      }
    }
    else throw fail(where + " is a resource kind the passes do not use");
    // A block is named by its type (the variable of `buffer Name { ... };` has none).
    binding.name = storage == kStorageUniformConstant || type.name.empty() ? variable.name : type.name;
    if (binding.name.empty()) throw fail(where + " has no name (compile without stripping debug names)");
    if (binding.kind == ResourceKind::storage_texel_buffer) {
      binding.writes = !variable.non_writable;
      binding.reads = !variable.non_readable;
    }
    if (binding.kind == ResourceKind::storage_buffer) {
      const bool all_non_writable = variable.non_writable || (type.members > 0 && type.non_writable_members >= type.members);
      const bool all_non_readable = variable.non_readable || (type.members > 0 && type.non_readable_members >= type.members);
      binding.writes = !all_non_writable;
      binding.reads = !all_non_readable;
    }
    out.push_back(std::move(binding));
  }
  std::sort(out.begin(), out.end(), [](const auto& a, const auto& b) { return a.binding < b.binding; });
  return out;
}

}  // namespace radbake::spirv
