#include "common.hpp"

#include <fcntl.h>
#include <sys/mman.h>
#include <sys/stat.h>
#include <unistd.h>

#include <algorithm>
#include <cctype>
#include <cerrno>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <limits>
#include <system_error>
#include <type_traits>

#include "mirrorcal/geometry/error.hpp"

namespace mirrorcal::datasets::internal {

namespace fs = std::filesystem;

void Fail(const std::string& source, const std::string& field, const std::string& msg) {
  throw InputError(source, field, msg);
}

std::string Indexed(const std::string& base, std::size_t i) {
  return base + "[" + std::to_string(i) + "]";
}

std::string Lower(std::string s) {
  for (char& c : s) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
  return s;
}

std::string FormatDouble(double v) {
  char buf[64];
  std::snprintf(buf, sizeof(buf), "%.17g", v);
  return buf;
}

std::vector<std::string> SplitWs(std::string_view line) {
  std::vector<std::string> out;
  std::size_t i = 0;
  while (true) {
    while (i < line.size() && std::isspace(static_cast<unsigned char>(line[i]))) ++i;
    if (i == line.size()) return out;
    const std::size_t start = i;
    while (i < line.size() && !std::isspace(static_cast<unsigned char>(line[i]))) ++i;
    out.emplace_back(line.substr(start, i - start));
  }
}

long ParseLong(const std::string& s, const std::string& source, const std::string& field) {
  char* end = nullptr;
  errno = 0;
  const long v = std::strtol(s.c_str(), &end, 10);
  if (s.empty() || *end != '\0' || errno != 0) Fail(source, field, "'" + s + "' is not an integer");
  return v;
}

double ParseDouble(const std::string& s, const std::string& source, const std::string& field) {
  char* end = nullptr;
  const double v = std::strtod(s.c_str(), &end);
  if (s.empty() || *end != '\0') Fail(source, field, "'" + s + "' is not a number");
  return v;
}

// ---- files -----------------------------------------------------------------------------------

FileReader::FileReader(const std::string& path) : path_(path) {
  // O_NONBLOCK: a FIFO put in place after the caller's check must not block the open.
  fd_ = ::open(path.c_str(), O_RDONLY | O_CLOEXEC | O_NONBLOCK);
  if (fd_ < 0)
    Fail(path, "<file>", "cannot open file for reading: " + std::string(std::strerror(errno)));
  struct stat st {};
  if (::fstat(fd_, &st) != 0 || !S_ISREG(st.st_mode)) {
    ::close(fd_);
    Fail(path, "<file>", "not a regular file");
  }
  size_ = static_cast<std::uint64_t>(st.st_size);
}

FileReader::~FileReader() { ::close(fd_); }

bool FileReader::Refill() {
  if (begin_ < end_) return true;
  if (buf_.empty()) buf_.resize(kChunkBytes);
  begin_ = end_ = 0;
  while (true) {
    const ssize_t got = ::read(fd_, buf_.data(), buf_.size());
    if (got > 0) {
      end_ = static_cast<std::size_t>(got);
      return true;
    }
    if (got == 0) return false;
    if (errno != EINTR) Fail(path_, "<file>", "read error: " + std::string(std::strerror(errno)));
  }
}

bool FileReader::NextLine(std::string* line) {
  line->clear();
  bool any = false;
  while (Refill()) {
    any = true;
    const char* b = buf_.data() + begin_;
    const auto* nl = static_cast<const char*>(std::memchr(b, '\n', end_ - begin_));
    const std::size_t n = nl ? static_cast<std::size_t>(nl - b) : end_ - begin_;
    line->append(b, n);
    const std::size_t used = nl ? n + 1 : n;
    begin_ += used;
    consumed_ += used;
    if (nl) break;
  }
  if (!line->empty() && line->back() == '\r') line->pop_back();
  return any;
}

std::size_t FileReader::Read(char* dst, std::size_t n) {
  std::size_t done = std::min(n, end_ - begin_);
  if (done > 0) std::memcpy(dst, buf_.data() + begin_, done);
  begin_ += done;
  // Large requests go straight from the kernel into dst.
  while (done < n) {
    const ssize_t got = ::read(fd_, dst + done, n - done);
    if (got == 0) break;
    if (got < 0) {
      if (errno == EINTR) continue;
      Fail(path_, "<file>", "read error: " + std::string(std::strerror(errno)));
    }
    done += static_cast<std::size_t>(got);
  }
  consumed_ += done;
  return done;
}

std::string FileReader::ReadRest() {
  std::string out(static_cast<std::size_t>(remaining()), '\0');
  out.resize(Read(out.data(), out.size()));
  // A file that grew since it was opened is read to its end.
  char chunk[4096];
  for (std::size_t got; (got = Read(chunk, sizeof(chunk))) > 0;) out.append(chunk, got);
  return out;
}

// ---- records -------------------------------------------------------------------------------

int ScalarSize(Scalar s) {
  switch (s) {
    case Scalar::kI8:
    case Scalar::kU8:
      return 1;
    case Scalar::kI16:
    case Scalar::kU16:
      return 2;
    case Scalar::kI32:
    case Scalar::kU32:
    case Scalar::kF32:
      return 4;
    default:
      return 8;
  }
}

bool IsFloat(Scalar s) { return s == Scalar::kF32 || s == Scalar::kF64; }

int FindColumn(const std::vector<Column>& cols, const std::string& name) {
  for (std::size_t i = 0; i < cols.size(); ++i) {
    if (cols[i].name == name) return static_cast<int>(i);
  }
  return -1;
}

namespace {

template <typename T>
double Load(const char* p) {
  T v;
  std::memcpy(&v, p, sizeof(T));
  return static_cast<double>(v);
}

// A 3 x n matrix whose memory is advised to be backed by 2 MiB pages and faulted in with one
// call. The first touch of fresh memory costs a page fault per 4 KiB page, which on a virtual
// machine (about 15-20 us per fault measured here) costs far more than decoding the points
// written into it: huge pages make 512 times fewer faults, and populating the unaligned ends
// up front (MADV_POPULATE_WRITE, Linux 5.14) costs about half of faulting them one by one.
// Both are hints: without the kernel's support nothing changes.
Points3 NewPoints(std::size_t n) {
  Points3 P(3, static_cast<Eigen::Index>(n));
  constexpr std::size_t kMinBytes = std::size_t{4} << 20;  // smaller buffers: not worth a call
  const std::size_t bytes = 3 * n * sizeof(double);
  if (bytes < kMinBytes) return P;
  const auto begin = reinterpret_cast<std::uintptr_t>(P.data());
  const std::uintptr_t end = begin + bytes;
#ifdef MADV_HUGEPAGE
  constexpr std::uintptr_t kHuge = std::uintptr_t{1} << 21;
  const std::uintptr_t b = (begin + kHuge - 1) & ~(kHuge - 1), e = end & ~(kHuge - 1);
  if (e > b) ::madvise(reinterpret_cast<void*>(b), e - b, MADV_HUGEPAGE);
#endif
#ifdef MADV_POPULATE_WRITE
  const auto page = static_cast<std::uintptr_t>(::sysconf(_SC_PAGESIZE));
  const std::uintptr_t pb = begin & ~(page - 1), pe = (end + page - 1) & ~(page - 1);
  ::madvise(reinterpret_cast<void*>(pb), pe - pb, MADV_POPULATE_WRITE);
#endif
  return P;
}

// Row k of the 3 x rows output `o` from the field at `offset` of each record of `stride` bytes.
template <typename T>
void DecodeField(const char* base, std::size_t stride, std::size_t offset, std::size_t rows, int k,
                 double* o) {
  const char* p = base + offset;
  o += k;
  for (std::size_t r = 0; r < rows; ++r, p += stride, o += 3) *o = Load<T>(p);
}

void DecodeField(Scalar s, const char* base, std::size_t stride, std::size_t offset,
                 std::size_t rows, int k, double* o) {
  switch (s) {
    case Scalar::kI8:
      return DecodeField<std::int8_t>(base, stride, offset, rows, k, o);
    case Scalar::kU8:
      return DecodeField<std::uint8_t>(base, stride, offset, rows, k, o);
    case Scalar::kI16:
      return DecodeField<std::int16_t>(base, stride, offset, rows, k, o);
    case Scalar::kU16:
      return DecodeField<std::uint16_t>(base, stride, offset, rows, k, o);
    case Scalar::kI32:
      return DecodeField<std::int32_t>(base, stride, offset, rows, k, o);
    case Scalar::kU32:
      return DecodeField<std::uint32_t>(base, stride, offset, rows, k, o);
    case Scalar::kI64:
      return DecodeField<std::int64_t>(base, stride, offset, rows, k, o);
    case Scalar::kU64:
      return DecodeField<std::uint64_t>(base, stride, offset, rows, k, o);
    case Scalar::kF32:
      return DecodeField<float>(base, stride, offset, rows, k, o);
    case Scalar::kF64:
      return DecodeField<double>(base, stride, offset, rows, k, o);
  }
}

// The common layout: the three wanted fields are consecutive scalars of one float type T at
// `offset` (x y z, possibly among other fields). The 3 x N output holds the same x y z sequence
// as packed records (stride 3 sizeof(T)), which are then one flat conversion.
template <typename T>
void DecodeTriple(const char* base, std::size_t stride, std::size_t offset, std::size_t rows,
                  double* o) {
  if (stride == 3 * sizeof(T)) {
    for (std::size_t i = 0; i < 3 * rows; ++i) o[i] = Load<T>(base + i * sizeof(T));
    return;
  }
  const char* p = base + offset;
  for (std::size_t r = 0; r < rows; ++r, p += stride, o += 3) {
    T v[3];
    std::memcpy(v, p, sizeof(v));
    o[0] = static_cast<double>(v[0]);
    o[1] = static_cast<double>(v[1]);
    o[2] = static_cast<double>(v[2]);
  }
}

// Whether the wanted columns are three consecutive scalars of type s (count 1).
bool IsTriple(const std::vector<Column>& cols, const std::array<int, 3>& want, Scalar s) {
  const std::size_t size = static_cast<std::size_t>(ScalarSize(s));
  for (int k = 0; k < 3; ++k) {
    const Column& c = cols[want[k]];
    if (c.type != s || c.count != 1 || c.offset != cols[want[0]].offset + k * size) return false;
  }
  return true;
}

// Reverses the byte order of the scalars of the wanted columns in k records of `stride` bytes
// (big-endian files on a little-endian host; the other columns are never decoded).
void SwapWanted(char* records, std::size_t stride, std::size_t k, const std::vector<Column>& cols,
                const std::array<int, 3>& want) {
  if (k == 0) return;  // no record: `records` may be null, and null + offset is undefined
  for (int j = 0; j < 3; ++j) {
    if ((j == 1 && want[1] == want[0]) || (j == 2 && (want[2] == want[0] || want[2] == want[1])))
      continue;  // a column listed twice is swapped once
    const Column& c = cols[want[j]];
    const std::size_t size = static_cast<std::size_t>(ScalarSize(c.type));
    char* p = records + c.offset;
    for (std::size_t r = 0; r < k; ++r, p += stride) {
      for (int e = 0; e < c.count; ++e) std::reverse(p + e * size, p + (e + 1) * size);
    }
  }
}

Points3 DecodeBinary(FileReader& in, const std::vector<Column>& cols, std::size_t rows,
                     const std::array<int, 3>& want, const std::string& data_field,
                     bool big_endian) {
  std::size_t stride = 0;
  for (const Column& c : cols) stride += static_cast<std::size_t>(ScalarSize(c.type)) * c.count;
  const std::uint64_t have = in.remaining();
  if (stride != 0 && rows > have / stride) {
    Fail(in.path(), data_field,
         "truncated: header promises " + std::to_string(rows) + " records of " +
             std::to_string(stride) + " bytes (" + std::to_string(rows * stride) +
             " bytes) but the file holds " + std::to_string(have) + " bytes of data");
  }
  // The file shrank after it was opened.
  auto short_read = [&](std::size_t r) {
    Fail(in.path(), data_field,
         "truncated: data ends in record " + std::to_string(r) + " of " + std::to_string(rows));
  };
  Points3 out = NewPoints(rows);
  const bool f32 = IsTriple(cols, want, Scalar::kF32);
  const bool f64 = !f32 && IsTriple(cols, want, Scalar::kF64);
  if (f64 && stride == 3 * sizeof(double)) {  // the file's bytes are the matrix
    const std::size_t n = rows * stride;
    const std::size_t got = in.Read(reinterpret_cast<char*>(out.data()), n);
    if (got != n) short_read(got / stride);
    if (big_endian) SwapWanted(reinterpret_cast<char*>(out.data()), stride, rows, cols, want);
    return out;
  }
  const std::size_t per_chunk = std::max<std::size_t>(1, kChunkBytes / stride);
  std::vector<char> chunk(per_chunk * stride);
  for (std::size_t r = 0; r < rows;) {
    const std::size_t k = std::min(per_chunk, rows - r);
    const std::size_t got = in.Read(chunk.data(), k * stride);
    if (got != k * stride) short_read(r + got / stride);
    if (big_endian) SwapWanted(chunk.data(), stride, k, cols, want);
    double* o = out.data() + 3 * r;
    if (f32) {
      DecodeTriple<float>(chunk.data(), stride, cols[want[0]].offset, k, o);
    } else if (f64) {
      DecodeTriple<double>(chunk.data(), stride, cols[want[0]].offset, k, o);
    } else {
      for (int j = 0; j < 3; ++j) {
        const Column& c = cols[want[j]];
        DecodeField(c.type, chunk.data(), stride, c.offset, k, j, o);
      }
    }
    r += k;
  }
  return out;
}

Points3 DecodeAscii(FileReader& in, const std::vector<Column>& cols, std::size_t rows,
                    const std::array<int, 3>& want, const std::string& data_field) {
  const std::string& path = in.path();
  std::size_t tokens_per_row = 0;
  for (const Column& c : cols) tokens_per_row += static_cast<std::size_t>(c.count);
  // Every token takes at least one byte.
  const std::uint64_t have = in.remaining();
  if (tokens_per_row != 0 && rows > have / tokens_per_row) {
    Fail(path, data_field,
         "truncated: header promises " + std::to_string(rows) + " records of " +
             std::to_string(tokens_per_row) + " values but the file holds only " +
             std::to_string(have) + " bytes of ascii data");
  }
  // No record: nothing to read, and no row buffer sized by the header's COUNTs (a COUNT of 4e7
  // on an empty cloud asked for 343 MB here; found by fuzz_pcd).
  if (rows == 0) return NewPoints(0);
  const std::string text = in.ReadRest();
  // Token index (within a row) of each column.
  std::vector<std::size_t> tok(cols.size());
  for (std::size_t i = 0, t = 0; i < cols.size(); t += cols[i].count, ++i) tok[i] = t;
  Points3 out = NewPoints(rows);
  const char* p = text.c_str();
  std::vector<double> row(tokens_per_row);
  for (std::size_t r = 0; r < rows; ++r) {
    for (std::size_t t = 0; t < tokens_per_row; ++t) {
      while (*p != '\0' && std::isspace(static_cast<unsigned char>(*p))) ++p;
      if (*p == '\0') {
        Fail(path, data_field,
             "truncated: ascii data ends after " + std::to_string(r) + " of " +
                 std::to_string(rows) + " records");
      }
      char* end = nullptr;
      row[t] = std::strtod(p, &end);
      if (end == p) {
        const char* q = p;
        while (*q != '\0' && !std::isspace(static_cast<unsigned char>(*q))) ++q;
        Fail(path, data_field,
             "record " + std::to_string(r) + ": '" + std::string(p, q) + "' is not a number");
      }
      p = end;
    }
    for (int k = 0; k < 3; ++k) out(k, static_cast<Eigen::Index>(r)) = row[tok[want[k]]];
  }
  return out;
}

}  // namespace

Points3 DecodeColumns(FileReader& in, bool binary, const std::vector<Column>& cols,
                      std::size_t rows, const std::array<int, 3>& want,
                      const std::string& data_field, bool big_endian) {
  return binary ? DecodeBinary(in, cols, rows, want, data_field, big_endian)
                : DecodeAscii(in, cols, rows, want, data_field);
}

Points3 DecodeFieldMajor(const char* data, const std::vector<Column>& cols, std::size_t rows,
                         const std::array<int, 3>& want) {
  Points3 out = NewPoints(rows);
  for (int k = 0; k < 3; ++k) {
    const Column& c = cols[want[k]];
    const std::size_t size = static_cast<std::size_t>(ScalarSize(c.type)) * c.count;
    DecodeField(c.type, data + rows * c.offset, size, 0, rows, k, out.data());
  }
  return out;
}

bool IsPly(const std::string& path) { return Lower(fs::path(path).extension().string()) == ".ply"; }

// ---- points ----------------------------------------------------------------------------------

std::size_t DropNanPoints(Points3* P, std::vector<std::size_t>* kept) {
  if (kept) kept->clear();
  Eigen::Index n = 0;
  for (Eigen::Index i = 0; i < P->cols(); ++i) {
    const auto p = P->col(i);
    const bool has_nan = p.hasNaN();
    const bool has_inf = !has_nan ? !p.allFinite() : (p.array().isInf()).any();
    if (has_nan && !has_inf) continue;
    if (n != i) P->col(n) = P->col(i);
    if (kept) kept->push_back(static_cast<std::size_t>(i));
    ++n;
  }
  const auto dropped = static_cast<std::size_t>(P->cols() - n);
  if (dropped > 0) P->conservativeResize(3, n);
  return dropped;
}

void ValidatePoints(const std::string& source, const std::string& field, const Points3& P,
                    int height, double max_median_range_m) {
  const bool check_median = max_median_range_m > 0.0;
  // One pass: the finite points and how many of them lie within the limit, |p| <= max. The
  // median is the element at index finite / 2 of the sorted ranges, so it exceeds the limit
  // exactly when at most finite / 2 ranges are within it; only then are the ranges sorted, for
  // the message. |p| <= max is decided on the squared norm s, without a square root, outside a
  // band of relative half-width 1e-12 around max^2: the rounding errors of s and of max^2 are a
  // few 1e-16, so there the decision is that of comparing Vec3::norm() with max. Inside the
  // band, and when max^2 is not a normal number, the norm itself is compared.
  const double max2 = max_median_range_m * max_median_range_m;
  const bool by_square = check_median && std::isnormal(max2);
  const double lo = max2 * (1.0 - 1e-12), hi = max2 * (1.0 + 1e-12);
  Eigen::Index finite = 0, within = 0;
  const double* d = P.data();
  for (Eigen::Index i = 0; i < P.cols(); ++i, d += 3) {
    const double x = d[0], y = d[1], z = d[2];
    // x - x is 0 for finite x and NaN for +-inf and NaN.
    if (!((x - x) + (y - y) + (z - z) == 0.0)) {
      for (int k = 0; k < 3; ++k) {
        if (std::isinf(d[k])) Fail(source, field, "point " + std::to_string(i) + " is infinite");
      }
      if (height <= 1) {
        Fail(source, field,
             "point " + std::to_string(i) +
                 " is NaN in an unorganised cloud (height 1); only organised clouds may mark "
                 "no-return pixels with NaN");
      }
      continue;
    }
    ++finite;
    if (!check_median) continue;
    const double s = x * x + y * y + z * z;
    if (by_square && s <= lo) {
      ++within;
    } else if (!(by_square && s >= hi)) {
      within += Vec3(x, y, z).norm() <= max_median_range_m;
    }
  }
  if (finite == 0) Fail(source, field, "cloud has no valid (finite) points");
  if (!check_median || within > finite / 2) return;
  std::vector<double> ranges;
  ranges.reserve(static_cast<std::size_t>(finite));
  for (Eigen::Index i = 0; i < P.cols(); ++i) {
    const Vec3 p = P.col(i);
    if (p.allFinite()) ranges.push_back(p.norm());
  }
  auto mid = ranges.begin() + static_cast<std::ptrdiff_t>(ranges.size() / 2);
  std::nth_element(ranges.begin(), mid, ranges.end());
  Fail(source, field,
       "median range " + FormatDouble(*mid) + " m exceeds " + FormatDouble(max_median_range_m) +
           " m: the cloud is probably in millimetres; captures must be in metres");
}

}  // namespace mirrorcal::datasets::internal
