// The queue of jobs waiting for a GPU context: priority first, then submission order.
// An interface, so that a farm can put it on a shared work queue; the daemon's own is in memory
// (the job store makes it durable: a restart re-queues from the job directories).
#pragma once

#include <condition_variable>
#include <cstdint>
#include <mutex>
#include <optional>
#include <set>
#include <string>

namespace radbake::service {

struct QueuedJob {
  std::string id;
  int priority = 0;
  std::uint64_t sequence = 0;  // lower was submitted first
};

class JobQueue {
 public:
  virtual ~JobQueue() = default;
  virtual void push(const QueuedJob& job) = 0;
  // Blocks until a job is available or the queue is closed (then nullopt).
  virtual std::optional<QueuedJob> pop() = 0;
  virtual bool remove(const std::string& id) = 0;
  virtual std::size_t size() const = 0;
  // 1-based place in the order pop() would take, 0 if not queued.
  virtual std::size_t position(const std::string& id) const = 0;
  // Wakes every pop() with nullopt; later pushes are kept but not popped.
  virtual void close() = 0;
};

class PriorityJobQueue final : public JobQueue {
 public:
  void push(const QueuedJob& job) override;
  std::optional<QueuedJob> pop() override;
  bool remove(const std::string& id) override;
  std::size_t size() const override;
  std::size_t position(const std::string& id) const override;
  void close() override;

 private:
  struct Order {
    bool operator()(const QueuedJob& a, const QueuedJob& b) const {
      if (a.priority != b.priority) return a.priority > b.priority;
      return a.sequence < b.sequence;
    }
  };
  mutable std::mutex mutex_;
  std::condition_variable available_;
  std::set<QueuedJob, Order> jobs_;
  bool closed_ = false;
};

}  // namespace radbake::service
