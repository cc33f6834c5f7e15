// Lightmap image files: float RGBA EXR (OpenEXR) and 8-bit RGBA PNG (libpng), encoded in
// memory so every file goes through write_file_atomically (atomic_file.h) like the other
// results. Two small libraries instead of OpenImageIO, whose ~250 shared libraries cost every
// process 0.3 s of dynamic linking before main() (docs/performance.md "Start-up").
#pragma once

#include <cstdint>
#include <filesystem>
#include <string>
#include <string_view>
#include <vector>

namespace radbake::image {

// Pixels row by row, top row first, four floats (R, G, B, A) each.
struct RgbaImage {
  int width = 0, height = 0;
  std::vector<float> pixels;
  bool has_alpha = false;  // the file had an A channel (else A reads 0)
};

// An EXR with four FLOAT channels R, G, B, A, ZIP-compressed. Throws std::runtime_error.
std::string encode_exr(int width, int height, const float* rgba);

// Reads an EXR's R, G, B and A (any pixel type, converted to float; a missing channel reads 0).
// Throws std::runtime_error naming the file and what is wrong with it.
RgbaImage read_exr(const std::filesystem::path& path);
// The same from bytes in memory (an upload), `name` for messages; more than `max_pixels`
// (0: any number) is refused before the pixels are decoded, since a small compressed file can
// hold a huge image.
RgbaImage decode_exr(std::string_view bytes, const std::string& name, std::int64_t max_pixels);

// An 8-bit RGBA PNG (straight alpha, values written as given), compressed for speed. Throws
// std::runtime_error.
std::string encode_png(int width, int height, const std::uint8_t* rgba8);

// An 8-bit RGBA image as decoded from a PNG or JPEG (a glTF texture), rows top first.
struct Rgba8Image {
  int width = 0, height = 0;
  std::vector<std::uint8_t> pixels;  // 4 bytes per pixel
};

// Decodes a PNG (libpng) or a JPEG (libjpeg-turbo), told apart by their signatures, to 8-bit
// RGBA: PNG's 16-bit channels are reduced to 8, a grey or RGB JPEG is widened, alpha is 255
// where the file has none. The decoders are the maintained system libraries, with their own
// checks of every length in the file, rather than the stb_image tinygltf bundles. Refused, with
// the reason in `error`: anything else, a corrupt file, or more than `max_pixels` pixels
// (checked before the pixels are decoded). `bytes` must hold `size` bytes: tinygltf does not
// check an image's view against its buffer, so the loader does first (scene_loader.cpp).
bool decode_png_or_jpeg(const std::uint8_t* bytes, std::size_t size, std::int64_t max_pixels, Rgba8Image& out, std::string& error);

// IEEE half floats, round to nearest even.
std::vector<std::uint16_t> to_half(const std::vector<float>& values);

}  // namespace radbake::image
