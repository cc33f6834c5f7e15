#include "event_hub.h"

#include <algorithm>

namespace radbake::service {

void EventHub::prune_locked() {
  std::erase_if(subscriptions_, [](const Subscription& s) { return s.subscriber.expired(); });
  // A frame of a kind nobody subscribes to any more is kept only for the default kind: 400
  // subscribers asking for distinct sizes once left 148 MB behind them.
  std::erase_if(latest_frames_, [&](const auto& latest) {
    return !(latest.first == PreviewKind{}) && std::none_of(subscriptions_.begin(), subscriptions_.end(), [&](const Subscription& s) {
      return s.wants_preview && s.kind == latest.first;
    });
  });
}

void EventHub::subscribe(Subscription subscription) {
  std::lock_guard lock(mutex_);
  auto subscriber = subscription.subscriber.lock();
  if (!subscriber) return;
  if (!finished_ && subscription.current_status)
    subscriber->send_text(subscription.current_status);
  else if (latest_status_)
    subscriber->send_text(latest_status_);
  subscription.current_status.reset();
  if (subscription.wants_preview)
    for (const auto& [kind, frame] : latest_frames_)
      if (kind == subscription.kind) {
        subscriber->send_frame(frame);
        subscription.last_frame = std::chrono::steady_clock::now();
      }
  if (finished_) {
    subscriber->finish();
    return;
  }
  prune_locked();
  subscriptions_.push_back(std::move(subscription));
}

void EventHub::publish_status(const std::string& status_json) {
  auto text = std::make_shared<const std::string>("{\"status\":" + status_json + "}");
  std::lock_guard lock(mutex_);
  latest_status_ = text;
  for (const Subscription& s : subscriptions_)
    if (auto subscriber = s.subscriber.lock()) subscriber->send_text(text);
}

void EventHub::publish_progress(const std::string& event_json) {
  std::lock_guard lock(mutex_);
  if (subscriptions_.empty()) return;
  auto text = std::make_shared<const std::string>(event_json);
  for (const Subscription& s : subscriptions_)
    if (auto subscriber = s.subscriber.lock()) subscriber->send_text(text);
}

std::vector<PreviewKind> EventHub::due_previews(std::chrono::steady_clock::time_point now) {
  std::lock_guard lock(mutex_);
  prune_locked();
  std::vector<PreviewKind> kinds;
  for (Subscription& s : subscriptions_)
    if (s.wants_preview && !s.awaiting_frame && (!s.last_frame || now - *s.last_frame >= s.interval)) {
      s.awaiting_frame = true;
      s.last_frame = now;
      if (std::find(kinds.begin(), kinds.end(), s.kind) == kinds.end()) kinds.push_back(s.kind);
    }
  return kinds;
}

void EventHub::publish_frame(const PreviewKind& kind, std::shared_ptr<const std::string> frame, bool force) {
  std::lock_guard lock(mutex_);
  if (finished_) return;
  auto latest = std::find_if(latest_frames_.begin(), latest_frames_.end(), [&](const auto& f) { return f.first == kind; });
  if (latest == latest_frames_.end())
    latest_frames_.emplace_back(kind, frame);
  else
    latest->second = frame;
  for (Subscription& s : subscriptions_) {
    if (!s.wants_preview || !(s.kind == kind) || !(force || s.awaiting_frame)) continue;
    s.awaiting_frame = false;
    if (auto subscriber = s.subscriber.lock()) subscriber->send_frame(frame);
  }
}

void EventHub::finish() {
  std::lock_guard lock(mutex_);
  finished_ = true;
  for (const Subscription& s : subscriptions_)
    if (auto subscriber = s.subscriber.lock()) subscriber->finish();
  subscriptions_.clear();
  prune_locked();
}

void EventHub::forget_frames() {
  std::lock_guard lock(mutex_);
  latest_frames_.clear();
  latest_frames_.shrink_to_fit();
}

std::size_t EventHub::frames_kept() {
  std::lock_guard lock(mutex_);
  prune_locked();
  return latest_frames_.size();
}

bool EventHub::has_subscribers() {
  std::lock_guard lock(mutex_);
  prune_locked();
  return !subscriptions_.empty();
}

}  // namespace radbake::service
