// Table1Options: the columns and displacements it asks for, and Validate's field names.
#include <gtest/gtest.h>

#include "mirrorcal/studies/table1.hpp"

namespace mirrorcal::studies {
namespace {

TEST(Table1Options, ColumnsAndDisplacements) {
  Table1Options o;
  EXPECT_EQ(o.Displacements(), (std::vector<double>{0.0, 2.0}));
  std::vector<std::string> names;
  for (const Table1Column& c : o.Columns()) names.push_back(c.name);
  EXPECT_EQ(names, (std::vector<std::string>{"direct", "reflection", "direct+reflection", "two-sensors",
                                             "nominal@+2.000", "calibrated@+2.000"}));
  o.displacement_deg = 0.0;
  EXPECT_EQ(o.Columns().size(), 4u);
  o.sweep_deg = {1.0, -1.0, 0.0, 1.0004, 3.0};
  EXPECT_EQ(o.Displacements(), (std::vector<double>{0.0, -1.0, 1.0, 3.0}));
  EXPECT_EQ(o.Columns().size(), 4u + 6u);
  EXPECT_EQ(o.Columns()[4].name, "nominal@-1.000");
  EXPECT_EQ(o.Columns()[5].plane, Table1Plane::kCalibrated);
}

TEST(Table1Options, ValidateNamesTheField) {
  EXPECT_EQ(Table1Options{}.Validate(), "");
  auto field = [](Table1Options o) {
    const std::string e = o.Validate();
    return e.substr(0, e.find(':'));
  };
  Table1Options o;
  o.scenes = 0;
  EXPECT_EQ(field(o), "scenes");
  o = {};
  o.frames = 1000;
  EXPECT_EQ(field(o), "frames");
  o = {};
  o.displacement_deg = std::nan("");
  EXPECT_EQ(field(o), "displacement_deg");
  o = {};
  o.sweep_deg = {20.0};
  EXPECT_EQ(field(o), "sweep_deg");
  o = {};
  o.detector.min_score = 2.0;
  EXPECT_EQ(field(o).rfind("detector.", 0), 0u);
  o = {};
  o.shard_index = 3;
  o.shard_count = 2;
  EXPECT_EQ(field(o), "shard_index");
  o = {};
  o.coverage_tolerance_m = -1.0;
  EXPECT_EQ(field(o), "coverage_tolerance_m");
}

}  // namespace
}  // namespace mirrorcal::studies
