// A .gltf with its buffers and images in files beside it (gltf_pack.h): it loads as its GLB does,
// and nothing outside its folder is ever read.
#include <gtest/gtest.h>

#include <fstream>

#include <nlohmann/json.hpp>

#include "daemon.h"
#include "gltf_builder.h"
#include "gltf_pack.h"
#include "scene.h"

namespace radbake::test {
namespace {

namespace fs = std::filesystem;

// A textured quad over a floor with a point light: buffers, an image, a light.
SceneBuilder textured_scene() {
  SceneBuilder b;
  MaterialSpec checker{.name = "checker"};
  checker.texture_width = 4;
  checker.texture_height = 4;
  for (int i = 0; i < 16; ++i)
    for (int c = 0; c < 3; ++c) checker.texture_srgb.push_back(static_cast<std::uint8_t>((i + (i / 4)) % 2 ? 230 : 20 + 40 * c));
  const int grey = b.add_material({});
  const int textured = b.add_material(checker);
  b.add_quad({-1, 0, -1}, {2, 0, 0}, {0, 0, 2}, grey, 2);
  b.add_mesh({{0, 0.5, 0}, {0.5, 0.5, 0}, {0.5, 1, 0}, {0, 1, 0}}, {0, 1, 2, 0, 2, 3}, textured, {},
             {{0, 0}, {1, 0}, {1, 1}, {0, 1}});
  b.add_light({.type = "point", .intensity = 5, .position = {0, 2, 0.5}});
  return b;
}

void expect_same_scene(const Scene& a, const Scene& b) {
  ASSERT_EQ(a.triangles.size(), b.triangles.size());
  for (std::size_t t = 0; t < a.triangles.size(); ++t)
    for (int k = 0; k < 3; ++k) {
      EXPECT_EQ(a.triangles[t].position[k].x, b.triangles[t].position[k].x) << "triangle " << t;
      EXPECT_EQ(a.triangles[t].position[k].y, b.triangles[t].position[k].y) << "triangle " << t;
      EXPECT_EQ(a.triangles[t].uv0[k].x, b.triangles[t].uv0[k].x) << "triangle " << t;
    }
  ASSERT_EQ(a.materials.size(), b.materials.size());
  ASSERT_EQ(a.textures.size(), b.textures.size());
  for (std::size_t i = 0; i < a.textures.size(); ++i) EXPECT_EQ(a.textures[i].rgb, b.textures[i].rgb) << "texture " << i;
  ASSERT_EQ(a.lights.size(), b.lights.size());
  for (std::size_t i = 0; i < a.lights.size(); ++i) EXPECT_EQ(a.lights[i].position.y, b.lights[i].position.y);
}

std::string pack_error(const fs::path& gltf) {
  try {
    pack_gltf_file(gltf);
  } catch (const GltfPackError& e) {
    return e.what();
  }
  return "";
}

nlohmann::json read_json(const fs::path& path) {
  std::ifstream in(path);
  return nlohmann::json::parse(in);
}

void write_json(const fs::path& path, const nlohmann::json& doc) {
  std::ofstream(path) << doc.dump();
}

TEST(GltfPack, ASeparateGltfLoadsAsItsGlbDoes) {
  const SceneBuilder b = textured_scene();
  const Scene from_glb = b.load();
  ASSERT_EQ(from_glb.textures.size(), 1u);
  TempDir dir("radbake-pack");
  // A space in the name, percent-encoded in the URI as exporters write it; the image in a
  // folder below.
  write_separate_gltf(b.glb(), dir.path() / "scene.gltf", "my%20scene.bin", "my scene.bin");
  ASSERT_TRUE(fs::exists(dir.path() / "images" / "0.png"));
  const Scene from_gltf = load_scene_file(dir.path() / "scene.gltf");
  expect_same_scene(from_glb, from_gltf);
  EXPECT_TRUE(from_gltf.report.warnings.empty());

  // The packed bytes are a GLB the loader takes as a request body: no URI left but data: ones.
  const std::vector<std::uint8_t> packed = pack_gltf_file(dir.path() / "scene.gltf");
  ASSERT_GE(packed.size(), 12u);
  EXPECT_EQ(std::string(packed.begin(), packed.begin() + 4), "glTF");
  EXPECT_FALSE(is_gltf_json(packed));
  expect_same_scene(from_glb, load_scene(packed));
}

TEST(GltfPack, KeepsDataUrisAndMovesEveryRangeWithItsBuffer) {
  // Buffer 0 a data: URI, buffers 1 and 2 files holding the same bytes (the second after 40
  // bytes of its own), the views spread over all three. After packing both files sit in the BIN
  // chunk (buffer 0), the second after the first, and the data: buffer is buffer 1.
  const SceneBuilder b = textured_scene();
  nlohmann::json doc = nlohmann::json::parse(b.gltf_json());
  TempDir dir("radbake-pack");
  write_separate_gltf(b.glb(), dir.path() / "split.gltf", "copy.bin", "copy.bin", false);
  constexpr std::uint64_t kPrefix = 40;
  {
    std::ifstream in(dir.path() / "copy.bin", std::ios::binary);
    std::ofstream out(dir.path() / "copy2.bin", std::ios::binary);
    out << std::string(kPrefix, '\x5a') << in.rdbuf();
  }
  const std::uint64_t length = doc["buffers"][0]["byteLength"].get<std::uint64_t>();
  doc["buffers"].push_back({{"uri", "copy.bin"}, {"byteLength", length}});
  doc["buffers"].push_back({{"uri", "copy2.bin"}, {"byteLength", length + kPrefix}});
  int view_index = 0;
  for (auto& view : doc["bufferViews"]) {
    view["buffer"] = view_index++ % 3;
    if (view["buffer"] == 2) view["byteOffset"] = view.value("byteOffset", std::uint64_t{0}) + kPrefix;
  }
  ASSERT_GE(view_index, 3);
  write_json(dir.path() / "mixed.gltf", doc);
  const nlohmann::json& first = doc["buffers"][0];
  ASSERT_TRUE(first["uri"].get<std::string>().starts_with("data:"));
  expect_same_scene(b.load(), load_scene_file(dir.path() / "mixed.gltf"));
}

TEST(GltfPack, NothingOutsideTheFolderIsRead) {
  TempDir root("radbake-pack");
  const fs::path folder = root.path() / "scene";
  write_separate_gltf(textured_scene().glb(), folder / "scene.gltf", "scene.bin", "scene.bin");
  fs::copy_file(folder / "scene.bin", root.path() / "outside.bin");
  fs::create_symlink(root.path() / "outside.bin", folder / "link.bin");
  const nlohmann::json good = read_json(folder / "scene.gltf");
  const struct {
    std::string uri, says;
  } cases[] = {
      {"../outside.bin", "reaches above the .gltf's folder"},
      {"images/..%2F..%2Foutside.bin", "reaches above the .gltf's folder"},
      {(root.path() / "outside.bin").string(), "an absolute path"},
      {"file://" + (root.path() / "outside.bin").string(), "never a URL or file: URI"},
      {"http://example.com/scene.bin", "never a URL or file: URI"},
      {"C:/scenes/scene.bin", "never a URL or file: URI"},
      {"link.bin", "outside the .gltf's folder"},
      {"missing.bin", "no such file"},
      {"images", "not a regular file"},  // the folder write_separate_gltf put the image in
      {"sub\\scene.bin", "glTF URIs separate folders with '/'"},
      {"scene%zz.bin", "malformed percent-encoding"},
  };
  for (const auto& c : cases) {
    nlohmann::json doc = good;
    doc["buffers"][0]["uri"] = c.uri;
    write_json(folder / "scene.gltf", doc);
    const std::string error = pack_error(folder / "scene.gltf");
    EXPECT_NE(error.find("buffers[0].uri"), std::string::npos) << c.uri << ": " << error;
    EXPECT_NE(error.find(c.says), std::string::npos) << c.uri << ": " << error;
    // The in-process bake's loader says the same, as a SceneError.
    try {
      load_scene_file(folder / "scene.gltf");
      ADD_FAILURE() << c.uri << " was read";
    } catch (const SceneError& e) {
      EXPECT_NE(std::string(e.what()).find(c.says), std::string::npos) << e.what();
    }
  }
  // Images follow the same rules.
  nlohmann::json doc = good;
  doc["images"][0]["uri"] = "../outside.bin";
  write_json(folder / "scene.gltf", doc);
  EXPECT_NE(pack_error(folder / "scene.gltf").find("images[0].uri '../outside.bin' refused"), std::string::npos)
      << pack_error(folder / "scene.gltf");
}

TEST(GltfPack, RefusesBuffersShorterThanDeclaredAndRangesPastTheirBuffer) {
  TempDir dir("radbake-pack");
  write_separate_gltf(textured_scene().glb(), dir.path() / "scene.gltf", "scene.bin", "scene.bin");
  const nlohmann::json good = read_json(dir.path() / "scene.gltf");
  const std::uint64_t length = good["buffers"][0]["byteLength"].get<std::uint64_t>();

  nlohmann::json doc = good;
  doc["buffers"][0]["byteLength"] = length + 1;
  write_json(dir.path() / "scene.gltf", doc);
  EXPECT_NE(pack_error(dir.path() / "scene.gltf").find("the buffer's byteLength says " + std::to_string(length + 1)), std::string::npos)
      << pack_error(dir.path() / "scene.gltf");

  // A view past its buffer's end would read the next buffer once they sit side by side.
  doc = good;
  doc["bufferViews"][0]["byteOffset"] = length - 4;
  doc["bufferViews"][0]["byteLength"] = 8;
  write_json(dir.path() / "scene.gltf", doc);
  EXPECT_NE(pack_error(dir.path() / "scene.gltf").find("bufferViews[0]: bytes"), std::string::npos) << pack_error(dir.path() / "scene.gltf");

  doc = good;
  doc["bufferViews"][0]["buffer"] = 7;
  write_json(dir.path() / "scene.gltf", doc);
  EXPECT_NE(pack_error(dir.path() / "scene.gltf").find("bufferViews[0].buffer: missing or not one of the 1 buffers"), std::string::npos)
      << pack_error(dir.path() / "scene.gltf");

  // An image whose bytes are neither PNG nor JPEG (nor WebP, KTX2) and that says no mimeType.
  doc = good;
  doc["images"][0]["uri"] = "scene.bin";
  write_json(dir.path() / "scene.gltf", doc);
  EXPECT_NE(pack_error(dir.path() / "scene.gltf").find("no mimeType given"), std::string::npos) << pack_error(dir.path() / "scene.gltf");

  // Deep nesting is refused before parsing, as the loader does.
  write_json(dir.path() / "scene.gltf", nlohmann::json::parse(std::string(300, '[') + std::string(300, ']')));
  EXPECT_NE(pack_error(dir.path() / "scene.gltf").find("nested deeper than 256"), std::string::npos) << pack_error(dir.path() / "scene.gltf");
}

TEST(GltfPack, TellsGltfFromGlb) {
  const std::string json = "  \n{\"asset\":{}}";
  EXPECT_TRUE(is_gltf_json({reinterpret_cast<const std::uint8_t*>(json.data()), json.size()}));
  const std::vector<std::uint8_t> glb = textured_scene().glb();
  EXPECT_FALSE(is_gltf_json(glb));
  EXPECT_FALSE(is_gltf_json({}));
}

}  // namespace
}  // namespace radbake::test
