#include "gltf_pack.h"

#include <algorithm>
#include <cctype>
#include <cstring>
#include <fstream>
#include <optional>
#include <string>

#include <nlohmann/json.hpp>

namespace radbake {
namespace {

namespace fs = std::filesystem;
using nlohmann::json;

constexpr int kMaxJsonDepth = 256;
constexpr std::uint64_t kMaxGlbBytes = 0xffffffffull;  // GLB's length field is 32 bits
constexpr std::size_t kBinAlignment = 8;                // enough for every accessor component

class Packer {
 public:
  Packer(const fs::path& folder, std::string_view name) : name_(name) {
    std::error_code ec;
    folder_ = fs::canonical(folder.empty() ? fs::path(".") : folder, ec);
    if (ec) fail("its folder '" + folder.string() + "' cannot be read: " + ec.message());
  }

  std::vector<std::uint8_t> run(std::string_view json_text) {
    if (!json_nesting_within(json_text, kMaxJsonDepth)) fail("glTF JSON nested deeper than " + std::to_string(kMaxJsonDepth) + " levels");
    json doc = json::parse(json_text.begin(), json_text.end(), nullptr, false);
    if (doc.is_discarded()) fail("not valid JSON");
    if (!doc.is_object()) fail("glTF JSON: top level is not an object");
    json& buffers = array_of(doc, "buffers");
    json& views = array_of(doc, "bufferViews");
    json& images = array_of(doc, "images");

    // Which buffers and images are files (the rest are data: URIs, or images in a bufferView).
    std::vector<bool> buffer_is_file(buffers.size()), image_is_file(images.size());
    for (std::size_t i = 0; i < buffers.size(); ++i) {
      const std::string where = "buffers[" + std::to_string(i) + "]";
      if (!buffers[i].is_object()) fail(where + ": not an object");
      const auto uri = buffers[i].find("uri");
      if (uri == buffers[i].end()) {
        // EXT_meshopt_compression's fallback buffer holds nothing (its views decode from another
        // buffer): kept as it is, without data.
        const json fallback = buffers[i].value("/extensions/EXT_meshopt_compression/fallback"_json_pointer, json(false));
        if (fallback.is_boolean() && fallback.get<bool>()) continue;
        fail(where + ": has no uri (only a GLB's first buffer may go without)");
      }
      buffer_is_file[i] = !is_data_uri(*uri, where + ".uri");
    }
    for (std::size_t i = 0; i < images.size(); ++i) {
      const std::string where = "images[" + std::to_string(i) + "]";
      if (!images[i].is_object()) fail(where + ": not an object");
      const auto uri = images[i].find("uri");
      image_is_file[i] = uri != images[i].end() && !is_data_uri(*uri, where + ".uri");
    }
    const bool has_bin = std::ranges::find(buffer_is_file, true) != buffer_is_file.end() ||
                         std::ranges::find(image_is_file, true) != image_is_file.end();

    // The files' buffers go to the BIN chunk (buffer 0); data: buffers keep their order after it.
    json kept = json::array();
    for (std::size_t i = 0; i < buffers.size(); ++i) {
      const std::string where = "buffers[" + std::to_string(i) + "]";
      if (!buffer_is_file[i]) {
        placed_.push_back({.file = false, .index = (has_bin ? 1 : 0) + kept.size(), .base = 0, .length = 0});
        kept.push_back(buffers[i]);
        continue;
      }
      const auto declared = buffers[i].find("byteLength");
      if (declared == buffers[i].end() || !declared->is_number_unsigned()) fail(where + ".byteLength: missing or not a non-negative integer");
      const std::uint64_t length = declared->get<std::uint64_t>();
      const std::uint64_t base = append_file(buffers[i]["uri"].get<std::string>(), where + ".uri", length);
      placed_.push_back({.file = true, .index = 0, .base = base, .length = length});
    }

    for (std::size_t v = 0; v < views.size(); ++v) {
      const std::string where = "bufferViews[" + std::to_string(v) + "]";
      if (!views[v].is_object()) fail(where + ": not an object");
      move_range(views[v], where);
      // EXT_meshopt_compression keeps the compressed bytes in a range of its own.
      if (auto ext = views[v].find("extensions"); ext != views[v].end() && ext->is_object())
        if (auto meshopt = ext->find("EXT_meshopt_compression"); meshopt != ext->end() && meshopt->is_object())
          move_range(*meshopt, where + ".extensions.EXT_meshopt_compression");
    }

    for (std::size_t i = 0; i < images.size(); ++i) {
      if (!image_is_file[i]) continue;
      const std::string where = "images[" + std::to_string(i) + "]";
      json& image = images[i];
      const std::uint64_t offset = append_file(image["uri"].get<std::string>(), where + ".uri", std::nullopt);
      const std::uint64_t bytes = bin_.size() - offset;
      const char* mime = sniff_image(std::span(bin_).subspan(offset));
      if (mime) image["mimeType"] = mime;
      else if (!image.contains("mimeType") || !image["mimeType"].is_string())
        fail(where + ".uri '" + image["uri"].get<std::string>() + "': not a PNG, JPEG, WebP or KTX2 image, and no mimeType given");
      image.erase("uri");
      image["bufferView"] = views.size();
      views.push_back({{"buffer", 0}, {"byteOffset", offset}, {"byteLength", bytes}});
    }

    if (has_bin) {
      json all = json::array({{{"byteLength", bin_.size()}}});
      for (json& b : kept) all.push_back(std::move(b));
      buffers = std::move(all);
    }
    if (doc["bufferViews"].empty()) doc.erase("bufferViews");
    if (doc["buffers"].empty()) doc.erase("buffers");
    if (doc["images"].empty()) doc.erase("images");
    return glb(doc.dump(), has_bin);
  }

