#include "mirrorcal/datasets/document.hpp"

#include <yaml-cpp/yaml.h>

#include <charconv>
#include <cmath>
#include <limits>
#include <nlohmann/json.hpp>
#include <stdexcept>

namespace mirrorcal::datasets {

std::string ShortestNumber(double v) {
  if (std::isnan(v)) return "nan";
  if (std::isinf(v)) return v > 0 ? "inf" : "-inf";
  char buf[64];
  const auto r = std::to_chars(buf, buf + sizeof(buf), v);  // shortest round trip (C++17)
  return std::string(buf, r.ptr);
}

Document::Document(bool v) : kind_(Kind::kBool), bool_(v) {}
Document::Document(int v) : kind_(Kind::kInt), int_(v) {}
Document::Document(long v) : kind_(Kind::kInt), int_(v) {}
Document::Document(long long v) : kind_(Kind::kInt), int_(v) {}
Document::Document(unsigned v) : kind_(Kind::kInt), int_(v) {}
Document::Document(unsigned long v) : Document(static_cast<unsigned long long>(v)) {}
Document::Document(unsigned long long v)
    : kind_(Kind::kInt),
      unsigned_(v > static_cast<unsigned long long>(std::numeric_limits<long long>::max())),
      int_(static_cast<long long>(v)) {}
Document::Document(double v) : kind_(Kind::kNumber), number_(v) {}
Document::Document(const char* v) : kind_(Kind::kString), string_(v) {}
Document::Document(std::string v) : kind_(Kind::kString), string_(std::move(v)) {}

Document Document::Object() {
  Document d;
  d.kind_ = Kind::kObject;
  return d;
}

Document Document::Array() {
  Document d;
  d.kind_ = Kind::kArray;
  return d;
}

Document Document::Vector(const Eigen::Ref<const Eigen::VectorXd>& v) {
  Document d = Array();
  for (Eigen::Index i = 0; i < v.size(); ++i) d.Append(v[i]);
  return d;
}

Document Document::Matrix(const Eigen::Ref<const Eigen::MatrixXd>& M) {
  Document d = Array();
  for (Eigen::Index r = 0; r < M.rows(); ++r) d.Append(Vector(M.row(r).transpose()));
  return d;
}

Document Document::Strings(const std::vector<std::string>& items) {
  Document d = Array();
  for (const std::string& s : items) d.Append(s);
  return d;
}

Document& Document::operator[](const std::string& key) {
  if (kind_ == Kind::kNull) kind_ = Kind::kObject;
  if (kind_ != Kind::kObject) throw std::logic_error("Document: key '" + key + "' on a non-object");
  for (auto& [k, v] : members_)
    if (k == key) return v;
  members_.emplace_back(key, Document());
  return members_.back().second;
}

const Document* Document::Find(const std::string& key) const {
  if (kind_ != Kind::kObject) return nullptr;
  for (const auto& [k, v] : members_)
    if (k == key) return &v;
  return nullptr;
}

Document& Document::Append(Document v) {
  if (kind_ == Kind::kNull) kind_ = Kind::kArray;
  if (kind_ != Kind::kArray) throw std::logic_error("Document: append to a non-array");
  elements_.push_back(std::move(v));
  return elements_.back();
}

namespace {

nlohmann::ordered_json ToJson(const Document& d) {
  using Kind = Document::Kind;
  switch (d.kind()) {
    case Kind::kNull:
      return nullptr;
    case Kind::kBool:
      return d.bool_value();
    case Kind::kInt:
      if (d.int_is_unsigned()) return static_cast<unsigned long long>(d.int_value());
      return d.int_value();
    case Kind::kNumber:
      // nlohmann prints a double in its shortest round-trip form; JSON has no NaN.
      if (!std::isfinite(d.number_value())) return nullptr;
      return d.number_value();
    case Kind::kString:
      return d.string_value();
    case Kind::kArray: {
      nlohmann::ordered_json a = nlohmann::ordered_json::array();
      for (const Document& e : d.elements()) a.push_back(ToJson(e));
      return a;
    }
    case Kind::kObject: {
      nlohmann::ordered_json o = nlohmann::ordered_json::object();
      for (const auto& [k, v] : d.members()) o[k] = ToJson(v);
      return o;
    }
  }
  return nullptr;
}

bool IsScalar(const Document& d) {
  return d.kind() != Document::Kind::kArray && d.kind() != Document::Kind::kObject;
}

// A string that a YAML reader would take for something else (number, bool, null) or that is
// empty must be quoted; yaml-cpp quotes only what is syntactically unsafe.
bool NeedsQuotes(const std::string& s) {
  if (s.empty()) return true;
  YAML::Node n;
  try {
    n = YAML::Load(s);
  } catch (const YAML::Exception&) {
    return true;
  }
  // Not read back as this very string (a list, a map, an escape, a comment...): quote it.
  if (!n.IsScalar() || n.Scalar() != s) return true;
  double dv;
  bool bv;
  if (YAML::convert<double>::decode(n, dv) || YAML::convert<bool>::decode(n, bv)) return true;
  return s == "~" || s == "null" || s == "Null" || s == "NULL";
}

void Emit(YAML::Emitter& out, const Document& d) {
  using Kind = Document::Kind;
  switch (d.kind()) {
    case Kind::kNull:
      out << YAML::Null;
      return;
    case Kind::kBool:
      out << d.bool_value();
      return;
    case Kind::kInt:
      if (d.int_is_unsigned()) {
        out << static_cast<unsigned long long>(d.int_value());
      } else {
        out << d.int_value();
      }
      return;
    case Kind::kNumber: {
      const double v = d.number_value();
      if (std::isnan(v)) {
        out << ".nan";
      } else if (std::isinf(v)) {
        out << (v > 0 ? ".inf" : "-.inf");
      } else {
        std::string s = ShortestNumber(v);
        out << s;  // a plain scalar: digits, '.', '-', 'e' only
      }
      return;
    }
    case Kind::kString:
      if (NeedsQuotes(d.string_value())) out << YAML::DoubleQuoted;
      out << d.string_value();
      return;
    case Kind::kArray: {
      bool all_scalars = true;
      for (const Document& e : d.elements()) all_scalars = all_scalars && IsScalar(e);
      if (all_scalars) out << YAML::Flow;
      out << YAML::BeginSeq;
      for (const Document& e : d.elements()) Emit(out, e);
      out << YAML::EndSeq;
      return;
    }
    case Kind::kObject:
      out << YAML::BeginMap;
      for (const auto& [k, v] : d.members()) {
        out << YAML::Key;
        if (NeedsQuotes(k)) out << YAML::DoubleQuoted;
        out << k << YAML::Value;
        Emit(out, v);
      }
      out << YAML::EndMap;
      return;
  }
}

}  // namespace

std::string Document::Json(int indent) const {
  const nlohmann::ordered_json j = ToJson(*this);
  if (indent >= 0) return j.dump(indent);
  // One line, with the separators the project's other JSON uses (", " and ": ").
  std::string compact = j.dump();
  std::string out;
  out.reserve(compact.size() + compact.size() / 8);
  bool in_string = false;
  for (std::size_t i = 0; i < compact.size(); ++i) {
    const char c = compact[i];
    out.push_back(c);
    if (in_string) {
      if (c == '\\') {
        out.push_back(compact[++i]);
      } else if (c == '"') {
        in_string = false;
      }
    } else if (c == '"') {
      in_string = true;
    } else if (c == ',' || c == ':') {
      out.push_back(' ');
    }
  }
  return out;
}

std::string Document::Yaml() const {
  YAML::Emitter out;
  Emit(out, *this);
  return std::string(out.c_str()) + "\n";
}

}  // namespace mirrorcal::datasets
