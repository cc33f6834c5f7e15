#include "atomic_file.h"

#include <fcntl.h>
#include <unistd.h>

#include <cerrno>
#include <cstring>

namespace radbake {
namespace fs = std::filesystem;

FileWriteError::FileWriteError(fs::path path, int error)
    : std::runtime_error(path.string() + ": cannot be written: " + std::strerror(error)), path_(std::move(path)), error_(error) {}

bool FileWriteError::disk_full() const { return error_ == ENOSPC || error_ == EDQUOT || error_ == EFBIG; }

namespace {

fs::path temporary_path_for(const fs::path& path) { return path.parent_path() / (".tmp-" + path.filename().string()); }

[[noreturn]] void give_up(const fs::path& temporary, const fs::path& path, int error) {
  ::unlink(temporary.c_str());
  throw FileWriteError(path, error);
}

// fsync (some file systems report a lack of space only here), close, rename.
void finish(int fd, const fs::path& temporary, const fs::path& path) {
  if (::fsync(fd) != 0 && errno != EINVAL) {
    const int error = errno;
    ::close(fd);
    give_up(temporary, path, error);
  }
  if (::close(fd) != 0) give_up(temporary, path, errno);
  if (::rename(temporary.c_str(), path.c_str()) != 0) give_up(temporary, path, errno);
}

}  // namespace

void write_file_atomically(const fs::path& path, std::string_view bytes) {
  const fs::path tmp = temporary_path_for(path);
  const int fd = ::open(tmp.c_str(), O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, 0644);
  if (fd < 0) throw FileWriteError(path, errno);
  for (std::size_t written = 0; written < bytes.size();) {
    const ssize_t n = ::write(fd, bytes.data() + written, bytes.size() - written);
    if (n < 0 && errno == EINTR) continue;
    if (n < 0) {
      const int error = errno;
      ::close(fd);
      give_up(tmp, path, error);
    }
    written += static_cast<std::size_t>(n);
  }
  finish(fd, tmp, path);
}

void fsync_directory(const fs::path& directory) noexcept {
  const int fd = ::open(directory.c_str(), O_RDONLY | O_DIRECTORY | O_CLOEXEC);
  if (fd < 0) return;
  ::fsync(fd);
  ::close(fd);
}

}  // namespace radbake
