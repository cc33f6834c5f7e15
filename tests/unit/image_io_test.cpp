// The lightmaps' image formats (server/common/image_io.h): what is written reads back exactly,
// from files as other tools write them too.
#include <gtest/gtest.h>

#include <unistd.h>

#include <cmath>
#include <cstring>
#include <filesystem>
#include <limits>
#include <string>
#include <vector>

#include <png.h>

#include "atomic_file.h"
#include "image_io.h"

namespace radbake::test {
namespace {

namespace fs = std::filesystem;

fs::path scratch_file(const std::string& name) {
  const fs::path dir = fs::temp_directory_path() / ("radbake_image_io_" + std::to_string(::getpid()));
  fs::create_directories(dir);
  return dir / name;
}

// Values no rounding through half floats or 8 bits would keep: every float must come back.
std::vector<float> awkward_pixels(int width, int height) {
  std::vector<float> pixels(static_cast<std::size_t>(width) * height * 4);
  for (std::size_t i = 0; i < pixels.size(); ++i)
    pixels[i] = i % 4 == 3 ? static_cast<float>(i % 2) : std::ldexp(1.0f + static_cast<float>(i) * 1e-7f, static_cast<int>(i % 40) - 20);
  pixels[1] = 1e-40f;  // subnormal
  pixels[2] = 3.0e38f;
  return pixels;
}

TEST(ImageIoTest, AFloatExrReadsBackBitForBit) {
  const int width = 37, height = 19;  // not square, not a power of two: rows and columns cannot swap unseen
  const std::vector<float> pixels = awkward_pixels(width, height);
  const fs::path path = scratch_file("round_trip.exr");
  write_file_atomically(path, image::encode_exr(width, height, pixels.data()));
  const image::RgbaImage back = image::read_exr(path);
  EXPECT_EQ(back.width, width);
  EXPECT_EQ(back.height, height);
  EXPECT_TRUE(back.has_alpha);
  ASSERT_EQ(back.pixels.size(), pixels.size());
  EXPECT_EQ(std::memcmp(back.pixels.data(), pixels.data(), pixels.size() * sizeof(float)), 0);
}

TEST(ImageIoTest, AnUnreadableExrNamesTheFile) {
  const fs::path path = scratch_file("not_an.exr");
  write_file_atomically(path, "this is not an EXR");
  try {
    image::read_exr(path);
    FAIL() << "read a file that is not an EXR";
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find(path.string()), std::string::npos) << e.what();
  }
  EXPECT_THROW(image::read_exr(scratch_file("missing.exr")), std::runtime_error);
}

TEST(ImageIoTest, APngDecodesToTheBytesGiven) {
  const int width = 13, height = 7;
  std::vector<std::uint8_t> rgba8(static_cast<std::size_t>(width) * height * 4);
  for (std::size_t i = 0; i < rgba8.size(); ++i) rgba8[i] = static_cast<std::uint8_t>((i * 37 + 11) % 256);
  const std::string bytes = image::encode_png(width, height, rgba8.data());
  // libpng's own reader, told to keep the alpha straight as it was written.
  png_image png{};
  png.version = PNG_IMAGE_VERSION;
  ASSERT_TRUE(png_image_begin_read_from_memory(&png, bytes.data(), bytes.size())) << png.message;
  EXPECT_EQ(png.width, static_cast<png_uint_32>(width));
  EXPECT_EQ(png.height, static_cast<png_uint_32>(height));
  png.format = PNG_FORMAT_RGBA;
  std::vector<std::uint8_t> decoded(PNG_IMAGE_SIZE(png));
  ASSERT_TRUE(png_image_finish_read(&png, nullptr, decoded.data(), 0, nullptr)) << png.message;
  EXPECT_EQ(decoded, rgba8);
}

TEST(ImageIoTest, HalfFloatsRoundToNearestEven) {
  const std::vector<std::uint16_t> half =
      image::to_half({1.0f, -2.0f, 0.1f, 65504.0f, 1e6f, 1e-8f, std::numeric_limits<float>::infinity()});
  EXPECT_EQ(half, (std::vector<std::uint16_t>{0x3c00, 0xc000, 0x2e66, 0x7bff, 0x7c00, 0x0000, 0x7c00}));
}

}  // namespace
}  // namespace radbake::test
