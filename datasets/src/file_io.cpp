#include "mirrorcal/datasets/file_io.hpp"

#include "file_io_internal.hpp"

#include <fcntl.h>
#include <signal.h>
#include <sys/stat.h>
#include <unistd.h>
#include <yaml-cpp/yaml.h>

#include <atomic>
#include <cerrno>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <set>

#include "mirrorcal/geometry/error.hpp"

namespace mirrorcal::datasets {

namespace fs = std::filesystem;

namespace internal {
std::string UniqueSuffix() {
  static std::atomic<unsigned> counter{0};
  return std::to_string(static_cast<long>(::getpid())) + "-" + std::to_string(counter++);
}

void RemoveStaleTemporaries(const std::string& dir, const std::string& prefix) {
  std::error_code ec;
  for (fs::directory_iterator it(dir.empty() ? "." : dir, ec), end; !ec && it != end;
       it.increment(ec)) {
    const std::string name = it->path().filename().string();
    if (name.size() <= prefix.size() || name.compare(0, prefix.size(), prefix) != 0) continue;
    // "<pid>-<counter>": only the temporaries of processes that no longer exist.
    char* rest = nullptr;
    const long pid = std::strtol(name.c_str() + prefix.size(), &rest, 10);
    if (pid <= 0 || *rest != '-' || pid == static_cast<long>(::getpid())) continue;
    if (::kill(static_cast<pid_t>(pid), 0) == 0 || errno != ESRCH) continue;
    std::error_code ignored;
    fs::remove_all(it->path(), ignored);
  }
}
}  // namespace internal

namespace {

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

  // A process killed between creating its temporary and the rename leaves it behind: the
  // next writer of the same file removes those of processes that no longer exist.
  const std::string tmp_prefix = "." + target.filename().string() + ".tmp-";
  internal::RemoveStaleTemporaries(dir.string(), tmp_prefix);
  // An existing target keeps its permission bits (a private 0600 file stays private).
  struct stat old_st {};
  const bool keep_mode = ::stat(path.c_str(), &old_st) == 0 && S_ISREG(old_st.st_mode);

