// glTF 2.0 / GLB -> Scene. tinygltf parses; this file validates everything it reads, because
// scenes arrive from the network: every index is range-checked, every accessor is bounds-checked
// with overflow-safe arithmetic, and only embedded data is read.
#include <algorithm>
#include <cmath>
#include <cstring>
#include <fstream>
#include <limits>
#include <optional>
#include <set>

#include <nlohmann/json.hpp>
#include <meshoptimizer.h>
#include <tiny_gltf.h>

#include "gltf_pack.h"
#include "image_io.h"

#include "scene.h"

namespace radbake {
namespace {

Matrix multiply(const Matrix& a, const Matrix& b) {
  Matrix r{};
  for (int c = 0; c < 4; ++c)
    for (int row = 0; row < 4; ++row) {
      double s = 0;
      for (int k = 0; k < 4; ++k) s += a[k * 4 + row] * b[c * 4 + k];
      r[c * 4 + row] = s;
    }
  return r;
}

Vec3 transform_direction(const Matrix& m, Vec3 d) {
  return {m[0] * d.x + m[4] * d.y + m[8] * d.z, m[1] * d.x + m[5] * d.y + m[9] * d.z,
          m[2] * d.x + m[6] * d.y + m[10] * d.z};
}

// The normal matrix's action, up to a positive scale: n -> |det| M^-T n, whose columns are the
// cross products of M's; the caller normalises.
Vec3 transform_normal(const Matrix& m, Vec3 n) {
  const Vec3 a{m[0], m[1], m[2]}, b{m[4], m[5], m[6]}, c{m[8], m[9], m[10]};
  const Vec3 r = cross(b, c) * n.x + cross(c, a) * n.y + cross(a, b) * n.z;
  return dot(a, cross(b, c)) < 0 ? r * -1.0 : r;
}

double determinant3(const Matrix& m) {
  return m[0] * (m[5] * m[10] - m[9] * m[6]) - m[4] * (m[1] * m[10] - m[9] * m[2]) +
         m[8] * (m[1] * m[6] - m[5] * m[2]);
}

Matrix node_matrix(const tinygltf::Node& node, const std::string& where) {
  Matrix m = kIdentity;
  if (!node.matrix.empty()) {
    if (node.matrix.size() != 16) throw SceneError(where + ".matrix: needs 16 numbers");
    std::copy(node.matrix.begin(), node.matrix.end(), m.begin());
  } else {
    Vec3 t{}, s{1, 1, 1};
    std::array<double, 4> q{0, 0, 0, 1};
    if (!node.translation.empty()) {
      if (node.translation.size() != 3) throw SceneError(where + ".translation: needs 3 numbers");
      t = {node.translation[0], node.translation[1], node.translation[2]};
    }
    if (!node.scale.empty()) {
      if (node.scale.size() != 3) throw SceneError(where + ".scale: needs 3 numbers");
      s = {node.scale[0], node.scale[1], node.scale[2]};
    }
    if (!node.rotation.empty()) {
      if (node.rotation.size() != 4) throw SceneError(where + ".rotation: needs 4 numbers");
      std::copy(node.rotation.begin(), node.rotation.end(), q.begin());
      const double len = std::sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]);
      if (!(len > 0) || !std::isfinite(len)) throw SceneError(where + ".rotation: not a unit quaternion");
      for (double& c : q) c /= len;
    }
    const double x = q[0], y = q[1], z = q[2], w = q[3];
    const Matrix r = {1 - 2 * (y * y + z * z), 2 * (x * y + z * w), 2 * (x * z - y * w), 0,
                      2 * (x * y - z * w), 1 - 2 * (x * x + z * z), 2 * (y * z + x * w), 0,
                      2 * (x * z + y * w), 2 * (y * z - x * w), 1 - 2 * (x * x + y * y), 0,
                      0, 0, 0, 1};
    for (int c = 0; c < 3; ++c)
      for (int row = 0; row < 3; ++row) m[c * 4 + row] = r[c * 4 + row] * s[c];
    m[12] = t.x, m[13] = t.y, m[14] = t.z;
  }
  for (double v : m)
    if (!std::isfinite(v)) throw SceneError(where + ": transform is not finite");
  return m;
}

// Checked a + b and a * b on 64-bit sizes: accessor arithmetic must not wrap.
std::uint64_t add_checked(std::uint64_t a, std::uint64_t b, const std::string& where) {
  std::uint64_t r;
  if (__builtin_add_overflow(a, b, &r)) throw SceneError(where + ": size overflows");
  return r;
}
std::uint64_t mul_checked(std::uint64_t a, std::uint64_t b, const std::string& where) {
  std::uint64_t r;
  if (__builtin_mul_overflow(a, b, &r)) throw SceneError(where + ": size overflows");
  return r;
}

// Which integer component types an accessor may have: none (core glTF's POSITION), normalized
// ones (core TEXCOORD; indices, which are SCALAR), or with KHR_mesh_quantization any 8- and
// 16-bit type, normalized or not (the node transform or a texture transform scales them back).
enum class Integers { none, normalized, quantized };

// Reads one accessor into doubles, `components` per element, normalising integer types as glTF
// says. Every byte read is proven inside both the buffer view and the buffer.
std::vector<double> read_accessor(const tinygltf::Model& model, int index, int expected_type,
                                  Integers integers, const std::string& where) {
  const std::string acc_where = "accessors[" + std::to_string(index) + "] (" + where + ")";
  if (index < 0 || index >= static_cast<int>(model.accessors.size()))
    throw SceneError(where + ": accessor index " + std::to_string(index) + " does not exist");
  const tinygltf::Accessor& acc = model.accessors[index];
  if (acc.type != expected_type)
    throw SceneError(acc_where + ": has type " + std::to_string(acc.type) + ", expected " +
                     std::to_string(expected_type));
  const int components = tinygltf::GetNumComponentsInType(static_cast<std::uint32_t>(acc.type));
  const int component_size = tinygltf::GetComponentSizeInBytes(static_cast<std::uint32_t>(acc.componentType));
  if (components <= 0 || component_size <= 0)
    throw SceneError(acc_where + ": unknown type or componentType");
  const bool is_float = acc.componentType == TINYGLTF_COMPONENT_TYPE_FLOAT;
  if (!is_float && integers == Integers::none)
    throw SceneError(acc_where + ": componentType must be FLOAT (integers need KHR_mesh_quantization in extensionsUsed)");
  if (!is_float && integers == Integers::quantized && acc.componentType == TINYGLTF_COMPONENT_TYPE_UNSIGNED_INT)
    throw SceneError(acc_where + ": KHR_mesh_quantization allows 8- and 16-bit integers, not UNSIGNED_INT");
  if (!is_float && !acc.normalized && expected_type != TINYGLTF_TYPE_SCALAR && integers != Integers::quantized)
    throw SceneError(acc_where + ": integer components must be normalized (unless the file uses KHR_mesh_quantization)");
  const auto decode = [&](const unsigned char* p) {
    switch (acc.componentType) {
      case TINYGLTF_COMPONENT_TYPE_FLOAT: { float f; std::memcpy(&f, p, 4); return double(f); }
      case TINYGLTF_COMPONENT_TYPE_UNSIGNED_BYTE: return acc.normalized ? *p / 255.0 : double(*p);
      case TINYGLTF_COMPONENT_TYPE_BYTE: { auto v = static_cast<signed char>(*p); return acc.normalized ? std::max(v / 127.0, -1.0) : double(v); }
      case TINYGLTF_COMPONENT_TYPE_UNSIGNED_SHORT: { std::uint16_t u; std::memcpy(&u, p, 2); return acc.normalized ? u / 65535.0 : double(u); }
      case TINYGLTF_COMPONENT_TYPE_SHORT: { std::int16_t v; std::memcpy(&v, p, 2); return acc.normalized ? std::max(v / 32767.0, -1.0) : double(v); }
      case TINYGLTF_COMPONENT_TYPE_UNSIGNED_INT: { std::uint32_t u; std::memcpy(&u, p, 4); return double(u); }
      default: throw SceneError(acc_where + ": unsupported componentType " + std::to_string(acc.componentType));
    }
  };
  // `count` elements of `element_size` bytes from `offset` in bufferView `view_index`, `stride`
  // apart (0: the view's byteStride, or tightly packed without one), proven inside both the view
  // and its buffer. Returns the first byte; `stride` becomes the one used.
  const auto locate = [&](int view_index, std::uint64_t offset, std::uint64_t count, std::uint64_t element_size,
                          std::uint64_t& stride, const std::string& what) -> const unsigned char* {
    if (view_index < 0 || view_index >= static_cast<int>(model.bufferViews.size()))
      throw SceneError(what + ": bufferView " + std::to_string(view_index) + " does not exist");
    const tinygltf::BufferView& view = model.bufferViews[view_index];
    const std::string view_where = "bufferViews[" + std::to_string(view_index) + "]";
    if (view.buffer < 0 || view.buffer >= static_cast<int>(model.buffers.size()))
      throw SceneError(view_where + ": buffer " + std::to_string(view.buffer) + " does not exist");
    const std::vector<unsigned char>& data = model.buffers[view.buffer].data;
    if (stride == 0) stride = view.byteStride ? view.byteStride : element_size;
    if (stride < element_size) throw SceneError(view_where + ": byteStride is smaller than an element");
    const std::uint64_t view_end = add_checked(view.byteOffset, view.byteLength, view_where);
    if (view_end > data.size()) throw SceneError(view_where + ": extends past the end of buffer " + std::to_string(view.buffer));
    if (count > 0) {
      const std::uint64_t last = add_checked(add_checked(offset, mul_checked(stride, count - 1, what), what), element_size, what);
      if (last > view.byteLength)
        throw SceneError(what + ": count " + std::to_string(count) + " x stride " + std::to_string(stride) + " from byteOffset " +
                         std::to_string(offset) + " reads past the end of " + view_where);
    }
    return data.data() + view.byteOffset + offset;
  };

  const std::uint64_t element_size = static_cast<std::uint64_t>(components) * component_size;
  std::vector<double> out(mul_checked(acc.count, static_cast<std::uint64_t>(components), acc_where), 0.0);
  // A sparse accessor without a bufferView starts from zeros (glTF 2.0, 3.6.2.3).
  if (acc.bufferView >= 0 || !acc.sparse.isSparse) {
    std::uint64_t stride = 0;
    const unsigned char* base = locate(acc.bufferView, acc.byteOffset, acc.count, element_size, stride, acc_where);
    for (std::size_t i = 0; i < acc.count; ++i)
      for (int c = 0; c < components; ++c) out[i * components + c] = decode(base + i * stride + c * component_size);
  }
  if (acc.sparse.isSparse) {
    // Then `count` elements replaced: their indices (strictly increasing, each below the
    // accessor's count) and their values, tightly packed.
    const std::string sparse_where = acc_where + ".sparse";
    const auto& sparse = acc.sparse;
    if (sparse.count < 1 || static_cast<std::uint64_t>(sparse.count) > acc.count)
      throw SceneError(sparse_where + ".count: " + std::to_string(sparse.count) + ", but the accessor has " + std::to_string(acc.count));
    const int index_size = tinygltf::GetComponentSizeInBytes(static_cast<std::uint32_t>(sparse.indices.componentType));
    if (sparse.indices.componentType != TINYGLTF_COMPONENT_TYPE_UNSIGNED_BYTE &&
        sparse.indices.componentType != TINYGLTF_COMPONENT_TYPE_UNSIGNED_SHORT &&
        sparse.indices.componentType != TINYGLTF_COMPONENT_TYPE_UNSIGNED_INT)
      throw SceneError(sparse_where + ".indices.componentType: not an unsigned byte, short or int");
    if (sparse.indices.byteOffset < 0 || sparse.values.byteOffset < 0) throw SceneError(sparse_where + ": negative byteOffset");
    std::uint64_t index_stride = index_size, value_stride = element_size;  // tightly packed, whatever the views say
    const unsigned char* indices = locate(sparse.indices.bufferView, static_cast<std::uint64_t>(sparse.indices.byteOffset), sparse.count,
                                          index_size, index_stride, sparse_where + ".indices");
    const unsigned char* values = locate(sparse.values.bufferView, static_cast<std::uint64_t>(sparse.values.byteOffset), sparse.count,
                                         element_size, value_stride, sparse_where + ".values");
    std::uint64_t previous = 0;
    for (int k = 0; k < sparse.count; ++k) {
      std::uint64_t element = 0;
      if (index_size == 1) element = indices[k];
      else if (index_size == 2) { std::uint16_t u; std::memcpy(&u, indices + 2 * k, 2); element = u; }
      else { std::uint32_t u; std::memcpy(&u, indices + 4 * static_cast<std::size_t>(k), 4); element = u; }
      if (element >= acc.count || (k > 0 && element <= previous))
        throw SceneError(sparse_where + ".indices[" + std::to_string(k) + "]: " + std::to_string(element) +
                         " is not increasing or not below the accessor's count " + std::to_string(acc.count));
      previous = element;
      for (int c = 0; c < components; ++c)
        out[element * components + c] = decode(values + static_cast<std::size_t>(k) * element_size + c * component_size);
    }
  }
  return out;
}

