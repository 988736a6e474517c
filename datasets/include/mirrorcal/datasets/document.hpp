#pragma once
/// @file document.hpp
/// The one serialiser of the project's result documents: a small ordered tree (objects keep the
/// order their keys were set in) that prints as JSON and as YAML with the same keys and the same
/// numbers. A calibration file (YAML) and `mirrorcal calibrate --json` are the same Document
/// printed two ways, so a key never exists in one and not in the other.
///
/// Numbers are printed in the shortest form that reads back to the same double (C++17
/// std::to_chars): 0.06, not 0.059999999999999998. JSON is printed by nlohmann-json, YAML by
/// yaml-cpp; neither type appears here.

#include <cstdint>
#include <list>
#include <string>
#include <utility>
#include <vector>

#include <Eigen/Core>

namespace mirrorcal::datasets {

/// The shortest decimal that round-trips to `v` (std::to_chars, e.g. "0.1", "1e-05", "3").
/// Non-finite values give "nan", "inf", "-inf" (JSON writers print them as null instead).
std::string ShortestNumber(double v);

class Document {
 public:
  enum class Kind { kNull, kBool, kInt, kNumber, kString, kArray, kObject };

  Document() = default;  ///< null
  Document(bool v);      // NOLINT: implicit on purpose, so doc["k"] = 3.5 reads naturally
  Document(int v);
  Document(long v);
  Document(long long v);
  Document(unsigned v);
  Document(unsigned long v);
  Document(unsigned long long v);
  Document(double v);
  Document(const char* v);
  Document(std::string v);
  /// A vector as an array of numbers.
  static Document Vector(const Eigen::Ref<const Eigen::VectorXd>& v);
  /// A matrix as an array of rows (each an array of numbers).
  static Document Matrix(const Eigen::Ref<const Eigen::MatrixXd>& M);
  /// A list of strings as an array.
  static Document Strings(const std::vector<std::string>& items);
  static Document Object();
  static Document Array();

  Kind kind() const { return kind_; }
  /// Object access: the value under `key`, inserted (null) at the end when absent. A null
  /// document becomes an object on first use.
  Document& operator[](const std::string& key);
  /// Object lookup: nullptr when this is not an object or has no such key.
  const Document* Find(const std::string& key) const;
  /// Array append (a null document becomes an array). Returns the appended element.
  Document& Append(Document v);

  /// JSON (RFC 8259). indent < 0: one line with ", " and ": " separators; otherwise pretty
  /// printed with that many spaces. Non-finite numbers print as null.
  std::string Json(int indent = -1) const;
  /// YAML block style; arrays of scalars in flow style ([1, 2, 3]), so a 4x4 matrix is four
  /// short lines. Strings that would read back as another type ("true", "0.5", "") are
  /// quoted; non-finite numbers print as .nan / .inf. Ends with a newline.
  std::string Yaml() const;

  // Scalar access (for the printers and tests).
  bool bool_value() const { return bool_; }
  long long int_value() const { return int_; }
  bool int_is_unsigned() const { return unsigned_; }
  double number_value() const { return number_; }
  const std::string& string_value() const { return string_; }
  const std::list<Document>& elements() const { return elements_; }
  const std::list<std::pair<std::string, Document>>& members() const { return members_; }

 private:
  Kind kind_ = Kind::kNull;
  bool bool_ = false;
  bool unsigned_ = false;  // int_ holds the bits of an unsigned value above LLONG_MAX
  long long int_ = 0;
  double number_ = 0.0;
  std::string string_;
  // Lists, so that a reference returned by operator[] or Append stays valid while siblings are
  // added (doc["a"]["x"] = 1 after a `Document& a = doc["a"]` and doc["b"] = 2).
  std::list<Document> elements_;
  std::list<std::pair<std::string, Document>> members_;
};

}  // namespace mirrorcal::datasets
