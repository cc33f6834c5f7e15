#include "job_store.h"

#include <cerrno>
#include <cstring>
#include <fstream>
#include <sstream>
#include <stdexcept>

#include "atomic_file.h"
#include "sha256.h"
#include "wire.h"

namespace radbake::service {
namespace fs = std::filesystem;

namespace {

std::string read_file(const fs::path& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw std::runtime_error(path.string() + ": cannot be read");
  std::ostringstream bytes;
  bytes << in.rdbuf();
  return bytes.str();
}


// Job ids come from the daemon, but a store must never be talked into a path outside itself.
void check_id(const std::string& id) {
  if (id.empty() || id.size() > 64 || id.find_first_not_of("abcdefghijklmnopqrstuvwxyz0123456789-") != std::string::npos)
    throw std::invalid_argument("bad job id '" + id + "'");
}

bool is_disk_full(int error) { return error == ENOSPC || error == EDQUOT || error == EFBIG; }

// "<job>/<file>": what a message may show of a path in the store.
std::string store_name(const fs::path& path) { return (path.parent_path().filename() / path.filename()).string(); }

[[noreturn]] void fail_write(const fs::path& path, int error) {
  throw StoreError(store_name(path) + ": cannot be written: " + std::strerror(error), is_disk_full(error));
}

// Runs a directory operation of std::filesystem, turning its error into a StoreError.
template <typename Operation>
void store_operation(const fs::path& path, Operation operation) {
  std::error_code ec;
  operation(ec);
  if (ec) throw StoreError(store_name(path) + ": " + ec.message(), is_disk_full(ec.value()));
}

}  // namespace

void write_file_atomically(const fs::path& path, std::string_view bytes) {
  try {
    radbake::write_file_atomically(path, bytes);
  } catch (const FileWriteError& e) {
    fail_write(path, e.error());
  }
}

DirectoryJobStore::DirectoryJobStore(fs::path data_dir) : jobs_dir_(std::move(data_dir) / "jobs") {
  std::error_code ec;
  fs::create_directories(jobs_dir_, ec);
  if (ec) throw std::runtime_error(jobs_dir_.string() + ": cannot create: " + ec.message());
}

fs::path DirectoryJobStore::job_dir(const std::string& id) const {
  check_id(id);
  return jobs_dir_ / id;
}

void DirectoryJobStore::create(const v1::StoredJob& job, std::string_view scene_bytes, const v1::JobStatus& status,
                               std::string_view environment_bytes) {
  // Everything is written into a hidden directory first; its rename is the moment the job exists.
  const fs::path final_dir = job_dir(job.id());
  const fs::path tmp_dir = jobs_dir_ / (".new-" + job.id());
  try {
    store_operation(tmp_dir, [&](std::error_code& ec) { fs::remove_all(tmp_dir, ec); });
    store_operation(tmp_dir, [&](std::error_code& ec) { fs::create_directories(tmp_dir, ec); });
    write_file_atomically(tmp_dir / "scene.glb", scene_bytes);
    if (!environment_bytes.empty()) write_file_atomically(tmp_dir / "environment.exr", environment_bytes);
    write_file_atomically(tmp_dir / "spec.json", wire::to_json(job) + "\n");
    write_file_atomically(tmp_dir / "status.json", wire::to_json(status) + "\n");
    store_operation(final_dir, [&](std::error_code& ec) { fs::rename(tmp_dir, final_dir, ec); });
  } catch (const StoreError&) {
    // Nothing of a job that was not created stays behind to fill the disk.
    std::error_code ignored;
    fs::remove_all(tmp_dir, ignored);
    throw;
  }
  fsync_directory(jobs_dir_);
}

void DirectoryJobStore::save_status(const v1::JobStatus& status) {
  write_file_atomically(job_dir(status.id()) / "status.json", wire::to_json(status) + "\n");
}

std::string DirectoryJobStore::read_scene(const std::string& id) const { return read_file(job_dir(id) / "scene.glb"); }

std::optional<fs::path> DirectoryJobStore::environment_file(const std::string& id) const {
  fs::path path = job_dir(id) / "environment.exr";
  std::error_code ec;
  if (!fs::is_regular_file(path, ec)) return std::nullopt;
  return path;
}

std::vector<StoredState> DirectoryJobStore::load_all(std::vector<std::string>& problems) const {
  std::vector<StoredState> jobs;
  for (const fs::directory_entry& entry : fs::directory_iterator(jobs_dir_)) {
    const std::string name = entry.path().filename().string();
    if (!entry.is_directory()) continue;
    if (name.starts_with(".new-")) {
      // A submission that crashed before it was acknowledged: nobody knows its id.
      fs::remove_all(entry.path());
      continue;
    }
    // Each file read on its own, so that a damaged one is named (without the server's path).
    StoredState state;
    std::string damage;
    const auto load = [&](const char* file, google::protobuf::Message& into) {
      std::string bytes;
      try {
        bytes = read_file(entry.path() / file);
      } catch (const std::exception&) {
        damage += std::string(damage.empty() ? "" : "; ") + file + " is missing or unreadable";
        return;
      }
      try {
        wire::from_json(bytes, into);
      } catch (const std::exception& e) {
        damage += std::string(damage.empty() ? "" : "; ") + file + " does not parse (" + e.what() + ")";
      }
    };
    load("spec.json", state.job);
    load("status.json", state.status);
    if (damage.empty() && (state.job.id() != name || state.status.id() != name)) damage = "the ids in spec.json and status.json are not the directory's";
    if (damage.empty()) {
      fs::remove_all(entry.path() / "results.tmp");  // results of a bake that did not finish writing
      jobs.push_back(std::move(state));
      continue;
    }
    // Kept, never deleted, and reported as what it is: the results it holds may be intact.
    problems.push_back(entry.path().string() + ": corrupt: " + damage);
    state.corrupt = true;
    state.job.set_id(name);
    v1::JobStatus corrupt;
    corrupt.set_id(name);
    corrupt.set_state(v1::JobStatus::CORRUPT);
    *corrupt.mutable_spec() = state.job.spec();
    corrupt.set_created_at(state.job.created_at());
    corrupt.mutable_error()->set_code("corrupt");
    corrupt.mutable_error()->set_message("the job's directory is damaged: " + damage + "; its results are served where they are intact");
    state.status = std::move(corrupt);
    jobs.push_back(std::move(state));
  }
  return jobs;
}

fs::path DirectoryJobStore::begin_results(const std::string& id) {
  const fs::path tmp = job_dir(id) / "results.tmp";
  store_operation(tmp, [&](std::error_code& ec) { fs::remove_all(tmp, ec); });
  store_operation(tmp, [&](std::error_code& ec) { fs::create_directories(tmp, ec); });
  return tmp;
}

void DirectoryJobStore::discard_results(const std::string& id) noexcept {
  std::error_code ignored;
  fs::remove_all(jobs_dir_ / id / "results.tmp", ignored);
}

void DirectoryJobStore::forget(const std::string& id) noexcept {
  std::error_code ignored;
  fs::remove_all(job_dir(id), ignored);
  std::lock_guard lock(checked_mutex_);
  const std::string dir = (job_dir(id) / "").string();
  std::erase_if(checked_, [&](const auto& entry) { return entry.first.starts_with(dir); });
}

bool DirectoryJobStore::out_of_space() const noexcept {
  std::error_code ec;
  const fs::space_info space = fs::space(jobs_dir_, ec);
  return !ec && space.available < 64 * 1024;
}

namespace {

// results/digests.txt: "<size> <sha256> <name>" per result file as written, so that a file
// truncated, replaced or corrupted later is found before it is served. Results committed before
// it existed have sizes.txt ("<size> <name>"), checked by size, or nothing, served unchecked.
constexpr const char* kDigestsFile = "digests.txt";
constexpr const char* kSizesFile = "sizes.txt";

}  // namespace

void DirectoryJobStore::commit_results(const std::string& id) {
  const fs::path dir = job_dir(id);
  std::string digests;
  std::map<std::string, Checked> hashed;  // by name: each file as it was when hashed
  for (const fs::directory_entry& entry : fs::directory_iterator(dir / "results.tmp"))
    if (entry.is_regular_file()) {
      const Checked before{entry.file_size(), fs::last_write_time(entry.path())};
      digests += std::to_string(before.size) + " " + sha256_file_hex(entry.path()) + " " + entry.path().filename().string() + "\n";
      hashed[entry.path().filename().string()] = before;
    }
  write_file_atomically(dir / "results.tmp" / kDigestsFile, digests);
  // rename() cannot replace a non-empty directory: move the old one aside first.
  if (fs::exists(dir / "results")) {
    store_operation(dir / "results.old", [&](std::error_code& ec) { fs::remove_all(dir / "results.old", ec); });
    store_operation(dir / "results", [&](std::error_code& ec) { fs::rename(dir / "results", dir / "results.old", ec); });
  }
  store_operation(dir / "results", [&](std::error_code& ec) { fs::rename(dir / "results.tmp", dir / "results", ec); });
  std::error_code ignored;
  fs::remove_all(dir / "results.old", ignored);
  fsync_directory(dir);
  // Just hashed: result_file need not read them again (the farm's upload reads each at once).
  // Only a file unchanged since its hash counts (a rename keeps the time of last write).
  std::lock_guard lock(checked_mutex_);
  for (const auto& [name, before] : hashed) {
    const fs::path file = dir / "results" / name;
    std::error_code ec;
    const std::uintmax_t size = fs::file_size(file, ec);
    const fs::file_time_type modified = ec ? fs::file_time_type{} : fs::last_write_time(file, ec);
    if (!ec && size == before.size && modified == before.modified) checked_[file.string()] = before;
  }
}

std::optional<fs::path> DirectoryJobStore::result_file(const std::string& id, const std::string& name) const {
  const fs::path file = job_dir(id) / "results" / name;
  std::error_code ec;
  if (!fs::is_regular_file(file, ec)) return std::nullopt;
  // What the commit recorded of this file: its size and, since digests.txt, its SHA-256.
  std::uintmax_t size = 0;
  std::string digest, listed;
  bool found = false;
  if (std::ifstream digests(job_dir(id) / "results" / kDigestsFile); digests) {
    while (!found && digests >> size >> digest >> listed) found = listed == name;
  } else if (std::ifstream sizes(job_dir(id) / "results" / kSizesFile); sizes) {
    while (!found && sizes >> size >> listed) found = listed == name;
  }
  if (!found) return file;
  const auto damaged = [&](const std::string& what) {
    return StoreError(id + "/" + name + ": " + what + " when it was written: the file is damaged", false);
  };
  const std::uintmax_t now = fs::file_size(file, ec);
  if (ec || now != size) throw damaged((ec ? ec.message() : std::to_string(now) + " bytes on disk") + ", " + std::to_string(size));
  if (digest.empty()) return file;
  const fs::file_time_type modified = fs::last_write_time(file, ec);
  {
    std::lock_guard lock(checked_mutex_);
    const auto known = checked_.find(file.string());
    if (!ec && known != checked_.end() && known->second.size == now && known->second.modified == modified) return file;
  }
  std::string actual;
  try {
    actual = sha256_file_hex(file);
  } catch (const std::exception& e) {
    throw StoreError(id + "/" + name + ": " + e.what(), false);
  }
  if (actual != digest) throw damaged("its SHA-256 is " + actual.substr(0, 12) + "..., " + digest.substr(0, 12) + "...");
  std::lock_guard lock(checked_mutex_);
  checked_[file.string()] = {now, modified};
  return file;
}

void DirectoryJobStore::save_layout(const std::string& id, const std::string& glb) { write_file_atomically(job_dir(id) / "layout.glb", glb); }

std::optional<fs::path> DirectoryJobStore::layout_file(const std::string& id) const {
  const fs::path file = job_dir(id) / "layout.glb";
  std::error_code ec;
  if (!fs::is_regular_file(file, ec)) return std::nullopt;
  return file;
}

void DirectoryJobStore::save_checkpoint(const std::string& id, const std::string& bytes) {
  write_file_atomically(job_dir(id) / "checkpoint.bin", bytes);
}

std::string DirectoryJobStore::read_checkpoint(const std::string& id) const {
  const fs::path file = job_dir(id) / "checkpoint.bin";
  std::error_code ec;
  if (!fs::is_regular_file(file, ec)) return {};
  try {
    return read_file(file);
  } catch (const std::exception&) {
    return {};  // unreadable: the bake starts afresh
  }
}

void DirectoryJobStore::discard_checkpoint(const std::string& id) noexcept {
  std::error_code ignored;
  fs::remove(jobs_dir_ / id / "checkpoint.bin", ignored);
}

}  // namespace radbake::service