std::vector<std::uint32_t> read_indices(const tinygltf::Model& model, int index, std::size_t vertex_count,
                                        const std::string& where) {
  const tinygltf::Accessor* acc =
      (index >= 0 && index < static_cast<int>(model.accessors.size())) ? &model.accessors[index] : nullptr;
  if (acc && acc->componentType != TINYGLTF_COMPONENT_TYPE_UNSIGNED_BYTE &&
      acc->componentType != TINYGLTF_COMPONENT_TYPE_UNSIGNED_SHORT &&
      acc->componentType != TINYGLTF_COMPONENT_TYPE_UNSIGNED_INT)
    throw SceneError(where + ": indices must be unsigned integers");
  const std::vector<double> raw = read_accessor(model, index, TINYGLTF_TYPE_SCALAR, Integers::normalized, where);
  std::vector<std::uint32_t> out(raw.size());
  for (std::size_t i = 0; i < raw.size(); ++i) {
    if (raw[i] >= static_cast<double>(vertex_count))
      throw SceneError(where + ": index " + std::to_string(static_cast<std::uint64_t>(raw[i])) + " at position " +
                       std::to_string(i) + " is past the " + std::to_string(vertex_count) + " vertices");
    out[i] = static_cast<std::uint32_t>(raw[i]);
  }
  return out;
}

// Refuses nesting deep enough to exhaust the stack of a recursive JSON parser.
void check_json_depth(std::string_view json) {
  if (!json_nesting_within(json, 256)) throw SceneError("glTF JSON: nested deeper than 256 levels");
}

std::uint32_t read_u32(std::span<const std::uint8_t> bytes, std::size_t offset) {
  std::uint32_t v;
  std::memcpy(&v, bytes.data() + offset, 4);
  return v;  // GLB is little-endian, as is every target we build for
}

struct GlbChunks {
  std::string_view json;
  std::optional<std::uint64_t> bin_length;  // absent: no BIN chunk
};

// Checks the GLB container's own lengths (header, JSON chunk, optional BIN chunk) and returns the
// JSON. tinygltf 2.7 trusts these lengths and reads past the end of a truncated file.
GlbChunks glb_chunks(std::span<const std::uint8_t> bytes) {
  if (bytes.size() < 20) throw SceneError("GLB: file is " + std::to_string(bytes.size()) + " bytes, shorter than its headers");
  const std::uint32_t version = read_u32(bytes, 4), length = read_u32(bytes, 8);
  if (version != 2) throw SceneError("GLB: version " + std::to_string(version) + ", expected 2");
  if (length != bytes.size())
    throw SceneError("GLB: header says " + std::to_string(length) + " bytes, file has " + std::to_string(bytes.size()));
  const std::uint32_t json_length = read_u32(bytes, 12), json_type = read_u32(bytes, 16);
  if (json_type != 0x4E4F534Au) throw SceneError("GLB: first chunk is not JSON");
  if (json_length > bytes.size() - 20) throw SceneError("GLB: JSON chunk runs past the end of the file");
  GlbChunks chunks{{reinterpret_cast<const char*>(bytes.data() + 20), json_length}, std::nullopt};
  const std::size_t bin_at = 20 + static_cast<std::size_t>(json_length);
  const std::size_t rest = bytes.size() - bin_at;
  if (rest == 0) return chunks;
  if (rest < 8) throw SceneError("GLB: " + std::to_string(rest) + " stray bytes after the JSON chunk");
  const std::uint32_t bin_length = read_u32(bytes, bin_at), bin_type = read_u32(bytes, bin_at + 4);
  if (bin_type != 0x004E4942u) throw SceneError("GLB: second chunk is not BIN");
  if (bin_length > rest - 8) throw SceneError("GLB: BIN chunk of " + std::to_string(bin_length) + " bytes runs past the end of the file");
  chunks.bin_length = bin_length;
  return chunks;
}

// Only data embedded in the file is read: a URI must be a data: URI (or absent, for the GLB
// buffer). Checked on the raw JSON before tinygltf sees it, so nothing is ever fetched.
nlohmann::json refuse_external_uris(std::string_view json_text, std::optional<std::uint64_t> glb_bin_length) {
  check_json_depth(json_text);
  const nlohmann::json doc = nlohmann::json::parse(json_text.begin(), json_text.end(), nullptr, false);
  if (doc.is_discarded()) throw SceneError("glTF JSON: not valid JSON");
  if (!doc.is_object()) throw SceneError("glTF JSON: top level is not an object");
  if (auto buffers = doc.find("buffers"); buffers != doc.end() && buffers->is_array() && !buffers->empty()) {
    const nlohmann::json& first = (*buffers)[0];
    // The GLB-stored buffer (buffers[0] without a uri) must fit in the BIN chunk.
    if (first.is_object() && !first.contains("uri")) {
      const auto declared = first.find("byteLength");
      if (declared == first.end() || !declared->is_number_unsigned())
        throw SceneError("buffers[0].byteLength: missing or not a non-negative integer");
      if (!glb_bin_length) throw SceneError("buffers[0]: has no uri and the file has no GLB BIN chunk");
      if (declared->get<std::uint64_t>() > *glb_bin_length)
        throw SceneError("buffers[0].byteLength: " + std::to_string(declared->get<std::uint64_t>()) +
                         " bytes, but the GLB BIN chunk holds " + std::to_string(*glb_bin_length));
    }
  }
  for (const char* section : {"buffers", "images"}) {
    auto it = doc.find(section);
    if (it == doc.end() || !it->is_array()) continue;
    for (std::size_t i = 0; i < it->size(); ++i) {
      const nlohmann::json& entry = (*it)[i];
      if (!entry.is_object()) continue;
      auto uri = entry.find("uri");
      if (uri == entry.end()) continue;
      const std::string where = std::string(section) + "[" + std::to_string(i) + "].uri";
      if (!uri->is_string()) throw SceneError(where + ": not a string");
      const std::string& text = uri->get_ref<const std::string&>();
      if (text.rfind("data:", 0) != 0) {
        throw SceneError(where + ": external URI '" + text.substr(0, 80) +
                         "' refused: a submitted scene is one file, so only GLB buffers and data: URIs are read. "
                         "Pack the .gltf and the files beside it into a GLB with `radbake pack SCENE.gltf SCENE.glb` "
                         "(`radbake submit` and `radbake-server bake` pack a .gltf themselves)");
      }
    }
  }
  return doc;
}