 private:
  [[noreturn]] void fail(const std::string& what) const { throw GltfPackError(name_ + ": " + what); }

  // The array `key` of the document, created empty when absent (and erased again if still empty).
  json& array_of(json& doc, const char* key) {
    json& a = doc[key];
    if (a.is_null()) a = json::array();
    if (!a.is_array()) fail(std::string(key) + ": not an array");
    return a;
  }

  bool is_data_uri(const json& uri, const std::string& where) const {
    if (!uri.is_string()) fail(where + ": not a string");
    return uri.get_ref<const std::string&>().starts_with("data:");
  }

  // A bufferView (or an extension's range) moved with its buffer into the BIN chunk, checked to
  // lie within that buffer: once the buffers sit side by side a range past the end of one would
  // read the next.
  void move_range(json& range, const std::string& where) const {
    const auto buffer = range.find("buffer");
    if (buffer == range.end() || !buffer->is_number_unsigned() || buffer->get<std::uint64_t>() >= placed_.size())
      fail(where + ".buffer: missing or not one of the " + std::to_string(placed_.size()) + " buffers");
    const std::size_t b = buffer->get<std::size_t>();
    const Placed& placed = placed_[b];
    if (placed.file) {
      const auto offset_it = range.find("byteOffset");
      const auto length_it = range.find("byteLength");
      if (offset_it != range.end() && !offset_it->is_number_unsigned()) fail(where + ".byteOffset: not a non-negative integer");
      if (length_it == range.end() || !length_it->is_number_unsigned()) fail(where + ".byteLength: missing or not a non-negative integer");
      const std::uint64_t offset = offset_it == range.end() ? 0 : offset_it->get<std::uint64_t>();
      const std::uint64_t bytes = length_it->get<std::uint64_t>();
      if (offset > placed.length || bytes > placed.length - offset)
        fail(where + ": bytes " + std::to_string(offset) + " to " + std::to_string(offset + bytes) + " run past buffers[" +
             std::to_string(b) + "], " + std::to_string(placed.length) + " bytes long");
      range["byteOffset"] = placed.base + offset;
    }
    range["buffer"] = placed.index;
  }

