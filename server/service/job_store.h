// Where jobs live between restarts. An interface, so that a farm can keep jobs in a shared store;
// the daemon's own keeps one directory per job under --data-dir (docs/api.md, "The data directory").
#pragma once

#include <cstdint>
#include <filesystem>
#include <map>
#include <mutex>
#include <optional>
#include <stdexcept>
#include <string>
#include <string_view>
#include <vector>

#include "radbake.pb.h"

namespace radbake::service {

// A write to the store failed. `disk_full`: for want of space (ENOSPC, EDQUOT, EFBIG), which
// the daemon answers with 507 / error code disk_full rather than as a fault of the job. The
// message names the file relative to the data directory, never the server's own path.
class StoreError : public std::runtime_error {
 public:
  StoreError(const std::string& what, bool disk_full) : std::runtime_error(what), disk_full_(disk_full) {}
  bool disk_full() const { return disk_full_; }

 private:
  bool disk_full_;
};

struct StoredState {
  v1::StoredJob job;
  v1::JobStatus status;
  bool corrupt = false;  // spec.json or status.json did not parse: status is CORRUPT, made up
};

class JobStore {
 public:
  virtual ~JobStore() = default;
  // All or nothing: the job exists afterwards with its scene, spec and status (and its uploaded
  // sky map, where `environment_bytes` is not empty), or not at all.
  virtual void create(const v1::StoredJob& job, std::string_view scene_bytes, const v1::JobStatus& status,
                      std::string_view environment_bytes) = 0;
  virtual void save_status(const v1::JobStatus& status) = 0;
  virtual std::string read_scene(const std::string& id) const = 0;
  // The job's uploaded environment.map (an EXR), or nullopt when it has none.
  virtual std::optional<std::filesystem::path> environment_file(const std::string& id) const = 0;
  // Every job that was completely created, in no particular order. Jobs whose files do not parse
  // are skipped with a warning in `problems`, never deleted.
  virtual std::vector<StoredState> load_all(std::vector<std::string>& problems) const = 0;
  // A fresh, empty directory to write a job's results into; commit_results makes it the served
  // one in one rename, replacing any earlier results.
  virtual std::filesystem::path begin_results(const std::string& id) = 0;
  virtual void commit_results(const std::string& id) = 0;
  // The file of a committed result, or nullopt. Throws StoreError when the file is no longer what
  // was committed (its size or its SHA-256 differ): a damaged result is never served.
  virtual std::optional<std::filesystem::path> result_file(const std::string& id, const std::string& name) const = 0;
  // The bake's layout (geometry and lightmap UVs, engine/bake.h layout_glb), written when the bake
  // has built its atlas, so that a viewer can show previews on the scene while it runs.
  virtual void save_layout(const std::string& id, const std::string& glb) = 0;
  virtual std::optional<std::filesystem::path> layout_file(const std::string& id) const = 0;
  // The bake's last checkpoint (engine/bake_session.h), replaced whole each time; removed when
  // the job finishes. read_checkpoint: empty when there is none (or it cannot be read).
  virtual void save_checkpoint(const std::string& id, const std::string& bytes) = 0;
  virtual std::string read_checkpoint(const std::string& id) const = 0;
  virtual void discard_checkpoint(const std::string& id) noexcept = 0;
  // Removes results begun and not committed (a write that failed), to give the space back.
  virtual void discard_results(const std::string& id) noexcept = 0;
  // The store's disk has (almost) no space left: what made a write fail that gave no errno.
  virtual bool out_of_space() const noexcept = 0;
  // Removes everything of the job. A farm's daemon keeps only a working copy of the jobs it
  // bakes (the farm holds the job): a new attempt starts from what the farm has.
  virtual void forget(const std::string& id) noexcept = 0;
};

class DirectoryJobStore final : public JobStore {
 public:
  explicit DirectoryJobStore(std::filesystem::path data_dir);

  void create(const v1::StoredJob& job, std::string_view scene_bytes, const v1::JobStatus& status,
              std::string_view environment_bytes) override;
  void save_status(const v1::JobStatus& status) override;
  std::string read_scene(const std::string& id) const override;
  std::optional<std::filesystem::path> environment_file(const std::string& id) const override;
  std::vector<StoredState> load_all(std::vector<std::string>& problems) const override;
  std::filesystem::path begin_results(const std::string& id) override;
  void commit_results(const std::string& id) override;
  std::optional<std::filesystem::path> result_file(const std::string& id, const std::string& name) const override;
  void save_layout(const std::string& id, const std::string& glb) override;
  std::optional<std::filesystem::path> layout_file(const std::string& id) const override;
  void save_checkpoint(const std::string& id, const std::string& bytes) override;
  std::string read_checkpoint(const std::string& id) const override;
  void discard_checkpoint(const std::string& id) noexcept override;
  void discard_results(const std::string& id) noexcept override;
  bool out_of_space() const noexcept override;
  void forget(const std::string& id) noexcept override;

 private:
  std::filesystem::path job_dir(const std::string& id) const;
  std::filesystem::path jobs_dir_;
  // Result files whose digest matched, as (size, modification time) when checked: hashed again
  // only when either changes, so a large file served often is read once per daemon, not per GET.
  struct Checked {
    std::uintmax_t size = 0;
    std::filesystem::file_time_type modified;
  };
  mutable std::mutex checked_mutex_;
  mutable std::map<std::string, Checked> checked_;
};

// Writes `bytes` to `path` through a temporary file in the same directory, fsync'd, then renamed:
// a reader (or a restart after a crash) sees the old file or the new one, never a torn one.
// Throws StoreError (the temporary file removed) when any step fails.
void write_file_atomically(const std::filesystem::path& path, std::string_view bytes);

}  // namespace radbake::service