// The extensions a scene uses, against what a diffuse bake reads. Required ones it cannot read
// (compressed geometry, anything unknown) are refused before tinygltf sees them, so
// the message names the extension rather than the accessor it leaves empty; used ones it ignores
// are named in a warning. Skins, morph targets and animation are warned about: the bake takes
// the mesh as stored (the bind pose, the base shape) and the nodes' rest transforms.
std::vector<std::string> check_extensions(const nlohmann::json& doc) {
  static const std::set<std::string> kRead = {"KHR_lights_punctual", "KHR_materials_emissive_strength", "KHR_texture_transform",
                                              "KHR_mesh_quantization", "EXT_meshopt_compression"};
  const auto names = [&](const char* key) {
    std::vector<std::string> out;
    if (auto it = doc.find(key); it != doc.end() && it->is_array())
      for (const auto& name : *it)
        if (name.is_string()) out.push_back(name.get<std::string>());
    return out;
  };
  for (const std::string& name : names("extensionsRequired")) {
    if (kRead.contains(name)) continue;
    std::string why = "radbake cannot read it";
    if (name == "KHR_draco_mesh_compression")
      why = "its meshes are Draco-compressed and radbake cannot decode Draco yet; export without Draco (Blender: glTF export > Data > "
            "Compression off), or recompress with meshopt, which radbake reads: `gltfpack -i IN -o OUT.glb -c`";
    throw SceneError("extensionsRequired: " + name + " is required by the file but not supported: " + why);
  }
  std::vector<std::string> warnings;
  for (const std::string& name : names("extensionsUsed")) {
    if (kRead.contains(name)) continue;
    if (name.starts_with("KHR_materials_"))
      warnings.push_back("extensionsUsed: " + name + " ignored: a diffuse bake reads base colour and emission only");
    else
      warnings.push_back("extensionsUsed: " + name + " ignored: radbake does not read it, the scene is baked without it");
  }
  const auto count = [&](const char* key) {
    auto it = doc.find(key);
    return it != doc.end() && it->is_array() ? it->size() : std::size_t{0};
  };
  if (count("skins") > 0)
    warnings.push_back("skins: " + std::to_string(count("skins")) +
                       " skin(s) not applied: skinned meshes are baked as stored, in their bind pose (scene.glb keeps the skins)");
  if (count("animations") > 0)
    warnings.push_back("animations: " + std::to_string(count("animations")) +
                       " animation(s) not applied: nodes are baked at their rest transforms (scene.glb keeps the animations)");
  std::size_t morphed = 0;
  if (auto meshes = doc.find("meshes"); meshes != doc.end() && meshes->is_array())
    for (const auto& mesh : *meshes)
      if (auto prims = mesh.find("primitives"); mesh.is_object() && prims != mesh.end() && prims->is_array())
        for (const auto& prim : *prims)
          if (prim.is_object() && prim.contains("targets")) ++morphed;
  if (morphed > 0)
    warnings.push_back("meshes: " + std::to_string(morphed) + " primitive(s) with morph targets baked in their base shape (the targets' weights are not applied; scene.glb keeps "
                       "the targets)");
  return warnings;
}

// tinygltf decodes embedded images while it parses, handing the decoder an image's bufferView
// without checking that the view lies inside its buffer: a view past the buffer's end made the
// decoder (stb_image, and then libpng) read beyond it (tests/fuzz/regressions). So every image's
// view is checked against its buffer's byteLength before tinygltf sees the file.
void check_image_views(const nlohmann::json& doc) {
  const auto images = doc.find("images");
  if (images == doc.end() || !images->is_array()) return;
  const auto list = [&](const char* key) -> const nlohmann::json* {
    auto it = doc.find(key);
    return it != doc.end() && it->is_array() ? &*it : nullptr;
  };
  const nlohmann::json* views = list("bufferViews");
  const nlohmann::json* buffers = list("buffers");
  const auto count = [](const nlohmann::json& object, const char* key, const std::string& where, std::uint64_t fallback) {
    auto it = object.find(key);
    if (it == object.end()) return fallback;
    if (!it->is_number_unsigned()) throw SceneError(where + "." + key + ": not a non-negative integer");
    return it->get<std::uint64_t>();
  };
  for (std::size_t i = 0; i < images->size(); ++i) {
    const nlohmann::json& image = (*images)[i];
    if (!image.is_object() || !image.contains("bufferView")) continue;
    const std::string where = "images[" + std::to_string(i) + "].bufferView";
    const std::uint64_t v = count(image, "bufferView", "images[" + std::to_string(i) + "]", 0);
    if (!views || v >= views->size() || !(*views)[v].is_object()) throw SceneError(where + ": bufferView " + std::to_string(v) + " does not exist");
    const std::string view_where = "bufferViews[" + std::to_string(v) + "]";
    const nlohmann::json& view = (*views)[v];
    const std::uint64_t b = count(view, "buffer", view_where, UINT64_MAX);
    if (!buffers || b >= buffers->size() || !(*buffers)[b].is_object()) throw SceneError(view_where + ".buffer: buffer does not exist");
    const std::uint64_t offset = count(view, "byteOffset", view_where, 0), length = count(view, "byteLength", view_where, 0);
    const std::uint64_t buffer_length = count((*buffers)[b], "byteLength", "buffers[" + std::to_string(b) + "]", 0);
    if (offset > buffer_length || length > buffer_length - offset)
      throw SceneError(where + ": " + view_where + " (bytes " + std::to_string(offset) + " + " + std::to_string(length) +
                       ") extends past the end of buffers[" + std::to_string(b) + "] (" + std::to_string(buffer_length) + " bytes)");
  }
}

// tinygltf's file-system hooks, all refusing: a second guard behind refuse_external_uris.
bool no_file_exists(const std::string&, void*) { return false; }
std::string no_expand(const std::string& path, void*) { return path; }
bool no_read(std::vector<unsigned char>*, std::string* err, const std::string& path, void*) {
  if (err) *err += "refused to read '" + path + "': only embedded data is read\n";
  return false;
}
bool no_write(std::string* err, const std::string&, const std::vector<unsigned char>&, void*) {
  if (err) *err += "writing is disabled\n";
  return false;
}

// tinygltf's image hook: libpng and libjpeg-turbo, maintained and with their own checks of every
// length, decode the images instead of its bundled stb_image (image_io.h). A texture of more
// than 8192 x 8192 pixels is refused: its linear floats alone would be 800 MB.
bool decode_gltf_image(tinygltf::Image* image, const int index, std::string* err, std::string*, int, int, const unsigned char* bytes,
                       int size, void*) {
  constexpr std::int64_t kMaxTexturePixels = 8192ll * 8192;
  image::Rgba8Image decoded;
  std::string why;
  if (size < 0 || !image::decode_png_or_jpeg(bytes, static_cast<std::size_t>(size), kMaxTexturePixels, decoded, why)) {
    if (err) *err += "images[" + std::to_string(index) + "]: " + why;
    return false;
  }
  image->width = decoded.width;
  image->height = decoded.height;
  image->component = 4;
  image->bits = 8;
  image->pixel_type = TINYGLTF_COMPONENT_TYPE_UNSIGNED_BYTE;
  image->image = std::move(decoded.pixels);
  return true;
}

