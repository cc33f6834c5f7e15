#include "image_io.h"

#include <csetjmp>
#include <cstdio>
#include <cstring>
#include <stdexcept>

#include <Imath/half.h>
#include <OpenEXR/ImfChannelList.h>
#include <OpenEXR/ImfFrameBuffer.h>
#include <OpenEXR/ImfHeader.h>
#include <OpenEXR/ImfInputFile.h>
#include <OpenEXR/ImfOutputFile.h>
#include <OpenEXR/ImfStdIO.h>
#include <png.h>
// jpeglib.h needs FILE and size_t declared before it.
#include <jpeglib.h>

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

namespace radbake::image {
namespace {

bool decode_png(const std::uint8_t* bytes, std::size_t size, std::int64_t max_pixels, Rgba8Image& out, std::string& error) {
  png_image png{};
  png.version = PNG_IMAGE_VERSION;
  if (!png_image_begin_read_from_memory(&png, bytes, size)) {
    error = std::string("PNG: ") + png.message;
    return false;
  }
  if (max_pixels > 0 && static_cast<std::int64_t>(png.width) * png.height > max_pixels) {
    png_image_free(&png);
    error = "PNG: " + std::to_string(png.width) + " x " + std::to_string(png.height) + " pixels, more than " + std::to_string(max_pixels);
    return false;
  }
  png.format = PNG_FORMAT_RGBA;
  out.width = static_cast<int>(png.width);
  out.height = static_cast<int>(png.height);
  out.pixels.assign(PNG_IMAGE_SIZE(png), 0);
  if (!png_image_finish_read(&png, nullptr, out.pixels.data(), 0, nullptr)) {
    error = std::string("PNG: ") + png.message;
    png_image_free(&png);
    return false;
  }
  return true;
}

// libjpeg reports a corrupt file through error_exit, which by default ends the process: it
// jumps back here instead.
struct JpegError {
  jpeg_error_mgr manager;
  std::jmp_buf back;
  char message[JMSG_LENGTH_MAX];
};

void jpeg_fail(j_common_ptr info) {
  auto* e = reinterpret_cast<JpegError*>(info->err);
  (*info->err->format_message)(info, e->message);
  std::longjmp(e->back, 1);
}

void jpeg_quiet(j_common_ptr, int) {}  // warnings (a corrupt but readable stream) are not errors here

bool decode_jpeg(const std::uint8_t* bytes, std::size_t size, std::int64_t max_pixels, Rgba8Image& out, std::string& error) {
  jpeg_decompress_struct info{};
  JpegError e{};
  info.err = jpeg_std_error(&e.manager);
  e.manager.error_exit = &jpeg_fail;
  e.manager.emit_message = &jpeg_quiet;
  // Nothing with a destructor lives between setjmp and the jumps: the rows go into `out`, which
  // outlives both.
  std::vector<std::uint8_t>& pixels = out.pixels;
  if (setjmp(e.back)) {
    jpeg_destroy_decompress(&info);
    error = std::string("JPEG: ") + e.message;
    return false;
  }
  jpeg_create_decompress(&info);
  jpeg_mem_src(&info, bytes, static_cast<unsigned long>(size));
  jpeg_read_header(&info, TRUE);
  if (max_pixels > 0 && static_cast<std::int64_t>(info.image_width) * info.image_height > max_pixels) {
    std::snprintf(e.message, sizeof e.message, "%u x %u pixels, more than %lld", info.image_width, info.image_height,
                  static_cast<long long>(max_pixels));
    jpeg_destroy_decompress(&info);
    error = std::string("JPEG: ") + e.message;
    return false;
  }
  info.out_color_space = JCS_EXT_RGBA;  // libjpeg-turbo: grey, YCbCr and RGB all come out RGBA
  jpeg_start_decompress(&info);
  out.width = static_cast<int>(info.output_width);
  out.height = static_cast<int>(info.output_height);
  pixels.assign(static_cast<std::size_t>(out.width) * out.height * 4, 255);
  while (info.output_scanline < info.output_height) {
    JSAMPROW row = pixels.data() + static_cast<std::size_t>(info.output_scanline) * out.width * 4;
    jpeg_read_scanlines(&info, &row, 1);
  }
  jpeg_finish_decompress(&info);
  jpeg_destroy_decompress(&info);
  return true;
}

}  // namespace

bool decode_png_or_jpeg(const std::uint8_t* bytes, std::size_t size, std::int64_t max_pixels, Rgba8Image& out, std::string& error) {
  static constexpr std::uint8_t kPng[8] = {0x89, 'P', 'N', 'G', '\r', '\n', 0x1a, '\n'};
  if (size >= 8 && std::memcmp(bytes, kPng, 8) == 0) return decode_png(bytes, size, max_pixels, out, error);
  if (size >= 3 && bytes[0] == 0xff && bytes[1] == 0xd8 && bytes[2] == 0xff) return decode_jpeg(bytes, size, max_pixels, out, error);
  error = "neither a PNG nor a JPEG (glTF's core image formats)";
  return false;
}

}  // namespace radbake::image
