// A .gltf and the files it names, packed into one GLB. The daemon takes a scene as one request
// body, so a .gltf whose buffers and images are files beside it (Blender's "glTF Separate", most
// of the glTF sample models) is packed first: by the client before upload (`radbake submit`,
// `radbake pack`) and by the in-process bake (`radbake-server bake scene.gltf`). Both link this
// small library, so the rules are one: only files in the .gltf's own folder or below it are read,
// never a URL, a `file:` URI, an absolute path, `..`, or a link leading out of the folder.
// data: URIs stay as they are (the loader reads them).
#pragma once

#include <cstdint>
#include <filesystem>
#include <span>
#include <stdexcept>
#include <string_view>
#include <vector>

namespace radbake {

// Names the .gltf, the JSON path (buffers[1].uri) and what to do.
class GltfPackError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

// True for glTF JSON (first non-blank byte '{'), false for a GLB or anything else.
bool is_gltf_json(std::span<const std::uint8_t> bytes);

// False where brackets nest deeper than `max_depth` outside strings: a recursive JSON parser
// would run out of stack first. (The loader and the packer check before parsing.)
bool json_nesting_within(std::string_view json, int max_depth);

// The .gltf at `path` with every external buffer and image in one BIN chunk: the buffers' bytes
// (each its declared byteLength, 8-byte aligned) become buffer 0, their bufferViews move with
// them (EXT_meshopt_compression's references too), and each external image becomes a bufferView
// with its mimeType. Everything else in the JSON is kept as written. Throws GltfPackError.
std::vector<std::uint8_t> pack_gltf_file(const std::filesystem::path& path);

// The same for JSON already read, its files resolved in `folder`; `name` is used in messages.
std::vector<std::uint8_t> pack_gltf(std::string_view json_text, const std::filesystem::path& folder, std::string_view name);

}  // namespace radbake