  int fd = -1;
  std::string tmp;
  int err = 0;
  for (int attempt = 0; attempt < 100 && fd < 0; ++attempt) {
    tmp = (dir / (tmp_prefix + internal::UniqueSuffix())).string();
    fd = ::open(tmp.c_str(), O_WRONLY | O_CREAT | O_EXCL | O_CLOEXEC, 0666);
    err = errno;
    if (fd < 0 && err != EEXIST) break;
  }
  if (fd < 0)
    throw InputError(path, "<file>",
                     "cannot create a temporary file in " + dir.string() + ": " + SystemError(err));
  TempFile file(fd, tmp);
  if (keep_mode && ::fchmod(file.fd(), old_st.st_mode & 07777) != 0)
    throw InputError(path, "<file>", "cannot keep the file's permissions: " + SystemError(errno));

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
  if (std::rename(file.path().c_str(), path.c_str()) != 0) {
    const int rename_err = errno;  // before anything else can overwrite it
    throw InputError(path, "<file>", "cannot replace the file: " + SystemError(rename_err));
  }
  file.Release();
  SyncDirectory(path, dir);
}

void CheckOutputIsNotInput(const std::string& out, const std::string& flag,
                           const std::vector<std::string>& inputs) {
  std::error_code ec;
  // The output need not exist yet: its directory must, and is what locates it.
  const fs::path out_abs = fs::weakly_canonical(fs::absolute(out, ec), ec);
  if (ec) return;  // the writer reports an impossible path itself
  for (const std::string& in : inputs) {
    std::error_code e2;
    if (fs::exists(out, e2) && fs::equivalent(out, in, e2) && !e2)
      throw InputError("<cli>", flag, "'" + out + "' is the input '" + in + "'; refusing to overwrite it");
    if (!fs::is_directory(in, e2)) continue;
    const fs::path dir = fs::canonical(in, e2);
    if (e2) continue;
    const fs::path rel = out_abs.lexically_relative(dir);
    if (!rel.empty() && *rel.begin() != "..")
      throw InputError("<cli>", flag,
                       "'" + out + "' is inside the input directory '" + in +
                           "'; write the output elsewhere (inputs are never modified)");
  }
}

std::string NotRegularFileReason(const std::string& path) {
  struct stat st {};
  if (::stat(path.c_str(), &st) != 0) {
    const int err = errno;
    if (err == ENOENT) return "does not exist";
    if (err == ENOTDIR) return "does not exist (a component of the path is not a directory)";
    return "cannot be examined: " + SystemError(err);
  }
  if (S_ISREG(st.st_mode)) return "";
  if (S_ISDIR(st.st_mode)) return "is a directory, not a file";
  if (S_ISFIFO(st.st_mode)) return "is a FIFO (named pipe), not a regular file";
  if (S_ISCHR(st.st_mode) || S_ISBLK(st.st_mode)) return "is a device, not a regular file";
  if (S_ISSOCK(st.st_mode)) return "is a socket, not a regular file";
  return "is not a regular file";
}

std::string ReadTextFile(const std::string& path, const std::string& what,
                         std::uint64_t max_bytes) {
  // O_NONBLOCK: opening a FIFO must not wait for a writer; the type is checked on the open
  // descriptor (no window between a check and the open).
  const int fd = ::open(path.c_str(), O_RDONLY | O_CLOEXEC | O_NONBLOCK);
  if (fd < 0) {
    const int err = errno;
    throw InputError(path, "<file>",
                     "cannot open " + what + ": " +
                         (err == ENOENT ? std::string("does not exist") : SystemError(err)));
  }
  struct Closer {
    int fd;
    ~Closer() { ::close(fd); }
  } closer{fd};
  struct stat st {};
  if (::fstat(fd, &st) != 0)
    throw InputError(path, "<file>", "cannot examine " + what + ": " + SystemError(errno));
  if (!S_ISREG(st.st_mode)) {
    const std::string reason = S_ISDIR(st.st_mode)    ? "is a directory"
                               : S_ISFIFO(st.st_mode) ? "is a FIFO (named pipe)"
                               : S_ISCHR(st.st_mode) || S_ISBLK(st.st_mode) ? "is a device"
                                                                           : "is not a regular file";
    throw InputError(path, "<file>", what + " " + reason + "; a regular file is needed");
  }
  const auto size = static_cast<std::uint64_t>(st.st_size);
  if (size > max_bytes)
    throw InputError(path, "<file>",
                     what + " is " + std::to_string(size) + " bytes, more than the limit of " +
                         std::to_string(max_bytes));
  std::string out(static_cast<std::size_t>(size), '\0');
  std::size_t done = 0;
  // Reads to the end of the file (it may have changed since fstat), never past the limit.
  while (true) {
    if (done == out.size()) {
      if (out.size() >= max_bytes + 1) break;
      out.resize(static_cast<std::size_t>(std::min<std::uint64_t>(max_bytes + 1, out.size() + 4096)));
    }
    const ssize_t n = ::read(fd, out.data() + done, out.size() - done);
    if (n < 0 && errno == EINTR) continue;
    if (n < 0) throw InputError(path, "<file>", "cannot read " + what + ": " + SystemError(errno));
    if (n == 0) break;
    done += static_cast<std::size_t>(n);
  }
  if (done > max_bytes)
    throw InputError(path, "<file>",
                     what + " grew past the limit of " + std::to_string(max_bytes) +
                         " bytes while it was read");
  out.resize(done);
  return out;
}

namespace {

struct YamlKeyChecker {
  const std::string& source;
  std::size_t nodes = 0;

  void Check(const YAML::Node& n, const std::string& path, int depth) {
    static constexpr int kMaxDepth = 64;
    static constexpr std::size_t kMaxNodes = 1000000;
    const std::string where = path.empty() ? "<root>" : path;
    if (depth > kMaxDepth)
      throw InputError(source, where, "nested deeper than " + std::to_string(kMaxDepth) + " levels");
    if (++nodes > kMaxNodes)
      throw InputError(source, where,
                       "more than " + std::to_string(kMaxNodes) + " nodes (alias expansion?)");
    if (n.IsSequence()) {
      for (std::size_t i = 0; i < n.size(); ++i)
        Check(n[i], where + "[" + std::to_string(i) + "]", depth + 1);
    } else if (n.IsMap()) {
      std::set<std::string> seen;
      for (const auto& kv : n) {
        if (!kv.first.IsScalar())
          throw InputError(source, where, "a mapping key is not a scalar (a list or mapping as key)");
        const std::string& key = kv.first.Scalar();
        const std::string field = path.empty() ? key : path + "." + key;
        if (!seen.insert(key).second)
          throw InputError(source, field, "duplicate key (given twice in one mapping)");
        Check(kv.second, field, depth + 1);
      }
    }
  }
};

}  // namespace

void CheckYamlKeys(const std::string& yaml, const std::string& source) {
  // The first document, the one the loaders read. Not YAML::LoadAll: yaml-cpp 0.7's loops
  // forever on a stray ',' before the first node (found by fuzz_calibration; fixed upstream in
  // yaml-cpp 0.8, jbeder/yaml-cpp#1319).
  YAML::Node doc;
  try {
    doc = YAML::Load(yaml);
  } catch (const YAML::Exception&) {
    return;  // the caller's parser reports syntax errors with its own field
  }
  YamlKeyChecker checker{source};
  checker.Check(doc, "", 0);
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
