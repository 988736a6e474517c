#include "mirrorcal/datasets/capture_io.hpp"

#include <yaml-cpp/yaml.h>

#include <unistd.h>
#include <algorithm>
#include <atomic>
#include <cctype>
#include <cerrno>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <iomanip>
#include <limits>
#include <map>
#include <set>
#include <sstream>
#include <string>
#include <system_error>
#include <vector>

#include "mirrorcal/geometry/error.hpp"

// Binary PCD and PLY data are read and written by memcpy of host scalars; both formats as used
// here are little-endian (PCD binary is host order in PCL, i.e. little-endian on every platform
// PCL ships for; PLY binary_little_endian by declaration).
static_assert(__BYTE_ORDER__ == __ORDER_LITTLE_ENDIAN__, "capture_io assumes a little-endian host");

namespace mirrorcal::datasets {
namespace {

namespace fs = std::filesystem;

constexpr double kPi = 3.14159265358979323846;
constexpr double kMaxTiltDeg = 90.0;

[[noreturn]] void Fail(const std::string& source, const std::string& field,
                       const std::string& msg) {
  throw InputError(source, field, msg);
}

std::string Indexed(const std::string& base, std::size_t i) {
  return base + "[" + std::to_string(i) + "]";
}

std::string Lower(std::string s) {
  for (char& c : s) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
  return s;
}

std::string ReadFileBytes(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in)
    Fail(path, "<file>", "cannot open file for reading: " + std::string(std::strerror(errno)));
  std::ostringstream ss;
  ss << in.rdbuf();
  if (in.bad()) Fail(path, "<file>", "read error");
  return ss.str();
}

std::atomic<unsigned> g_temp_counter{0};

std::string TempSuffix() {
  return std::to_string(static_cast<long>(::getpid())) + "-" + std::to_string(g_temp_counter++);
}

// Writes to "<path>.tmp-<pid>-<n>" and renames over `path`, so readers never see a partial file.
void WriteFileAtomic(const std::string& path, const std::string& bytes) {
  const std::string tmp = path + ".tmp-" + TempSuffix();
  {
    std::ofstream out(tmp, std::ios::binary | std::ios::trunc);
    if (!out) Fail(path, "<file>", "cannot open for writing: " + std::string(std::strerror(errno)));
    out.write(bytes.data(), static_cast<std::streamsize>(bytes.size()));
    out.flush();
    if (!out) {
      std::error_code ec;
      fs::remove(tmp, ec);
      Fail(path, "<file>", "write failed");
    }
  }
  std::error_code ec;
  fs::rename(tmp, path, ec);
  if (ec) {
    std::error_code ec2;
    fs::remove(tmp, ec2);
    Fail(path, "<file>", "cannot rename temporary file into place: " + ec.message());
  }
}

template <typename T>
void AppendRaw(std::string* out, T v) {
  char buf[sizeof(T)];
  std::memcpy(buf, &v, sizeof(T));
  out->append(buf, sizeof(T));
}

std::string FormatDouble(double v) {
  char buf[64];
  std::snprintf(buf, sizeof(buf), "%.17g", v);
  return buf;
}

std::vector<std::string> SplitWs(const std::string& line) {
  std::vector<std::string> out;
  std::istringstream ss(line);
  std::string t;
  while (ss >> t) out.push_back(t);
  return out;
}

// Reads one header line from `bytes` starting at *pos (terminated by '\n'; a trailing '\r' is
// dropped). Returns false at end of data.
bool NextLine(const std::string& bytes, std::size_t* pos, std::string* line) {
  if (*pos >= bytes.size()) return false;
  std::size_t end = bytes.find('\n', *pos);
  if (end == std::string::npos) end = bytes.size();
  *line = bytes.substr(*pos, end - *pos);
  if (!line->empty() && line->back() == '\r') line->pop_back();
  *pos = std::min(end + 1, bytes.size());
  return true;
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

// ---- scalar decoding shared by PCD and PLY ---------------------------------------------------

enum class Scalar { kI8, kU8, kI16, kU16, kI32, kU32, kI64, kU64, kF32, kF64 };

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

template <typename T>
double Load(const char* p) {
  T v;
  std::memcpy(&v, p, sizeof(T));
  return static_cast<double>(v);
}

double Decode(Scalar s, const char* p) {
  switch (s) {
    case Scalar::kI8:
      return Load<std::int8_t>(p);
    case Scalar::kU8:
      return Load<std::uint8_t>(p);
    case Scalar::kI16:
      return Load<std::int16_t>(p);
    case Scalar::kU16:
      return Load<std::uint16_t>(p);
    case Scalar::kI32:
      return Load<std::int32_t>(p);
    case Scalar::kU32:
      return Load<std::uint32_t>(p);
    case Scalar::kI64:
      return Load<std::int64_t>(p);
    case Scalar::kU64:
      return Load<std::uint64_t>(p);
    case Scalar::kF32:
      return Load<float>(p);
    case Scalar::kF64:
      return Load<double>(p);
  }
  return 0.0;
}

// A flat table: `names.size()` columns of `rows` values, each column decoded to double (exact
// for every integer type used by the formats here and for float32/float64).
struct Column {
  std::string name;
  Scalar type;
  int count = 1;           // PCD COUNT; 1 for PLY
  std::size_t offset = 0;  // byte offset within a binary record
};

// Decodes the first element of each column in `want` from `bytes` starting at `data_pos`.
// Binary: fixed-size records. Ascii: whitespace-separated tokens, `count` per column.
std::vector<std::vector<double>> DecodeTable(const std::string& path, const std::string& bytes,
                                             std::size_t data_pos, bool binary,
                                             const std::vector<Column>& cols, std::size_t rows,
                                             const std::vector<int>& want,
                                             const std::string& data_field) {
  std::vector<std::vector<double>> out(want.size(), std::vector<double>(rows));
  if (binary) {
    std::size_t stride = 0;
    for (const Column& c : cols) stride += static_cast<std::size_t>(ScalarSize(c.type)) * c.count;
    const std::size_t have = bytes.size() - data_pos;
    if (stride != 0 && rows > have / stride) {
      Fail(path, data_field,
           "truncated: header promises " + std::to_string(rows) + " records of " +
               std::to_string(stride) + " bytes (" + std::to_string(rows * stride) +
               " bytes) but the file holds " + std::to_string(have) + " bytes of data");
    }
    const char* base = bytes.data() + data_pos;
    for (std::size_t r = 0; r < rows; ++r) {
      const char* rec = base + r * stride;
      for (std::size_t k = 0; k < want.size(); ++k) {
        const Column& c = cols[want[k]];
        out[k][r] = Decode(c.type, rec + c.offset);
      }
    }
    return out;
  }
  std::size_t tokens_per_row = 0;
  for (const Column& c : cols) tokens_per_row += c.count;
  // Token index (within a row) of each wanted column.
  std::vector<std::size_t> tok(cols.size());
  for (std::size_t i = 0, t = 0; i < cols.size(); t += cols[i].count, ++i) tok[i] = t;
  const char* p = bytes.c_str() + data_pos;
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
    for (std::size_t k = 0; k < want.size(); ++k) out[k][r] = row[tok[want[k]]];
  }
  return out;
}

// ---- PCD ----------------------------------------------------------------------------------

struct PcdFile {
  std::string bytes;
  std::vector<Column> cols;
  long width = -1;
  long height = -1;
  bool binary = false;
  std::size_t data_pos = 0;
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

PcdFile ParsePcd(const std::string& path) {
  PcdFile f;
  f.bytes = ReadFileBytes(path);
  std::vector<std::string> names, sizes, types, counts;
  long points = -1;
  bool have_data = false;
  std::size_t pos = 0;
  std::string line;
  while (NextLine(f.bytes, &pos, &line)) {
    const std::size_t first = line.find_first_not_of(" \t");
    if (first == std::string::npos || line[first] == '#') continue;
    std::vector<std::string> tok = SplitWs(line);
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
      if (args.size() != 1) Fail(path, "DATA", "expected 'DATA ascii' or 'DATA binary'");
      if (args[0] == "ascii") {
        f.binary = false;
      } else if (args[0] == "binary") {
        f.binary = true;
      } else if (args[0] == "binary_compressed") {
        Fail(path, "DATA", "binary_compressed PCD is not supported; save as binary or ascii");
      } else {
        Fail(path, "DATA", "unknown encoding '" + args[0] + "'");
      }
      have_data = true;
      f.data_pos = pos;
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
    c.count = static_cast<int>(ParseLong(counts[i], path, "COUNT"));
    if (c.count < 1) Fail(path, "COUNT", "field '" + names[i] + "': COUNT must be >= 1");
    c.offset = offset;
    offset += static_cast<std::size_t>(ScalarSize(c.type)) * c.count;
    f.cols.push_back(c);
  }
  return f;
}

int FindColumn(const std::vector<Column>& cols, const std::string& name) {
  for (std::size_t i = 0; i < cols.size(); ++i) {
    if (cols[i].name == name) return static_cast<int>(i);
  }
  return -1;
}

Points3 ReadPcd(const std::string& path, int* width, int* height) {
  const PcdFile f = ParsePcd(path);
  std::vector<int> want;
  for (const char* n : {"x", "y", "z"}) {
    const int i = FindColumn(f.cols, n);
    if (i < 0) Fail(path, "FIELDS", std::string("no field '") + n + "' (need x y z)");
    if (!IsFloat(f.cols[i].type))
      Fail(path, "TYPE", std::string("field '") + n + "' must be F (float32/float64)");
    if (f.cols[i].count != 1)
      Fail(path, "COUNT", std::string("field '") + n + "' must have COUNT 1");
    want.push_back(i);
  }
  const std::size_t n = static_cast<std::size_t>(f.width * f.height);
  const auto t = DecodeTable(path, f.bytes, f.data_pos, f.binary, f.cols, n, want, "DATA");
  Points3 P(3, static_cast<Eigen::Index>(n));
  for (std::size_t i = 0; i < n; ++i) {
    P.col(static_cast<Eigen::Index>(i)) = Vec3(t[0][i], t[1][i], t[2][i]);
  }
  if (width) *width = static_cast<int>(f.width);
  if (height) *height = static_cast<int>(f.height);
  return P;
}

// ---- PLY ----------------------------------------------------------------------------------

Scalar PlyScalar(const std::string& t, const std::string& path) {
  static const std::map<std::string, Scalar> kTypes = {
      {"char", Scalar::kI8},    {"int8", Scalar::kI8},     {"uchar", Scalar::kU8},
      {"uint8", Scalar::kU8},   {"short", Scalar::kI16},   {"int16", Scalar::kI16},
      {"ushort", Scalar::kU16}, {"uint16", Scalar::kU16},  {"int", Scalar::kI32},
      {"int32", Scalar::kI32},  {"uint", Scalar::kU32},    {"uint32", Scalar::kU32},
      {"float", Scalar::kF32},  {"float32", Scalar::kF32}, {"double", Scalar::kF64},
      {"float64", Scalar::kF64}};
  const auto it = kTypes.find(t);
  if (it == kTypes.end()) Fail(path, "property", "unknown PLY type '" + t + "'");
  return it->second;
}

Points3 ReadPly(const std::string& path, int* width, int* height) {
  const std::string bytes = ReadFileBytes(path);
  std::size_t pos = 0;
  std::string line;
  if (!NextLine(bytes, &pos, &line) || line != "ply") Fail(path, "ply", "missing 'ply' magic line");
  bool binary = false, have_format = false, have_end = false;
  std::vector<std::string> elements;
  long vertices = -1;
  std::vector<Column> cols;
  while (NextLine(bytes, &pos, &line)) {
    const std::vector<std::string> tok = SplitWs(line);
    if (tok.empty()) continue;
    if (tok[0] == "end_header") {
      have_end = true;
      break;
    }
    if (tok[0] == "comment" || tok[0] == "obj_info") continue;
    if (tok[0] == "format") {
      if (tok.size() != 3 || tok[2] != "1.0")
        Fail(path, "format", "expected 'format <encoding> 1.0'");
      if (tok[1] == "ascii") {
        binary = false;
      } else if (tok[1] == "binary_little_endian") {
        binary = true;
      } else {
        Fail(path, "format",
             "unsupported PLY encoding '" + tok[1] +
                 "' (ascii and binary_little_endian are accepted)");
      }
      have_format = true;
    } else if (tok[0] == "element") {
      if (tok.size() != 3) Fail(path, "element", "expected 'element <name> <count>'");
      elements.push_back(tok[1]);
      if (tok[1] == "vertex") {
        if (elements.size() != 1) Fail(path, "element", "'vertex' must be the first element");
        vertices = ParseLong(tok[2], path, "element");
        if (vertices < 0 || vertices > std::numeric_limits<int>::max()) {
          Fail(path, "element", "invalid vertex count " + tok[2]);
        }
      }
    } else if (tok[0] == "property") {
      if (elements.empty()) Fail(path, "property", "property before any element");
      if (elements.back() != "vertex") continue;  // properties of later elements are ignored
      if (tok.size() >= 2 && tok[1] == "list") {
        Fail(path, "property", "list properties in 'vertex' are not supported");
      }
      if (tok.size() != 3) Fail(path, "property", "expected 'property <type> <name>'");
      Column c;
      c.name = tok[2];
      c.type = PlyScalar(tok[1], path);
      c.offset = cols.empty() ? 0 : cols.back().offset + ScalarSize(cols.back().type);
      cols.push_back(c);
    } else {
      Fail(path, "header", "unknown PLY header line '" + line + "' (missing end_header?)");
    }
  }
  if (!have_end) Fail(path, "end_header", "missing (header truncated?)");
  if (!have_format) Fail(path, "format", "missing");
  if (vertices < 0) Fail(path, "element", "no 'element vertex'");
  std::vector<int> want;
  for (const char* n : {"x", "y", "z"}) {
    const int i = FindColumn(cols, n);
    if (i < 0) Fail(path, "property", std::string("no vertex property '") + n + "' (need x y z)");
    if (!IsFloat(cols[i].type))
      Fail(path, "property", std::string("'") + n + "' must be float or double");
    want.push_back(i);
  }
  const std::size_t n = static_cast<std::size_t>(vertices);
  const auto t = DecodeTable(path, bytes, pos, binary, cols, n, want, "vertex");
  Points3 P(3, static_cast<Eigen::Index>(n));
  for (std::size_t i = 0; i < n; ++i) {
    P.col(static_cast<Eigen::Index>(i)) = Vec3(t[0][i], t[1][i], t[2][i]);
  }
  if (width) *width = static_cast<int>(n);
  if (height) *height = 1;
  return P;
}

bool IsPly(const std::string& path) { return Lower(fs::path(path).extension().string()) == ".ply"; }

// ---- point validation shared by load and save ----------------------------------------------

// Organised clouds (height > 1) may mark no-return pixels with NaN; +-inf is never a valid
// measurement. Also rejects clouds without a single finite point and clouds whose median range
// suggests millimetres.
void ValidatePoints(const std::string& source, const std::string& field, const Points3& P,
                    int height, double max_median_range_m) {
  std::vector<double> ranges;
  ranges.reserve(static_cast<std::size_t>(P.cols()));
  for (Eigen::Index i = 0; i < P.cols(); ++i) {
    const Vec3 p = P.col(i);
    if (p.allFinite()) {
      ranges.push_back(p.norm());
      continue;
    }
    for (int k = 0; k < 3; ++k) {
      if (std::isinf(p[k])) Fail(source, field, "point " + std::to_string(i) + " is infinite");
    }
    if (height <= 1) {
      Fail(source, field,
           "point " + std::to_string(i) +
               " is NaN in an unorganised cloud (height 1); only organised clouds may mark "
               "no-return pixels with NaN");
    }
  }
  if (ranges.empty()) Fail(source, field, "cloud has no valid (finite) points");
  if (max_median_range_m > 0.0) {
    auto mid = ranges.begin() + static_cast<std::ptrdiff_t>(ranges.size() / 2);
    std::nth_element(ranges.begin(), mid, ranges.end());
    if (*mid > max_median_range_m) {
      Fail(source, field,
           "median range " + FormatDouble(*mid) + " m exceeds " + FormatDouble(max_median_range_m) +
               " m: the cloud is probably in millimetres; captures must be in metres");
    }
  }
}

void ValidateTruthValues(const std::string& source, const std::string& field, const ScanTruth& t) {
  for (std::size_t i = 0; i < t.label.size(); ++i) {
    if (t.label[i] < -1)
      Fail(source, field.empty() ? "label" : field + ".label",
           "value " + std::to_string(t.label[i]) + " < -1 at index " + std::to_string(i));
  }
  for (std::size_t i = 0; i < t.via_mirror.size(); ++i) {
    if (t.via_mirror[i] > 1)
      Fail(source, field.empty() ? "via_mirror" : field + ".via_mirror",
           "value " + std::to_string(t.via_mirror[i]) + " is not 0 or 1 at index " +
               std::to_string(i));
  }
  for (std::size_t i = 0; i < t.mirror_index.size(); ++i) {
    if (t.mirror_index[i] < -1)
      Fail(source, field.empty() ? "mirror_index" : field + ".mirror_index",
           "value " + std::to_string(t.mirror_index[i]) + " < -1 at index " + std::to_string(i));
  }
}

// ---- manifest -------------------------------------------------------------------------------

struct ManifestRobot {
  std::string id;
  std::vector<double> joints_deg;
};

struct ManifestScan {
  std::string cloud;
  std::string truth;  // empty if absent
  double tilt_deg = 0.0;
  double timestamp_s = 0.0;
  std::string sensor_id = "main";
  std::vector<ManifestRobot> robots;
  int width = 0;
  int height = 0;
};

struct Manifest {
  std::string cell;
  std::vector<ManifestScan> scans;
};

// Keys starting with "x_" are free for writers' own metadata; any other unknown key is an error
// (a typo such as "tilt" for "tilt_deg" must not be ignored silently).
void CheckKeys(const YAML::Node& map, const std::set<std::string>& known, const std::string& src,
               const std::string& prefix) {
  for (const auto& kv : map) {
    std::string key;
    try {
      key = kv.first.as<std::string>();
    } catch (const YAML::Exception&) {
      Fail(src, prefix.empty() ? "<key>" : prefix, "non-scalar key");
    }
    if (known.count(key) == 0 && key.rfind("x_", 0) != 0) {
      std::string list;
      for (const auto& k : known) list += (list.empty() ? "" : ", ") + k;
      Fail(src, prefix.empty() ? key : prefix + "." + key,
           "unknown key (known: " + list + "; use an 'x_' prefix for custom metadata)");
    }
  }
}

YAML::Node Require(const YAML::Node& map, const std::string& key, const std::string& src,
                   const std::string& field) {
  const YAML::Node n = map[key];
  if (!n.IsDefined() || n.IsNull()) Fail(src, field, "required field is missing");
  return n;
}

std::string AsString(const YAML::Node& n, const std::string& src, const std::string& field) {
  if (!n.IsScalar()) Fail(src, field, "expected a string");
  return n.as<std::string>();
}

double AsFiniteDouble(const YAML::Node& n, const std::string& src, const std::string& field) {
  if (!n.IsScalar()) Fail(src, field, "expected a number");
  double v = 0.0;
  try {
    v = n.as<double>();
  } catch (const YAML::Exception&) {
    Fail(src, field, "expected a number, got '" + n.Scalar() + "'");
  }
  if (!std::isfinite(v)) Fail(src, field, "must be finite, got '" + n.Scalar() + "'");
  return v;
}

int AsInt(const YAML::Node& n, const std::string& src, const std::string& field) {
  if (!n.IsScalar()) Fail(src, field, "expected an integer");
  try {
    return n.as<int>();
  } catch (const YAML::Exception&) {
    Fail(src, field, "expected an integer, got '" + n.Scalar() + "'");
  }
}

// Relative path inside the capture directory: neither absolute nor escaping via "..".
std::string CheckRelativePath(const std::string& p, const std::string& src,
                              const std::string& field) {
  if (p.empty()) Fail(src, field, "empty path");
  const fs::path fp(p);
  if (fp.is_absolute()) Fail(src, field, "'" + p + "' must be relative to the capture directory");
  for (const auto& part : fp.lexically_normal()) {
    if (part == "..") Fail(src, field, "'" + p + "' must not leave the capture directory");
  }
  return fp.lexically_normal().generic_string();
}

Manifest ParseManifest(const std::string& dir) {
  const std::string src = (fs::path(dir) / kCaptureManifestName).string();
  if (!fs::is_regular_file(src)) {
    Fail(src, "<file>", "capture manifest not found (is '" + dir + "' a capture directory?)");
  }
  YAML::Node root;
  try {
    root = YAML::LoadFile(src);
  } catch (const YAML::Exception& e) {
    Fail(src, "<yaml>", std::string("YAML syntax error: ") + e.what());
  }
  if (!root.IsMap()) Fail(src, "<root>", "manifest must be a YAML mapping");
  CheckKeys(root, {"format", "version", "cell", "units", "frame", "scans"}, src, "");

  const std::string format = AsString(Require(root, "format", src, "format"), src, "format");
  if (format != kCaptureFormatName) {
    Fail(src, "format", "unknown format '" + format + "' (expected '" + kCaptureFormatName + "')");
  }
  const int version = AsInt(Require(root, "version", src, "version"), src, "version");
  if (version != kCaptureFormatVersion) {
    Fail(src, "version",
         "unsupported version " + std::to_string(version) + " (this build reads " +
             std::to_string(kCaptureFormatVersion) + ")");
  }
  const std::string units = AsString(Require(root, "units", src, "units"), src, "units");
  if (units != "m") {
    Fail(src, "units",
         "units '" + units +
             "' are not supported: clouds must be in metres "
             "('units: m'); convert millimetres by dividing by 1000");
  }
  const std::string frame = AsString(Require(root, "frame", src, "frame"), src, "frame");
  if (frame != "tilted_sensor") {
    Fail(src, "frame",
         "frame '" + frame +
             "' is not supported: points must be in the tilted "
             "sensor frame S(theta) ('frame: tilted_sensor')");
  }
  Manifest m;
  m.cell = AsString(Require(root, "cell", src, "cell"), src, "cell");

  const YAML::Node scans = Require(root, "scans", src, "scans");
  if (!scans.IsSequence()) Fail(src, "scans", "expected a list of scans");
  if (scans.size() == 0) Fail(src, "scans", "capture has no scans");
  std::map<std::string, std::string> used_paths;  // normalised path -> field that used it
  auto claim = [&](const std::string& path, const std::string& field) {
    const auto [it, fresh] = used_paths.emplace(path, field);
    if (!fresh) Fail(src, field, "'" + path + "' is already used by " + it->second);
  };
  for (std::size_t i = 0; i < scans.size(); ++i) {
    const std::string f = Indexed("scans", i);
    const YAML::Node s = scans[i];
    if (!s.IsMap()) Fail(src, f, "expected a mapping");
    CheckKeys(s,
              {"cloud", "truth", "tilt_deg", "timestamp", "sensor_id", "robots", "width", "height"},
              src, f);
    ManifestScan ms;
    ms.cloud = CheckRelativePath(
        AsString(Require(s, "cloud", src, f + ".cloud"), src, f + ".cloud"), src, f + ".cloud");
    claim(ms.cloud, f + ".cloud");
    if (s["truth"].IsDefined() && !s["truth"].IsNull()) {
      ms.truth = CheckRelativePath(AsString(s["truth"], src, f + ".truth"), src, f + ".truth");
      claim(ms.truth, f + ".truth");
    }
    ms.tilt_deg =
        AsFiniteDouble(Require(s, "tilt_deg", src, f + ".tilt_deg"), src, f + ".tilt_deg");
    if (std::abs(ms.tilt_deg) > kMaxTiltDeg) {
      Fail(src, f + ".tilt_deg",
           "tilt " + FormatDouble(ms.tilt_deg) +
               " deg is outside [-90, 90] "
               "(degrees expected, not radians or encoder counts?)");
    }
    ms.timestamp_s =
        AsFiniteDouble(Require(s, "timestamp", src, f + ".timestamp"), src, f + ".timestamp");
    if (s["sensor_id"].IsDefined()) {
      ms.sensor_id = AsString(s["sensor_id"], src, f + ".sensor_id");
      if (ms.sensor_id.empty()) Fail(src, f + ".sensor_id", "must not be empty");
    }
    ms.width = AsInt(Require(s, "width", src, f + ".width"), src, f + ".width");
    ms.height = AsInt(Require(s, "height", src, f + ".height"), src, f + ".height");
    if (ms.width < 1) Fail(src, f + ".width", "must be >= 1");
    if (ms.height < 1) Fail(src, f + ".height", "must be >= 1");
    if (ms.width > std::numeric_limits<int>::max() / ms.height)
      Fail(src, f + ".width", "width * height too large");
    const YAML::Node robots = s["robots"];
    if (robots.IsDefined() && !robots.IsNull()) {
      if (!robots.IsSequence()) Fail(src, f + ".robots", "expected a list of {id, joints_deg}");
      std::set<std::string> ids;
      for (std::size_t r = 0; r < robots.size(); ++r) {
        const std::string fr = f + Indexed(".robots", r);
        const YAML::Node rn = robots[r];
        if (!rn.IsMap()) Fail(src, fr, "expected a mapping {id, joints_deg}");
        CheckKeys(rn, {"id", "joints_deg"}, src, fr);
        ManifestRobot mr;
        mr.id = AsString(Require(rn, "id", src, fr + ".id"), src, fr + ".id");
        if (mr.id.empty()) Fail(src, fr + ".id", "must not be empty");
        if (!ids.insert(mr.id).second) Fail(src, fr + ".id", "duplicate robot id '" + mr.id + "'");
        const YAML::Node j = Require(rn, "joints_deg", src, fr + ".joints_deg");
        if (!j.IsSequence()) Fail(src, fr + ".joints_deg", "expected a list of numbers (degrees)");
        for (std::size_t k = 0; k < j.size(); ++k) {
          mr.joints_deg.push_back(AsFiniteDouble(j[k], src, fr + Indexed(".joints_deg", k)));
        }
        ms.robots.push_back(std::move(mr));
      }
    }
    m.scans.push_back(std::move(ms));
  }
  return m;
}

std::string Quote(const std::string& s) {
  std::string out = "\"";
  for (char c : s) {
    if (c == '"' || c == '\\') {
      out += '\\';
      out += c;
    } else if (static_cast<unsigned char>(c) < 0x20) {
      char buf[8];
      std::snprintf(buf, sizeof(buf), "\\x%02x", static_cast<unsigned char>(c));
      out += buf;
    } else {
      out += c;
    }
  }
  return out + "\"";
}

std::string ScanFileName(std::size_t i, const char* suffix) {
  char buf[64];
  std::snprintf(buf, sizeof(buf), "scan_%03zu%s", i, suffix);
  return buf;
}

void ValidateForSave(const Capture& c, const SaveOptions& o) {
  const std::string src = "<capture>";
  if (c.scans.empty()) Fail(src, "scans", "capture has no scans");
  const bool with_truth = o.write_truth && !c.truth.empty();
  if (with_truth && c.truth.size() != c.scans.size()) {
    Fail(src, "truth",
         "has " + std::to_string(c.truth.size()) + " entries for " +
             std::to_string(c.scans.size()) + " scans");
  }
  for (std::size_t i = 0; i < c.scans.size(); ++i) {
    const Scan& s = c.scans[i];
    const std::string f = Indexed("scans", i);
    if (s.sensor_id.empty()) Fail(src, f + ".sensor_id", "must not be empty");
    if (!std::isfinite(s.tilt_rad) || std::abs(s.tilt_rad * 180.0 / kPi) > kMaxTiltDeg) {
      Fail(src, f + ".tilt_rad", "must be finite and within [-pi/2, pi/2]");
    }
    if (!std::isfinite(s.timestamp_s)) Fail(src, f + ".timestamp_s", "must be finite");
    if (s.width < 1 || s.height < 1) Fail(src, f + ".width", "width and height must be >= 1");
    if (s.points.cols() != static_cast<Eigen::Index>(s.width) * s.height) {
      Fail(src, f + ".points",
           "has " + std::to_string(s.points.cols()) + " points, width * height = " +
               std::to_string(static_cast<long>(s.width) * s.height));
    }
    std::set<std::string> ids;
    for (std::size_t r = 0; r < s.robots.size(); ++r) {
      const std::string fr = f + Indexed(".robots", r);
      if (s.robots[r].robot_id.empty()) Fail(src, fr + ".robot_id", "must not be empty");
      if (!ids.insert(s.robots[r].robot_id).second)
        Fail(src, fr + ".robot_id", "duplicate robot id");
      for (std::size_t k = 0; k < s.robots[r].joints_rad.size(); ++k) {
        if (!std::isfinite(s.robots[r].joints_rad[k])) {
          Fail(src, fr + Indexed(".joints_rad", k), "must be finite");
        }
      }
    }
    ValidatePoints(src, f + ".points", s.points, s.height, o.max_median_range_m);
    if (with_truth) {
      const ScanTruth& t = c.truth[i];
      const auto n = static_cast<std::size_t>(s.points.cols());
      if (t.label.size() != n || t.via_mirror.size() != n || t.mirror_index.size() != n) {
        Fail(src, Indexed("truth", i),
             "label/via_mirror/mirror_index must each have one entry per point");
      }
      ValidateTruthValues(src, Indexed("truth", i), t);
    }
  }
}

std::string ManifestText(const Capture& c, bool with_truth) {
  std::ostringstream m;
  m << "# mirrorcal capture manifest (docs/formats.md). Points: frame S(theta), metres.\n"
    << "format: " << kCaptureFormatName << "\n"
    << "version: " << kCaptureFormatVersion << "\n"
    << "cell: " << Quote(c.cell_name) << "\n"
    << "units: m\n"
    << "frame: tilted_sensor\n"
    << "scans:\n";
  for (std::size_t i = 0; i < c.scans.size(); ++i) {
    const Scan& s = c.scans[i];
    m << "  - cloud: " << ScanFileName(i, ".pcd") << "\n";
    if (with_truth) m << "    truth: " << ScanFileName(i, ".truth.pcd") << "\n";
    m << "    tilt_deg: " << FormatDouble(s.tilt_rad * 180.0 / kPi) << "\n"
      << "    timestamp: " << FormatDouble(s.timestamp_s) << "\n"
      << "    sensor_id: " << Quote(s.sensor_id) << "\n"
      << "    width: " << s.width << "\n"
      << "    height: " << s.height << "\n";
    if (s.robots.empty()) {
      m << "    robots: []\n";
      continue;
    }
    m << "    robots:\n";
    for (const RobotJoints& r : s.robots) {
      m << "      - id: " << Quote(r.robot_id) << "\n        joints_deg: [";
      for (std::size_t k = 0; k < r.joints_rad.size(); ++k) {
        m << (k ? ", " : "") << FormatDouble(r.joints_rad[k] * 180.0 / kPi);
      }
      m << "]\n";
    }
  }
  return m.str();
}

struct Fnv1a64 {
  std::uint64_t h = 14695981039346656037ull;
  void Update(const void* data, std::size_t n) {
    const auto* p = static_cast<const unsigned char*>(data);
    for (std::size_t i = 0; i < n; ++i) {
      h ^= p[i];
      h *= 1099511628211ull;
    }
  }
  void Update(const std::string& s) { Update(s.data(), s.size()); }
};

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

// ---- public API ---------------------------------------------------------------------------

void LoadOptions::Validate() const {
  if (std::isnan(max_median_range_m)) Fail("<options>", "max_median_range_m", "must not be NaN");
}

void SaveOptions::Validate() const {
  if (std::isnan(max_median_range_m)) Fail("<options>", "max_median_range_m", "must not be NaN");
}

Points3 ReadCloud(const std::string& path, int* width, int* height) {
  if (!fs::is_regular_file(path)) Fail(path, "<file>", "cloud file not found");
  const std::string ext = Lower(fs::path(path).extension().string());
  if (ext == ".pcd") return ReadPcd(path, width, height);
  if (ext == ".ply") return ReadPly(path, width, height);
  Fail(path, "<file>", "unknown cloud file extension '" + ext + "' (expected .pcd or .ply)");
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
  WriteFileAtomic(path, bytes);
}

void WritePlyColored(const std::string& path, const Points3& points,
                     const Eigen::Matrix<std::uint8_t, 3, Eigen::Dynamic>& colours,
                     const std::string& comment) {
  MIRRORCAL_CHECK(
      colours.cols() == points.cols(),
      "WritePlyColored: " << colours.cols() << " colours for " << points.cols() << " points");
  std::size_t n = 0;
  for (Eigen::Index i = 0; i < points.cols(); ++i) n += points.col(i).allFinite() ? 1 : 0;
  std::string c = comment;
  std::replace(c.begin(), c.end(), '\n', ' ');
  std::replace(c.begin(), c.end(), '\r', ' ');
  std::ostringstream h;
  h << "ply\nformat binary_little_endian 1.0\ncomment written by mirrorcal\n";
  if (!c.empty()) h << "comment " << c << "\n";
  h << "element vertex " << n << "\nproperty float x\nproperty float y\nproperty float z\n"
    << "property uchar red\nproperty uchar green\nproperty uchar blue\nend_header\n";
  std::string bytes = h.str();
  bytes.reserve(bytes.size() + n * 15);
  for (Eigen::Index i = 0; i < points.cols(); ++i) {
    if (!points.col(i).allFinite()) continue;
    for (int k = 0; k < 3; ++k) AppendRaw(&bytes, static_cast<float>(points(k, i)));
    for (int k = 0; k < 3; ++k) AppendRaw(&bytes, colours(k, i));
  }
  WriteFileAtomic(path, bytes);
}

ScanTruth ReadTruth(const std::string& path, int* width, int* height) {
  if (!fs::is_regular_file(path)) Fail(path, "<file>", "truth file not found");
  const PcdFile f = ParsePcd(path);
  std::vector<int> want;
  for (const char* n : {"label", "via_mirror", "mirror_index"}) {
    const int i = FindColumn(f.cols, n);
    if (i < 0)
      Fail(path, "FIELDS",
           std::string("no field '") + n + "' (need label via_mirror mirror_index)");
    if (IsFloat(f.cols[i].type))
      Fail(path, "TYPE", std::string("field '") + n + "' must be an integer type");
    want.push_back(i);
  }
  const std::size_t n = static_cast<std::size_t>(f.width * f.height);
  const auto t = DecodeTable(path, f.bytes, f.data_pos, f.binary, f.cols, n, want, "DATA");
  ScanTruth truth;
  truth.label.resize(n);
  truth.via_mirror.resize(n);
  truth.mirror_index.resize(n);
  for (std::size_t i = 0; i < n; ++i) {
    if (t[0][i] < -1 || t[0][i] > std::numeric_limits<std::int32_t>::max() ||
        t[0][i] != std::floor(t[0][i])) {
      Fail(path, "label",
           "invalid label " + FormatDouble(t[0][i]) + " at index " + std::to_string(i));
    }
    if (t[1][i] != 0 && t[1][i] != 1) {
      Fail(path, "via_mirror",
           "value " + FormatDouble(t[1][i]) + " is not 0 or 1 at index " + std::to_string(i));
    }
    if (t[2][i] < -1 || t[2][i] > std::numeric_limits<std::int16_t>::max() ||
        t[2][i] != std::floor(t[2][i])) {
      Fail(path, "mirror_index",
           "invalid mirror index " + FormatDouble(t[2][i]) + " at index " + std::to_string(i));
    }
    truth.label[i] = static_cast<std::int32_t>(t[0][i]);
    truth.via_mirror[i] = static_cast<std::uint8_t>(t[1][i]);
    truth.mirror_index[i] = static_cast<std::int16_t>(t[2][i]);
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
  WriteFileAtomic(path, bytes);
}

Capture LoadCapture(const std::string& dir, const LoadOptions& options) {
  options.Validate();
  const Manifest m = ParseManifest(dir);
  const std::string src = (fs::path(dir) / kCaptureManifestName).string();
  Capture c;
  c.cell_name = m.cell;
  for (std::size_t i = 0; i < m.scans.size(); ++i) {
    const ManifestScan& ms = m.scans[i];
    const std::string f = Indexed("scans", i);
    const std::string cloud_path = (fs::path(dir) / ms.cloud).string();
    if (!fs::is_regular_file(cloud_path)) {
      Fail(src, f + ".cloud", "cloud file '" + cloud_path + "' does not exist");
    }
    Scan s;
    s.sensor_id = ms.sensor_id;
    s.tilt_rad = ms.tilt_deg * kPi / 180.0;
    s.timestamp_s = ms.timestamp_s;
    for (const ManifestRobot& r : ms.robots) {
      RobotJoints j;
      j.robot_id = r.id;
      for (double d : r.joints_deg) j.joints_rad.push_back(d * kPi / 180.0);
      s.robots.push_back(std::move(j));
    }
    int w = 0, h = 0;
    s.points = ReadCloud(cloud_path, &w, &h);
    const long declared = static_cast<long>(ms.width) * ms.height;
    if (IsPly(cloud_path)) {
      // PLY has no image dimensions: the manifest supplies them (row-major vertex order).
      if (s.points.cols() != declared) {
        Fail(src, f + ".width",
             "width * height = " + std::to_string(declared) + " but '" + cloud_path + "' has " +
                 std::to_string(s.points.cols()) + " vertices");
      }
    } else if (w != ms.width || h != ms.height) {
      Fail(src, w != ms.width ? f + ".width" : f + ".height",
           "manifest says " + std::to_string(ms.width) + " x " + std::to_string(ms.height) +
               " but '" + cloud_path + "' has WIDTH " + std::to_string(w) + " HEIGHT " +
               std::to_string(h));
    }
    s.width = ms.width;
    s.height = ms.height;
    ValidatePoints(cloud_path, "points", s.points, s.height, options.max_median_range_m);
    if (options.load_truth) {
      if (ms.truth.empty()) {
        Fail(src, f + ".truth",
             "missing; LoadOptions::load_truth needs a truth file for every scan");
      }
      const std::string truth_path = (fs::path(dir) / ms.truth).string();
      if (!fs::is_regular_file(truth_path)) {
        Fail(src, f + ".truth", "truth file '" + truth_path + "' does not exist");
      }
      int tw = 0, th = 0;
      ScanTruth t = ReadTruth(truth_path, &tw, &th);
      if (static_cast<long>(tw) * th != declared || (!IsPly(cloud_path) && (tw != w || th != h))) {
        Fail(src, f + ".truth",
             "'" + truth_path + "' is " + std::to_string(tw) + " x " + std::to_string(th) +
                 ", the scan " + std::to_string(ms.width) + " x " + std::to_string(ms.height));
      }
      c.truth.push_back(std::move(t));
    }
    c.scans.push_back(std::move(s));
  }
  return c;
}

void SaveCapture(const Capture& capture, const std::string& dir, const SaveOptions& options) {
  options.Validate();
  ValidateForSave(capture, options);
  fs::path target = fs::path(dir).lexically_normal();
  if (target.filename().empty()) target = target.parent_path();  // trailing slash
  if (target.empty()) Fail(dir, "<dir>", "empty target directory");
  const fs::path parent = target.has_parent_path() ? target.parent_path() : fs::path(".");
  const std::string name = target.filename().string();
  std::error_code ec;
  if (!fs::is_directory(parent, ec))
    Fail(dir, "<dir>", "parent directory '" + parent.string() + "' does not exist");
  const bool exists = fs::exists(target, ec);
  if (exists) {
    if (!fs::is_directory(target, ec)) Fail(dir, "<dir>", "exists and is not a directory");
    if (!fs::is_empty(target, ec)) {
      if (!options.overwrite) {
        Fail(dir, "<dir>", "exists and is not empty; set SaveOptions::overwrite to replace it");
      }
      if (!fs::is_regular_file(target / kCaptureManifestName, ec)) {
        Fail(dir, "<dir>", "is not empty and holds no capture.yaml; refusing to replace it");
      }
    }
  }

  const bool with_truth = options.write_truth && !capture.truth.empty();
  const fs::path tmp = parent / ("." + name + ".tmp-" + TempSuffix());
  if (!fs::create_directory(tmp, ec) || ec) {
    Fail(dir, "<dir>", "cannot create temporary directory '" + tmp.string() + "': " + ec.message());
  }
  try {
    for (std::size_t i = 0; i < capture.scans.size(); ++i) {
      const Scan& s = capture.scans[i];
      WritePcdBinary((tmp / ScanFileName(i, ".pcd")).string(), s.points, s.width, s.height,
                     options.precision);
      if (with_truth) {
        WriteTruth((tmp / ScanFileName(i, ".truth.pcd")).string(), capture.truth[i], s.width,
                   s.height);
      }
    }
    WriteFileAtomic((tmp / kCaptureManifestName).string(), ManifestText(capture, with_truth));
  } catch (...) {
    fs::remove_all(tmp, ec);
    throw;
  }

  // Commit. POSIX rename cannot replace a non-empty directory, so an existing capture is first
  // moved aside and restored if the second rename fails; it is deleted only after success.
  fs::path old;
  if (exists) {
    old = parent / ("." + name + ".old-" + TempSuffix());
    fs::rename(target, old, ec);
    if (ec) {
      std::error_code ec2;
      fs::remove_all(tmp, ec2);
      Fail(dir, "<dir>", "cannot move existing directory aside: " + ec.message());
    }
  }
  fs::rename(tmp, target, ec);
  if (ec) {
    std::error_code ec2;
    if (!old.empty()) fs::rename(old, target, ec2);
    fs::remove_all(tmp, ec2);
    Fail(dir, "<dir>", "cannot rename temporary capture into place: " + ec.message());
  }
  if (!old.empty()) fs::remove_all(old, ec);
}

std::string HashCapture(const std::string& dir) {
  const Manifest m = ParseManifest(dir);
  const std::string src = (fs::path(dir) / kCaptureManifestName).string();
  Fnv1a64 h;
  h.Update(ReadFileBytes(src));
  for (std::size_t i = 0; i < m.scans.size(); ++i) {
    const std::string cloud_path = (fs::path(dir) / m.scans[i].cloud).string();
    if (!fs::is_regular_file(cloud_path)) {
      Fail(src, Indexed("scans", i) + ".cloud", "cloud file '" + cloud_path + "' does not exist");
    }
    const std::string bytes = ReadFileBytes(cloud_path);
    // Length-prefix path and content so that concatenation boundaries cannot collide.
    const std::uint64_t path_len = m.scans[i].cloud.size(), len = bytes.size();
    h.Update(&path_len, sizeof(path_len));
    h.Update(m.scans[i].cloud);
    h.Update(&len, sizeof(len));
    h.Update(bytes);
  }
  char buf[32];
  std::snprintf(buf, sizeof(buf), "fnv1a64:%016llx", static_cast<unsigned long long>(h.h));
  return buf;
}

}  // namespace mirrorcal::datasets
