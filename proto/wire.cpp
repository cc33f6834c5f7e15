#include "wire.h"

#include <bit>
#include <cstring>

#include <google/protobuf/util/json_util.h>

namespace radbake::wire {
namespace {

constexpr char kMagic[4] = {'R', 'B', 'P', 'V'};
constexpr std::uint16_t kVersion = 1;

template <typename T>
void put(std::string& out, std::size_t offset, T value) {
  // Little-endian on the wire; every platform radbake builds on is little-endian.
  static_assert(std::endian::native == std::endian::little);
  std::memcpy(out.data() + offset, &value, sizeof value);
}

template <typename T>
T get(std::string_view in, std::size_t offset) {
  T value;
  std::memcpy(&value, in.data() + offset, sizeof value);
  return value;
}

}  // namespace

std::string to_json(const google::protobuf::Message& message) {
  google::protobuf::util::JsonPrintOptions options;
  options.preserve_proto_field_names = true;
  std::string json;
  const auto status = google::protobuf::util::MessageToJsonString(message, &json, options);
  if (!status.ok()) throw WireError("cannot encode " + message.GetTypeName() + ": " + std::string(status.message()));
  return json;
}

void from_json(std::string_view json, google::protobuf::Message& message, UnknownFields unknown) {
  google::protobuf::util::JsonParseOptions options;
  options.ignore_unknown_fields = unknown == UnknownFields::ignore;
  message.Clear();
  const auto status = google::protobuf::util::JsonStringToMessage(google::protobuf::StringPiece(json.data(), json.size()),
                                                                  &message, options);
  if (!status.ok()) throw WireError(message.GetTypeName() + ": " + std::string(status.message()));
}

bool is_finished(v1::JobStatus::State state) {
  return state == v1::JobStatus::CONVERGED || state == v1::JobStatus::STOPPED || state == v1::JobStatus::CANCELLED ||
         state == v1::JobStatus::FAILED || state == v1::JobStatus::CORRUPT;
}

bool has_results(const v1::JobStatus& status) {
  // A corrupt job's results are served where they are intact (each is checked before it is).
  return status.state() == v1::JobStatus::CONVERGED || status.state() == v1::JobStatus::STOPPED ||
         status.state() == v1::JobStatus::CORRUPT ||
         (status.state() == v1::JobStatus::CANCELLED && status.partial());
}

std::string encode_preview_header(const PreviewHeader& h) {
  std::string out(kPreviewHeaderBytes, '\0');
  std::memcpy(out.data(), kMagic, 4);
  put<std::uint16_t>(out, 4, kVersion);
  put<std::uint16_t>(out, 6, static_cast<std::uint16_t>(h.format));
  put<std::uint32_t>(out, 8, h.width);
  put<std::uint32_t>(out, 12, h.height);
  put<std::uint64_t>(out, 16, h.iteration);
  put<float>(out, 24, h.residual);
  put<float>(out, 28, h.exposure);
  return out;
}

std::optional<PreviewHeader> decode_preview_header(std::string_view frame) {
  if (frame.size() < kPreviewHeaderBytes || std::memcmp(frame.data(), kMagic, 4) != 0) return std::nullopt;
  if (get<std::uint16_t>(frame, 4) != kVersion) return std::nullopt;
  PreviewHeader h;
  const auto format = get<std::uint16_t>(frame, 6);
  if (format != 1 && format != 2) return std::nullopt;
  h.format = static_cast<PreviewFormat>(format);
  h.width = get<std::uint32_t>(frame, 8);
  h.height = get<std::uint32_t>(frame, 12);
  h.iteration = get<std::uint64_t>(frame, 16);
  h.residual = get<float>(frame, 24);
  h.exposure = get<float>(frame, 28);
  return h;
}

}  // namespace radbake::wire