  // A relative URI resolved in the folder. Refused: a scheme (http:, file:, C:), an absolute
  // path, a `..` segment, a backslash, and any path whose real location (links followed) is not
  // inside the folder.
  fs::path resolve(const std::string& uri, const std::string& where) const {
    std::string shown = uri.substr(0, 120);  // (built in place: GCC 12 warns falsely on "'" + string)
    shown.insert(shown.begin(), '\'');
    shown += '\'';
    if (has_scheme(uri))
      fail(where + " " + shown + " refused: only files beside the .gltf are read, never a URL or file: URI; "
                   "save the file next to the .gltf and name it by a relative path");
    const std::optional<std::string> decoded = percent_decode(uri);
    if (!decoded) fail(where + " " + shown + ": malformed percent-encoding");
    if (decoded->empty()) fail(where + ": empty");
    if (decoded->find('\0') != std::string::npos) fail(where + " " + shown + ": holds a NUL byte");
    if (decoded->find('\\') != std::string::npos) fail(where + " " + shown + ": holds '\\'; glTF URIs separate folders with '/'");
    if (decoded->front() == '/') fail(where + " " + shown + " refused: an absolute path; only files beside the .gltf are read");
    std::size_t start = 0;
    while (start <= decoded->size()) {
      const std::size_t end = std::min(decoded->find('/', start), decoded->size());
      if (decoded->compare(start, end - start, "..") == 0)
        fail(where + " " + shown + " refused: it reaches above the .gltf's folder");
      start = end + 1;
    }
    const fs::path candidate = folder_ / *decoded;
    std::error_code ec;
    const fs::path real = fs::canonical(candidate, ec);
    if (ec) fail(where + " " + shown + ": no such file (looked for " + candidate.string() + ")");
    const auto [folder_end, real_end] = std::mismatch(folder_.begin(), folder_.end(), real.begin(), real.end());
    if (folder_end != folder_.end())
      fail(where + " " + shown + " refused: it leads to " + real.string() + ", outside the .gltf's folder");
    if (!fs::is_regular_file(real, ec)) fail(where + " " + shown + ": not a regular file");
    return real;
  }

  // The file's bytes read straight into the BIN chunk, 8-byte aligned: exactly `wanted` of them
  // (a buffer's byteLength; the file may be longer), or all (an image). Returns their offset.
  std::uint64_t append_file(const std::string& uri, const std::string& where, std::optional<std::uint64_t> wanted) {
    const fs::path path = resolve(uri, where);
    std::error_code ec;
    const std::uint64_t size = fs::file_size(path, ec);
    if (ec) fail(where + " '" + uri + "': " + ec.message());
    if (wanted && size < *wanted)
      fail(where + " '" + uri + "': the file has " + std::to_string(size) + " bytes, the buffer's byteLength says " + std::to_string(*wanted));
    const std::uint64_t count = wanted.value_or(size);
    if (count > kMaxGlbBytes - bin_.size()) fail(where + " '" + uri + "': the packed GLB would pass 4 GiB, GLB's limit");
    const std::uint64_t offset = (bin_.size() + kBinAlignment - 1) / kBinAlignment * kBinAlignment;
    bin_.resize(offset + count, 0);
    std::ifstream in(path, std::ios::binary);
    if (!in.read(reinterpret_cast<char*>(bin_.data() + offset), static_cast<std::streamsize>(count)))
      fail(where + " '" + uri + "': cannot be read");
    return offset;
  }

  static bool has_scheme(std::string_view uri) {
    // RFC 3986: ALPHA *( ALPHA / DIGIT / "+" / "-" / "." ) ":", before any '/', '?' or '#'.
    if (uri.empty() || !std::isalpha(static_cast<unsigned char>(uri[0]))) return false;
    for (char c : uri.substr(1)) {
      if (c == ':') return true;
      if (!std::isalnum(static_cast<unsigned char>(c)) && c != '+' && c != '-' && c != '.') return false;
    }
    return false;
  }

  static std::optional<std::string> percent_decode(std::string_view uri) {
    std::string out;
    for (std::size_t i = 0; i < uri.size(); ++i) {
      if (uri[i] != '%') {
        out += uri[i];
        continue;
      }
      if (i + 2 >= uri.size()) return std::nullopt;  // '%' needs two hex digits after it
      const auto hex = [](char c) -> int {
        if (c >= '0' && c <= '9') return c - '0';
        if (c >= 'a' && c <= 'f') return c - 'a' + 10;
        if (c >= 'A' && c <= 'F') return c - 'A' + 10;
        return -1;
      };
      const int hi = hex(uri[i + 1]), lo = hex(uri[i + 2]);
      if (hi < 0 || lo < 0) return std::nullopt;
      out += static_cast<char>(hi * 16 + lo);
      i += 2;
    }
    return out;
  }