Texture decode_texture(const tinygltf::Model& model, int texture_index, bool srgb, const std::string& where) {
  if (texture_index < 0 || texture_index >= static_cast<int>(model.textures.size()))
    throw SceneError(where + ": texture " + std::to_string(texture_index) + " does not exist");
  const tinygltf::Texture& tex = model.textures[texture_index];
  const std::string tex_where = "textures[" + std::to_string(texture_index) + "]";
  if (tex.source < 0 || tex.source >= static_cast<int>(model.images.size()))
    throw SceneError(tex_where + ".source: image " + std::to_string(tex.source) + " does not exist");
  const tinygltf::Image& image = model.images[tex.source];
  const std::string image_where = "images[" + std::to_string(tex.source) + "]";
  const int bytes_per_component = image.bits == 16 ? 2 : 1;
  if (image.width <= 0 || image.height <= 0 || image.component < 1 || image.component > 4 ||
      (image.bits != 8 && image.bits != 16))
    throw SceneError(image_where + ": could not be decoded");
  const std::uint64_t expected = static_cast<std::uint64_t>(image.width) * image.height * image.component * bytes_per_component;
  if (image.image.size() < expected) throw SceneError(image_where + ": decoded size does not match");
  Texture out;
  out.width = image.width;
  out.height = image.height;
  out.rgb.resize(static_cast<std::size_t>(image.width) * image.height * 3);
  for (std::size_t p = 0; p < static_cast<std::size_t>(image.width) * image.height; ++p) {
    for (int c = 0; c < 3; ++c) {
      const int source_channel = image.component >= 3 ? c : 0;  // grey images repeat their channel
      const std::size_t at = (p * image.component + source_channel) * bytes_per_component;
      float v = bytes_per_component == 2
                    ? static_cast<float>(image.image[at] | (image.image[at + 1] << 8)) / 65535.0f
                    : static_cast<float>(image.image[at]) / 255.0f;
      out.rgb[p * 3 + c] = srgb ? srgb_to_linear(v) : v;
    }
  }
  if (tex.sampler >= 0 && tex.sampler < static_cast<int>(model.samplers.size())) {
    const tinygltf::Sampler& s = model.samplers[tex.sampler];
    out.repeat_s = s.wrapS != TINYGLTF_TEXTURE_WRAP_CLAMP_TO_EDGE;
    out.repeat_t = s.wrapT != TINYGLTF_TEXTURE_WRAP_CLAMP_TO_EDGE;
    out.mirror_s = s.wrapS == TINYGLTF_TEXTURE_WRAP_MIRRORED_REPEAT;
    out.mirror_t = s.wrapT == TINYGLTF_TEXTURE_WRAP_MIRRORED_REPEAT;
  }
  return out;
}

class Loader {
 public:
  explicit Loader(const tinygltf::Model& model)
      : model_(model),
        quantized_(std::ranges::find(model.extensionsUsed, "KHR_mesh_quantization") != model.extensionsUsed.end()) {}

  Scene run() {
    load_materials();
    std::vector<int> roots;
    if (!model_.scenes.empty()) {
      const int scene_index = model_.defaultScene >= 0 ? model_.defaultScene : 0;
      if (scene_index >= static_cast<int>(model_.scenes.size()))
        throw SceneError("scene: default scene " + std::to_string(scene_index) + " does not exist");
      roots = model_.scenes[scene_index].nodes;
    } else {
      // No scenes: every node that is nobody's child is a root.
      std::vector<bool> is_child(model_.nodes.size(), false);
      for (const auto& node : model_.nodes)
        for (int c : node.children)
          if (c >= 0 && c < static_cast<int>(is_child.size())) is_child[c] = true;
      for (std::size_t i = 0; i < model_.nodes.size(); ++i)
        if (!is_child[i]) roots.push_back(static_cast<int>(i));
    }
    std::vector<int> path;
    for (int root : roots) visit(root, kIdentity, path);
    finish();
    carry_through();
    return std::move(scene_);
  }

 private:
  int texture_slot(int texture_index, bool srgb, const std::string& where) {
    const auto key = std::make_pair(texture_index, srgb);
    auto it = texture_slots_.find(key);
    if (it != texture_slots_.end()) return it->second;
    scene_.textures.push_back(decode_texture(model_, texture_index, srgb, where));
    const int slot = static_cast<int>(scene_.textures.size()) - 1;
    texture_slots_[key] = slot;
    return slot;
  }

  TextureRef texture_ref(const tinygltf::TextureInfo& info, const std::string& where) {
    if (info.index < 0) return {};
    TextureRef ref{.texture = -1, .texcoord = info.texCoord};
    std::string texcoord_where = where + ".texCoord";
    if (auto ext = info.extensions.find("KHR_texture_transform"); ext != info.extensions.end()) {
      const std::string at = where + ".extensions.KHR_texture_transform";
      const tinygltf::Value& t = ext->second;
      if (!t.IsObject()) throw SceneError(at + ": not an object");
      const auto number = [&](const tinygltf::Value& v, const std::string& field) {
        if (!v.IsNumber() || !std::isfinite(v.GetNumberAsDouble())) throw SceneError(at + "." + field + ": not a finite number");
        return v.GetNumberAsDouble();
      };
      const auto pair = [&](const char* field, double fallback) -> std::array<double, 2> {
        if (!t.Has(field)) return {fallback, fallback};
        const tinygltf::Value& v = t.Get(field);
        if (!v.IsArray() || v.ArrayLen() != 2) throw SceneError(at + "." + field + ": needs 2 numbers");
        return {number(v.Get(0), std::string(field) + "[0]"), number(v.Get(1), std::string(field) + "[1]")};
      };
      const auto offset = pair("offset", 0), scale = pair("scale", 1);
      const double rotation = t.Has("rotation") ? number(t.Get("rotation"), "rotation") : 0;
      const double c = std::cos(rotation), s = std::sin(rotation);
      ref.uv_transform = {c * scale[0], s * scale[1], offset[0], -s * scale[0], c * scale[1], offset[1]};
      if (t.Has("texCoord")) {
        if (!t.Get("texCoord").IsInt()) throw SceneError(at + ".texCoord: not an integer");
        ref.texcoord = t.Get("texCoord").GetNumberAsInt();
        texcoord_where = at + ".texCoord";
      }
    }
    if (ref.texcoord < 0 || ref.texcoord > 1)
      throw SceneError(texcoord_where + ": TEXCOORD_" + std::to_string(ref.texcoord) + " is not supported (0 or 1)");
    ref.texture = texture_slot(info.index, true, where);
    return ref;
  }

  void load_materials() {
    for (std::size_t i = 0; i < model_.materials.size(); ++i) {
      const tinygltf::Material& m = model_.materials[i];
      const std::string where = "materials[" + std::to_string(i) + "]";
      Material out;
      out.name = m.name.empty() ? where : m.name;
      const auto& bc = m.pbrMetallicRoughness.baseColorFactor;
      if (bc.size() != 4) throw SceneError(where + ".pbrMetallicRoughness.baseColorFactor: needs 4 numbers");
      out.base_color = {bc[0], bc[1], bc[2]};
      if (!is_finite(out.base_color) || std::min({bc[0], bc[1], bc[2]}) < 0 || std::max({bc[0], bc[1], bc[2]}) > 1)
        throw SceneError(where + ".pbrMetallicRoughness.baseColorFactor: must be in [0, 1]");
      out.base_color_texture = texture_ref(m.pbrMetallicRoughness.baseColorTexture, where + ".pbrMetallicRoughness.baseColorTexture");
      if (m.emissiveFactor.size() != 3) throw SceneError(where + ".emissiveFactor: needs 3 numbers");
      double strength = 1;
      auto ext = m.extensions.find("KHR_materials_emissive_strength");
      if (ext != m.extensions.end() && ext->second.Has("emissiveStrength")) {
        const tinygltf::Value& v = ext->second.Get("emissiveStrength");
        if (!v.IsNumber()) throw SceneError(where + ".extensions.KHR_materials_emissive_strength.emissiveStrength: not a number");
        strength = v.GetNumberAsDouble();
        if (!(strength >= 0) || !std::isfinite(strength))
          throw SceneError(where + ".extensions.KHR_materials_emissive_strength.emissiveStrength: must be finite and >= 0");
      }
      out.emission = Vec3{m.emissiveFactor[0], m.emissiveFactor[1], m.emissiveFactor[2]} * strength;
      if (!is_finite(out.emission) || std::min({out.emission.x, out.emission.y, out.emission.z}) < 0)
        throw SceneError(where + ".emissiveFactor: must be finite and >= 0");
      out.emissive_texture = texture_ref(m.emissiveTexture, where + ".emissiveTexture");
      out.double_sided = m.doubleSided;
      scene_.materials.push_back(std::move(out));
    }
  }

  int default_material() {
    if (default_material_ < 0) {
      Material m;
      m.name = "(glTF default material)";
      scene_.materials.push_back(m);
      default_material_ = static_cast<int>(scene_.materials.size()) - 1;
      scene_.report.warnings.push_back("a primitive has no material: using the glTF default (white, reflectance 1)");
    }
    return default_material_;
  }

