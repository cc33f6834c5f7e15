// One connection to a job's WebSocket event stream (docs/api.md, "GET /v1/jobs/{id}/events").
#pragma once

#include <functional>
#include <optional>
#include <string>
#include <string_view>

#include "radbake.pb.h"
#include "retry.h"
#include "server_url.h"

namespace radbake::client {

// Why a connection to the stream ended.
struct StreamEnd {
  bool saw_event = false;  // at least one event arrived, so the connection itself worked
  std::string why;         // for messages: "closed by the server (1000)", "connect failed: Connection refused"
  std::optional<Clock::duration> retry_after;  // when the upgrade was refused with 429/503 and Retry-After
};

// Called for every Event; returns false to close the stream from this side.
using EventHandler = std::function<bool(const v1::Event&)>;

// Connects to ws://.../v1/jobs/{job_id}/events?preview=none and hands each text frame, parsed as
// an Event, to `on_event` until the server closes the stream, the connection drops, or on_event
// returns false. Binary frames (previews) are skipped. Never throws for a network failure: that
// is a StreamEnd for the caller to reconnect after. Throws ClientError(kExitRefused) when the
// server refuses the upgrade with a 4xx other than 429 (an unknown job is 404).
StreamEnd stream_events(const ServerUrl& server, std::string_view job_id, const EventHandler& on_event);

}  // namespace radbake::client
