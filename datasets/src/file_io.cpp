#include "mirrorcal/datasets/file_io.hpp"

#include "file_io_internal.hpp"

#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>

#include <atomic>
#include <cerrno>
#include <cstdio>
#include <cstring>
#include <filesystem>

#include "mirrorcal/geometry/error.hpp"

namespace mirrorcal::datasets {

namespace internal {
std::string UniqueSuffix() {
  static std::atomic<unsigned> counter{0};
  return std::to_string(static_cast<long>(::getpid())) + "-" + std::to_string(counter++);
}
}  // namespace internal

namespace {

namespace fs = std::filesystem;

std::string SystemError(int err) { return std::strerror(err); }

// Closes the descriptor and removes the temporary file unless released (every error path).
class TempFile {
 public:
  TempFile(int fd, std::string path) : fd_(fd), path_(std::move(path)) {}
  TempFile(const TempFile&) = delete;
  TempFile& operator=(const TempFile&) = delete;
  ~TempFile() {
    if (fd_ >= 0) ::close(fd_);
    if (!path_.empty()) ::unlink(path_.c_str());
  }
  int fd() const { return fd_; }
  const std::string& path() const { return path_; }
  // close(2) reports deferred write errors (e.g. on NFS): checked, unlike the destructor's.
  int Close() {
    const int rc = ::close(fd_);
    fd_ = -1;
    return rc;
  }
  void Release() { path_.clear(); }

 private:
  int fd_;
  std::string path_;
};

void SyncDirectory(const std::string& path, const fs::path& dir) {
  const int fd = ::open(dir.c_str(), O_RDONLY | O_DIRECTORY | O_CLOEXEC);
  if (fd < 0)
    throw InputError(path, "<file>",
                     "written, but cannot open its directory to sync it: " + SystemError(errno));
  const int rc = ::fsync(fd);
  const int err = errno;
  ::close(fd);
  // A file system that cannot sync directories (EINVAL: some FUSE and network file systems)
  // offers no stronger guarantee than the rename itself.
  if (rc != 0 && err != EINVAL && err != ENOTSUP)
    throw InputError(path, "<file>", "written, but syncing its directory failed: " + SystemError(err));
}

}  // namespace

void WriteFileAtomically(const std::string& path, const std::string& bytes) {
  const fs::path target(path);
  if (target.filename().empty() || target.filename() == "." || target.filename() == "..")
    throw InputError(path, "<file>", "is not a file name");
  const fs::path dir = target.has_parent_path() ? target.parent_path() : fs::path(".");
  std::error_code ec;
  if (!fs::is_directory(dir, ec))
    throw InputError(path, "<file>", "the directory " + dir.string() + " does not exist");

  int fd = -1;
  std::string tmp;
  int err = 0;
  for (int attempt = 0; attempt < 100 && fd < 0; ++attempt) {
    tmp = (dir / ("." + target.filename().string() + ".tmp-" + internal::UniqueSuffix()))
              .string();
    fd = ::open(tmp.c_str(), O_WRONLY | O_CREAT | O_EXCL | O_CLOEXEC, 0666);
    err = errno;
    if (fd < 0 && err != EEXIST) break;
  }
  if (fd < 0)
    throw InputError(path, "<file>",
                     "cannot create a temporary file in " + dir.string() + ": " + SystemError(err));
  TempFile file(fd, tmp);

  const char* p = bytes.data();
  std::size_t left = bytes.size();
  while (left > 0) {
    const ssize_t n = ::write(file.fd(), p, left);
    if (n < 0 && errno == EINTR) continue;
    if (n < 0)
      throw InputError(path, "<file>", "cannot write the temporary file: " + SystemError(errno));
    p += n;
    left -= static_cast<std::size_t>(n);
  }
  if (::fsync(file.fd()) != 0)
    throw InputError(path, "<file>", "cannot sync the temporary file: " + SystemError(errno));
  if (file.Close() != 0)
    throw InputError(path, "<file>", "cannot close the temporary file: " + SystemError(errno));
  if (std::rename(file.path().c_str(), path.c_str()) != 0)
    throw InputError(path, "<file>", "cannot replace the file: " + SystemError(errno));
  file.Release();
  SyncDirectory(path, dir);
}

std::string JsonEscape(const std::string& text) {
  static const char* const kHex = "0123456789abcdef";
  std::string out;
  out.reserve(text.size());
  for (const char ch : text) {
    const auto u = static_cast<unsigned char>(ch);
    switch (ch) {
      case '"': out += "\\\""; break;
      case '\\': out += "\\\\"; break;
      case '\b': out += "\\b"; break;
      case '\f': out += "\\f"; break;
      case '\n': out += "\\n"; break;
      case '\r': out += "\\r"; break;
      case '\t': out += "\\t"; break;
      default:
        if (u < 0x20) {
          out += "\\u00";
          out += kHex[u >> 4];
          out += kHex[u & 0xf];
        } else {
          out += ch;
        }
    }
  }
  return out;
}

std::string JsonString(const std::string& text) { return "\"" + JsonEscape(text) + "\""; }

}  // namespace mirrorcal::datasets