  void visit(int node_index, const Matrix& parent, std::vector<int>& path, int parent_instance = -1) {
    const std::string where = "nodes[" + std::to_string(node_index) + "]";
    if (node_index < 0 || node_index >= static_cast<int>(model_.nodes.size()))
      throw SceneError(where + ": does not exist");
    if (std::find(path.begin(), path.end(), node_index) != path.end())
      throw SceneError(where + ": node hierarchy has a cycle");
    if (path.size() > 1000) throw SceneError(where + ": node hierarchy deeper than 1000");
    const tinygltf::Node& node = model_.nodes[node_index];
    const Matrix local = node_matrix(node, where);
    const Matrix world = multiply(parent, local);
    const int instance = static_cast<int>(scene_.nodes.size());
    scene_.nodes.push_back({node.name, parent_instance, local, {}, {}, {}, world, -1, "", node_index, -1, -1, {}});
    if (node.matrix.empty()) {
      SceneNode& kept = scene_.nodes.back();
      kept.translation = node.translation, kept.rotation = node.rotation, kept.scale = node.scale;
    }
    if (node.mesh >= 0) {
      if (node.mesh >= static_cast<int>(model_.meshes.size())) throw SceneError(where + ".mesh: mesh " + std::to_string(node.mesh) + " does not exist");
      scene_.nodes.back().mesh = node.mesh;
      scene_.nodes.back().mesh_name = model_.meshes[node.mesh].name;
      load_mesh(node_index, node.mesh, world, instance);
    } else if (node.mesh < -1) {
      throw SceneError(where + ".mesh: mesh " + std::to_string(node.mesh) + " does not exist");
    }
    auto ext = node.extensions.find("KHR_lights_punctual");
    if (ext != node.extensions.end() && ext->second.Has("light")) load_light(where, ext->second.Get("light"), world, instance);
    path.push_back(node_index);
    for (int child : node.children) visit(child, world, path, instance);
    path.pop_back();
  }

  void load_light(const std::string& node_where, const tinygltf::Value& index_value, const Matrix& world, int instance) {
    const std::string where = node_where + ".extensions.KHR_lights_punctual.light";
    if (!index_value.IsInt()) throw SceneError(where + ": not an integer");
    const int index = index_value.GetNumberAsInt();
    if (index < 0 || index >= static_cast<int>(model_.lights.size())) throw SceneError(where + ": light " + std::to_string(index) + " does not exist");
    const tinygltf::Light& l = model_.lights[index];
    const std::string light_where = "extensions.KHR_lights_punctual.lights[" + std::to_string(index) + "]";
    Light out;
    out.name = l.name.empty() ? light_where : l.name;
    Vec3 color{1, 1, 1};
    if (!l.color.empty()) {
      if (l.color.size() != 3) throw SceneError(light_where + ".color: needs 3 numbers");
      color = {l.color[0], l.color[1], l.color[2]};
    }
    out.intensity = color * l.intensity;
    out.gltf_color = color;
    out.gltf_intensity = l.intensity;
    out.instance = instance;
    if (!is_finite(out.intensity) || std::min({out.intensity.x, out.intensity.y, out.intensity.z}) < 0)
      throw SceneError(light_where + ": colour x intensity must be finite and >= 0");
    if (l.type == "point") out.type = Light::Type::point;
    else if (l.type == "spot") out.type = Light::Type::spot;
    else if (l.type == "directional") out.type = Light::Type::directional;
    else throw SceneError(light_where + ".type: unknown light type '" + l.type + "'");
    out.position = transform_point(world, {0, 0, 0});
    const Vec3 dir = transform_direction(world, {0, 0, -1});
    if (!(length(dir) > 0) || !is_finite(dir)) throw SceneError(node_where + ": transform collapses the light's direction");
    out.direction = normalize(dir);
    out.inner_cone = l.spot.innerConeAngle;
    out.outer_cone = l.spot.outerConeAngle;
    if (out.type == Light::Type::spot &&
        !(out.inner_cone >= 0 && out.inner_cone < out.outer_cone && out.outer_cone <= kPi / 2))
      throw SceneError(light_where + ".spot: need 0 <= innerConeAngle < outerConeAngle <= pi/2");
    out.range = l.range;
    if (l.range > 0) scene_.report.warnings.push_back(light_where + ".range is ignored: light falls off by the inverse-square law");
    scene_.lights.push_back(out);
  }

  // The attributes scene.glb writes back as they were (Scene::kept_attributes), once per primitive
  // however many nodes draw it, and its morph targets' displacements. One it cannot write back
  // without changing it (integers that are not normalized, an _ID say, other than JOINTS_n), or
  // that is malformed, is left out with a warning: it never refuses a scene the bake itself can
  // read. A primitive whose targets cannot all be kept keeps none, so target indices still
  // match the weights.
  void keep_attributes(const tinygltf::Primitive& prim, int mesh_index, int primitive, std::size_t vertex_count, const std::string& where) {
    const auto key = std::make_pair(mesh_index, primitive);
    if (scene_.kept_attributes.contains(key)) return;
    std::vector<VertexAttribute>& kept = scene_.kept_attributes[key];
    const auto read = [&](const std::string& name, int accessor, int target, const std::string& attribute_where) {
      if (accessor < 0 || accessor >= static_cast<int>(model_.accessors.size())) throw SceneError(attribute_where + ": no such accessor");
      const tinygltf::Accessor& acc = model_.accessors[accessor];
      const bool joints = target < 0 && name.starts_with("JOINTS_");
      if (joints) {
        if ((acc.componentType != TINYGLTF_COMPONENT_TYPE_UNSIGNED_BYTE && acc.componentType != TINYGLTF_COMPONENT_TYPE_UNSIGNED_SHORT) ||
            acc.normalized || acc.type != TINYGLTF_TYPE_VEC4)
          throw SceneError(attribute_where + ": joint indices must be a VEC4 of unsigned bytes or shorts, not normalized");
      } else if (acc.componentType != TINYGLTF_COMPONENT_TYPE_FLOAT && !acc.normalized && !(target >= 0 && quantized_)) {
        // scene.glb writes floats: an integer attribute that is not normalized (an _ID) would change type.
        throw SceneError(attribute_where + ": integers that are not normalized");
      }
      const int type = acc.type;
      const int components = tinygltf::GetNumComponentsInType(static_cast<std::uint32_t>(type));
      if (components < 1 || components > 4) throw SceneError(attribute_where + ": not a scalar or vector");
      const std::vector<double> values =
          read_accessor(model_, accessor, type, quantized_ || joints ? Integers::quantized : Integers::normalized, attribute_where);
      if (values.size() != vertex_count * static_cast<std::size_t>(components)) throw SceneError(attribute_where + ": count differs from POSITION");
      VertexAttribute attribute{name, components, {}, target, joints};
      attribute.values.reserve(values.size());
      for (double v : values) attribute.values.push_back(std::isfinite(v) ? static_cast<float>(v) : 0.0f);
      return attribute;
    };
    for (const auto& [name, accessor] : prim.attributes) {
      const bool extra_uv = name.starts_with("TEXCOORD_") && name != "TEXCOORD_0" && name != "TEXCOORD_1";
      if (!(name == "TANGENT" || name.starts_with("COLOR_") || extra_uv || name.starts_with("JOINTS_") || name.starts_with("WEIGHTS_") ||
            name.starts_with("_")))
        continue;
      try {
        kept.push_back(read(name, accessor, -1, where + ".attributes." + name));
      } catch (const SceneError& e) {
        scene_.report.warnings.push_back(std::string(e.what()) + "; scene.glb leaves it out");
      }
    }
    std::vector<VertexAttribute> targets;
    try {
      for (std::size_t t = 0; t < prim.targets.size(); ++t)
        for (const auto& [name, accessor] : prim.targets[t]) {
          const std::string target_where = where + ".targets[" + std::to_string(t) + "]." + name;
          if (name != "POSITION" && name != "NORMAL" && name != "TANGENT")
            throw SceneError(target_where + ": scene.glb keeps POSITION, NORMAL and TANGENT displacements only");
          targets.push_back(read(name, accessor, static_cast<int>(t), target_where));
          if (targets.back().components != 3) throw SceneError(target_where + ": not a VEC3");
        }
      for (VertexAttribute& target : targets) kept.push_back(std::move(target));
    } catch (const SceneError& e) {
      scene_.report.warnings.push_back(std::string(e.what()) + "; scene.glb leaves this primitive's morph targets out");
    }
  }

