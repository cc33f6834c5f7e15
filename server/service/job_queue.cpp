#include "job_queue.h"

#include <algorithm>

namespace radbake::service {

void PriorityJobQueue::push(const QueuedJob& job) {
  {
    std::lock_guard lock(mutex_);
    jobs_.insert(job);
  }
  available_.notify_one();
}

std::optional<QueuedJob> PriorityJobQueue::pop() {
  std::unique_lock lock(mutex_);
  available_.wait(lock, [&] { return closed_ || !jobs_.empty(); });
  if (closed_) return std::nullopt;
  QueuedJob job = *jobs_.begin();
  jobs_.erase(jobs_.begin());
  return job;
}

bool PriorityJobQueue::remove(const std::string& id) {
  std::lock_guard lock(mutex_);
  const auto it = std::find_if(jobs_.begin(), jobs_.end(), [&](const QueuedJob& j) { return j.id == id; });
  if (it == jobs_.end()) return false;
  jobs_.erase(it);
  return true;
}

std::size_t PriorityJobQueue::size() const {
  std::lock_guard lock(mutex_);
  return jobs_.size();
}

std::size_t PriorityJobQueue::position(const std::string& id) const {
  std::lock_guard lock(mutex_);
  std::size_t place = 1;
  for (const QueuedJob& j : jobs_) {
    if (j.id == id) return place;
    ++place;
  }
  return 0;
}

void PriorityJobQueue::close() {
  {
    std::lock_guard lock(mutex_);
    closed_ = true;
  }
  available_.notify_all();
}

}  // namespace radbake::service
