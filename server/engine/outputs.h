// What server/engine/outputs.cpp makes of a bake: the result files, the layout the web page
// draws previews on, and the previews themselves.
#pragma once

#include <array>
#include <cstdint>
#include <filesystem>
#include <string>
#include <vector>

namespace radbake {

struct BakeResult;

// A preview of the radiosity atlas: box-filtered to at most `max_size` pixels per side
// (covered texels only), then either tone-mapped as preview.png and PNG-encoded, or left linear
// as RGBA half floats (row-major, alpha 1 where covered).
enum class PreviewEncoding { png, rgba16f };
struct PreviewImage {
  int width = 0, height = 0;
  float exposure = 1;  // the tone mapper's scale (png), 1 for half floats
  std::string bytes;
};
// `texel`: Elements::texel of the bake (the atlas texel of each element).
PreviewImage encode_preview(int atlas_resolution, const std::vector<std::uint32_t>& texel, const std::vector<double>& radiosity,
                            int max_size, PreviewEncoding encoding);

// The files write_outputs writes (docs/outputs.md), named once: the daemon serves these names.
namespace result_file {
inline constexpr const char* irradiance = "irradiance.exr";
inline constexpr const char* radiosity = "radiosity.exr";
inline constexpr const char* preview = "preview.png";
inline constexpr const char* report = "report.json";
inline constexpr const char* scene = "scene.glb";
inline constexpr std::array<const char*, 5> all = {irradiance, radiosity, preview, report, scene};
}  // namespace result_file

// Writes irradiance.exr, radiosity.exr, preview.png, report.json and scene.glb into `dir`
// (created if missing). Each file is written to a temporary name and renamed, so a reader never
// sees a half-written output.
void write_outputs(const BakeResult& result, const std::filesystem::path& dir);

// scene.glb without the lightmap: the triangles, their lightmap UVs (TEXCOORD_1) and the
// materials' factors, known once the atlas is built. The web page draws the live previews on it.
std::string layout_glb(const BakeResult& so_far);

}  // namespace radbake