  void load_mesh(int node_index, int mesh_index, const Matrix& world, int instance) {
    const tinygltf::Mesh& mesh = model_.meshes[mesh_index];
    const bool mirrored = determinant3(world) < 0;
    for (std::size_t p = 0; p < mesh.primitives.size(); ++p) {
      const tinygltf::Primitive& prim = mesh.primitives[p];
      const std::string where = "meshes[" + std::to_string(mesh_index) + "].primitives[" + std::to_string(p) + "]";
      if (prim.mode != TINYGLTF_MODE_TRIANGLES && prim.mode != TINYGLTF_MODE_TRIANGLE_STRIP &&
          prim.mode != TINYGLTF_MODE_TRIANGLE_FAN) {
        ++scene_.report.skipped_primitives;
        scene_.report.warnings.push_back(where + ": mode " + std::to_string(prim.mode) + " is not triangles; skipped");
        continue;
      }
      auto pos_it = prim.attributes.find("POSITION");
      if (pos_it == prim.attributes.end()) throw SceneError(where + ".attributes: no POSITION");
      const std::vector<double> positions =
          read_accessor(model_, pos_it->second, TINYGLTF_TYPE_VEC3, quantized_ ? Integers::quantized : Integers::none,
                        where + ".attributes.POSITION");
      const std::size_t vertex_count = positions.size() / 3;
      for (std::size_t i = 0; i < positions.size(); ++i)
        if (!std::isfinite(positions[i]))
          throw SceneError(where + ".attributes.POSITION: vertex " + std::to_string(i / 3) + " is not finite (NaN or Inf)");
      std::array<std::vector<double>, 2> uvs;
      for (int set = 0; set < 2; ++set) {
        auto it = prim.attributes.find("TEXCOORD_" + std::to_string(set));
        if (it == prim.attributes.end()) continue;
        const std::string uv_where = where + ".attributes.TEXCOORD_" + std::to_string(set);
        uvs[set] = read_accessor(model_, it->second, TINYGLTF_TYPE_VEC2, quantized_ ? Integers::quantized : Integers::normalized, uv_where);
        if (uvs[set].size() / 2 != vertex_count) throw SceneError(uv_where + ": count differs from POSITION");
        for (double v : uvs[set])
          if (!std::isfinite(v)) throw SceneError(uv_where + ": not finite");
      }
      keep_attributes(prim, mesh_index, static_cast<int>(p), vertex_count, where);
      std::vector<double> normals;
      if (auto it = prim.attributes.find("NORMAL"); it != prim.attributes.end()) {
        const std::string normal_where = where + ".attributes.NORMAL";
        normals = read_accessor(model_, it->second, TINYGLTF_TYPE_VEC3, quantized_ ? Integers::quantized : Integers::none, normal_where);
        if (normals.size() / 3 != vertex_count) throw SceneError(normal_where + ": count differs from POSITION");
      }
      std::vector<std::uint32_t> indices;
      if (prim.indices >= 0) {
        indices = read_indices(model_, prim.indices, vertex_count, where + ".indices");
      } else {
        indices.resize(vertex_count);
        for (std::size_t i = 0; i < vertex_count; ++i) indices[i] = static_cast<std::uint32_t>(i);
      }
      int material = prim.material;
      if (material < 0) material = default_material();
      else if (material >= static_cast<int>(model_.materials.size()))
        throw SceneError(where + ".material: material " + std::to_string(material) + " does not exist");

      auto emit = [&](std::uint32_t a, std::uint32_t b, std::uint32_t c) {
        Triangle t;
        t.vertex = {a, b, c};
        if (mirrored) std::swap(t.vertex[1], t.vertex[2]);  // mirrored transforms reverse the winding
        t.flipped = mirrored;
        for (int k = 0; k < 3; ++k) {
          const std::uint32_t v = t.vertex[k];
          t.position[k] = transform_point(world, {positions[v * 3], positions[v * 3 + 1], positions[v * 3 + 2]});
          if (!uvs[0].empty()) t.uv0[k] = {uvs[0][v * 2], uvs[0][v * 2 + 1]};
          if (!uvs[1].empty()) t.uv1[k] = {uvs[1][v * 2], uvs[1][v * 2 + 1]};
        }
        t.has_normals = !normals.empty();
        for (int k = 0; k < 3 && t.has_normals; ++k) {
          const std::uint32_t v = t.vertex[k];
          const Vec3 n = transform_normal(world, {normals[v * 3], normals[v * 3 + 1], normals[v * 3 + 2]});
          // A zero or broken normal says nothing about smoothness: the triangle counts as flat.
          if (!(length(n) > 0) || !is_finite(n)) t.has_normals = false;
          else t.shading_normal[k] = normalize(n);
        }
        t.has_uv0 = !uvs[0].empty();
        t.has_uv1 = !uvs[1].empty();
        t.material = material;
        t.double_sided = scene_.materials[material].double_sided;
        t.node = node_index, t.mesh = mesh_index, t.primitive = static_cast<int>(p), t.instance = instance;
        const double area = t.area();
        if (!(area > 0) || !std::isfinite(area) || !is_finite(t.normal())) {
          ++scene_.report.degenerate_triangles;
          return;
        }
        scene_.triangles.push_back(t);
      };
      if (prim.mode == TINYGLTF_MODE_TRIANGLES) {
        if (indices.size() % 3 != 0)
          scene_.report.warnings.push_back(where + ": index count is not a multiple of 3; the rest is ignored");
        for (std::size_t i = 0; i + 2 < indices.size(); i += 3)
          emit(indices[i], indices[i + 1], indices[i + 2]);
      } else if (prim.mode == TINYGLTF_MODE_TRIANGLE_STRIP) {
        for (std::size_t i = 0; i + 2 < indices.size(); ++i) {
          if (i % 2 == 0) emit(indices[i], indices[i + 1], indices[i + 2]);
          else emit(indices[i + 1], indices[i], indices[i + 2]);
        }
      } else {
        for (std::size_t i = 1; i + 1 < indices.size(); ++i)
          emit(indices[0], indices[i], indices[i + 1]);
      }
    }
  }

  void finish() {
    if (scene_.triangles.empty()) throw SceneError("scene: no triangles to bake");
    Vec3 lo{1e300, 1e300, 1e300}, hi{-1e300, -1e300, -1e300};
    bool all_uv1 = true;
    for (const Triangle& t : scene_.triangles) {
      all_uv1 = all_uv1 && t.has_uv1;
      for (const Vec3& p : t.position)
        for (int a = 0; a < 3; ++a) lo[a] = std::min(lo[a], p[a]), hi[a] = std::max(hi[a], p[a]);
    }
    scene_.bounds_min = lo;
    scene_.bounds_max = hi;
    scene_.every_triangle_has_uv1 = all_uv1;
    if (scene_.report.degenerate_triangles > 0)
      scene_.report.warnings.push_back(std::to_string(scene_.report.degenerate_triangles) + " zero-area triangles dropped");
  }

