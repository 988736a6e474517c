#pragma once
// Pieces of the capture format (capture_io.hpp, docs/formats.md) shared by the manifest, PCD,
// PLY and hash code (internal, not installed): error helpers, a buffered file reader and atomic
// writes, the scalar decoder of binary and ascii records, and the point checks that LoadCapture
// and SaveCapture both apply.

#include <array>
#include <cstddef>
#include <cstdint>
#include <cstring>
#include <string>
#include <string_view>
#include <vector>

#include "mirrorcal/geometry/types.hpp"

// Binary PCD and PLY data are read and written by memcpy of host scalars: PCD binary is host
// order in PCL, i.e. little-endian on every platform PCL ships for, and PLY declares its order
// (binary_little_endian as is, binary_big_endian byte-swapped on reading).
static_assert(__BYTE_ORDER__ == __ORDER_LITTLE_ENDIAN__, "capture_io assumes a little-endian host");

namespace mirrorcal::datasets::internal {

inline constexpr double kPi = 3.14159265358979323846;

// ---- errors and small string helpers --------------------------------------------------------

[[noreturn]] void Fail(const std::string& source, const std::string& field, const std::string& msg);
std::string Indexed(const std::string& base, std::size_t i);
std::string Lower(std::string s);
// %.17g: round-trips every double.
std::string FormatDouble(double v);
// The whitespace-separated tokens of a header line.
std::vector<std::string> SplitWs(std::string_view line);
long ParseLong(const std::string& s, const std::string& source, const std::string& field);
double ParseDouble(const std::string& s, const std::string& source, const std::string& field);

// ---- files -----------------------------------------------------------------------------------

// Sequential reader of a file through a small buffer: the header lines, then the data as
// binary records (straight into the caller's memory) or as text. Clouds are decoded as they
// stream in rather than from a copy of the whole file: that copy would be tens of megabytes of
// freshly faulted memory per scan, which costs more than the decoding itself.
class FileReader {
 public:
  // Throws InputError(path, "<file>") if the file cannot be opened.
  explicit FileReader(const std::string& path);
  ~FileReader();
  FileReader(const FileReader&) = delete;
  FileReader& operator=(const FileReader&) = delete;

  const std::string& path() const { return path_; }
  // Bytes not yet consumed, counted from the size the file had when it was opened.
  std::uint64_t remaining() const { return size_ - consumed_; }
  // The next line, without its '\n' and a trailing '\r'. False at end of file.
  bool NextLine(std::string* line);
  // Reads up to n bytes into dst; returns fewer only at end of file.
  std::size_t Read(char* dst, std::size_t n);
  // Everything not yet consumed.
  std::string ReadRest();

 private:
  bool Refill();  // reads more into buf_ when it is empty; false at end of file

  std::string path_;
  int fd_ = -1;
  std::uint64_t size_ = 0;
  std::uint64_t consumed_ = 0;
  std::vector<char> buf_;
  std::size_t begin_ = 0, end_ = 0;  // buffered, unconsumed bytes
};

// Chunk size of FileReader and of the binary decoder: small enough to stay in L2 and below
// glibc's mmap threshold (so the buffers are recycled heap memory, not fresh pages).
inline constexpr std::size_t kChunkBytes = std::size_t{1} << 16;


template <typename T>
void AppendRaw(std::string* out, T v) {
  char buf[sizeof(T)];
  std::memcpy(buf, &v, sizeof(T));
  out->append(buf, sizeof(T));
}

// ---- records: scalar columns shared by PCD and PLY -------------------------------------------

enum class Scalar { kI8, kU8, kI16, kU16, kI32, kU32, kI64, kU64, kF32, kF64 };

int ScalarSize(Scalar s);
bool IsFloat(Scalar s);

// One field (PCD) or property (PLY) of a record.
struct Column {
  std::string name;
  Scalar type = Scalar::kF32;
  int count = 1;           // PCD COUNT; 1 for PLY
  std::size_t offset = 0;  // byte offset within a binary record
};

// Index of the column called `name`, or -1.
int FindColumn(const std::vector<Column>& cols, const std::string& name);

// Decodes the first element of the three columns `want` of `rows` records, the data that
// follows the header in `in`, into row k of a 3 x rows matrix (exact: every integer type the
// formats use and float32/float64 convert to double without rounding). Binary: fixed-size
// records of the columns' total size. Ascii: whitespace-separated tokens, `count` per column.
// The file must be able to hold what the header promises before anything is allocated: a
// truncated or lying header fails InputError(path, data_field). `big_endian`: binary records
// whose scalars are big-endian (PLY binary_big_endian); they are byte-swapped as they are read.
Points3 DecodeColumns(FileReader& in, bool binary, const std::vector<Column>& cols,
                      std::size_t rows, const std::array<int, 3>& want,
                      const std::string& data_field, bool big_endian = false);

// The same from field-major data in memory (the decompressed block of a binary_compressed PCD:
// every record's first field, then every record's second field, ...): column c starts at byte
// rows * c.offset and its values are SIZE * COUNT bytes apart. `data` must hold rows times the
// record size (checked by the caller against the file before it allocated `data`).
Points3 DecodeFieldMajor(const char* data, const std::vector<Column>& cols, std::size_t rows,
                         const std::array<int, 3>& want);

// ---- clouds ------------------------------------------------------------------------------

// The format readers behind ReadCloud (pcd.cpp, ply.cpp); same contract.
Points3 ReadPcd(const std::string& path, int* width, int* height);
Points3 ReadPly(const std::string& path, int* width, int* height);
bool IsPly(const std::string& path);

// Removes the points (columns) of P that have a NaN coordinate and no infinite one (the "no
// return" of a driver that writes unorganised clouds without filtering them; +-inf stays, for
// ValidatePoints to reject), keeping the order of the others. `kept`, when given, receives the
// original index of each point kept. Returns the number of points removed.
std::size_t DropNanPoints(Points3* P, std::vector<std::size_t>* kept = nullptr);

// Organised clouds (height > 1) may mark no-return pixels with NaN; +-inf is never a valid
// measurement. Also rejects clouds without a single finite point and clouds whose median range
// |p| over the finite points exceeds max_median_range_m (millimetres; <= 0 disables the check).
void ValidatePoints(const std::string& source, const std::string& field, const Points3& P,
                    int height, double max_median_range_m);

}  // namespace mirrorcal::datasets::internal
