// PLY clouds (docs/formats.md): ascii, binary_little_endian and binary_big_endian vertices, and the coloured binary
// clouds written for viewers.
#include <algorithm>
#include <array>
#include <limits>
#include <map>
#include <sstream>
#include <string>
#include <vector>

#include "common.hpp"
#include "mirrorcal/datasets/file_io.hpp"
#include "mirrorcal/datasets/capture_io.hpp"
#include "mirrorcal/geometry/error.hpp"

namespace mirrorcal::datasets {

using internal::AppendRaw;
using internal::Column;
using internal::Fail;
using internal::Scalar;

namespace {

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

}  // namespace

Points3 internal::ReadPly(const std::string& path, int* width, int* height) {
  FileReader in(path);
  std::string line;
  if (!in.NextLine(&line) || line != "ply") Fail(path, "ply", "missing 'ply' magic line");
  bool binary = false, big_endian = false, have_format = false, have_end = false;
  std::vector<std::string> elements;
  long vertices = -1;
  std::vector<Column> cols;
  while (in.NextLine(&line)) {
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
      } else if (tok[1] == "binary_big_endian") {
        binary = true;
        big_endian = true;
      } else {
        Fail(path, "format",
             "unsupported PLY encoding '" + tok[1] +
                 "' (ascii, binary_little_endian and binary_big_endian are accepted)");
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
  std::array<int, 3> want{};
  const char* const names[3] = {"x", "y", "z"};
  for (int k = 0; k < 3; ++k) {
    const char* n = names[k];
    const int i = FindColumn(cols, n);
    if (i < 0) Fail(path, "property", std::string("no vertex property '") + n + "' (need x y z)");
    if (!IsFloat(cols[i].type))
      Fail(path, "property", std::string("'") + n + "' must be float or double");
    want[k] = i;
  }
  const std::size_t n = static_cast<std::size_t>(vertices);
  Points3 P = DecodeColumns(in, binary, cols, n, want, "vertex", big_endian);
  if (width) *width = static_cast<int>(n);
  if (height) *height = 1;
  return P;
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
  WriteFileAtomically(path, bytes);
}

}  // namespace mirrorcal::datasets