  // Skins, animations, cameras and morph weights, carried through to scene.glb (scene.h): read as
  // the file has them. What is malformed, or points at a node the default scene does not draw,
  // is left out with a warning and never refuses the scene, since the bake does not use it.
  void carry_through() {
    std::map<int, int> first_visit;  // input node -> its first visit (Scene::nodes)
    for (std::size_t i = 0; i < scene_.nodes.size(); ++i) first_visit.emplace(scene_.nodes[i].source, static_cast<int>(i));
    const auto drawn = [&](int node) { return first_visit.contains(node); };
    const auto leave_out = [&](const SceneError& e) { scene_.report.warnings.push_back(std::string(e.what()) + "; scene.glb leaves it out"); };
    const auto positive = [](double v) { return std::isfinite(v) && v > 0; };

    std::vector<int> camera_slot(model_.cameras.size(), -1);
    for (std::size_t c = 0; c < model_.cameras.size(); ++c) {
      const tinygltf::Camera& in = model_.cameras[c];
      const std::string where = "cameras[" + std::to_string(c) + "]";
      try {
        Camera out{.name = in.name, .perspective = in.type == "perspective"};
        if (in.type == "perspective") {
          const auto& p = in.perspective;
          if (!positive(p.yfov) || !positive(p.znear) || !(p.zfar == 0 || (std::isfinite(p.zfar) && p.zfar > p.znear)) ||
              !(p.aspectRatio == 0 || positive(p.aspectRatio)))
            throw SceneError(where + ".perspective: needs yfov > 0, znear > 0, zfar > znear (or none) and aspectRatio > 0 (or none)");
          out.aspect_ratio = p.aspectRatio, out.yfov = p.yfov, out.znear = p.znear, out.zfar = p.zfar;
        } else if (in.type == "orthographic") {
          const auto& o = in.orthographic;
          if (!std::isfinite(o.xmag) || !std::isfinite(o.ymag) || o.xmag == 0 || o.ymag == 0 || !(o.znear >= 0) || !std::isfinite(o.zfar) ||
              !(o.zfar > o.znear))
            throw SceneError(where + ".orthographic: needs xmag, ymag not 0, znear >= 0 and zfar > znear");
          out.xmag = o.xmag, out.ymag = o.ymag, out.znear = o.znear, out.zfar = o.zfar;
        } else {
          throw SceneError(where + ".type: '" + in.type + "' is neither perspective nor orthographic");
        }
        scene_.cameras.push_back(out);
        camera_slot[c] = static_cast<int>(scene_.cameras.size()) - 1;
      } catch (const SceneError& e) {
        leave_out(e);
      }
    }

    std::vector<int> skin_slot(model_.skins.size(), -1);
    for (std::size_t k = 0; k < model_.skins.size(); ++k) {
      const tinygltf::Skin& in = model_.skins[k];
      const std::string where = "skins[" + std::to_string(k) + "]";
      try {
        if (in.joints.empty()) throw SceneError(where + ".joints: empty");
        for (int joint : in.joints)
          if (!drawn(joint)) throw SceneError(where + ".joints: node " + std::to_string(joint) + " is not in the default scene");
        if (in.skeleton >= 0 && !drawn(in.skeleton)) throw SceneError(where + ".skeleton: node " + std::to_string(in.skeleton) + " is not in the default scene");
        Skin out{.name = in.name, .joints = in.joints, .skeleton = in.skeleton, .inverse_bind_matrices = {}};
        if (in.inverseBindMatrices >= 0) {
          const std::vector<double> matrices =
              read_accessor(model_, in.inverseBindMatrices, TINYGLTF_TYPE_MAT4, Integers::none, where + ".inverseBindMatrices");
          if (matrices.size() != in.joints.size() * 16) throw SceneError(where + ".inverseBindMatrices: count differs from joints");
          for (double v : matrices) {
            if (!std::isfinite(v)) throw SceneError(where + ".inverseBindMatrices: not finite");
            out.inverse_bind_matrices.push_back(static_cast<float>(v));
          }
        }
        scene_.skins.push_back(std::move(out));
        skin_slot[k] = static_cast<int>(scene_.skins.size()) - 1;
      } catch (const SceneError& e) {
        leave_out(e);
      }
    }

    const auto target_count = [&](int mesh) -> std::size_t {
      if (mesh < 0 || mesh >= static_cast<int>(model_.meshes.size()) || model_.meshes[mesh].primitives.empty()) return 0;
      return model_.meshes[mesh].primitives.front().targets.size();
    };
    for (SceneNode& n : scene_.nodes) {
      const tinygltf::Node& node = model_.nodes[n.source];
      const std::string where = "nodes[" + std::to_string(n.source) + "]";
      if (node.camera >= 0 && node.camera < static_cast<int>(camera_slot.size())) n.camera = camera_slot[node.camera];
      if (node.skin >= 0 && node.skin < static_cast<int>(skin_slot.size()) && n.mesh >= 0) n.skin = skin_slot[node.skin];
      if (!node.weights.empty() && node.weights.size() == target_count(n.mesh)) n.weights = node.weights;
      else if (!node.weights.empty()) leave_out(SceneError(where + ".weights: " + std::to_string(node.weights.size()) + " weights for " +
                                                        std::to_string(target_count(n.mesh)) + " morph targets"));
    }
    for (std::size_t m = 0; m < model_.meshes.size(); ++m)
      if (!model_.meshes[m].weights.empty() && model_.meshes[m].weights.size() == target_count(static_cast<int>(m)))
        scene_.mesh_weights[static_cast<int>(m)] = model_.meshes[m].weights;

    for (std::size_t a = 0; a < model_.animations.size(); ++a) {
      const tinygltf::Animation& in = model_.animations[a];
      Animation out{.name = in.name, .samplers = {}, .channels = {}};
      std::map<int, int> sampler_slot;  // the input's sampler -> out.samplers
      for (std::size_t c = 0; c < in.channels.size(); ++c) {
        const tinygltf::AnimationChannel& channel = in.channels[c];
        const std::string where = "animations[" + std::to_string(a) + "].channels[" + std::to_string(c) + "]";
        try {
          if (!drawn(channel.target_node)) throw SceneError(where + ".target.node: node " + std::to_string(channel.target_node) + " is not in the default scene");
          static const std::map<std::string, int> kComponents = {{"translation", 3}, {"rotation", 4}, {"scale", 3}, {"weights", 1}};
          const auto path = kComponents.find(channel.target_path);
          if (path == kComponents.end()) throw SceneError(where + ".target.path: '" + channel.target_path + "' is not a node property glTF animates");
          const std::size_t targets = target_count(model_.nodes[channel.target_node].mesh);
          if (channel.target_path == "weights" && targets == 0) throw SceneError(where + ": animates the weights of a node with no morph targets");
          if (channel.sampler < 0 || channel.sampler >= static_cast<int>(in.samplers.size()))
            throw SceneError(where + ".sampler: " + std::to_string(channel.sampler) + " does not exist");
          if (!sampler_slot.contains(channel.sampler)) {
            const tinygltf::AnimationSampler& sampler = in.samplers[channel.sampler];
            const std::string sampler_where = "animations[" + std::to_string(a) + "].samplers[" + std::to_string(channel.sampler) + "]";
            if (sampler.interpolation != "LINEAR" && sampler.interpolation != "STEP" && sampler.interpolation != "CUBICSPLINE")
              throw SceneError(sampler_where + ".interpolation: '" + sampler.interpolation + "' is not LINEAR, STEP or CUBICSPLINE");
            static constexpr int kTypes[] = {0, TINYGLTF_TYPE_SCALAR, 0, TINYGLTF_TYPE_VEC3, TINYGLTF_TYPE_VEC4};
            const std::vector<double> input = read_accessor(model_, sampler.input, TINYGLTF_TYPE_SCALAR, Integers::none, sampler_where + ".input");
            const std::vector<double> output =
                read_accessor(model_, sampler.output, kTypes[path->second], Integers::normalized, sampler_where + ".output");
            const std::size_t per_key = (sampler.interpolation == "CUBICSPLINE" ? 3 : 1) * static_cast<std::size_t>(path->second) *
                                        (channel.target_path == "weights" ? targets : 1);
            if (input.empty() || output.size() != input.size() * per_key)
              throw SceneError(sampler_where + ": " + std::to_string(output.size()) + " output values for " + std::to_string(input.size()) +
                               " key times (" + std::to_string(per_key) + " a key expected)");
            Animation::Sampler kept{.interpolation = sampler.interpolation, .input = {}, .output = {}, .components = path->second};
            for (std::size_t i = 0; i < input.size(); ++i) {
              if (!std::isfinite(input[i]) || input[i] < 0 || (i > 0 && input[i] <= input[i - 1]))
                throw SceneError(sampler_where + ".input: key times must be finite, >= 0 and increasing");
              kept.input.push_back(static_cast<float>(input[i]));
            }
            for (double v : output) kept.output.push_back(std::isfinite(v) ? static_cast<float>(v) : 0.0f);
            out.samplers.push_back(std::move(kept));
            sampler_slot[channel.sampler] = static_cast<int>(out.samplers.size()) - 1;
          }
          out.channels.push_back({sampler_slot[channel.sampler], channel.target_node, channel.target_path});
        } catch (const SceneError& e) {
          leave_out(e);
        }
      }
      if (!out.channels.empty()) scene_.animations.push_back(std::move(out));
    }
  }

  const tinygltf::Model& model_;
  const bool quantized_;  // KHR_mesh_quantization: integer POSITION and TEXCOORD
  Scene scene_;
  std::map<std::pair<int, bool>, int> texture_slots_;
  int default_material_ = -1;
};

}  // namespace

float srgb_to_linear(float encoded) {
  return encoded <= 0.04045f ? encoded / 12.92f : std::pow((encoded + 0.055f) / 1.055f, 2.4f);
}

Vec3 Texture::sample(Vec2 uv) const {
  auto wrap = [](double t, int size, bool repeat, bool mirror) {
    const double x = t * size - 0.5;
    return std::pair{x, std::array{repeat, mirror}};
  };
  auto texel_index = [](long i, int size, bool repeat, bool mirror) -> long {
    if (!repeat) return std::clamp(i, 0L, static_cast<long>(size) - 1);
    if (mirror) {
      const long period = 2L * size;
      long m = ((i % period) + period) % period;
      return m < size ? m : period - 1 - m;
    }
    return ((i % size) + size) % size;
  };
  const auto [fx, ws] = wrap(uv.x, width, repeat_s, mirror_s);
  const auto [fy, wt] = wrap(uv.y, height, repeat_t, mirror_t);
  if (!std::isfinite(fx) || !std::isfinite(fy) || std::abs(fx) > 1e9 || std::abs(fy) > 1e9) return {0, 0, 0};
  const long x0 = static_cast<long>(std::floor(fx)), y0 = static_cast<long>(std::floor(fy));
  const double ax = fx - static_cast<double>(x0), ay = fy - static_cast<double>(y0);
  Vec3 result{};
  for (int dy = 0; dy < 2; ++dy)
    for (int dx = 0; dx < 2; ++dx) {
      const long x = texel_index(x0 + dx, width, ws[0], ws[1]);
      const long y = texel_index(y0 + dy, height, wt[0], wt[1]);
      const double w = (dx ? ax : 1 - ax) * (dy ? ay : 1 - ay);
      const float* p = &rgb[(static_cast<std::size_t>(y) * width + x) * 3];
      result += Vec3{p[0], p[1], p[2]} * w;
    }
  return result;
}

