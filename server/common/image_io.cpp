#include "image_io.h"

#include <stdexcept>

#include <Imath/half.h>
#include <OpenEXR/ImfChannelList.h>
#include <OpenEXR/ImfFrameBuffer.h>
#include <OpenEXR/ImfHeader.h>
#include <OpenEXR/ImfInputFile.h>
#include <OpenEXR/ImfOutputFile.h>
#include <OpenEXR/ImfStdIO.h>
#include <png.h>

namespace radbake::image {
namespace {

constexpr const char* kChannels[4] = {"R", "G", "B", "A"};

// The frame buffer slots of an RGBA float image: channel c of pixel (x, y) at pixels[4 (y w + x) + c].
Imf::FrameBuffer rgba_slots(float* pixels, int width) {
  Imf::FrameBuffer frame;
  const std::size_t x_stride = 4 * sizeof(float), y_stride = x_stride * static_cast<std::size_t>(width);
  for (int c = 0; c < 4; ++c)
    frame.insert(kChannels[c], Imf::Slice(Imf::FLOAT, reinterpret_cast<char*>(pixels + c), x_stride, y_stride, 1, 1, 0.0));
  return frame;
}

}  // namespace

std::string encode_exr(int width, int height, const float* rgba) {
  try {
    Imf::Header header(width, height);
    header.compression() = Imf::ZIP_COMPRESSION;
    for (const char* name : kChannels) header.channels().insert(name, Imf::Channel(Imf::FLOAT));
    Imf::StdOSStream stream;
    {
      Imf::OutputFile file(stream, header);
      // OpenEXR writes from the frame buffer and never through it.
      file.setFrameBuffer(rgba_slots(const_cast<float*>(rgba), width));
      file.writePixels(height);
    }
    return stream.str();
  } catch (const std::exception& e) {
    throw std::runtime_error(std::string("EXR encoder: ") + e.what());
  }
}

namespace {

// The pixels of an open EXR, refused past `max_pixels` (0: no limit) before any is decoded.
RgbaImage read_pixels(Imf::InputFile& file, std::int64_t max_pixels) {
  const Imath::Box2i window = file.header().dataWindow();
  RgbaImage image;
  const std::int64_t width = std::int64_t{window.max.x} - window.min.x + 1, height = std::int64_t{window.max.y} - window.min.y + 1;
  if (width < 1 || height < 1) throw std::runtime_error("empty data window");
  if (max_pixels > 0 && width * height > max_pixels)
    throw std::runtime_error(std::to_string(width) + " x " + std::to_string(height) + " pixels, more than the limit of " +
                             std::to_string(max_pixels));
  image.width = static_cast<int>(width);
  image.height = static_cast<int>(height);
  image.has_alpha = file.header().channels().findChannel("A") != nullptr;
  image.pixels.assign(static_cast<std::size_t>(image.width) * image.height * 4, 0.0f);
  // The slots are addressed from the data window's origin, which need not be (0, 0).
  float* origin = image.pixels.data() - 4 * (static_cast<std::ptrdiff_t>(window.min.y) * image.width + window.min.x);
  file.setFrameBuffer(rgba_slots(origin, image.width));
  file.readPixels(window.min.y, window.max.y);
  return image;
}

}  // namespace

RgbaImage read_exr(const std::filesystem::path& path) {
  try {
    Imf::InputFile file(path.c_str());
    return read_pixels(file, 0);
  } catch (const std::exception& e) {
    throw std::runtime_error(path.string() + ": " + e.what());
  }
}

RgbaImage decode_exr(std::string_view bytes, const std::string& name, std::int64_t max_pixels) {
  try {
    if (bytes.size() < 4 || bytes.substr(0, 4) != std::string_view("\x76\x2f\x31\x01", 4)) throw std::runtime_error("not an OpenEXR file");
    Imf::StdISStream stream;
    stream.str(std::string(bytes));
    Imf::InputFile file(stream);
    return read_pixels(file, max_pixels);
  } catch (const std::exception& e) {
    throw std::runtime_error(name + ": " + e.what());
  }
}

std::string encode_png(int width, int height, const std::uint8_t* rgba8) {
  png_image png{};
  png.version = PNG_IMAGE_VERSION;
  png.width = static_cast<png_uint_32>(width);
  png.height = static_cast<png_uint_32>(height);
  png.format = PNG_FORMAT_RGBA;
  // zlib's fast setting: 50 ms less per bake on the Cornell box (preview.png and scene.glb's
  // lightmap), for files about a third larger (23.7 -> 32.4 KB for its preview). The PNGs are
  // previews and an engine's 8-bit copy; the lightmaps of record are the EXRs.
  png.flags |= PNG_IMAGE_FLAG_FAST;
  png_alloc_size_t size = 0;
  // The first call measures, the second writes.
  if (!png_image_write_to_memory(&png, nullptr, &size, 0, rgba8, 0, nullptr))
    throw std::runtime_error(std::string("PNG encoder: ") + png.message);
  std::string bytes(size, '\0');
  if (!png_image_write_to_memory(&png, bytes.data(), &size, 0, rgba8, 0, nullptr))
    throw std::runtime_error(std::string("PNG encoder: ") + png.message);
  bytes.resize(size);
  return bytes;
}

std::vector<std::uint16_t> to_half(const std::vector<float>& values) {
  std::vector<std::uint16_t> out(values.size());
  for (std::size_t i = 0; i < values.size(); ++i) out[i] = Imath::half(values[i]).bits();
  return out;
}

}  // namespace radbake::image
