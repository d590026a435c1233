// The measurements' outputs (measure/output.hpp): /fields, /fields_average
// with the scalars beside a window, /escapes, each read back with the HDF5 C
// API and compared exactly; their sidecar collections, a run killed by
// SIGKILL, grids and arrays that do not fit.
#include "granflow/measure/output.hpp"

#include <gtest/gtest.h>
#include <hdf5.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cmath>
#include <csignal>
#include <cstdio>
#include <fstream>
#include <limits>
#include <sstream>
#include <stdexcept>
#include <string>
#include <vector>

#include "granflow/xdmf.hpp"
#include "h5md_testing.hpp"

namespace granflow {
namespace {

using namespace h5md_testing;
using measure::AverageScalars;
using measure::EscapeTable;

class MeasureOutputTest : public H5mdWriterTest {};

// ---- binned fields -------------------------------------------------------------

// A 4 x 3 grid from (-1, 0); the test box is 50 x 60 x 20 (depth 20).
measure::BinGrid field_grid() {
  measure::BinGrid g;
  g.x0 = -1.0;
  g.x1 = 7.0;
  g.y0 = 0.0;
  g.y1 = 4.5;
  g.nx = 4;
  g.ny = 3;
  g.periodic_y = true;
  return g;
}

// The outputs of a file, on the grid above and the test box.
struct Outputs {
  measure::FieldsOutput fields{test_box(), field_grid()};
  measure::AveragesOutput averages{test_box(), field_grid()};
  measure::EscapesOutput escapes;
};

// Every value a function of (field, frame, bin); NaN in bin 5 of every field
// but the counts (an empty bin), to see that NaN survives.
double field_value(std::size_t field, int frame, std::size_t bin) {
  if (bin == 5 && field > 2) return std::numeric_limits<double>::quiet_NaN();
  return 100.0 * static_cast<double>(field) + frame + 1e-3 * static_cast<double>(bin) + 1.0 / 3.0;
}

measure::FieldSample make_sample(int frame) {
  measure::FieldSample s;
  s.grid = field_grid();
  s.time = -1.0;  // not what the writer stores: it takes the time it is given
  for (std::size_t f = 0; f < measure::kFieldCount; ++f) {
    s.values[f].resize(s.grid.size());
    for (std::size_t b = 0; b < s.grid.size(); ++b) s.values[f][b] = field_value(f, frame, b);
  }
  return s;
}

double field_time(int frame) { return 0.5 * frame + 0.1; }

measure::FieldAverage make_average(int window) {
  measure::FieldAverage a;
  a.grid = field_grid();
  a.samples = static_cast<std::size_t>(10 + window);
  a.t_first = 125.0 * window;
  a.t_last = 125.0 * window + 124.5;
  a.confidence = 0.95;
  const std::size_t n = a.grid.size();
  for (std::size_t f = 0; f < measure::kFieldCount; ++f) {
    a.count[f].resize(n);
    a.mean[f].resize(n);
    a.sem[f].resize(n);
    a.half_width[f].resize(n);
    for (std::size_t b = 0; b < n; ++b) {
      a.count[f][b] = static_cast<std::int64_t>(f * 1000 + b) + window;
      a.mean[f][b] = field_value(f, window, b);
      a.sem[f][b] = 0.5 * field_value(f, window, b);
      a.half_width[f][b] = 1.96 * field_value(f, window, b);
    }
  }
  for (std::size_t b = 0; b < n; ++b) {
    a.shear_rate_of_mean.push_back(-1.0 * static_cast<double>(b) - window);
    a.fraction_large_of_counts.push_back(0.01 * static_cast<double>(b) + window);
    a.fraction_small_of_counts.push_back(1.0 - 0.01 * static_cast<double>(b) + window);
  }
  return a;
}

// Expects exactly `frames` field frames as make_sample wrote them.
void expect_fields(const File& file, int frames) {
  const auto uf = static_cast<hsize_t>(frames);
  const std::size_t bins = field_grid().size();
  for (std::size_t f = 0; f < measure::kFieldCount; ++f) {
    const std::string base = "/fields/" + std::string(measure::field_name(measure::kAllFields[f]));
    SCOPED_TRACE(base);
    ASSERT_EQ(dims_of(file, base + "/value"), (std::vector<hsize_t>{uf, 3, 4}));
    const auto value = doubles(file, base + "/value");
    for (int k = 0; k < frames; ++k)
      for (std::size_t b = 0; b < bins; ++b) {
        const double expected = field_value(f, k, b);
        const double got = value[static_cast<std::size_t>(k) * bins + b];
        if (std::isnan(expected))
          EXPECT_TRUE(std::isnan(got)) << "frame " << k << " bin " << b;
        else
          EXPECT_EQ(got, expected) << "frame " << k << " bin " << b;
      }
    const auto steps = int64s(file, base + "/step");
    const auto times = doubles(file, base + "/time");
    ASSERT_EQ(steps.size(), uf);
    ASSERT_EQ(times.size(), uf);
    for (int k = 0; k < frames; ++k) {
      EXPECT_EQ(steps[static_cast<std::size_t>(k)], step_of(k));
      EXPECT_EQ(times[static_cast<std::size_t>(k)], field_time(k));
    }
  }
}

TEST_F(MeasureOutputTest, FieldsRoundTripExactlyWithTheGridAndUnits) {
  Grains g = make_grains(4);
  {
    H5mdWriter w(path_, test_box(), kSceneJson);
    Outputs o;
    for (int k = 0; k < 3; ++k) {
      set_frame_state(g, k);
      w.write_frame(step_of(k), time_of(k), g, observables_of(k));
      o.fields.write(w, step_of(k), field_time(k), make_sample(k));
    }
    EXPECT_EQ(o.fields.frames(), 3);
    EXPECT_EQ(w.frames(), 3);
  }
  expect_frames(path_, 4, 3);  // the particle frames are untouched by the fields
  File file(path_);
  expect_fields(file, 3);
  EXPECT_EQ(numeric_attribute<double>(file, "/fields", "x_edges", H5T_NATIVE_DOUBLE),
            (std::vector<double>{-1.0, 1.0, 3.0, 5.0, 7.0}));
  EXPECT_EQ(numeric_attribute<double>(file, "/fields", "y_edges", H5T_NATIVE_DOUBLE),
            (std::vector<double>{0.0, 1.5, 3.0, 4.5}));
  EXPECT_EQ(numeric_attribute<double>(file, "/fields", "bin_size", H5T_NATIVE_DOUBLE),
            (std::vector<double>{2.0, 1.5}));
  EXPECT_EQ(numeric_attribute<double>(file, "/fields", "depth", H5T_NATIVE_DOUBLE),
            std::vector<double>{20.0});
  const std::vector<std::pair<std::string, std::string>> units = {
      {"/fields/count_large/value", "1"},    {"/fields/fraction_small/value", "1"},
      {"/fields/solids_fraction/value", "1"}, {"/fields/uy/value", "sqrt(g d_p)"},
      {"/fields/speed/value", "sqrt(g d_p)"}, {"/fields/T/value", "g d_p"},
      {"/fields/Ty_minus_Tx/value", "g d_p"}, {"/fields/shear_rate/value", "sqrt(g/d_p)"},
      {"/fields/wz/value", "sqrt(g/d_p)"},
      {"/fields/ux/time", "sqrt(d_p/g)"}};
  for (const auto& [object, unit] : units)
    EXPECT_EQ(string_attribute(file, object, "unit"), std::vector<std::string>{unit}) << object;
  EXPECT_EQ(stored_type_class(file, "/fields/ux/value"), H5T_FLOAT);
  EXPECT_EQ(stored_type_size(file, "/fields/ux/value"), 8u);
  EXPECT_FALSE(exists(file, "/fields_average"));
}

TEST_F(MeasureOutputTest, FieldAveragesRoundTripExactly) {
  {
    H5mdWriter w(path_, test_box(), kSceneJson);
    Outputs o;
    o.fields.write(w, step_of(0), field_time(0), make_sample(0));
    o.averages.write(w, make_average(0));
    o.averages.write(w, make_average(1));
    EXPECT_EQ(o.averages.windows(), 2);
  }
  File file(path_);
  const std::size_t bins = field_grid().size();
  EXPECT_EQ(numeric_attribute<double>(file, "/fields_average", "confidence", H5T_NATIVE_DOUBLE),
            std::vector<double>{0.95});
  EXPECT_EQ(numeric_attribute<double>(file, "/fields_average", "bin_size", H5T_NATIVE_DOUBLE),
            (std::vector<double>{2.0, 1.5}));
  EXPECT_EQ(numeric_attribute<double>(file, "/fields_average", "depth", H5T_NATIVE_DOUBLE),
            std::vector<double>{20.0});
  auto same = [](double got, double expected) {
    return std::isnan(expected) ? std::isnan(got) : got == expected;
  };
  for (std::size_t f = 0; f < measure::kFieldCount; ++f) {
    const std::string base =
        "/fields_average/" + std::string(measure::field_name(measure::kAllFields[f]));
    SCOPED_TRACE(base);
    EXPECT_EQ(doubles(file, base + "/t_first"), (std::vector<double>{0.0, 125.0}));
    EXPECT_EQ(doubles(file, base + "/t_last"), (std::vector<double>{124.5, 249.5}));
    EXPECT_EQ(int64s(file, base + "/samples"), (std::vector<std::int64_t>{10, 11}));
    for (const char* name : {"mean", "sem", "half_width", "count"})
      ASSERT_EQ(dims_of(file, base + "/" + name), (std::vector<hsize_t>{2, 3, 4})) << name;
    const auto mean = doubles(file, base + "/mean");
    const auto sem = doubles(file, base + "/sem");
    const auto half = doubles(file, base + "/half_width");
    const auto count = int64s(file, base + "/count");
    for (int w = 0; w < 2; ++w) {
      const measure::FieldAverage a = make_average(w);
      for (std::size_t b = 0; b < bins; ++b) {
        const std::size_t at = static_cast<std::size_t>(w) * bins + b;
        EXPECT_TRUE(same(mean[at], a.mean[f][b])) << "window " << w << " bin " << b;
        EXPECT_TRUE(same(sem[at], a.sem[f][b])) << "window " << w << " bin " << b;
        EXPECT_TRUE(same(half[at], a.half_width[f][b])) << "window " << w << " bin " << b;
        EXPECT_EQ(count[at], a.count[f][b]) << "window " << w << " bin " << b;
      }
    }
  }
  struct Derived {
    const char* name;
    std::vector<double> measure::FieldAverage::*member;
  };
  using A = measure::FieldAverage;
  for (const Derived& d : {Derived{"shear_rate_of_mean", &A::shear_rate_of_mean},
                           Derived{"fraction_large_of_counts", &A::fraction_large_of_counts},
                           Derived{"fraction_small_of_counts", &A::fraction_small_of_counts}}) {
    const std::string base = std::string("/fields_average/") + d.name;
    SCOPED_TRACE(base);
    EXPECT_FALSE(exists(file, base + "/sem"));
    EXPECT_EQ(int64s(file, base + "/samples"), (std::vector<std::int64_t>{10, 11}));
    const auto mean = doubles(file, base + "/mean");
    ASSERT_EQ(mean.size(), 2 * bins);
    for (int w = 0; w < 2; ++w)
      for (std::size_t b = 0; b < bins; ++b)
        EXPECT_EQ(mean[static_cast<std::size_t>(w) * bins + b], (make_average(w).*d.member)[b]);
  }
  EXPECT_EQ(string_attribute(file, "/fields_average/shear_rate_of_mean/mean", "unit"),
            std::vector<std::string>{"sqrt(g/d_p)"});
}

TEST_F(MeasureOutputTest, KilledRunAfterAFieldsFrameLeavesEveryFrame) {
  ASSERT_NO_FATAL_FAILURE(write_then_sigkill([&] {
    Grains g = make_grains(4);
    H5mdWriter w(path_, test_box(), kSceneJson, H5mdOptions{.xdmf = true});
    Outputs o;
    for (int k = 0; k < 2; ++k) {
      set_frame_state(g, k);
      w.write_frame(step_of(k), time_of(k), g, observables_of(k));
      o.fields.write(w, step_of(k), field_time(k), make_sample(k));
    }
    o.averages.write(w, make_average(0));
    std::raise(SIGKILL);  // the writer still open
  }));
  expect_frames(path_, 4, 2);
  File file(path_);
  expect_fields(file, 2);
  EXPECT_EQ(dims_of(file, "/fields_average/T/mean"), (std::vector<hsize_t>{1, 3, 4}));
  // The sidecars name exactly what the file holds.
  const std::string xdmf = xdmf::sidecar_path(path_);
  std::ifstream in(xdmf);
  std::stringstream ss;
  ss << in.rdbuf();
  const std::string doc = ss.str();
  EXPECT_NE(doc.find("Dimensions=\"2 4 3\" NumberType=\"Float\""), std::string::npos) << doc;
  EXPECT_NE(doc.find("Dimensions=\"2 3 4\" NumberType=\"Float\""), std::string::npos) << doc;
  std::remove(xdmf.c_str());
  std::remove(xdmf::sidecar_path(path_, ".average.xdmf").c_str());
}

// The particle sidecar is rewritten when its frames have doubled (or 10 s
// have passed: not within this test) and by close(); the average sidecar
// after every window.
TEST_F(MeasureOutputTest, XdmfSidecarsFollowTheWritesAndListEveryFrameAtClose) {
  const std::string xdmf = xdmf::sidecar_path(path_);
  const std::string average = xdmf::sidecar_path(path_, ".average.xdmf");
  auto text = [](const std::string& p) {
    std::ifstream in(p);
    std::stringstream ss;
    ss << in.rdbuf();
    return ss.str();
  };
  auto count = [](const std::string& t, const std::string& what) {
    std::size_t n = 0;
    for (std::size_t at = t.find(what); at != std::string::npos; at = t.find(what, at + 1)) ++n;
    return n;
  };
  {
    H5mdWriter w(path_, test_box(), kSceneJson, H5mdOptions{.xdmf = true});
    Outputs o;
    EXPECT_EQ(w.sidecar_paths(), std::vector<std::string>{xdmf});
    EXPECT_EQ(count(text(xdmf), "<Grid"), 0u);  // written at once, empty
    Grains g = make_grains(4);
    w.write_frame(step_of(0), time_of(0), g, {});
    EXPECT_EQ(count(text(xdmf), "<Grid Name=\"particles\" GridType=\"Uniform\""), 1u);
    EXPECT_EQ(count(text(xdmf), "<Grid Name=\"fields\""), 0u);
    o.fields.write(w, step_of(0), field_time(0), make_sample(0));  // 2 frames: doubled
    EXPECT_EQ(count(text(xdmf), "<Grid Name=\"fields\" GridType=\"Uniform\""), 1u);
    w.write_frame(step_of(1), time_of(1), g, {});  // 3 < 2 x 2: not yet
    EXPECT_EQ(count(text(xdmf), "<Grid Name=\"particles\" GridType=\"Uniform\""), 1u);
    w.close();
    const std::string t = text(xdmf);
    EXPECT_EQ(count(t, "<Grid Name=\"particles\" GridType=\"Uniform\""), 2u);
    EXPECT_EQ(count(t, "<Grid Name=\"fields\" GridType=\"Uniform\""), 1u);
    EXPECT_EQ(count(t, "Center=\"Cell\""), measure::kFieldCount);
    // Bins from the grid, the depth and z origin from the box (lo.z = 2.5).
    EXPECT_NE(t.find("Format=\"XML\">2.5 0 -1</DataItem>"), std::string::npos) << t;
    EXPECT_NE(t.find("Format=\"XML\">20 1.5 2</DataItem>"), std::string::npos) << t;
    EXPECT_NE(t.find(">" + xdmf::file_name(path_) + ":/fields/shear_rate/value<"),
              std::string::npos);
    EXPECT_EQ(::access(average.c_str(), F_OK), -1);  // no window yet
    o.averages.write(w, make_average(0));
    const std::string a = text(average);
    EXPECT_EQ(count(a, "<Grid Name=\"fields_average\" GridType=\"Uniform\""), 1u);
    EXPECT_NE(a.find("<Time Value=\"62.25\"/>"), std::string::npos) << a;  // mid-window
    EXPECT_EQ(count(a, "Center=\"Cell\""), measure::kFieldCount + 3);
    EXPECT_NE(a.find(":/fields_average/fraction_large_of_counts/mean<"), std::string::npos);
    EXPECT_EQ(w.sidecar_paths(), (std::vector<std::string>{xdmf, average}));
  }
  EXPECT_EQ(::access((xdmf + ".tmp").c_str(), F_OK), -1);
  std::remove(xdmf.c_str());
  std::remove(average.c_str());
}

TEST_F(MeasureOutputTest, FieldGridChangesAndShortArraysThrowAndTheWriterGoesOn) {
  H5mdWriter w(path_, test_box(), kSceneJson);
  Outputs o;
  o.fields.write(w, 0, 0.0, make_sample(0));
  measure::FieldSample other = make_sample(1);
  other.grid.nx = 8;
  try {
    o.fields.write(w, 1, 0.1, other);
    FAIL() << "no exception";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("8 x 3"), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("4 x 3"), std::string::npos) << e.what();
  }
  measure::FieldSample short_one = make_sample(1);
  short_one.values[3].pop_back();
  EXPECT_THROW(o.fields.write(w, 1, 0.1, short_one), std::invalid_argument);
  measure::FieldAverage bad = make_average(0);
  bad.fraction_large_of_counts.clear();
  EXPECT_THROW(o.averages.write(w, bad), std::invalid_argument);
  measure::FieldAverage other_grid = make_average(0);
  other_grid.grid.y1 = 9.0;
  EXPECT_THROW(o.averages.write(w, other_grid), std::invalid_argument);
  o.fields.write(w, 1, field_time(1), make_sample(1));
  EXPECT_EQ(o.fields.frames(), 2);
  File file(path_);
  EXPECT_EQ(dims_of(file, "/fields/ux/value"), (std::vector<hsize_t>{2, 3, 4}));
  EXPECT_FALSE(exists(file, "/fields_average"));
}

// Scalars of a window, e.g. its free surface: theta per side, distinct per window.
std::vector<AverageScalars> beside_of(int window) {
  AverageScalars s;
  s.field = measure::Field::solids_fraction;
  s.group = "free_surface";
  s.values = {
      {"theta_left_deg", 12.0 + window, "deg"},
      {"surface_left", window == 0 ? std::numeric_limits<double>::quiet_NaN() : 40.5, "d_p"}};
  s.attributes.numbers = {{"threshold", 0.3}};
  s.attributes.texts = {{"definition", "test"}};
  return {s};
}

TEST_F(MeasureOutputTest, ScalarsBesideAnAverageGetARowPerWindow) {
  const std::string average_xdmf = xdmf::sidecar_path(path_, ".average.xdmf");
  {
    H5mdWriter w(path_, test_box(), kSceneJson, H5mdOptions{.xdmf = true});
    Outputs o;
    std::vector<AverageScalars> bad = beside_of(0);
    bad[0].group = "mean";  // a dataset of the average
    EXPECT_THROW(o.averages.write(w, make_average(0), bad), std::invalid_argument);
    bad = beside_of(0);
    bad[0].values[1].name = "theta_left_deg";
    EXPECT_THROW(o.averages.write(w, make_average(0), bad), std::invalid_argument);
    EXPECT_EQ(o.averages.windows(), 0);
    o.averages.write(w, make_average(0), beside_of(0));
    o.averages.write(w, make_average(1), beside_of(1));
    // Later windows must give what the first gave.
    std::vector<AverageScalars> other = beside_of(2);
    other[0].values.pop_back();
    EXPECT_THROW(o.averages.write(w, make_average(2), other), std::invalid_argument);
    EXPECT_THROW(o.averages.write(w, make_average(2)), std::invalid_argument);
    EXPECT_EQ(o.averages.windows(), 2);
  }
  File file(path_);
  const std::string g = "/fields_average/solids_fraction/free_surface";
  EXPECT_EQ(doubles(file, g + "/theta_left_deg"), (std::vector<double>{12.0, 13.0}));
  const auto surface = doubles(file, g + "/surface_left");
  ASSERT_EQ(surface.size(), 2u);
  EXPECT_TRUE(std::isnan(surface[0]));
  EXPECT_EQ(surface[1], 40.5);
  EXPECT_EQ(string_attribute(file, g + "/theta_left_deg", "unit"), std::vector<std::string>{"deg"});
  EXPECT_EQ(string_attribute(file, g + "/surface_left", "unit"), std::vector<std::string>{"d_p"});
  EXPECT_EQ(numeric_attribute<double>(file, g, "threshold", H5T_NATIVE_DOUBLE),
            std::vector<double>{0.3});
  EXPECT_EQ(string_attribute(file, g, "definition"), std::vector<std::string>{"test"});
  // The average itself is as without them (two windows), and the sidecar
  // lists only the fields' means.
  EXPECT_EQ(dims_of(file, "/fields_average/solids_fraction/mean"), (std::vector<hsize_t>{2, 3, 4}));
  std::ifstream in(average_xdmf);
  std::stringstream ss;
  ss << in.rdbuf();
  EXPECT_EQ(ss.str().find("free_surface"), std::string::npos);
  std::remove(xdmf::sidecar_path(path_).c_str());
  std::remove(average_xdmf.c_str());
}

measure::Escape escape_of(int k) {
  const double inf = std::numeric_limits<double>::infinity();
  return {k % 2 == 0 ? measure::Edge::left : measure::Edge::right,
          static_cast<std::int64_t>(100 + k),
          static_cast<std::int32_t>(k % 3),
          0.01 * k,
          20.0 - k,
          30.0 + 0.5 * k,
          k % 2 == 0 ? -0.1 * k : 0.2 * k,
          k == 1 ? -inf : 10.0 + k};
}

EscapeTable escape_table() {
  EscapeTable t;
  t.species_names = {"large", "small", "tracer"};
  t.species_diameters = {1.0, 0.5, 0.75};
  t.critical_speeds = {std::sqrt(0.5), 0.5, std::sqrt(0.375)};
  t.attributes.numbers = {{"left_edge", 20.0}};
  t.attributes.texts = {{"definition", "test"}};
  return t;
}

void expect_escapes(const File& file, int rows) {
  const std::string g = "/escapes";
  std::vector<double> time, x, y, vx, surface;
  std::vector<std::int64_t> id, species, edge;
  for (int k = 0; k < rows; ++k) {
    const measure::Escape e = escape_of(k);
    time.push_back(e.time);
    x.push_back(e.x);
    y.push_back(e.y);
    vx.push_back(e.vx);
    surface.push_back(e.surface);
    id.push_back(e.id);
    species.push_back(e.species);
    edge.push_back(e.edge == measure::Edge::left ? 0 : 1);
  }
  EXPECT_EQ(doubles(file, g + "/time"), time);
  EXPECT_EQ(doubles(file, g + "/x"), x);
  EXPECT_EQ(doubles(file, g + "/y"), y);
  EXPECT_EQ(doubles(file, g + "/vx"), vx);
  EXPECT_EQ(doubles(file, g + "/surface"), surface);
  EXPECT_EQ(int64s(file, g + "/id"), id);
  EXPECT_EQ(int64s(file, g + "/species"), species);
  EXPECT_EQ(int64s(file, g + "/edge"), edge);
}

TEST_F(MeasureOutputTest, EscapesAreAppendedRowsWithTheSpeciesTable) {
  {
    H5mdWriter w(path_, test_box(), kSceneJson);
    Outputs o;
    const measure::Escape none[1] = {escape_of(0)};
    EXPECT_THROW(o.escapes.append(w, none), std::logic_error);  // before create_escapes
    EscapeTable bad = escape_table();
    bad.critical_speeds.pop_back();
    EXPECT_THROW(o.escapes.create(w, bad), std::invalid_argument);
    o.escapes.create(w, escape_table());
    EXPECT_THROW(o.escapes.create(w, escape_table()), std::logic_error);
    const std::vector<measure::Escape> first = {escape_of(0), escape_of(1), escape_of(2)};
    const std::vector<measure::Escape> second = {escape_of(3), escape_of(4)};
    o.escapes.append(w, first);
    o.escapes.append(w, {});  // nothing seen since the last frame
    EXPECT_EQ(o.escapes.rows(), 3);
    o.escapes.append(w, second);
    EXPECT_EQ(o.escapes.rows(), 5);
  }
  File file(path_);
  expect_escapes(file, 5);
  EXPECT_EQ(stored_type_size(file, "/escapes/edge"), 1u);
  EXPECT_EQ(stored_type_size(file, "/escapes/species"), 4u);
  EXPECT_EQ(stored_type_class(file, "/escapes/edge"), H5T_INTEGER);
  EXPECT_EQ(string_attribute(file, "/escapes", "species_names"),
            (std::vector<std::string>{"large", "small", "tracer"}));
  EXPECT_EQ(string_attribute(file, "/escapes", "edge_names"),
            (std::vector<std::string>{"left", "right"}));
  EXPECT_EQ(numeric_attribute<double>(file, "/escapes", "species_diameters", H5T_NATIVE_DOUBLE),
            (std::vector<double>{1.0, 0.5, 0.75}));
  EXPECT_EQ(numeric_attribute<double>(file, "/escapes", "critical_speeds", H5T_NATIVE_DOUBLE),
            escape_table().critical_speeds);
  EXPECT_EQ(numeric_attribute<double>(file, "/escapes", "left_edge", H5T_NATIVE_DOUBLE),
            std::vector<double>{20.0});
  EXPECT_EQ(string_attribute(file, "/escapes", "definition"), std::vector<std::string>{"test"});
  for (const auto& [name, unit] : std::vector<std::pair<std::string, std::string>>{
           {"time", "sqrt(d_p/g)"}, {"x", "d_p"}, {"vx", "sqrt(g d_p)"}, {"surface", "d_p"}})
    EXPECT_EQ(string_attribute(file, "/escapes/" + name, "unit"), std::vector<std::string>{unit})
        << name;
}

TEST_F(MeasureOutputTest, KilledRunKeepsTheEscapesAppendedBeforeIt) {
  ASSERT_NO_FATAL_FAILURE(write_then_sigkill([&] {
    Grains g = make_grains(4);
    H5mdWriter w(path_, test_box(), kSceneJson);
    Outputs o;
    o.escapes.create(w, escape_table());
    w.write_frame(step_of(0), time_of(0), g, observables_of(0));
    const std::vector<measure::Escape> rows = {escape_of(0), escape_of(1), escape_of(2)};
    o.escapes.append(w, rows);
    std::raise(SIGKILL);  // the writer still open
  }));
  File file(path_);
  expect_escapes(file, 3);
}

}  // namespace
}  // namespace granflow