  static const char* sniff_image(std::span<const std::uint8_t> b) {
    const auto starts = [&](std::initializer_list<std::uint8_t> magic, std::size_t at = 0) {
      return b.size() >= at + magic.size() && std::equal(magic.begin(), magic.end(), b.begin() + static_cast<std::ptrdiff_t>(at));
    };
    if (starts({0x89, 'P', 'N', 'G', 0x0d, 0x0a, 0x1a, 0x0a})) return "image/png";
    if (starts({0xff, 0xd8, 0xff})) return "image/jpeg";
    if (starts({'R', 'I', 'F', 'F'}) && starts({'W', 'E', 'B', 'P'}, 8)) return "image/webp";
    if (starts({0xab, 'K', 'T', 'X', ' ', '2', '0', 0xbb, 0x0d, 0x0a, 0x1a, 0x0a})) return "image/ktx2";
    return nullptr;
  }

  std::vector<std::uint8_t> glb(std::string json_text, bool has_bin) {
    json_text.resize((json_text.size() + 3) / 4 * 4, ' ');
    bin_.resize((bin_.size() + 3) / 4 * 4, 0);
    const std::uint64_t total = 12 + 8 + json_text.size() + (has_bin ? 8 + bin_.size() : 0);
    if (total > kMaxGlbBytes) fail("the packed GLB would be " + std::to_string(total) + " bytes, past GLB's 4 GiB limit");
    std::vector<std::uint8_t> out;
    out.reserve(total);
    const auto u32 = [&](std::uint64_t v) {
      const std::uint32_t w = static_cast<std::uint32_t>(v);
      const auto* p = reinterpret_cast<const std::uint8_t*>(&w);  // little-endian, as GLB is
      out.insert(out.end(), p, p + 4);
    };
    out.insert(out.end(), {'g', 'l', 'T', 'F'});
    u32(2);
    u32(total);
    u32(json_text.size());
    out.insert(out.end(), {'J', 'S', 'O', 'N'});
    out.insert(out.end(), json_text.begin(), json_text.end());
    if (has_bin) {
      u32(bin_.size());
      out.insert(out.end(), {'B', 'I', 'N', 0});
      out.insert(out.end(), bin_.begin(), bin_.end());
    }
    return out;
  }

  // Where each of the input's buffers went: a file's into the BIN chunk (buffer 0) at `base`,
  // `length` bytes; a data: URI's to buffer `index`, unchanged.
  struct Placed {
    bool file;
    std::uint64_t index, base, length;
  };

  std::string name_;
  fs::path folder_;
  std::vector<Placed> placed_;
  std::vector<std::uint8_t> bin_;
};

}  // namespace

bool is_gltf_json(std::span<const std::uint8_t> bytes) {
  for (std::uint8_t c : bytes) {
    if (c == ' ' || c == '\t' || c == '\n' || c == '\r') continue;
    // A UTF-8 byte order mark is not allowed by glTF, but some tools write one.
    return c == '{';
  }
  return false;
}

bool json_nesting_within(std::string_view json_text, int max_depth) {
  int depth = 0;
  bool in_string = false, escaped = false;
  for (char c : json_text) {
    if (in_string) {
      if (escaped) escaped = false;
      else if (c == '\\') escaped = true;
      else if (c == '"') in_string = false;
    } else if (c == '"') {
      in_string = true;
    } else if (c == '[' || c == '{') {
      if (++depth > max_depth) return false;
    } else if (c == ']' || c == '}') {
      --depth;
    }
  }
  return true;
}

std::vector<std::uint8_t> pack_gltf(std::string_view json_text, const std::filesystem::path& folder, std::string_view name) {
  return Packer(folder, name).run(json_text);
}

std::vector<std::uint8_t> pack_gltf_file(const std::filesystem::path& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw GltfPackError(path.string() + ": cannot be opened");
  const std::string text((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  return pack_gltf(text, path.parent_path(), path.string());
}

}  // namespace radbake
