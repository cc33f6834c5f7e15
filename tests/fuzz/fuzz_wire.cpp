// libFuzzer target: what crosses the wire in either direction (issue 19 item 4). Any bytes as a
// job spec, the JSON the daemon reads from a client (unknown fields refused); as an Event, the
// JSON text frame the client's WebSocket handler reads from a daemon (unknown fields ignored);
// and as a binary preview frame's header. Bad input is a WireError or no header, never a crash;
// a spec that parses writes back out to JSON that parses again to the same spec, and a header
// that decodes encodes back to the same 32 bytes.
#include <cstddef>
#include <cstdint>
#include <cstdlib>
#include <cstring>
#include <string_view>

#include <google/protobuf/util/message_differencer.h>

#include "wire.h"

namespace {

void check(bool holds) {
  if (!holds) std::abort();
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  using namespace radbake;
  const std::string_view input(reinterpret_cast<const char*>(data), size);
  try {
    v1::JobSpec spec;
    wire::from_json(input, spec, wire::UnknownFields::refuse);
    v1::JobSpec again;
    wire::from_json(wire::to_json(spec), again, wire::UnknownFields::refuse);
    check(google::protobuf::util::MessageDifferencer::Equals(again, spec));
  } catch (const wire::WireError&) {
  }
  try {
    v1::Event event;
    wire::from_json(input, event, wire::UnknownFields::ignore);
  } catch (const wire::WireError&) {
  }
  if (const auto header = wire::decode_preview_header(input))
    check(std::memcmp(wire::encode_preview_header(*header).data(), input.data(), wire::kPreviewHeaderBytes) == 0);
  return 0;
}
