// datasets::Document: one tree, printed as JSON and as YAML with the same keys and numbers that
// read back exactly.
#include "mirrorcal/datasets/document.hpp"

#include <gtest/gtest.h>
#include <yaml-cpp/yaml.h>

#include <cmath>
#include <cstdlib>
#include <cstring>
#include <limits>
#include <random>

namespace mirrorcal::datasets {
namespace {

TEST(ShortestNumber, RoundTripsRandomDoublesInFewDigits) {
  std::mt19937_64 rng(11);
  int trials = 0;
  while (trials < 20000) {
    const std::uint64_t bits = rng();
    double v;
    std::memcpy(&v, &bits, sizeof v);
    if (!std::isfinite(v)) continue;
    ++trials;
    const std::string s = ShortestNumber(v);
    EXPECT_EQ(std::strtod(s.c_str(), nullptr), v) << s;  // strtod: subnormals too
    EXPECT_LE(s.size(), 24u) << s;
  }
  // Values a person wrote: printed as written.
  EXPECT_EQ(ShortestNumber(0.06), "0.06");
  EXPECT_EQ(ShortestNumber(0.1 + 0.2), "0.30000000000000004");
  EXPECT_EQ(ShortestNumber(3.0), "3");
  EXPECT_EQ(ShortestNumber(-1e-5), "-1e-05");
  EXPECT_EQ(ShortestNumber(std::nan("")), "nan");
  EXPECT_EQ(ShortestNumber(-std::numeric_limits<double>::infinity()), "-inf");
}

Document Example() {
  Document d = Document::Object();
  d["schema"] = "x";
  d["zeta"] = 1;  // insertion order, not alphabetical
  d["alpha"] = 0.06;
  Document& block = d["block"];
  block["flag"] = true;
  block["big"] = std::numeric_limits<std::uint64_t>::max();
  block["neg"] = -7LL;
  block["nan"] = std::nan("");
  d["matrix"] = Document::Matrix(Eigen::Matrix2d{{1.0, 0.5}, {-0.25, 1e-300}});
  Document& list = d["list"] = Document::Array();
  Document& item = list.Append(Document::Object());
  item["path"] = "a b";
  list.Append(Document());  // null
  // Strings a YAML reader would take for something else stay strings.
  Document& tricky = d["tricky"];
  for (const char* s : {"true", "no", "0.5", "", "null", "~", "a: b", "- x", "#c", " lead",
                        "[1]", "{", "\"q\"", "tab\there", "line\nbreak", "\x01", "caf\xc3\xa9"})
    tricky.Append(std::string(s));
  d["last"] = "end";
  return d;
}

TEST(Document, YamlReadsBackWithTheSameKeysOrderAndValues) {
  const Document d = Example();
  const YAML::Node y = YAML::Load(d.Yaml());
  std::vector<std::string> keys;
  for (const auto& kv : y) keys.push_back(kv.first.as<std::string>());
  EXPECT_EQ(keys, (std::vector<std::string>{"schema", "zeta", "alpha", "block", "matrix", "list",
                                            "tricky", "last"}));
  EXPECT_EQ(y["alpha"].as<double>(), 0.06);
  EXPECT_EQ(y["block"]["flag"].as<bool>(), true);
  EXPECT_EQ(y["block"]["big"].as<std::uint64_t>(), std::numeric_limits<std::uint64_t>::max());
  EXPECT_EQ(y["block"]["neg"].as<long long>(), -7);
  EXPECT_TRUE(std::isnan(y["block"]["nan"].as<double>()));
  EXPECT_EQ(y["matrix"][1][1].as<double>(), 1e-300);
  EXPECT_EQ(y["matrix"][1][0].as<double>(), -0.25);
  EXPECT_EQ(y["list"][0]["path"].as<std::string>(), "a b");
  EXPECT_TRUE(y["list"][1].IsNull());
  const Document* tricky = d.Find("tricky");
  ASSERT_NE(tricky, nullptr);
  std::size_t i = 0;
  for (const Document& e : tricky->elements()) {
    const YAML::Node n = y["tricky"][i++];
    ASSERT_TRUE(n.IsScalar()) << e.string_value();
    EXPECT_EQ(n.as<std::string>(), e.string_value());
    if (n.Tag() == "?") {  // printed plain: a reader must not take it for a number or a bool
      double dv;
      bool bv;
      EXPECT_FALSE(YAML::convert<double>::decode(n, dv) || YAML::convert<bool>::decode(n, bv) ||
                   n.IsNull())
          << "'" << e.string_value() << "' would be read as a non-string";
    }
  }
  EXPECT_EQ(i, 17u);
}

TEST(Document, JsonHasTheSameTreeAndNullForNonFinite) {
  const Document d = Example();
  const std::string json = d.Json();
  // YAML's flow style reads JSON: the same keys at the same paths.
  const YAML::Node j = YAML::Load(json);
  const YAML::Node y = YAML::Load(d.Yaml());
  for (const auto& kv : y) EXPECT_TRUE(j[kv.first.as<std::string>()]) << kv.first.as<std::string>();
  EXPECT_EQ(j["alpha"].as<double>(), 0.06);
  EXPECT_TRUE(j["block"]["nan"].IsNull());
  EXPECT_NE(json.find("\"alpha\": 0.06, "), std::string::npos) << json;
  EXPECT_NE(json.find("\"line\\nbreak\""), std::string::npos);
  EXPECT_NE(json.find("\"\\u0001\""), std::string::npos);
  EXPECT_EQ(json.find('\n'), std::string::npos);  // one line
  EXPECT_NE(d.Json(2).find('\n'), std::string::npos);
  EXPECT_EQ(j["tricky"][0].as<std::string>(), "true");
}

TEST(Document, ReferencesStayValidWhileSiblingsAreAdded) {
  Document d;
  Document& a = d["a"];
  for (int k = 0; k < 100; ++k) d["k" + std::to_string(k)] = k;
  a["x"] = 1;  // a still points into d
  EXPECT_EQ(d.Find("a")->Find("x")->int_value(), 1);
  Document arr;
  Document& first = arr.Append(Document::Object());
  for (int k = 0; k < 100; ++k) arr.Append(k);
  first["y"] = 2;
  EXPECT_EQ(arr.elements().front().Find("y")->int_value(), 2);
}

TEST(Document, SettingAKeyTwiceReplacesItInPlace) {
  Document d;
  d["a"] = 1;
  d["b"] = 2;
  d["a"] = "one";
  EXPECT_EQ(d.members().size(), 2u);
  EXPECT_EQ(d.members().front().first, "a");
  EXPECT_EQ(d.members().front().second.string_value(), "one");
}

TEST(Document, MisuseIsALogicError) {
  Document arr = Document::Array();
  EXPECT_THROW(arr["k"], std::logic_error);
  Document obj = Document::Object();
  EXPECT_THROW(obj.Append(1), std::logic_error);
  EXPECT_EQ(obj.Find("missing"), nullptr);
}

}  // namespace
}  // namespace mirrorcal::datasets
