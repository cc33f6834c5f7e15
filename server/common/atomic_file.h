// Files that appear whole or not at all: written under a temporary name in the same directory,
// fsync'd, then renamed over the final name, so a reader (or a restart after a crash) sees the
// old file or the new one, never a torn one. One helper for the engine's outputs and the job
// store alike.
#pragma once

#include <filesystem>
#include <stdexcept>
#include <string_view>

namespace radbake {

// A write that failed, with the errno that says why (ENOSPC, EDQUOT, EFBIG: no room).
class FileWriteError : public std::runtime_error {
 public:
  FileWriteError(std::filesystem::path path, int error);
  const std::filesystem::path& path() const { return path_; }
  int error() const { return error_; }
  bool disk_full() const;

 private:
  std::filesystem::path path_;
  int error_;
};

// Writes `bytes` to `path` atomically (above), through ".tmp-NAME" beside it. Throws
// FileWriteError, the temporary removed.
void write_file_atomically(const std::filesystem::path& path, std::string_view bytes);

// Makes a directory's entries (a rename into it) durable; errors are ignored.
void fsync_directory(const std::filesystem::path& directory) noexcept;

}  // namespace radbake
