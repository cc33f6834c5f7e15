// Fan-out of one job's events to its WebSocket subscribers. The bake thread publishes and never
// waits: each subscriber queues what it is given on its own strand and writes at its own pace.
// The hub keeps the latest status and the latest preview of each kind some subscriber holds
// (and of the default kind, which a finished job's late subscribers get), so a late subscriber
// starts from the current state; a kind's frame goes with its last subscriber.
#pragma once

#include <chrono>
#include <memory>
#include <mutex>
#include <optional>
#include <string>
#include <vector>

#include "bake_session.h"

namespace radbake::service {

struct PreviewKind {
  PreviewEncoding encoding = PreviewEncoding::png;
  int max_size = 256;
  bool operator==(const PreviewKind&) const = default;
};

class Subscriber {
 public:
  virtual ~Subscriber() = default;
  // Each may be called from any thread; none may block.
  virtual void send_text(std::shared_ptr<const std::string> json) = 0;
  virtual void send_frame(std::shared_ptr<const std::string> frame) = 0;
  // The stream is over: send what is queued, then close normally.
  virtual void finish() = 0;
};

struct Subscription {
  std::weak_ptr<Subscriber> subscriber;
  bool wants_preview = true;
  PreviewKind kind;
  std::chrono::steady_clock::duration interval{std::chrono::milliseconds(500)};
  std::optional<std::chrono::steady_clock::time_point> last_frame;  // none: never sent a frame, one is due at once
  bool awaiting_frame = false;  // due_previews() promised it the next frame of its kind
  // The job's status as of subscribing (with live progress); the hub's own copy changes only
  // with the state. Ignored once the job has finished: the final status is newer.
  std::shared_ptr<const std::string> current_status;
};

class EventHub {
 public:
  // Sends the current status and the latest preview of the subscriber's kind (if any) first;
  // a finished job's subscriber then gets finish() at once.
  void subscribe(Subscription subscription);

  void publish_status(const std::string& status_json);
  void publish_progress(const std::string& event_json);
  // Preview kinds some subscriber is due a frame of (empty: no snapshot needed now). The due
  // subscribers are promised the next frame of their kind, so a frame being encoded is not
  // asked for again.
  std::vector<PreviewKind> due_previews(std::chrono::steady_clock::time_point now);
  // Goes to the subscribers promised one; `force`: to every subscriber of `kind` (the final
  // frame). Either way it becomes the latest frame late subscribers get.
  void publish_frame(const PreviewKind& kind, std::shared_ptr<const std::string> frame, bool force);
  // Ends every stream after the final status; later subscribers get the final state and finish.
  void finish();
  // Drops the frames kept for late subscribers (a job finished long ago: its preview.png is served
  // as a result); they get the final status alone.
  void forget_frames();
  // Lets a publisher skip building events nobody would receive.
  bool has_subscribers();
  // Latest frames held, one per kind (for tests and the metrics of memory held).
  std::size_t frames_kept();

 private:
  void prune_locked();
  mutable std::mutex mutex_;
  std::vector<Subscription> subscriptions_;
  std::shared_ptr<const std::string> latest_status_;
  std::vector<std::pair<PreviewKind, std::shared_ptr<const std::string>>> latest_frames_;
  bool finished_ = false;
};

}  // namespace radbake::service