namespace {

// Sets the byteLength of every EXT_meshopt_compression fallback buffer without a uri (but the
// first, which is the BIN chunk's) to 1; true if there was one.
bool shorten_meshopt_fallbacks(nlohmann::json& doc, std::optional<std::uint64_t> bin_length) {
  bool changed = false;
  auto buffers = doc.find("buffers");
  if (buffers == doc.end() || !buffers->is_array()) return false;
  for (std::size_t i = 1; i < buffers->size(); ++i) {
    nlohmann::json& buffer = (*buffers)[i];
    if (!buffer.is_object() || buffer.contains("uri")) continue;
    const nlohmann::json* fallback = nullptr;
    if (auto e = buffer.find("extensions"); e != buffer.end() && e->is_object())
      if (auto m = e->find("EXT_meshopt_compression"); m != e->end() && m->is_object())
        if (auto f = m->find("fallback"); f != m->end()) fallback = &*f;
    if (!fallback || !fallback->is_boolean() || !fallback->get<bool>()) continue;
    if (!bin_length || *bin_length == 0)
      throw SceneError("buffers[" + std::to_string(i) + "]: an EXT_meshopt_compression fallback buffer, but the file has no GLB BIN chunk");
    buffer["byteLength"] = 1;
    changed = true;
  }
  return changed;
}

// The GLB again with `json` for its JSON chunk (padded with spaces) and the same BIN chunk.
std::vector<std::uint8_t> rebuild_glb(const std::string& json, std::span<const std::uint8_t> original, const GlbChunks& chunks) {
  std::string text = json;
  while (text.size() % 4) text.push_back(' ');
  const std::size_t bin_at = 20 + chunks.json.size();
  const std::span<const std::uint8_t> bin = original.subspan(bin_at);
  std::vector<std::uint8_t> out;
  out.reserve(20 + text.size() + bin.size());
  const auto u32 = [&](std::uint32_t v) {
    for (int b = 0; b < 4; ++b) out.push_back(static_cast<std::uint8_t>(v >> (8 * b)));
  };
  const std::size_t total = 20 + text.size() + bin.size();
  if (total > std::numeric_limits<std::uint32_t>::max()) throw SceneError("GLB: larger than 4 GiB");
  u32(0x46546C67u), u32(2), u32(static_cast<std::uint32_t>(total));
  u32(static_cast<std::uint32_t>(text.size())), u32(0x4E4F534Au);
  out.insert(out.end(), text.begin(), text.end());
  out.insert(out.end(), bin.begin(), bin.end());
  return out;
}

// EXT_meshopt_compression: every buffer view the extension compresses is decoded by
// meshoptimizer (Debian's libmeshoptimizer) into a buffer of its own and the view pointed there,
// so the loader reads it like any other. Every parameter is checked before meshoptimizer sees it
// (its own checks are asserts), and a view may not decode to more than 128 x its compressed
// bytes (meshopt's vertex codec stays within 64 x), so a small file cannot ask for much memory.
void decode_meshopt(tinygltf::Model& model) {
  for (std::size_t v = 0; v < model.bufferViews.size(); ++v) {
    tinygltf::BufferView& view = model.bufferViews[v];
    const auto ext = view.extensions.find("EXT_meshopt_compression");
    if (ext == view.extensions.end()) continue;
    const std::string where = "bufferViews[" + std::to_string(v) + "].extensions.EXT_meshopt_compression";
    const tinygltf::Value& e = ext->second;
    const auto integer = [&](const char* key, bool required, std::uint64_t fallback) -> std::uint64_t {
      if (!e.Has(key)) {
        if (required) throw SceneError(where + ": no " + key);
        return fallback;
      }
      const tinygltf::Value& value = e.Get(key);
      if (!value.IsNumber() || value.GetNumberAsDouble() < 0 || value.GetNumberAsDouble() != std::floor(value.GetNumberAsDouble()) ||
          value.GetNumberAsDouble() > 9e15)
        throw SceneError(where + "." + key + ": not a non-negative integer");
      return static_cast<std::uint64_t>(value.GetNumberAsDouble());
    };
    const auto text = [&](const char* key, const std::string& fallback) {
      return e.Has(key) && e.Get(key).IsString() ? e.Get(key).Get<std::string>() : fallback;
    };
    const std::uint64_t buffer = integer("buffer", true, 0), offset = integer("byteOffset", false, 0),
                        length = integer("byteLength", true, 0), stride = integer("byteStride", true, 0), count = integer("count", true, 0);
    const std::string mode = text("mode", ""), filter = text("filter", "NONE");
    if (buffer >= model.buffers.size()) throw SceneError(where + ".buffer: buffer " + std::to_string(buffer) + " does not exist");
    const std::vector<unsigned char>& source = model.buffers[buffer].data;
    if (add_checked(offset, length, where) > source.size()) throw SceneError(where + ": byteOffset + byteLength lie outside buffer " + std::to_string(buffer));
    const std::uint64_t size = mul_checked(count, stride, where);
    if (size > view.byteLength) throw SceneError(where + ": count x byteStride is more than the view's byteLength");
    if (size > mul_checked(length, 128, where) + 1024) throw SceneError(where + ": decodes to more than 128 times its compressed size");
    std::vector<unsigned char> decoded(view.byteLength, 0);
    const unsigned char* data = source.data() + offset;
    int status = -1;
    if (mode == "ATTRIBUTES") {
      if (stride == 0 || stride > 256 || stride % 4 != 0) throw SceneError(where + ".byteStride: ATTRIBUTES needs a multiple of 4 up to 256");
      status = meshopt_decodeVertexBuffer(decoded.data(), count, stride, data, length);
      if (status == 0 && filter == "OCTAHEDRAL") {
        if (stride != 4 && stride != 8) throw SceneError(where + ".byteStride: the OCTAHEDRAL filter needs 4 or 8");
        meshopt_decodeFilterOct(decoded.data(), count, stride);
      } else if (status == 0 && filter == "QUATERNION") {
        if (stride != 8) throw SceneError(where + ".byteStride: the QUATERNION filter needs 8");
        meshopt_decodeFilterQuat(decoded.data(), count, stride);
      } else if (status == 0 && filter == "EXPONENTIAL") {
        meshopt_decodeFilterExp(decoded.data(), count, stride);
      } else if (filter != "NONE") {
        throw SceneError(where + ".filter: unknown filter '" + filter + "'");
      }
    } else if (mode == "TRIANGLES" || mode == "INDICES") {
      if (stride != 2 && stride != 4) throw SceneError(where + ".byteStride: " + mode + " needs 2 or 4");
      if (mode == "TRIANGLES" && count % 3 != 0) throw SceneError(where + ".count: TRIANGLES needs a multiple of 3");
      if (filter != "NONE") throw SceneError(where + ".filter: " + mode + " takes no filter");
      status = mode == "TRIANGLES" ? meshopt_decodeIndexBuffer(decoded.data(), count, stride, data, length)
                                   : meshopt_decodeIndexSequence(decoded.data(), count, stride, data, length);
    } else {
      throw SceneError(where + ".mode: '" + mode + "' is not ATTRIBUTES, TRIANGLES or INDICES");
    }
    if (status != 0) throw SceneError(where + ": the compressed data is corrupt (meshoptimizer: " + std::to_string(status) + ")");
    tinygltf::Buffer out;
    out.data = std::move(decoded);
    model.buffers.push_back(std::move(out));
    view.buffer = static_cast<int>(model.buffers.size()) - 1;
    view.byteOffset = 0;
    view.extensions.erase("EXT_meshopt_compression");
  }
}

}  // namespace

Scene load_scene(std::span<const std::uint8_t> bytes) {
  const bool is_glb = bytes.size() >= 4 && std::memcmp(bytes.data(), "glTF", 4) == 0;
  if (bytes.size() > std::numeric_limits<unsigned int>::max()) throw SceneError("scene: larger than 4 GiB");
  GlbChunks chunks;
  if (is_glb) chunks = glb_chunks(bytes);
  else chunks.json = std::string_view(reinterpret_cast<const char*>(bytes.data()), bytes.size());
  nlohmann::json doc = refuse_external_uris(chunks.json, chunks.bin_length);
  const std::vector<std::string> extension_warnings = check_extensions(doc);
  check_image_views(doc);
  // EXT_meshopt_compression's fallback buffers hold nothing (their views are decoded from
  // another buffer, decode_meshopt), but tinygltf takes every buffer without a uri in a GLB for
  // the BIN chunk and refuses one longer than it: such a file goes to tinygltf with its fallback
  // buffers one byte long. Only meshopt files are rebuilt, and theirs is the compressed size.
  std::vector<std::uint8_t> rebuilt;
  if (is_glb && shorten_meshopt_fallbacks(doc, chunks.bin_length)) {
    rebuilt = rebuild_glb(doc.dump(), bytes, chunks);
    bytes = rebuilt;
  }

  tinygltf::TinyGLTF gltf;
  gltf.SetFsCallbacks(tinygltf::FsCallbacks{&no_file_exists, &no_expand, &no_read, &no_write, nullptr});
  gltf.SetImageLoader(&decode_gltf_image, nullptr);
  tinygltf::Model model;
  std::string err, warn;
  const bool ok = is_glb
      ? gltf.LoadBinaryFromMemory(&model, &err, &warn, bytes.data(), static_cast<unsigned int>(bytes.size()), "")
      : gltf.LoadASCIIFromString(&model, &err, &warn, reinterpret_cast<const char*>(bytes.data()),
                                 static_cast<unsigned int>(bytes.size()), "");
  if (!ok) {
    while (!err.empty() && (err.back() == '\n' || err.back() == ' ')) err.pop_back();
    throw SceneError("glTF: " + (err.empty() ? std::string("could not be parsed") : err));
  }
  decode_meshopt(model);
  Scene scene = Loader(model).run();
  scene.report.warnings.insert(scene.report.warnings.end(), extension_warnings.begin(), extension_warnings.end());
  if (!warn.empty()) scene.report.warnings.push_back("glTF: " + warn);
  return scene;
}

Scene load_scene_file(const std::filesystem::path& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw SceneError(path.string() + ": cannot be opened");
  std::vector<std::uint8_t> bytes((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  // A .gltf may name files beside it: packed first, by the same rules as the client's.
  if (is_gltf_json(bytes)) {
    try {
      bytes = pack_gltf(std::string_view(reinterpret_cast<const char*>(bytes.data()), bytes.size()), path.parent_path(),
                        path.string());
    } catch (const GltfPackError& e) {
      throw SceneError(e.what());
    }
  }
  try {
    return load_scene(bytes);
  } catch (const SceneError& e) {
    throw SceneError(path.string() + ": " + e.what());
  }
}

}  // namespace radbake
