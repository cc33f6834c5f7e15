// What both ends of the job API share beyond the schema: the JSON mapping with the options the
// API fixes, and the binary preview frame header (docs/api.md).
#pragma once

#include <cstdint>
#include <optional>
#include <stdexcept>
#include <string>
#include <string_view>

#include <google/protobuf/message.h>

#include "radbake.pb.h"

namespace radbake::wire {

// JSON that does not parse into the message; the message says where (protobuf's own text).
class WireError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

// Canonical proto3 JSON with the schema's field names (snake_case). One line.
std::string to_json(const google::protobuf::Message& message);
// What to do with a field the schema does not know.
enum class UnknownFields {
  refuse,  // what the daemon does with a client's spec: a typo is an error, not silently ignored
  ignore,  // what a client does with the daemon's answers: a newer daemon may add fields
};
void from_json(std::string_view json, google::protobuf::Message& message, UnknownFields unknown = UnknownFields::refuse);

// "QUEUED" -> true for the states a job leaves only by being re-queued.
bool is_finished(v1::JobStatus::State state);
// Results exist: converged, stopped, or cancelled with a partial result.
bool has_results(const v1::JobStatus& status);

constexpr std::size_t kPreviewHeaderBytes = 32;
enum class PreviewFormat : std::uint16_t { png = 1, rgba16f = 2 };

struct PreviewHeader {
  PreviewFormat format = PreviewFormat::png;
  std::uint32_t width = 0, height = 0;
  std::uint64_t iteration = 0;
  float residual = 0;
  float exposure = 1;
};

std::string encode_preview_header(const PreviewHeader& header);
// nullopt when `frame` is shorter than a header, has the wrong magic or an unknown version.
std::optional<PreviewHeader> decode_preview_header(std::string_view frame);

}  // namespace radbake::wire
