// PCD v0.7 clouds and truth files (docs/formats.md): header parsing, ascii, binary and
// binary_compressed data (LZF decoded by PCL, sizes validated here).
#include <array>
#include <cmath>
#include <cstdint>
#include <filesystem>
#include <limits>
#include <sstream>
#include <string>
#include <vector>

#include <pcl/io/lzf.h>

#include "common.hpp"
#include "mirrorcal/datasets/file_io.hpp"
#include "mirrorcal/datasets/capture_io.hpp"
#include "mirrorcal/geometry/error.hpp"

namespace mirrorcal::datasets {

using internal::AppendRaw;
using internal::Column;
using internal::Fail;
using internal::FileReader;
using internal::FindColumn;
using internal::FormatDouble;
using internal::IsFloat;
using internal::ParseDouble;
using internal::ParseLong;
using internal::Scalar;
using internal::ScalarSize;
using internal::SplitWs;

namespace {

// A parsed header; the reader is left at the first byte of the data.
struct PcdHeaderInfo {
  std::vector<Column> cols;
  long width = -1;
  long height = -1;
  bool binary = false;
  bool compressed = false;  // DATA binary_compressed (then binary is true too)
};

Scalar PcdScalar(char type, long size, const std::string& path, const std::string& name) {
  if (type == 'F' && size == 4) return Scalar::kF32;
  if (type == 'F' && size == 8) return Scalar::kF64;
  if (type == 'I' || type == 'U') {
    const bool u = type == 'U';
    switch (size) {
      case 1:
        return u ? Scalar::kU8 : Scalar::kI8;
      case 2:
        return u ? Scalar::kU16 : Scalar::kI16;
      case 4:
        return u ? Scalar::kU32 : Scalar::kI32;
      case 8:
        return u ? Scalar::kU64 : Scalar::kI64;
      default:
        break;
    }
  }
  Fail(path, "TYPE",
       "field '" + name + "': unsupported TYPE " + std::string(1, type) + " with SIZE " +
           std::to_string(size));
}

PcdHeaderInfo ParsePcd(FileReader& in) {
  const std::string& path = in.path();
  PcdHeaderInfo f;
  std::vector<std::string> names, sizes, types, counts;
  long points = -1;
  bool have_data = false;
  std::string line;
  while (in.NextLine(&line)) {
    // Blank (any whitespace, e.g. a stray '\r' or '\v') and comment lines carry no keyword.
    std::vector<std::string> tok = SplitWs(line);
    if (tok.empty() || tok[0][0] == '#') continue;
    const std::string key = tok[0];
    std::vector<std::string> args(tok.begin() + 1, tok.end());
    if (key == "VERSION") {
      if (args.size() != 1 || (args[0] != "0.7" && args[0] != ".7")) {
        Fail(path, "VERSION", "only PCD VERSION 0.7 is supported");
      }
    } else if (key == "FIELDS") {
      names = args;
    } else if (key == "SIZE") {
      sizes = args;
    } else if (key == "TYPE") {
      types = args;
    } else if (key == "COUNT") {
      counts = args;
    } else if (key == "WIDTH") {
      if (args.size() != 1) Fail(path, "WIDTH", "expected one integer");
      f.width = ParseLong(args[0], path, "WIDTH");
    } else if (key == "HEIGHT") {
      if (args.size() != 1) Fail(path, "HEIGHT", "expected one integer");
      f.height = ParseLong(args[0], path, "HEIGHT");
    } else if (key == "POINTS") {
      if (args.size() != 1) Fail(path, "POINTS", "expected one integer");
      points = ParseLong(args[0], path, "POINTS");
    } else if (key == "VIEWPOINT") {
      // A viewpoint other than identity would mean the points are not in the sensor frame.
      const double id[7] = {0, 0, 0, 1, 0, 0, 0};
      if (args.size() != 7) Fail(path, "VIEWPOINT", "expected 7 numbers (tx ty tz qw qx qy qz)");
      for (int i = 0; i < 7; ++i) {
        if (ParseDouble(args[i], path, "VIEWPOINT") != id[i]) {
          Fail(path, "VIEWPOINT",
               "non-identity viewpoint; points must already be in the sensor frame S(theta)");
        }
      }
    } else if (key == "DATA") {
      if (args.size() != 1)
        Fail(path, "DATA", "expected 'DATA ascii', 'DATA binary' or 'DATA binary_compressed'");
      if (args[0] == "ascii") {
        f.binary = false;
      } else if (args[0] == "binary") {
        f.binary = true;
      } else if (args[0] == "binary_compressed") {
        f.binary = true;
        f.compressed = true;
      } else {
        Fail(path, "DATA", "unknown encoding '" + args[0] + "'");
      }
      have_data = true;
      break;
    } else {
      Fail(path, "header",
           "unknown PCD header keyword '" + key.substr(0, 40) +
               "' (not a PCD v0.7 file, or DATA line missing?)");
    }
  }
  if (!have_data) Fail(path, "DATA", "missing DATA line (not a PCD file, or header truncated)");
  if (names.empty()) Fail(path, "FIELDS", "missing or empty");
  if (sizes.size() != names.size()) Fail(path, "SIZE", "must list one size per field");
  if (types.size() != names.size()) Fail(path, "TYPE", "must list one type per field");
  if (counts.empty()) counts.assign(names.size(), "1");
  if (counts.size() != names.size()) Fail(path, "COUNT", "must list one count per field");
  if (f.width < 0) Fail(path, "WIDTH", "missing or negative");
  if (f.height < 0) Fail(path, "HEIGHT", "missing or negative");
  if (f.width > std::numeric_limits<int>::max() || f.height > std::numeric_limits<int>::max() ||
      (f.height > 0 && f.width > std::numeric_limits<int>::max() / f.height)) {
    Fail(path, "WIDTH", "WIDTH * HEIGHT is too large");
  }
  if (points >= 0 && points != f.width * f.height) {
    Fail(path, "POINTS",
         "POINTS " + std::to_string(points) + " != WIDTH * HEIGHT = " + std::to_string(f.width) +
             " * " + std::to_string(f.height));
  }
  std::size_t offset = 0;
  for (std::size_t i = 0; i < names.size(); ++i) {
    if (types[i].size() != 1) Fail(path, "TYPE", "'" + types[i] + "' is not one of F I U");
    Column c;
    c.name = names[i];
    c.type = PcdScalar(types[i][0], ParseLong(sizes[i], path, "SIZE"), path, names[i]);
    const long count = ParseLong(counts[i], path, "COUNT");
    if (count < 1) Fail(path, "COUNT", "field '" + names[i] + "': COUNT must be >= 1");
    if (count > std::numeric_limits<int>::max())
      Fail(path, "COUNT", "field '" + names[i] + "': COUNT " + counts[i] + " is too large");
    c.count = static_cast<int>(count);
    c.offset = offset;
    offset += static_cast<std::size_t>(ScalarSize(c.type)) * c.count;
    f.cols.push_back(c);
  }
  return f;
}

// LZF (liblzf's format, which PCL writes) expands at most 88 times: its longest back-reference
// copies 264 bytes and costs 3 bytes. A header that claims more is corrupt, and is refused
// before the output buffer is allocated.
constexpr std::uint64_t kLzfMaxExpansion = 88;

// DATA binary_compressed, as pcl::PCDWriter::writeBinaryCompressed writes it: two little-endian
// uint32, the compressed and the uncompressed size, then the compressed bytes. Uncompressed,
// the data is field-major (every record's first field, then every record's second field, ...).
// Everything the header and the two sizes promise is checked against each other and against the
// file's length before anything is allocated; PCL's lzfDecompress, which checks every
// back-reference against its buffers, does the decoding.
Points3 DecodeCompressed(FileReader& in, const PcdHeaderInfo& f, std::size_t rows,
                         const std::array<int, 3>& want) {
  const std::string& path = in.path();
  std::uint64_t stride = 0;
  for (const Column& c : f.cols) stride += static_cast<std::uint64_t>(ScalarSize(c.type)) * c.count;
  std::uint32_t sizes[2] = {0, 0};  // compressed, uncompressed
  if (in.Read(reinterpret_cast<char*>(sizes), sizeof(sizes)) != sizeof(sizes)) {
    Fail(path, "DATA", "truncated: binary_compressed data ends before its two size words");
  }
  const std::uint64_t compressed = sizes[0], uncompressed = sizes[1];
  if (stride != 0 && rows > std::numeric_limits<std::uint32_t>::max() / stride) {
    Fail(path, "DATA",
         "binary_compressed: " + std::to_string(rows) + " records of " + std::to_string(stride) +
             " bytes exceed the format's 4 GiB limit");
  }
  const std::uint64_t expected = rows * stride;
  if (uncompressed != expected) {
    Fail(path, "DATA",
         "binary_compressed: uncompressed size " + std::to_string(uncompressed) +
             " bytes != WIDTH * HEIGHT * record size = " + std::to_string(rows) + " * " +
             std::to_string(stride) + " = " + std::to_string(expected));
  }
  if (compressed > in.remaining()) {
    Fail(path, "DATA",
         "truncated: binary_compressed data of " + std::to_string(compressed) +
             " bytes but the file holds " + std::to_string(in.remaining()) + " bytes after the sizes");
  }
  if (uncompressed > kLzfMaxExpansion * compressed) {
    Fail(path, "DATA",
         "binary_compressed: " + std::to_string(compressed) + " compressed bytes cannot hold " +
             std::to_string(uncompressed) + " bytes (LZF expands at most " +
             std::to_string(kLzfMaxExpansion) + " times): corrupt sizes");
  }
  if (rows == 0) return Points3(3, 0);
  std::vector<char> packed(static_cast<std::size_t>(compressed));
  if (in.Read(packed.data(), packed.size()) != packed.size()) {
    Fail(path, "DATA", "truncated: binary_compressed data ends early (the file shrank?)");
  }
  std::vector<char> raw(static_cast<std::size_t>(uncompressed));
  const unsigned int got =
      pcl::lzfDecompress(packed.data(), static_cast<unsigned int>(compressed), raw.data(),
                         static_cast<unsigned int>(uncompressed));
  if (got != uncompressed) {
    Fail(path, "DATA",
         "binary_compressed: corrupt LZF data (decoded " + std::to_string(got) + " of " +
             std::to_string(uncompressed) + " bytes)");
  }
  return internal::DecodeFieldMajor(raw.data(), f.cols, rows, want);
}

// The data after the header, in whichever encoding DATA declared.
Points3 DecodePcdData(FileReader& in, const PcdHeaderInfo& f, const std::array<int, 3>& want) {
  const std::size_t n = static_cast<std::size_t>(f.width * f.height);
  if (f.compressed) return DecodeCompressed(in, f, n, want);
  return internal::DecodeColumns(in, f.binary, f.cols, n, want, "DATA");
}

std::string PcdHeader(const std::string& fields, const std::string& size, const std::string& type,
                      const std::string& count, int width, int height) {
  std::ostringstream h;
  h << "# .PCD v0.7 - Point Cloud Data file format (written by mirrorcal)\n"
    << "VERSION 0.7\nFIELDS " << fields << "\nSIZE " << size << "\nTYPE " << type << "\nCOUNT "
    << count << "\nWIDTH " << width << "\nHEIGHT " << height << "\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS "
    << static_cast<long>(width) * height << "\nDATA binary\n";
  return h.str();
}

}  // namespace

Points3 internal::ReadPcd(const std::string& path, int* width, int* height) {
  FileReader in(path);
  const PcdHeaderInfo f = ParsePcd(in);
  std::array<int, 3> want{};
  const char* const names[3] = {"x", "y", "z"};
  for (int k = 0; k < 3; ++k) {
    const char* n = names[k];
    const int i = FindColumn(f.cols, n);
    if (i < 0) Fail(path, "FIELDS", std::string("no field '") + n + "' (need x y z)");
    if (!IsFloat(f.cols[i].type))
      Fail(path, "TYPE", std::string("field '") + n + "' must be F (float32/float64)");
    if (f.cols[i].count != 1)
      Fail(path, "COUNT", std::string("field '") + n + "' must have COUNT 1");
    want[k] = i;
  }
  Points3 P = DecodePcdData(in, f, want);
  if (width) *width = static_cast<int>(f.width);
  if (height) *height = static_cast<int>(f.height);
  return P;
}

void WritePcdBinary(const std::string& path, const Points3& points, int width, int height,
                    PcdPrecision precision) {
  MIRRORCAL_CHECK(
      width >= 0 && height >= 0 && points.cols() == static_cast<Eigen::Index>(width) * height,
      "WritePcdBinary: " << points.cols() << " points for " << width << " x " << height);
  const bool f64 = precision == PcdPrecision::kFloat64;
  std::string bytes = PcdHeader("x y z", f64 ? "8 8 8" : "4 4 4", "F F F", "1 1 1", width, height);
  bytes.reserve(bytes.size() + static_cast<std::size_t>(points.cols()) * (f64 ? 24 : 12));
  for (Eigen::Index i = 0; i < points.cols(); ++i) {
    for (int k = 0; k < 3; ++k) {
      if (f64) {
        AppendRaw(&bytes, points(k, i));
      } else {
        AppendRaw(&bytes, static_cast<float>(points(k, i)));
      }
    }
  }
  WriteFileAtomically(path, bytes);
}

ScanTruth ReadTruth(const std::string& path, int* width, int* height) {
  if (const std::string why = NotRegularFileReason(path); !why.empty())
    Fail(path, "<file>", "truth file " + why);
  FileReader in(path);
  const PcdHeaderInfo f = ParsePcd(in);
  std::array<int, 3> want{};
  const char* const names[3] = {"label", "via_mirror", "mirror_index"};
  for (int k = 0; k < 3; ++k) {
    const char* n = names[k];
    const int i = FindColumn(f.cols, n);
    if (i < 0)
      Fail(path, "FIELDS",
           std::string("no field '") + n + "' (need label via_mirror mirror_index)");
    if (IsFloat(f.cols[i].type))
      Fail(path, "TYPE", std::string("field '") + n + "' must be an integer type");
    want[k] = i;
  }
  const std::size_t n = static_cast<std::size_t>(f.width * f.height);
  // Row k of t holds the values of field names[k], decoded exactly to double.
  const Points3 t = DecodePcdData(in, f, want);
  ScanTruth truth;
  truth.label.resize(n);
  truth.via_mirror.resize(n);
  truth.mirror_index.resize(n);
  for (std::size_t i = 0; i < n; ++i) {
    const auto j = static_cast<Eigen::Index>(i);
    if (t(0, j) < -1 || t(0, j) > std::numeric_limits<std::int32_t>::max() ||
        t(0, j) != std::floor(t(0, j))) {
      Fail(path, "label",
           "invalid label " + FormatDouble(t(0, j)) + " at index " + std::to_string(i));
    }
    if (t(1, j) != 0 && t(1, j) != 1) {
      Fail(path, "via_mirror",
           "value " + FormatDouble(t(1, j)) + " is not 0 or 1 at index " + std::to_string(i));
    }
    if (t(2, j) < -1 || t(2, j) > std::numeric_limits<std::int16_t>::max() ||
        t(2, j) != std::floor(t(2, j))) {
      Fail(path, "mirror_index",
           "invalid mirror index " + FormatDouble(t(2, j)) + " at index " + std::to_string(i));
    }
    truth.label[i] = static_cast<std::int32_t>(t(0, j));
    truth.via_mirror[i] = static_cast<std::uint8_t>(t(1, j));
    truth.mirror_index[i] = static_cast<std::int16_t>(t(2, j));
  }
  if (width) *width = static_cast<int>(f.width);
  if (height) *height = static_cast<int>(f.height);
  return truth;
}

void WriteTruth(const std::string& path, const ScanTruth& truth, int width, int height) {
  const auto n = static_cast<std::size_t>(width) * static_cast<std::size_t>(height);
  MIRRORCAL_CHECK(width >= 0 && height >= 0 && truth.label.size() == n &&
                      truth.via_mirror.size() == n && truth.mirror_index.size() == n,
                  "WriteTruth: vectors must have width * height = " << n << " entries");
  std::string bytes =
      PcdHeader("label via_mirror mirror_index", "4 1 2", "I U I", "1 1 1", width, height);
  bytes.reserve(bytes.size() + n * 7);
  for (std::size_t i = 0; i < n; ++i) {
    AppendRaw(&bytes, truth.label[i]);
    AppendRaw(&bytes, truth.via_mirror[i]);
    AppendRaw(&bytes, truth.mirror_index[i]);
  }
  WriteFileAtomically(path, bytes);
}

}  // namespace mirrorcal::datasets
