// The bake's files. Every file is written under a temporary name in the same directory, fsync'd
// and renamed into place (atomic_file.h), so a crash never leaves a truncated result behind a
// final name.
#include "outputs.h"

#include <algorithm>
#include <cmath>
#include <cstring>
#include <map>
#include <sstream>
#include <type_traits>

#include <tiny_gltf.h>

#include "atomic_file.h"
#include "bake.h"
#include "image_io.h"
#include "seams.h"

namespace radbake {
namespace {

// Texels of dilation around every chart in irradiance.exr, radiosity.exr and scene.glb's
// lightmap: enough for bilinear filtering and a mip level or two.
constexpr int kDilationRings = 4;

namespace fs = std::filesystem;

std::uint8_t encode_srgb(double linear) {
  linear = std::clamp(linear, 0.0, 1.0);
  const double e = linear <= 0.0031308 ? 12.92 * linear : 1.055 * std::pow(linear, 1 / 2.4) - 0.055;
  return static_cast<std::uint8_t>(std::lround(e * 255));
}

// Exposure from the 99th percentile of covered texels' luminance, then x / (1 + x): bright
// emitters do not wash out the walls.
std::vector<std::uint8_t> tonemap(const std::vector<float>& rgba, float* exposure_used = nullptr) {
  std::vector<double> luminance;
  for (std::size_t p = 0; p < rgba.size() / 4; ++p)
    if (rgba[p * 4 + 3] > 0) luminance.push_back(0.2126 * rgba[p * 4] + 0.7152 * rgba[p * 4 + 1] + 0.0722 * rgba[p * 4 + 2]);
  double white = 1;
  if (!luminance.empty()) {
    const std::size_t k = std::min(luminance.size() - 1, luminance.size() * 99 / 100);
    std::nth_element(luminance.begin(), luminance.begin() + static_cast<long>(k), luminance.end());
    if (luminance[k] > 0) white = luminance[k];
  }
  const double exposure = 2.0 / white;  // the 99th percentile lands at 2/(1+2) before sRGB
  if (exposure_used) *exposure_used = static_cast<float>(exposure);
  std::vector<std::uint8_t> out(rgba.size());
  for (std::size_t p = 0; p < rgba.size() / 4; ++p) {
    for (int c = 0; c < 3; ++c) {
      const double x = rgba[p * 4 + c] * exposure;
      out[p * 4 + c] = encode_srgb(x / (1 + x));
    }
    out[p * 4 + 3] = rgba[p * 4 + 3] > 0 ? 255 : 0;
  }
  return out;
}

// Fills the empty texels (alpha 0) within `rings` texels of a chart, ring by ring, with the mean
// of their filled 8-neighbours; alpha is left as it was, so it still marks coverage. A bilinear
// lookup at a chart's edge reads texels whose centres lie outside the chart: without this they
// are black and the lookup darkens (a median 0.83 of the texel on chart edges). An empty texel
// that one chart's lookups read (`owner`, lookup_owners) takes only that chart's neighbours: a
// generated atlas packs charts so close that it may touch another chart's texels too. Every
// such texel lies next to a covered texel of its chart, so the first ring fills it.
void dilate_charts(std::vector<float>& rgba, int res, int rings, const std::vector<std::int32_t>& owner) {
  const std::size_t texels = static_cast<std::size_t>(res) * static_cast<std::size_t>(res);
  std::vector<std::uint8_t> filled(texels);
  for (std::size_t p = 0; p < texels; ++p) filled[p] = rgba[p * 4 + 3] > 0 ? 1 : 0;
  std::vector<std::size_t> ring;
  for (int r = 0; r < rings; ++r) {
    ring.clear();
    for (int y = 0; y < res; ++y)
      for (int x = 0; x < res; ++x) {
        const std::size_t p = static_cast<std::size_t>(y) * res + x;
        if (filled[p]) continue;
        float sum[3] = {0, 0, 0}, own_sum[3] = {0, 0, 0};
        int n = 0, own_n = 0;
        for (int dy = -1; dy <= 1; ++dy)
          for (int dx = -1; dx <= 1; ++dx) {
            const int nx = x + dx, ny = y + dy;
            if (nx < 0 || ny < 0 || nx >= res || ny >= res) continue;
            const std::size_t q = static_cast<std::size_t>(ny) * res + nx;
            if (!filled[q]) continue;
            const bool own = owner[p] >= 0 && owner[q] == owner[p];
            for (int c = 0; c < 3; ++c) sum[c] += rgba[q * 4 + c], own_sum[c] += own ? rgba[q * 4 + c] : 0.0f;
            ++n, own_n += own ? 1 : 0;
          }
        if (n == 0) continue;
        // Without a neighbour of its own chart (a degenerate triangle's lookups), all of them.
        const float* from = own_n > 0 ? own_sum : sum;
        for (int c = 0; c < 3; ++c) rgba[p * 4 + c] = from[c] / static_cast<float>(own_n > 0 ? own_n : n);
        ring.push_back(p);
      }
    if (ring.empty()) break;
    for (const std::size_t p : ring) filled[p] = 1;  // after the whole ring: each ring reads only the one before
  }
}

// The lightmap a viewer applies: irradiance H scaled by 1/intensity into [0, 1] (the 99.9th
// percentile of covered texels lands at 1) and sRGB-encoded for precision in 8 bits. A viewer
// decodes sRGB and multiplies by `intensity` to get H in W/m^2.
std::string lightmap_png(const Elements& elements, const std::vector<float>& irradiance_rgba, double* intensity) {
  std::vector<float> peaks;
  for (std::size_t p = 0; p < irradiance_rgba.size() / 4; ++p)
    if (irradiance_rgba[p * 4 + 3] > 0)
      peaks.push_back(std::max({irradiance_rgba[p * 4], irradiance_rgba[p * 4 + 1], irradiance_rgba[p * 4 + 2]}));
  double scale = 1;
  if (!peaks.empty()) {
    const std::size_t k = std::min(peaks.size() - 1, peaks.size() * 999 / 1000);
    std::nth_element(peaks.begin(), peaks.begin() + static_cast<long>(k), peaks.end());
    if (peaks[k] > 0) scale = peaks[k];
  }
  *intensity = scale;
  // The image comes dilated (write_outputs), so bilinear filtering at a chart's edge does not
  // pull in black; the PNG is opaque, so a viewer's filtering does not blend towards transparent.
  const std::vector<float>& dilated = irradiance_rgba;
  std::vector<std::uint8_t> rgba8(dilated.size());
  for (std::size_t p = 0; p < dilated.size() / 4; ++p) {
    for (int c = 0; c < 3; ++c) rgba8[p * 4 + c] = encode_srgb(dilated[p * 4 + c] / scale);
    rgba8[p * 4 + 3] = 255;  // opaque: a viewer's filtering must not blend towards transparent black
  }
  return image::encode_png(elements.atlas_resolution, elements.atlas_resolution, rgba8.data());
}

// What an accessor's buffer view holds: vertex attributes, indices, or neither (animation keys,
// inverse bind matrices), which glTF wants without a target.
enum class ViewTarget { vertices, indices, none };

// `values` as an accessor in buffer 0: floats, unsigned shorts (joint indices) or unsigned ints
// (indices); `with_bounds` adds min and max, which POSITION and animation key times need.
template <typename T>
int add_accessor(tinygltf::Model& model, const std::vector<T>& values, int components, int type, bool with_bounds,
                 ViewTarget target = std::is_same_v<T, std::uint32_t> ? ViewTarget::indices : ViewTarget::vertices) {
  static_assert(std::is_same_v<T, float> || std::is_same_v<T, std::uint16_t> || std::is_same_v<T, std::uint32_t>);
  tinygltf::Buffer& buffer = model.buffers[0];
  while (buffer.data.size() % 4) buffer.data.push_back(0);
  tinygltf::BufferView view;
  view.buffer = 0;
  view.byteOffset = buffer.data.size();
  view.byteLength = values.size() * sizeof(T);
  if (target != ViewTarget::none)
    view.target = target == ViewTarget::indices ? TINYGLTF_TARGET_ELEMENT_ARRAY_BUFFER : TINYGLTF_TARGET_ARRAY_BUFFER;
  const auto* bytes = reinterpret_cast<const unsigned char*>(values.data());
  buffer.data.insert(buffer.data.end(), bytes, bytes + view.byteLength);
  model.bufferViews.push_back(view);
  tinygltf::Accessor acc;
  acc.bufferView = static_cast<int>(model.bufferViews.size()) - 1;
  acc.componentType = std::is_same_v<T, float>           ? TINYGLTF_COMPONENT_TYPE_FLOAT
                      : std::is_same_v<T, std::uint16_t> ? TINYGLTF_COMPONENT_TYPE_UNSIGNED_SHORT
                                                         : TINYGLTF_COMPONENT_TYPE_UNSIGNED_INT;
  acc.count = values.size() / components;
  acc.type = type;
  if (with_bounds) {
    acc.minValues.assign(components, 1e300);
    acc.maxValues.assign(components, -1e300);
    for (std::size_t i = 0; i < values.size(); ++i) {
      acc.minValues[i % components] = std::min<double>(acc.minValues[i % components], values[i]);
      acc.maxValues[i % components] = std::max<double>(acc.maxValues[i % components], values[i]);
    }
  }
  model.accessors.push_back(acc);
  return static_cast<int>(model.accessors.size()) - 1;
}

// An embedded PNG: its bytes in buffer 0, an image, a sampler and a texture; returns the texture.
int add_png_texture(tinygltf::Model& model, const std::string& png, const std::string& name, int wrap_s, int wrap_t) {
  tinygltf::Buffer& buffer = model.buffers[0];
  while (buffer.data.size() % 4) buffer.data.push_back(0);
  tinygltf::BufferView view;
  view.buffer = 0;
  view.byteOffset = buffer.data.size();
  view.byteLength = png.size();
  buffer.data.insert(buffer.data.end(), png.begin(), png.end());
  model.bufferViews.push_back(view);
  tinygltf::Image image;
  image.name = name;
  image.mimeType = "image/png";
  image.bufferView = static_cast<int>(model.bufferViews.size()) - 1;
  model.images.push_back(image);
  tinygltf::Sampler sampler;
  sampler.magFilter = TINYGLTF_TEXTURE_FILTER_LINEAR;
  sampler.minFilter = TINYGLTF_TEXTURE_FILTER_LINEAR;
  sampler.wrapS = wrap_s;
  sampler.wrapT = wrap_t;
  model.samplers.push_back(sampler);
  tinygltf::Texture texture;
  texture.name = name;
  texture.source = static_cast<int>(model.images.size()) - 1;
  texture.sampler = static_cast<int>(model.samplers.size()) - 1;
  model.textures.push_back(texture);
  return static_cast<int>(model.textures.size()) - 1;
}

// Names `extension` in extensionsUsed, once.
void use_extension(tinygltf::Model& model, const std::string& extension) {
  if (std::find(model.extensionsUsed.begin(), model.extensionsUsed.end(), extension) == model.extensionsUsed.end())
    model.extensionsUsed.push_back(extension);
}

int wrap_mode(bool repeat, bool mirror) {
  return mirror ? TINYGLTF_TEXTURE_WRAP_MIRRORED_REPEAT : repeat ? TINYGLTF_TEXTURE_WRAP_REPEAT : TINYGLTF_TEXTURE_WRAP_CLAMP_TO_EDGE;
}

// The input's texture back as an sRGB PNG (the loader linearised it), once per texture.
int input_texture(tinygltf::Model& model, const Scene& scene, int index, std::map<int, int>& written) {
  if (auto it = written.find(index); it != written.end()) return it->second;
  const Texture& t = scene.textures[index];
  std::vector<std::uint8_t> rgba8(static_cast<std::size_t>(t.width) * t.height * 4, 255);
  for (std::size_t p = 0; p < rgba8.size() / 4; ++p)
    for (int c = 0; c < 3; ++c) rgba8[p * 4 + c] = encode_srgb(t.rgb[p * 3 + c]);
  const int texture = add_png_texture(model, image::encode_png(t.width, t.height, rgba8.data()), "texture " + std::to_string(index),
                                      wrap_mode(t.repeat_s, t.mirror_s), wrap_mode(t.repeat_t, t.mirror_t));
  written[index] = texture;
  return texture;
}

// A material's texture reference as glTF writes it, with KHR_texture_transform where the input
// had one (the matrix taken apart again into offset, rotation and scale). Left out where it cannot
// be kept: a TEXCOORD_1 texture when the atlas was generated, so TEXCOORD_1 is the lightmap's.
void write_texture_info(tinygltf::Model& model, const BakeResult& r, const TextureRef& ref, std::map<int, int>& written,
                        tinygltf::TextureInfo& info) {
  if (ref.texture < 0 || (ref.texcoord == 1 && r.atlas.generated)) return;
  const Scene& scene = r.scene;
  info.index = input_texture(model, scene, ref.texture, written);
  info.texCoord = ref.texcoord;
  const auto& m = ref.uv_transform;
  if (m != std::array<double, 6>{1, 0, 0, 0, 1, 0}) {
    const double scale_x = std::hypot(m[0], m[3]), rotation = std::atan2(-m[3], m[0]);
    const double scale_y = std::cos(rotation) * m[4] + std::sin(rotation) * m[1];
    tinygltf::Value::Object transform;
    transform["offset"] = tinygltf::Value(tinygltf::Value::Array{tinygltf::Value(m[2]), tinygltf::Value(m[5])});
    transform["rotation"] = tinygltf::Value(rotation);
    transform["scale"] = tinygltf::Value(tinygltf::Value::Array{tinygltf::Value(scale_x), tinygltf::Value(scale_y)});
    info.extensions["KHR_texture_transform"] = tinygltf::Value(transform);
    use_extension(model, "KHR_texture_transform");
  }
}

// Inverse of an affine column-major matrix (the node transforms: no projection).
Matrix inverse_affine(const Matrix& m) {
  const Vec3 a{m[0], m[1], m[2]}, b{m[4], m[5], m[6]}, c{m[8], m[9], m[10]}, t{m[12], m[13], m[14]};
  const double det = dot(a, cross(b, c));
  // Rows of the inverse 3x3 are the cross products of the columns over the determinant.
  const Vec3 r0 = cross(b, c) / det, r1 = cross(c, a) / det, r2 = cross(a, b) / det;
  Matrix inv{};
  inv[0] = r0.x, inv[4] = r0.y, inv[8] = r0.z;
  inv[1] = r1.x, inv[5] = r1.y, inv[9] = r1.z;
  inv[2] = r2.x, inv[6] = r2.y, inv[10] = r2.z;
  inv[12] = -dot(r0, t), inv[13] = -dot(r1, t), inv[14] = -dot(r2, t), inv[15] = 1;
  return inv;
}

// A world normal back in a node's local space: the inverse of n -> M^-T n is n -> M^T n.
Vec3 local_normal(const Matrix& world, Vec3 n) {
  const Vec3 local{world[0] * n.x + world[1] * n.y + world[2] * n.z, world[4] * n.x + world[5] * n.y + world[6] * n.z,
                   world[8] * n.x + world[9] * n.y + world[10] * n.z};
  return length(local) > 0 ? normalize(local) : n;
}

// One node's (or, for triangles no node drew, the world's) triangles as a mesh: a primitive per
// input primitive and material, vertices in the node's local space and shared where a vertex of
// the input keeps one lightmap UV, its NORMAL the input's (the face's where it had none), its
// other attributes and morph targets as the input had them. JOINTS_n and WEIGHTS_n only for a
// node with a skin: glTF wants a skin on every node that draws them.
int write_mesh(tinygltf::Model& model, const BakeResult& r, const std::vector<std::uint32_t>& triangles, const std::string& name,
               const Matrix* world, bool skinned) {
  const Matrix to_local = world ? inverse_affine(*world) : kIdentity;
  std::map<std::pair<int, int>, std::vector<std::uint32_t>> groups;  // (primitive, material) -> triangles
  for (std::uint32_t t : triangles) groups[{r.scene.triangles[t].primitive, r.scene.triangles[t].material}].push_back(t);
  tinygltf::Mesh mesh;
  mesh.name = name;
  for (const auto& [key, members] : groups) {
    std::vector<float> position, normal, uv0, uv1;
    std::vector<std::uint32_t> indices;
    // The input primitive's other attributes, written back as they were (mesh space is the node's).
    const Triangle& first = r.scene.triangles[members.front()];
    const std::vector<VertexAttribute>* kept = nullptr;
    if (first.instance >= 0)
      if (auto it = r.scene.kept_attributes.find({first.mesh, first.primitive}); it != r.scene.kept_attributes.end()) kept = &it->second;
    std::vector<std::vector<float>> kept_values(kept ? kept->size() : 0);
    std::map<std::tuple<std::uint32_t, float, float>, std::uint32_t> shared;  // (input vertex, lightmap uv) -> index
    for (std::uint32_t t : members) {
      const Triangle& tri = r.scene.triangles[t];
      std::array<int, 3> order{0, 1, 2};
      if (tri.flipped) std::swap(order[1], order[2]);  // the loader reversed a mirrored node's winding; its local space has the input's
      for (const int k : order) {
        const Vec2 lightmap = r.atlas.uv[t][k];
        const auto vertex_key = std::make_tuple(tri.vertex[k], static_cast<float>(lightmap.x), static_cast<float>(lightmap.y));
        if (tri.instance >= 0)
          if (auto it = shared.find(vertex_key); it != shared.end()) {
            indices.push_back(it->second);
            continue;
          }
        const auto index = static_cast<std::uint32_t>(position.size() / 3);
        if (tri.instance >= 0) shared.emplace(vertex_key, index);
        indices.push_back(index);
        const Vec3 p = transform_point(to_local, tri.position[k]);
        const Vec3 world_normal = tri.has_normals ? tri.shading_normal[k] : tri.normal();
        const Vec3 n = world ? local_normal(*world, world_normal) : world_normal;
        for (int a = 0; a < 3; ++a) position.push_back(static_cast<float>(p[a])), normal.push_back(static_cast<float>(n[a]));
        uv1.insert(uv1.end(), {static_cast<float>(lightmap.x), static_cast<float>(lightmap.y)});
        const Vec2 own = tri.has_uv0 ? tri.uv0[k] : lightmap;
        uv0.insert(uv0.end(), {static_cast<float>(own.x), static_cast<float>(own.y)});
        for (std::size_t a = 0; kept && a < kept->size(); ++a) {
          const VertexAttribute& attribute = (*kept)[a];
          const std::size_t at = std::size_t{tri.vertex[k]} * attribute.components;
          kept_values[a].insert(kept_values[a].end(), attribute.values.begin() + static_cast<long>(at),
                                attribute.values.begin() + static_cast<long>(at + attribute.components));
        }
      }
    }
    tinygltf::Primitive prim;
    prim.mode = TINYGLTF_MODE_TRIANGLES;
    prim.material = key.second;
    prim.attributes["POSITION"] = add_accessor(model, position, 3, TINYGLTF_TYPE_VEC3, true);
    prim.attributes["NORMAL"] = add_accessor(model, normal, 3, TINYGLTF_TYPE_VEC3, false);
    prim.attributes["TEXCOORD_0"] = add_accessor(model, uv0, 2, TINYGLTF_TYPE_VEC2, false);
    prim.attributes["TEXCOORD_1"] = add_accessor(model, uv1, 2, TINYGLTF_TYPE_VEC2, false);
    for (std::size_t a = 0; kept && a < kept->size(); ++a) {
      static constexpr int kTypes[] = {0, TINYGLTF_TYPE_SCALAR, TINYGLTF_TYPE_VEC2, TINYGLTF_TYPE_VEC3, TINYGLTF_TYPE_VEC4};
      const VertexAttribute& attribute = (*kept)[a];
      const bool skinning = attribute.target < 0 && (attribute.name.starts_with("JOINTS_") || attribute.name.starts_with("WEIGHTS_"));
      if (skinning && !skinned) continue;
      const int type = kTypes[attribute.components];
      const int accessor =
          attribute.integers
              ? add_accessor(model, std::vector<std::uint16_t>(kept_values[a].begin(), kept_values[a].end()), attribute.components, type, false)
              : add_accessor(model, kept_values[a], attribute.components, type, attribute.target >= 0 && attribute.name == "POSITION");
      if (attribute.target < 0) {
        prim.attributes[attribute.name] = accessor;
      } else {
        if (prim.targets.size() <= static_cast<std::size_t>(attribute.target)) prim.targets.resize(attribute.target + 1);
        prim.targets[attribute.target][attribute.name] = accessor;
      }
    }
    prim.indices = add_accessor(model, indices, 1, TINYGLTF_TYPE_SCALAR, false);
    mesh.primitives.push_back(prim);
  }
  // glTF wants every primitive of a mesh to have the same targets, and a skinned mesh's every
  // primitive its joints: where the input's primitives disagree (one's targets were malformed and
  // left out), none keeps them.
  const auto all = [&](auto&& predicate) { return std::all_of(mesh.primitives.begin(), mesh.primitives.end(), predicate); };
  const std::size_t targets = mesh.primitives.front().targets.size();
  if (!all([&](const tinygltf::Primitive& p) { return p.targets.size() == targets; }))
    for (tinygltf::Primitive& p : mesh.primitives) p.targets.clear();
  if (!all([](const tinygltf::Primitive& p) { return p.attributes.contains("JOINTS_0") && p.attributes.contains("WEIGHTS_0"); }))
    for (tinygltf::Primitive& p : mesh.primitives)
      std::erase_if(p.attributes, [](const auto& a) { return a.first.starts_with("JOINTS_") || a.first.starts_with("WEIGHTS_"); });
  if (!mesh.primitives.front().targets.empty())
    if (auto it = r.scene.mesh_weights.find(r.scene.triangles[triangles.front()].mesh); it != r.scene.mesh_weights.end()) mesh.weights = it->second;
  model.meshes.push_back(mesh);
  return static_cast<int>(model.meshes.size()) - 1;
}

// The input's skins, animations and cameras (scene.h), which the bake does not use but an engine
// does: the lightmap's UVs move with the vertices, so a skinned or animated mesh keeps its
// lightmap (lit as it was baked, in the bind pose and rest transforms). Node references go to
// the first visit of the input's node; a "weights" channel only where the node kept its targets.
void write_rigs(tinygltf::Model& model, const BakeResult& r) {
  const Scene& scene = r.scene;
  std::map<int, int> first_visit;
  for (std::size_t i = 0; i < scene.nodes.size(); ++i) first_visit.emplace(scene.nodes[i].source, static_cast<int>(i));
  const auto node_of = [&](int source) { return first_visit.at(source); };  // the loader kept only drawn nodes
  for (const Skin& in : scene.skins) {
    tinygltf::Skin skin;
    skin.name = in.name;
    for (int joint : in.joints) skin.joints.push_back(node_of(joint));
    if (in.skeleton >= 0) skin.skeleton = node_of(in.skeleton);
    if (!in.inverse_bind_matrices.empty())
      skin.inverseBindMatrices = add_accessor(model, in.inverse_bind_matrices, 16, TINYGLTF_TYPE_MAT4, false, ViewTarget::none);
    model.skins.push_back(skin);
  }
  for (const Camera& in : scene.cameras) {
    tinygltf::Camera camera;
    camera.name = in.name;
    camera.type = in.perspective ? "perspective" : "orthographic";
    if (in.perspective)
      camera.perspective.aspectRatio = in.aspect_ratio, camera.perspective.yfov = in.yfov, camera.perspective.znear = in.znear,
      camera.perspective.zfar = in.zfar;
    else
      camera.orthographic.xmag = in.xmag, camera.orthographic.ymag = in.ymag, camera.orthographic.znear = in.znear,
      camera.orthographic.zfar = in.zfar;
    model.cameras.push_back(camera);
  }
  for (const Animation& in : scene.animations) {
    tinygltf::Animation animation;
    animation.name = in.name;
    std::map<int, int> sampler_slot;  // written only when a channel uses it
    for (const Animation::Channel& channel : in.channels) {
      const int node = node_of(channel.node);
      if (channel.path == "weights" && (model.nodes[static_cast<std::size_t>(node)].mesh < 0 ||
                                        model.meshes[static_cast<std::size_t>(model.nodes[static_cast<std::size_t>(node)].mesh)].primitives.front().targets.empty()))
        continue;
      if (!sampler_slot.contains(channel.sampler)) {
        static constexpr int kTypes[] = {0, TINYGLTF_TYPE_SCALAR, 0, TINYGLTF_TYPE_VEC3, TINYGLTF_TYPE_VEC4};
        const Animation::Sampler& s = in.samplers[static_cast<std::size_t>(channel.sampler)];
        tinygltf::AnimationSampler sampler;
        sampler.interpolation = s.interpolation;
        sampler.input = add_accessor(model, s.input, 1, TINYGLTF_TYPE_SCALAR, true, ViewTarget::none);
        sampler.output = add_accessor(model, s.output, s.components, kTypes[s.components], false, ViewTarget::none);
        animation.samplers.push_back(sampler);
        sampler_slot[channel.sampler] = static_cast<int>(animation.samplers.size()) - 1;
      }
      tinygltf::AnimationChannel out;
      out.sampler = sampler_slot[channel.sampler];
      out.target_node = node;
      out.target_path = channel.path;
      animation.channels.push_back(out);
    }
    if (!animation.channels.empty()) model.animations.push_back(animation);
  }
}

// The input's node tree (Scene::nodes) with its names and local transforms. Every node that
// draws triangles gets a mesh of its own, so two instances of one input mesh become two meshes:
// each has its own texels in the atlas, so its own TEXCOORD_1.
void write_nodes(tinygltf::Model& model, const BakeResult& r) {
  const Scene& scene = r.scene;
  std::vector<std::vector<std::uint32_t>> drawn(scene.nodes.size());
  std::vector<std::uint32_t> unplaced;  // scenes made without the loader: world space, one node
  for (std::size_t t = 0; t < scene.triangles.size(); ++t) {
    const int instance = scene.triangles[t].instance;
    if (instance >= 0 && instance < static_cast<int>(scene.nodes.size())) drawn[instance].push_back(static_cast<std::uint32_t>(t));
    else unplaced.push_back(static_cast<std::uint32_t>(t));
  }
  std::map<int, int> instances_of_mesh;
  for (const SceneNode& n : scene.nodes)
    if (n.mesh >= 0) ++instances_of_mesh[n.mesh];
  tinygltf::Scene out_scene;
  for (std::size_t i = 0; i < scene.nodes.size(); ++i) {
    const SceneNode& n = scene.nodes[i];
    tinygltf::Node node;
    node.name = n.name;
    if (!n.translation.empty() || !n.rotation.empty() || !n.scale.empty())
      node.translation = n.translation, node.rotation = n.rotation, node.scale = n.scale;
    else if (n.local != kIdentity)
      node.matrix.assign(n.local.begin(), n.local.end());
    if (!drawn[i].empty()) {
      std::string name = n.mesh_name.empty() ? "mesh " + std::to_string(n.mesh) : n.mesh_name;
      if (instances_of_mesh[n.mesh] > 1) name += " (node " + (n.name.empty() ? std::to_string(i) : n.name) + ")";
      node.mesh = write_mesh(model, r, drawn[i], name, &n.world, n.skin >= 0);
      const tinygltf::Mesh& written = model.meshes[static_cast<std::size_t>(node.mesh)];
      if (n.skin >= 0 && written.primitives.front().attributes.contains("JOINTS_0")) node.skin = n.skin;
      if (!written.primitives.front().targets.empty()) node.weights = n.weights;
    }
    node.camera = n.camera;
    model.nodes.push_back(node);
    if (n.parent < 0) out_scene.nodes.push_back(static_cast<int>(i));
    else model.nodes[static_cast<std::size_t>(n.parent)].children.push_back(static_cast<int>(i));
  }
  // The input's punctual lights back on their nodes, as the file gave them (the environment's
  // lights, which the bake adds, are not the scene's).
  for (const Light& light : scene.lights) {
    if (light.instance < 0 || light.instance >= static_cast<int>(model.nodes.size())) continue;
    tinygltf::Light out;
    out.name = light.name.starts_with("extensions.KHR_lights_punctual") ? "" : light.name;  // the loader's stand-in for no name
    out.type = light.type == Light::Type::point ? "point" : light.type == Light::Type::spot ? "spot" : "directional";
    out.color = {light.gltf_color.x, light.gltf_color.y, light.gltf_color.z};
    out.intensity = light.gltf_intensity;
    if (light.range > 0) out.range = light.range;
    if (light.type == Light::Type::spot) out.spot.innerConeAngle = light.inner_cone, out.spot.outerConeAngle = light.outer_cone;
    model.lights.push_back(out);
    tinygltf::Value::Object reference;
    reference["light"] = tinygltf::Value(static_cast<int>(model.lights.size()) - 1);
    model.nodes[static_cast<std::size_t>(light.instance)].extensions["KHR_lights_punctual"] = tinygltf::Value(reference);
  }
  if (!model.lights.empty()) use_extension(model, "KHR_lights_punctual");
  write_rigs(model, r);
  // tinygltf writes a node with no member as null, which is not a node: give such a leaf (an
  // empty transform, as a skin's joints often are) its identity matrix.
  for (tinygltf::Node& node : model.nodes)
    if (node.name.empty() && node.mesh < 0 && node.camera < 0 && node.matrix.empty() && node.translation.empty() && node.rotation.empty() &&
        node.scale.empty() && node.children.empty() && node.extensions.empty())
      node.matrix.assign(kIdentity.begin(), kIdentity.end());
  if (!unplaced.empty()) {
    tinygltf::Node node;
    node.name = "baked";
    node.mesh = write_mesh(model, r, unplaced, "baked", nullptr, false);
    model.nodes.push_back(node);
    out_scene.nodes.push_back(static_cast<int>(model.nodes.size()) - 1);
  }
  model.scenes.push_back(out_scene);
  model.defaultScene = 0;
}

// The input's nodes and meshes (write_nodes) with the lightmap UVs as TEXCOORD_1: what a viewer
// needs to apply irradiance.exr as a light map. TEXCOORD_0 is the
// input's where a triangle had one (else the lightmap UVs again, so every primitive has both),
// and the materials keep their base colour and emissive textures. With no irradiance (the
// layout, before the solve) no lightmap is attached.
std::string baked_scene_glb(const BakeResult& r, const std::vector<float>& irradiance_rgba) {
  const bool with_lightmap = !irradiance_rgba.empty();
  tinygltf::Model model;
  model.asset.version = "2.0";
  model.asset.generator = "radbake " RADBAKE_VERSION;
  model.buffers.resize(1);
  // The lightmap as an embedded PNG, referenced from every material through MOZ_lightmap
  // (the extension three.js-based viewers read: texture, TEXCOORD_1, intensity).
  double lightmap_intensity = 1;
  if (with_lightmap) {
    const std::string png = lightmap_png(r.elements, irradiance_rgba, &lightmap_intensity);
    add_png_texture(model, png, "lightmap", TINYGLTF_TEXTURE_WRAP_CLAMP_TO_EDGE, TINYGLTF_TEXTURE_WRAP_CLAMP_TO_EDGE);  // texture 0
    use_extension(model, "MOZ_lightmap");
  }
  std::map<int, int> written_textures;  // the scene's texture -> the file's
  for (const Material& m : r.scene.materials) {
    tinygltf::Material out;
    out.name = m.name;
    out.pbrMetallicRoughness.baseColorFactor = {m.base_color.x, m.base_color.y, m.base_color.z, 1.0};
    out.pbrMetallicRoughness.metallicFactor = 0;
    out.pbrMetallicRoughness.roughnessFactor = 1;
    const double peak = std::max({m.emission.x, m.emission.y, m.emission.z});
    if (peak > 0) {
      out.emissiveFactor = {m.emission.x / peak, m.emission.y / peak, m.emission.z / peak};
      if (peak != 1) {
        tinygltf::Value::Object strength;
        strength["emissiveStrength"] = tinygltf::Value(peak);
        out.extensions["KHR_materials_emissive_strength"] = tinygltf::Value(strength);
        use_extension(model, "KHR_materials_emissive_strength");
      }
    }
    out.doubleSided = m.double_sided;
    write_texture_info(model, r, m.base_color_texture, written_textures, out.pbrMetallicRoughness.baseColorTexture);
    write_texture_info(model, r, m.emissive_texture, written_textures, out.emissiveTexture);
    if (!with_lightmap) {
      model.materials.push_back(out);
      continue;
    }
    tinygltf::Value::Object lightmap;
    lightmap["index"] = tinygltf::Value(0);
    lightmap["texCoord"] = tinygltf::Value(1);
    lightmap["intensity"] = tinygltf::Value(lightmap_intensity);
    out.extensions["MOZ_lightmap"] = tinygltf::Value(lightmap);
    model.materials.push_back(out);
  }
  write_nodes(model, r);
  std::ostringstream stream;
  tinygltf::TinyGLTF writer;
  if (!writer.WriteGltfSceneToStream(&model, stream, false, true)) throw std::runtime_error("scene.glb: tinygltf could not write it");
  return stream.str();
}

}  // namespace

PreviewImage encode_preview(int atlas_resolution, const std::vector<std::uint32_t>& texel, const std::vector<double>& radiosity,
                            int max_size, PreviewEncoding encoding) {
  const int res = atlas_resolution;
  const int factor = std::max(1, (res + max_size - 1) / std::max(max_size, 1));
  PreviewImage image;
  image.width = image.height = (res + factor - 1) / factor;
  const std::size_t pixels = static_cast<std::size_t>(image.width) * image.height;
  // Sum of covered texels per output pixel, then their mean: an edge pixel is not darkened by
  // the empty atlas around its chart.
  std::vector<float> rgba(pixels * 4, 0.0f);
  std::vector<int> covered(pixels, 0);
  const auto brightness = [&](std::size_t i) { return radiosity[3 * i] + radiosity[3 * i + 1] + radiosity[3 * i + 2]; };
  for (std::size_t i = 0; i < texel.size(); ++i) {
    // The two faces of a two-sided texel are neighbours (front, then back): the preview shows the
    // brighter one (the lightmap files choose per chart, stored_faces in elements.h).
    if (i + 1 < texel.size() && texel[i + 1] == texel[i] && brightness(i + 1) > brightness(i)) continue;
    if (i > 0 && texel[i - 1] == texel[i] && brightness(i - 1) >= brightness(i)) continue;
    const int t = static_cast<int>(texel[i]);
    const std::size_t p = static_cast<std::size_t>((t / res) / factor) * image.width + (t % res) / factor;
    for (int c = 0; c < 3; ++c) rgba[p * 4 + c] += static_cast<float>(radiosity[3 * i + c]);
    ++covered[p];
  }
  for (std::size_t p = 0; p < pixels; ++p)
    if (covered[p] > 0) {
      for (int c = 0; c < 3; ++c) rgba[p * 4 + c] /= static_cast<float>(covered[p]);
      rgba[p * 4 + 3] = 1;
    }
  if (encoding == PreviewEncoding::png) {
    image.bytes = image::encode_png(image.width, image.height, tonemap(rgba, &image.exposure).data());
  } else {
    const std::vector<std::uint16_t> half = image::to_half(rgba);
    image.bytes.assign(reinterpret_cast<const char*>(half.data()), half.size() * sizeof(std::uint16_t));
  }
  return image;
}

// Stitches both dilated images along the scene's smooth seams (seams.h) and says what it did.
// Irradiance is continuous across a smooth seam whatever the materials; radiosity B = E + rho H
// only where both sides share a material, so radiosity.exr is stitched on those seams alone.
nlohmann::json stitch_lightmap_seams(const BakeResult& result, const std::vector<std::uint8_t>& stored, std::vector<float>& irradiance,
                                     std::vector<float>& radiosity) {
  const Elements& elements = result.elements;
  // Which charts' lightmap holds the back face (two-sided texels): a seam between a chart that
  // stores its front and one that stores its back joins two different surfaces.
  std::vector<std::uint8_t> chart_stores_back(elements.front_charts, 0);
  for (std::size_t i = 0; i < elements.size(); ++i)
    if (elements.back[i] && (stored.empty() || stored[i])) {
      const std::uint32_t chart = elements.chart[i] - elements.front_charts;
      if (chart < chart_stores_back.size()) chart_stores_back[chart] = 1;
    }
  std::vector<std::uint8_t> face_is_back(result.scene.triangles.size(), 0);
  for (std::size_t t = 0; t < face_is_back.size(); ++t) {
    const auto chart = static_cast<std::size_t>(result.atlas.chart[t]);
    face_is_back[t] = result.scene.triangles[t].double_sided && chart < chart_stores_back.size() && chart_stores_back[chart];
  }
  const std::vector<SeamEdge> seams = find_smooth_seams(result.scene, result.atlas, face_is_back);
  std::vector<SeamEdge> same_material;
  for (const SeamEdge& s : seams)
    if (result.scene.triangles[s.triangle_a].material == result.scene.triangles[s.triangle_b].material) same_material.push_back(s);
  const int res = elements.atlas_resolution;
  const SeamStitch h = stitch_seams(irradiance, res, seams);
  const SeamStitch b = stitch_seams(radiosity, res, same_material);
  auto difference = [](double median, double p95, double largest) {
    return nlohmann::json{{"median", median}, {"p95", p95}, {"max", largest}};
  };
  return {{"edges", h.edges},
          {"radiosity_edges", b.edges},
          {"samples", h.samples},
          {"texels_solved", h.texels_solved},
          {"covered_texels_changed", h.covered_texels_changed},
          {"largest_covered_change", h.largest_covered_change},
          {"difference_before", difference(h.before_median, h.before_p95, h.before_max)},
          {"difference_after", difference(h.after_median, h.after_p95, h.after_max)}};
}

void write_outputs(const BakeResult& result, const fs::path& dir) {
  std::error_code ec;
  fs::create_directories(dir, ec);
  if (ec) throw std::runtime_error(dir.string() + ": cannot create: " + ec.message());
  const int res = result.elements.atlas_resolution;
  const std::vector<std::uint8_t> stored =
      stored_faces(result.elements, result.solution.irradiance, result.settings.lightmap_two_sided);
  std::vector<float> irradiance = atlas_image(result.elements, result.solution.irradiance, stored);
  std::vector<float> radiosity = atlas_image(result.elements, result.solution.radiosity, stored);
  // The preview shows the atlas as solved; the files an engine samples are dilated.
  const std::vector<uint8_t> preview = tonemap(radiosity);
  const std::vector<std::int32_t> owner = lookup_owners(result.atlas);
  dilate_charts(irradiance, res, kDilationRings, owner);
  dilate_charts(radiosity, res, kDilationRings, owner);
  nlohmann::json report = make_report(result);
  if (result.settings.lightmap_stitch_seams) report["seams"] = stitch_lightmap_seams(result, stored, irradiance, radiosity);
  write_file_atomically(dir / result_file::irradiance, image::encode_exr(res, res, irradiance.data()));
  write_file_atomically(dir / result_file::radiosity, image::encode_exr(res, res, radiosity.data()));
  write_file_atomically(dir / result_file::preview, image::encode_png(res, res, preview.data()));
  write_file_atomically(dir / result_file::scene, baked_scene_glb(result, irradiance));
  write_file_atomically(dir / result_file::report, report.dump(2) + "\n");
}

std::string layout_glb(const BakeResult& so_far) { return baked_scene_glb(so_far, {}); }

}  // namespace radbake
