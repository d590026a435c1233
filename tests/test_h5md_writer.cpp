// H5mdWriter: every dataset read back with the HDF5 C API and compared exactly
// (values are copied, never computed, so equality is the right test), grains
// permuted between frames to check id ordering, a run killed by SIGKILL, and
// the errors; binned fields and their window averages likewise, the XDMF
// sidecars following every write, observable attributes and units, scalars
// beside a window's average, the escape rows, and no file lock.
#include "granflow/h5md_writer.hpp"

#include <gtest/gtest.h>
#include <hdf5.h>
#include <sys/resource.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cmath>
#include <csignal>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <fstream>
#include <limits>
#include <sstream>
#include <stdexcept>
#include <string>
#include <vector>

#include "granflow/xdmf.hpp"

namespace granflow {
namespace {

// ---- reading helpers: throw on any HDF5 failure, which gtest reports ----------

void ok(bool good, const std::string& what) {
  if (!good) throw std::runtime_error("HDF5 read failed: " + what);
}

struct Id {
  hid_t id;
  herr_t (*close)(hid_t);
  Id(hid_t i, herr_t (*c)(hid_t), const std::string& what) : id(i), close(c) { ok(i >= 0, what); }
  ~Id() { close(id); }
  Id(const Id&) = delete;
  Id& operator=(const Id&) = delete;
};

struct File {
  Id f;
  explicit File(const std::string& path)
      : f(H5Fopen(path.c_str(), H5F_ACC_RDONLY, H5P_DEFAULT), H5Fclose, "open " + path) {}
  hid_t get() const { return f.id; }
};

std::vector<hsize_t> dims_of(const File& file, const std::string& path) {
  Id ds(H5Dopen2(file.get(), path.c_str(), H5P_DEFAULT), H5Dclose, "open " + path);
  Id space(H5Dget_space(ds.id), H5Sclose, "space of " + path);
  const int rank = H5Sget_simple_extent_ndims(space.id);
  ok(rank >= 0, "rank of " + path);
  std::vector<hsize_t> dims(static_cast<std::size_t>(rank));
  H5Sget_simple_extent_dims(space.id, dims.data(), nullptr);
  return dims;
}

template <class T>
std::vector<T> read(const File& file, const std::string& path, hid_t mem_type) {
  std::size_t n = 1;
  for (const hsize_t d : dims_of(file, path)) n *= d;
  std::vector<T> out(n);
  Id ds(H5Dopen2(file.get(), path.c_str(), H5P_DEFAULT), H5Dclose, "open " + path);
  if (n > 0)
    ok(H5Dread(ds.id, mem_type, H5S_ALL, H5S_ALL, H5P_DEFAULT, out.data()) >= 0, "read " + path);
  return out;
}

std::vector<double> doubles(const File& f, const std::string& p) {
  return read<double>(f, p, H5T_NATIVE_DOUBLE);
}
std::vector<std::int64_t> int64s(const File& f, const std::string& p) {
  return read<std::int64_t>(f, p, H5T_NATIVE_INT64);
}

H5T_class_t stored_type_class(const File& file, const std::string& path) {
  Id ds(H5Dopen2(file.get(), path.c_str(), H5P_DEFAULT), H5Dclose, "open " + path);
  Id type(H5Dget_type(ds.id), H5Tclose, "type of " + path);
  return H5Tget_class(type.id);
}

std::size_t stored_type_size(const File& file, const std::string& path) {
  Id ds(H5Dopen2(file.get(), path.c_str(), H5P_DEFAULT), H5Dclose, "open " + path);
  Id type(H5Dget_type(ds.id), H5Tclose, "type of " + path);
  return H5Tget_size(type.id);
}

// Fixed-length string attribute (scalar or 1-D), as the writer stores them.
std::vector<std::string> string_attribute(const File& file, const std::string& object,
                                          const std::string& name) {
  const std::string what = object + "@" + name;
  Id attr(H5Aopen_by_name(file.get(), object.c_str(), name.c_str(), H5P_DEFAULT, H5P_DEFAULT),
          H5Aclose, "open " + what);
  Id type(H5Aget_type(attr.id), H5Tclose, "type of " + what);
  ok(H5Tget_class(type.id) == H5T_STRING && H5Tis_variable_str(type.id) == 0,
     what + " is a fixed-length string");
  const std::size_t width = H5Tget_size(type.id);
  Id space(H5Aget_space(attr.id), H5Sclose, "space of " + what);
  const hssize_t n = H5Sget_simple_extent_npoints(space.id);
  std::vector<char> buf(width * static_cast<std::size_t>(n) + 1, '\0');
  ok(H5Aread(attr.id, type.id, buf.data()) >= 0, "read " + what);
  std::vector<std::string> out;
  for (hssize_t i = 0; i < n; ++i) {
    const char* s = buf.data() + static_cast<std::size_t>(i) * width;
    out.emplace_back(s, strnlen(s, width));
  }
  return out;
}

template <class T>
std::vector<T> numeric_attribute(const File& file, const std::string& object,
                                 const std::string& name, hid_t mem_type) {
  const std::string what = object + "@" + name;
  Id attr(H5Aopen_by_name(file.get(), object.c_str(), name.c_str(), H5P_DEFAULT, H5P_DEFAULT),
          H5Aclose, "open " + what);
  Id space(H5Aget_space(attr.id), H5Sclose, "space of " + what);
  std::vector<T> out(static_cast<std::size_t>(H5Sget_simple_extent_npoints(space.id)));
  ok(H5Aread(attr.id, mem_type, out.data()) >= 0, "read " + what);
  return out;
}

std::string vlen_string(const File& file, const std::string& path) {
  Id ds(H5Dopen2(file.get(), path.c_str(), H5P_DEFAULT), H5Dclose, "open " + path);
  Id type(H5Dget_type(ds.id), H5Tclose, "type of " + path);
  ok(H5Tis_variable_str(type.id) > 0, path + " is a variable-length string");
  char* text = nullptr;
  ok(H5Dread(ds.id, type.id, H5S_ALL, H5S_ALL, H5P_DEFAULT, &text) >= 0, "read " + path);
  std::string out = text == nullptr ? "" : text;
  H5free_memory(text);
  return out;
}

bool exists(const File& file, const std::string& path) {
  return H5Lexists(file.get(), path.c_str(), H5P_DEFAULT) > 0;
}

// ---- the data written: every value a function of (id, frame) -------------------

Vec3 pos_of(std::int64_t id, int frame) {
  return {1.0 * id + 0.5 * frame, 2.0 * id - 0.25 * frame, -1.0 * id + 0.125 * frame};
}
Vec3 vel_of(std::int64_t id, int frame) {
  return {0.1 * id + frame, 0.3 * id - frame, 1e-7 * id * (frame + 1)};
}
Vec3 omega_of(std::int64_t id, int frame) {
  return {-3.5 * id, 1.0 / (id + 1.0) + frame, 1e300 * (frame - 1)};
}
std::int64_t step_of(int frame) { return 1000 * frame + 7; }
double time_of(int frame) { return 1e-4 * static_cast<double>(step_of(frame)); }
Observables observables_of(int frame) {
  return {{"kinetic_energy", 0.5 * frame + 0.1}, {"exit_count", 3.0 * frame}};
}

// Grains of alternating diameters 1 and 0.5 and species 0 and 1.
Grains make_grains(int n) {
  Grains g;
  for (int k = 0; k < n; ++k)
    g.add(pos_of(k, 0), vel_of(k, 0), omega_of(k, 0), k % 2 == 0 ? 1.0 : 0.5, 1.0 + k, k % 2);
  return g;
}

void set_frame_state(Grains& g, int frame) {
  for (std::size_t k = 0; k < g.size(); ++k) {
    const auto i = static_cast<std::size_t>(g.index_of_id[k]);
    const auto id = static_cast<std::int64_t>(k);
    g.set_position(i, pos_of(id, frame));
    g.set_velocity(i, vel_of(id, frame));
    g.set_angular_velocity(i, omega_of(id, frame));
  }
}

Box test_box() {
  Box b;
  b.lo = {-1.0, 0.0, 2.5};
  b.hi = {49.0, 60.0, 22.5};
  b.periodic = {false, true, true};
  return b;
}

const std::string kSceneJson =
    "{\n  \"name\": \"channel \\\"two inserts\\\"\",\n  \"note\": \"\xc2\xb5-scale, tab\\t\","
    "\n  \"box\": {\"lo\": [-1, 0, 2.5], \"hi\": [49, 60, 22.5]}\n}\n";

// Writes `frames` frames of `n` grains, permuting them before frames 1 and 2.
void write_run(H5mdWriter& w, Grains& g, int frames) {
  const std::vector<std::vector<std::int32_t>> orders = {{3, 1, 0, 2}, {2, 0, 3, 1}};
  for (int f = 0; f < frames; ++f) {
    if (f >= 1 && f <= 2 && g.size() == 4) g.permute(orders[f - 1]);
    set_frame_state(g, f);
    w.write_frame(step_of(f), time_of(f), g, observables_of(f));
  }
}

// Expects exactly `frames` frames of the data above, for grains made by make_grains(n).
void expect_frames(const std::string& path, int n, int frames) {
  File file(path);
  const auto un = static_cast<hsize_t>(n);
  const auto uf = static_cast<hsize_t>(frames);
  const Grains reference = make_grains(n);  // unpermuted: index = id
  struct Vector {
    const char* name;
    Vec3 (*of)(std::int64_t, int);
  };
  for (const Vector& v : {Vector{"position", pos_of}, Vector{"velocity", vel_of},
                          Vector{"angular_velocity", omega_of}}) {
    SCOPED_TRACE(v.name);
    const std::string base = std::string("/particles/all/") + v.name;
    EXPECT_EQ(dims_of(file, base + "/value"), (std::vector<hsize_t>{uf, un, 3}));
    const auto value = doubles(file, base + "/value");
    for (int f = 0; f < frames; ++f)
      for (int k = 0; k < n; ++k)
        for (int c = 0; c < 3; ++c)
          EXPECT_EQ(value[(static_cast<std::size_t>(f) * un + static_cast<std::size_t>(k)) * 3 +
                          static_cast<std::size_t>(c)],
                    v.of(k, f)[c])
              << "frame " << f << " id " << k << " component " << c;
    const auto steps = int64s(file, base + "/step");
    const auto times = doubles(file, base + "/time");
    ASSERT_EQ(steps.size(), uf);
    ASSERT_EQ(times.size(), uf);
    for (int f = 0; f < frames; ++f) {
      EXPECT_EQ(steps[static_cast<std::size_t>(f)], step_of(f));
      EXPECT_EQ(times[static_cast<std::size_t>(f)], time_of(f));
    }
  }
  const auto ids = int64s(file, "/particles/all/id");
  const auto species = read<std::int32_t>(file, "/particles/all/species", H5T_NATIVE_INT32);
  const auto diameter = doubles(file, "/particles/all/diameter");
  const auto mass = doubles(file, "/particles/all/mass");
  ASSERT_EQ(ids.size(), un);
  ASSERT_EQ(species.size(), un);
  ASSERT_EQ(diameter.size(), un);
  ASSERT_EQ(mass.size(), un);
  for (std::size_t k = 0; k < un; ++k) {
    EXPECT_EQ(ids[k], static_cast<std::int64_t>(k));
    EXPECT_EQ(species[k], static_cast<std::int32_t>(k % 2));
    EXPECT_EQ(diameter[k], k % 2 == 0 ? 1.0 : 0.5);
    EXPECT_EQ(mass[k], reference.mass[k]);
  }
  for (const auto& observable : observables_of(0)) {
    const std::string& name = observable.first;
    SCOPED_TRACE(name);
    const std::string base = "/observables/" + name;
    const auto value = doubles(file, base + "/value");
    const auto steps = int64s(file, base + "/step");
    const auto times = doubles(file, base + "/time");
    ASSERT_EQ(value.size(), uf);
    ASSERT_EQ(steps.size(), uf);
    ASSERT_EQ(times.size(), uf);
    for (int f = 0; f < frames; ++f) {
      double expected = 0;
      for (const auto& o : observables_of(f))
        if (o.first == name) expected = o.second;
      EXPECT_EQ(value[static_cast<std::size_t>(f)], expected);
      EXPECT_EQ(steps[static_cast<std::size_t>(f)], step_of(f));
      EXPECT_EQ(times[static_cast<std::size_t>(f)], time_of(f));
    }
  }
}

class H5mdWriterTest : public ::testing::Test {
 protected:
  void SetUp() override {
    const auto* info = ::testing::UnitTest::GetInstance()->current_test_info();
    path_ = ::testing::TempDir() + "granflow_h5md_" + info->name() + "_" +
            std::to_string(::getpid()) + ".h5";
    std::remove(path_.c_str());
  }
  void TearDown() override { std::remove(path_.c_str()); }
  std::string path_;
};

TEST_F(H5mdWriterTest, ThreeFramesInIdOrderReadBackExactly) {
  Grains g = make_grains(4);
  {
    H5mdWriter w(path_, test_box(), kSceneJson);
    EXPECT_EQ(w.path(), path_);
    write_run(w, g, 3);
    EXPECT_EQ(w.frames(), 3);
    // The grains really were reordered: index no longer equals id.
    EXPECT_NE(g.id, (std::vector<std::int64_t>{0, 1, 2, 3}));
  }
  expect_frames(path_, 4, 3);
}

TEST_F(H5mdWriterTest, DataIsReadableWhileTheWriterIsStillOpen) {
  Grains g = make_grains(4);
  H5mdWriter w(path_, test_box(), kSceneJson);
  write_run(w, g, 2);
  expect_frames(path_, 4, 2);
}

TEST_F(H5mdWriterTest, MetadataBoxUnitsAndChunking) {
  Grains g = make_grains(4);
  { H5mdWriter w(path_, test_box(), kSceneJson); write_run(w, g, 1); }
  File file(path_);
  EXPECT_EQ(numeric_attribute<std::int32_t>(file, "/h5md", "version", H5T_NATIVE_INT32),
            (std::vector<std::int32_t>{1, 1}));
  EXPECT_EQ(string_attribute(file, "/h5md/author", "name"), std::vector<std::string>{"granflow"});
  EXPECT_EQ(string_attribute(file, "/h5md/creator", "name"), std::vector<std::string>{"granflow"});
  EXPECT_EQ(string_attribute(file, "/h5md/creator", "version"), std::vector<std::string>{"0.1.0"});

  const std::string box = "/particles/all/box";
  EXPECT_EQ(numeric_attribute<std::int32_t>(file, box, "dimension", H5T_NATIVE_INT32),
            std::vector<std::int32_t>{3});
  EXPECT_EQ(string_attribute(file, box, "boundary"),
            (std::vector<std::string>{"none", "periodic", "periodic"}));
  EXPECT_EQ(doubles(file, box + "/edges"), (std::vector<double>{50.0, 60.0, 20.0}));
  EXPECT_EQ(numeric_attribute<double>(file, box, "lo", H5T_NATIVE_DOUBLE),
            (std::vector<double>{-1.0, 0.0, 2.5}));

  const std::vector<std::pair<std::string, std::string>> units = {
      {box + "/edges", "d_p"},
      {"/particles/all/position/value", "d_p"},
      {"/particles/all/position/time", "sqrt(d_p/g)"},
      {"/particles/all/velocity/value", "sqrt(g d_p)"},
      {"/particles/all/angular_velocity/value", "sqrt(g/d_p)"},
      {"/particles/all/diameter", "d_p"},
      {"/particles/all/mass", "rho_p d_p^3"},
      {"/observables/kinetic_energy/value", "reduced"},
  };
  for (const auto& [object, unit] : units)
    EXPECT_EQ(string_attribute(file, object, "unit"), std::vector<std::string>{unit}) << object;

  // Stored types: int64 steps and ids, int32 species, float64 everything else.
  EXPECT_EQ(stored_type_class(file, "/particles/all/position/step"), H5T_INTEGER);
  EXPECT_EQ(stored_type_size(file, "/particles/all/position/step"), 8u);
  EXPECT_EQ(stored_type_size(file, "/particles/all/id"), 8u);
  EXPECT_EQ(stored_type_size(file, "/particles/all/species"), 4u);
  EXPECT_EQ(stored_type_class(file, "/particles/all/position/value"), H5T_FLOAT);
  EXPECT_EQ(stored_type_size(file, "/particles/all/position/value"), 8u);

  // Extendible along frames only; 4 grains are few, so frames are grouped into
  // chunks of about 64 KiB (682 frames of 4 x 3 doubles).
  Id ds(H5Dopen2(file.get(), "/particles/all/position/value", H5P_DEFAULT), H5Dclose, "open");
  Id space(H5Dget_space(ds.id), H5Sclose, "space");
  hsize_t dims[3], maxdims[3];
  ASSERT_EQ(H5Sget_simple_extent_dims(space.id, dims, maxdims), 3);
  EXPECT_EQ(maxdims[0], H5S_UNLIMITED);
  EXPECT_EQ(maxdims[1], 4u);
  EXPECT_EQ(maxdims[2], 3u);
  Id dcpl(H5Dget_create_plist(ds.id), H5Pclose, "dcpl");
  hsize_t chunk[3];
  ASSERT_EQ(H5Pget_chunk(dcpl.id, 3, chunk), 3);
  EXPECT_EQ(chunk[0], 682u);
  EXPECT_EQ(chunk[1], 4u);
  EXPECT_EQ(chunk[2], 3u);
}

TEST_F(H5mdWriterTest, SceneJsonRoundTripsVerbatim) {
  { H5mdWriter w(path_, test_box(), kSceneJson); }
  File file(path_);
  EXPECT_EQ(vlen_string(file, "/parameters/scene"), kSceneJson);
  // No frame written: the time-dependent groups are not there yet.
  EXPECT_FALSE(exists(file, "/particles/all/position"));
}

TEST_F(H5mdWriterTest, EmptySceneJsonIsAnEmptyString) {
  { H5mdWriter w(path_, test_box(), ""); }
  File file(path_);
  EXPECT_EQ(vlen_string(file, "/parameters/scene"), "");
}

TEST_F(H5mdWriterTest, KilledRunLeavesAFileWithEveryFlushedFrame) {
  std::fflush(nullptr);  // nothing buffered is written twice by the child
  const pid_t child = ::fork();
  ASSERT_GE(child, 0);
  if (child == 0) {
    // No gtest assertions here: a child that fails exits 1, which the parent sees.
    try {
      Grains g = make_grains(4);
      H5mdWriter w(path_, test_box(), kSceneJson);
      write_run(w, g, 2);
      std::raise(SIGKILL);  // no destructor, no H5Fclose, no atexit
    } catch (...) {
    }
    ::_exit(1);
  }
  int status = 0;
  ASSERT_EQ(::waitpid(child, &status, 0), child);
  ASSERT_TRUE(WIFSIGNALED(status)) << "child exited with " << WEXITSTATUS(status);
  ASSERT_EQ(WTERMSIG(status), SIGKILL);
  expect_frames(path_, 4, 2);
  File file(path_);
  EXPECT_EQ(vlen_string(file, "/parameters/scene"), kSceneJson);
}

TEST_F(H5mdWriterTest, UnwritablePathThrowsNamingThePathAndPrintsNothing) {
  const std::string bad = "/nonexistent-granflow-dir/sub/out.h5";
  ::testing::internal::CaptureStderr();
  std::string message;
  try {
    H5mdWriter w(bad, test_box(), kSceneJson);
    ADD_FAILURE() << "no exception";
  } catch (const std::runtime_error& e) {
    message = e.what();
  }
  const std::string printed = ::testing::internal::GetCapturedStderr();
  EXPECT_NE(message.find(bad), std::string::npos) << message;
  EXPECT_NE(message.find("create file"), std::string::npos) << message;
  EXPECT_EQ(printed, "") << "HDF5 printed its error stack";
  // The writer restored HDF5's automatic error printing it found.
  H5E_auto2_t func = nullptr;
  void* data = nullptr;
  H5Eget_auto2(H5E_DEFAULT, &func, &data);
  EXPECT_NE(func, nullptr);
}

TEST_F(H5mdWriterTest, GrainCountChangeThrowsNamingBothCounts) {
  H5mdWriter w(path_, test_box(), kSceneJson);
  Grains g = make_grains(3);
  w.write_frame(0, 0.0, g, {});
  Grains more = make_grains(5);
  try {
    w.write_frame(1, 0.1, more, {});
    FAIL() << "no exception";
  } catch (const std::invalid_argument& e) {
    const std::string m = e.what();
    EXPECT_NE(m.find("from 3"), std::string::npos) << m;
    EXPECT_NE(m.find("to 5"), std::string::npos) << m;
  }
  // Nothing was written for the refused frame, and the writer goes on.
  w.write_frame(2, 0.2, g, {});
  EXPECT_EQ(w.frames(), 2);
  File file(path_);
  EXPECT_EQ(dims_of(file, "/particles/all/position/value"), (std::vector<hsize_t>{2, 3, 3}));
  EXPECT_FALSE(exists(file, "/observables"));
}

TEST_F(H5mdWriterTest, ObservableNamesChangingThrows) {
  H5mdWriter w(path_, test_box(), kSceneJson);
  Grains g = make_grains(2);
  w.write_frame(0, 0.0, g, {{"a", 1.0}, {"b", 2.0}});
  for (const Observables& wrong : {Observables{{"a", 1.0}, {"c", 2.0}}, Observables{{"a", 1.0}},
                                   Observables{{"b", 2.0}, {"a", 1.0}}, Observables{}}) {
    try {
      w.write_frame(1, 0.1, g, wrong);
      ADD_FAILURE() << "no exception for " << wrong.size() << " observables";
    } catch (const std::invalid_argument& e) {
      EXPECT_NE(std::string(e.what()).find("[a, b]"), std::string::npos) << e.what();
    }
  }
  w.write_frame(1, 0.1, g, {{"a", 3.0}, {"b", 4.0}});
  File file(path_);
  EXPECT_EQ(doubles(file, "/observables/a/value"), (std::vector<double>{1.0, 3.0}));
  EXPECT_EQ(doubles(file, "/observables/b/value"), (std::vector<double>{2.0, 4.0}));
}

TEST_F(H5mdWriterTest, BadObservableNamesAndInconsistentGrainsThrow) {
  H5mdWriter w(path_, test_box(), kSceneJson);
  Grains g = make_grains(2);
  EXPECT_THROW(w.write_frame(0, 0.0, g, {{"a/b", 1.0}}), std::invalid_argument);
  EXPECT_THROW(w.write_frame(0, 0.0, g, {{"", 1.0}}), std::invalid_argument);
  EXPECT_THROW(w.write_frame(0, 0.0, g, {{"a", 1.0}, {"a", 2.0}}), std::invalid_argument);
  Grains broken = g;
  broken.index_of_id[0] = 1;
  EXPECT_THROW(w.write_frame(0, 0.0, broken, {}), std::invalid_argument);
  EXPECT_EQ(w.frames(), 0);
}

TEST_F(H5mdWriterTest, NoGrainsGiveEmptyRows) {
  Grains none;
  {
    H5mdWriter w(path_, test_box(), kSceneJson);
    w.write_frame(0, 0.0, none, {{"e", 1.0}});
    w.write_frame(5, 0.5, none, {{"e", 2.0}});
  }
  File file(path_);
  EXPECT_EQ(dims_of(file, "/particles/all/position/value"), (std::vector<hsize_t>{2, 0, 3}));
  EXPECT_EQ(dims_of(file, "/particles/all/id"), std::vector<hsize_t>{0});
  EXPECT_EQ(int64s(file, "/particles/all/velocity/step"), (std::vector<std::int64_t>{0, 5}));
  EXPECT_EQ(doubles(file, "/observables/e/value"), (std::vector<double>{1.0, 2.0}));
}

TEST_F(H5mdWriterTest, ManyFramesCrossChunkBoundaries) {
  // More frames than one step/time chunk (1024) or one value chunk (910 frames
  // of 3 grains) holds.
  Grains g = make_grains(3);
  const int frames = 1500;
  {
    H5mdWriter w(path_, test_box(), kSceneJson);
    for (int f = 0; f < frames; ++f) {
      set_frame_state(g, f);
      w.write_frame(step_of(f), time_of(f), g, {{"f", static_cast<double>(f)}});
    }
  }
  File file(path_);
  const auto steps = int64s(file, "/particles/all/position/step");
  const auto value = doubles(file, "/particles/all/position/value");
  const auto obs = doubles(file, "/observables/f/value");
  ASSERT_EQ(steps.size(), static_cast<std::size_t>(frames));
  ASSERT_EQ(obs.size(), static_cast<std::size_t>(frames));
  ASSERT_EQ(value.size(), static_cast<std::size_t>(frames) * 9);
  for (int f = 0; f < frames; ++f) {
    const auto uf = static_cast<std::size_t>(f);
    ASSERT_EQ(steps[uf], step_of(f));
    ASSERT_EQ(obs[uf], f);
    ASSERT_EQ(value[uf * 9 + 3 * 2 + 1], pos_of(2, f).y());
  }
}

TEST_F(H5mdWriterTest, ManyGrainsSplitIntoEqualChunks) {
  // 70000 grains: three chunks of 23334 rows (not 32768 + 32768 + a mostly empty one).
  const int n = 70000;
  Grains g = make_grains(n);
  {
    H5mdWriter w(path_, test_box(), kSceneJson);
    set_frame_state(g, 0);
    w.write_frame(step_of(0), time_of(0), g, observables_of(0));
    std::vector<std::int32_t> reverse(static_cast<std::size_t>(n));
    for (int k = 0; k < n; ++k) reverse[static_cast<std::size_t>(k)] = n - 1 - k;
    g.permute(reverse);
    set_frame_state(g, 1);
    w.write_frame(step_of(1), time_of(1), g, observables_of(1));
  }
  expect_frames(path_, n, 2);
  File file(path_);
  Id ds(H5Dopen2(file.get(), "/particles/all/velocity/value", H5P_DEFAULT), H5Dclose, "open");
  Id dcpl(H5Dget_create_plist(ds.id), H5Pclose, "dcpl");
  hsize_t chunk[3];
  ASSERT_EQ(H5Pget_chunk(dcpl.id, 3, chunk), 3);
  EXPECT_EQ(chunk[0], 1u);  // a frame is 1.7 MB: one per chunk
  EXPECT_EQ(chunk[1], 23334u);
}

// h5py (what the figure scripts use) reads the file and finds the layout;
// skipped where python3 with h5py or the source tree is not at hand.
TEST_F(H5mdWriterTest, H5pyReadsTheLayout) {
  const char* source = std::getenv("GRANFLOW_SOURCE_DIR");
  if (source == nullptr) GTEST_SKIP() << "GRANFLOW_SOURCE_DIR not set";
  if (std::system("/usr/bin/python3 -c 'import h5py' >/dev/null 2>&1") != 0)
    GTEST_SKIP() << "python3 with h5py not available";
  Grains g = make_grains(4);
  { H5mdWriter w(path_, test_box(), kSceneJson); write_run(w, g, 3); }
  const std::string command =
      std::string("/usr/bin/python3 ") + source + "/tests/h5md_check.py " + path_;
  EXPECT_EQ(std::system(command.c_str()), 0) << command;
}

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

TEST_F(H5mdWriterTest, FieldsRoundTripExactlyWithTheGridAndUnits) {
  Grains g = make_grains(4);
  {
    H5mdWriter w(path_, test_box(), kSceneJson);
    for (int k = 0; k < 3; ++k) {
      set_frame_state(g, k);
      w.write_frame(step_of(k), time_of(k), g, observables_of(k));
      w.write_fields(step_of(k), field_time(k), make_sample(k));
    }
    EXPECT_EQ(w.field_frames(), 3);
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

TEST_F(H5mdWriterTest, FieldAveragesRoundTripExactly) {
  {
    H5mdWriter w(path_, test_box(), kSceneJson);
    w.write_fields(step_of(0), field_time(0), make_sample(0));
    w.write_field_average(make_average(0));
    w.write_field_average(make_average(1));
    EXPECT_EQ(w.average_windows(), 2);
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

TEST_F(H5mdWriterTest, KilledRunAfterAFieldsFrameLeavesEveryFrame) {
  std::fflush(nullptr);
  const pid_t child = ::fork();
  ASSERT_GE(child, 0);
  if (child == 0) {
    try {
      Grains g = make_grains(4);
      H5mdWriter w(path_, test_box(), kSceneJson, H5mdOptions{.xdmf = true});
      for (int k = 0; k < 2; ++k) {
        set_frame_state(g, k);
        w.write_frame(step_of(k), time_of(k), g, observables_of(k));
        w.write_fields(step_of(k), field_time(k), make_sample(k));
      }
      w.write_field_average(make_average(0));
      std::raise(SIGKILL);
    } catch (...) {
    }
    ::_exit(1);
  }
  int status = 0;
  ASSERT_EQ(::waitpid(child, &status, 0), child);
  ASSERT_TRUE(WIFSIGNALED(status)) << "child exited with " << WEXITSTATUS(status);
  ASSERT_EQ(WTERMSIG(status), SIGKILL);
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

// A write that fails in HDF5 (here: the file may not grow, RLIMIT_FSIZE)
// throws naming the file, and every later write is refused rather than
// landing on datasets in an unknown state. In a child: the limit is the
// process's.
TEST_F(H5mdWriterTest, AFailedWriteRefusesEveryLaterWrite) {
  std::fflush(nullptr);
  const pid_t child = ::fork();
  ASSERT_GE(child, 0);
  if (child == 0) {
    // Exit codes: 0 passed, 2.. the check that failed.
    int code = 0;
    try {
      std::signal(SIGXFSZ, SIG_IGN);  // write(2) fails with EFBIG instead
      Grains g = make_grains(20000);
      H5mdWriter w(path_, test_box(), kSceneJson);
      w.write_frame(step_of(0), time_of(0), g, observables_of(0));
      struct stat st {};
      if (::stat(path_.c_str(), &st) != 0) ::_exit(2);
      const rlim_t room = static_cast<rlim_t>(st.st_size) + 64 * 1024;
      const rlimit limit{room, room};
      if (::setrlimit(RLIMIT_FSIZE, &limit) != 0) ::_exit(3);
      std::string failure;
      int written = 1;
      for (; written < 50 && failure.empty(); ++written) {
        try {
          w.write_frame(step_of(written), time_of(written), g, observables_of(written));
        } catch (const std::runtime_error& e) {
          failure = e.what();
        }
      }
      if (failure.empty()) ::_exit(4);  // the limit never bit
      if (failure.find(path_) == std::string::npos) ::_exit(5);
      const std::int64_t frames = w.frames();
      auto refused = [&](auto&& write, std::string_view what) {
        try {
          write();
        } catch (const std::runtime_error& e) {
          const std::string m = e.what();
          return m.find("an earlier HDF5 error") != std::string::npos &&
                 m.find(std::string("no more ") + std::string(what)) != std::string::npos;
        }
        return false;
      };
      if (!refused([&] { w.write_frame(step_of(60), time_of(60), g, observables_of(60)); },
                   "frames"))
        code = 6;
      else if (!refused([&] { w.write_fields(step_of(0), field_time(0), make_sample(0)); },
                        "fields"))
        code = 7;
      else if (!refused([&] { w.write_field_average(make_average(0)); }, "windows"))
        code = 8;
      else if (w.frames() != frames || w.field_frames() != 0)
        code = 9;
    } catch (...) {
      code = 10;
    }
    ::_exit(code);
  }
  int status = 0;
  ASSERT_EQ(::waitpid(child, &status, 0), child);
  ASSERT_TRUE(WIFEXITED(status)) << "child died of signal " << WTERMSIG(status);
  EXPECT_EQ(WEXITSTATUS(status), 0) << "the check numbered by the exit code failed";
}

// The particle sidecar is rewritten when its frames have doubled (or 10 s
// have passed: not within this test) and by close(); the average sidecar
// after every window.
TEST_F(H5mdWriterTest, XdmfSidecarsFollowTheWritesAndListEveryFrameAtClose) {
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
    EXPECT_EQ(w.xdmf_path(), xdmf);
    EXPECT_EQ(w.xdmf_average_path(), average);
    EXPECT_EQ(count(text(xdmf), "<Grid"), 0u);  // written at once, empty
    Grains g = make_grains(4);
    w.write_frame(step_of(0), time_of(0), g, {});
    EXPECT_EQ(count(text(xdmf), "<Grid Name=\"particles\" GridType=\"Uniform\""), 1u);
    EXPECT_EQ(count(text(xdmf), "<Grid Name=\"fields\""), 0u);
    w.write_fields(step_of(0), field_time(0), make_sample(0));  // 2 frames: doubled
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
    w.write_field_average(make_average(0));
    const std::string a = text(average);
    EXPECT_EQ(count(a, "<Grid Name=\"fields_average\" GridType=\"Uniform\""), 1u);
    EXPECT_NE(a.find("<Time Value=\"62.25\"/>"), std::string::npos) << a;  // mid-window
    EXPECT_EQ(count(a, "Center=\"Cell\""), measure::kFieldCount + 3);
    EXPECT_NE(a.find(":/fields_average/fraction_large_of_counts/mean<"), std::string::npos);
  }
  EXPECT_EQ(::access((xdmf + ".tmp").c_str(), F_OK), -1);
  std::remove(xdmf.c_str());
  std::remove(average.c_str());
}

TEST_F(H5mdWriterTest, FieldGridChangesAndShortArraysThrowAndTheWriterGoesOn) {
  H5mdWriter w(path_, test_box(), kSceneJson);
  w.write_fields(0, 0.0, make_sample(0));
  measure::FieldSample other = make_sample(1);
  other.grid.nx = 8;
  try {
    w.write_fields(1, 0.1, other);
    FAIL() << "no exception";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("8 x 3"), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("4 x 3"), std::string::npos) << e.what();
  }
  measure::FieldSample short_one = make_sample(1);
  short_one.values[3].pop_back();
  EXPECT_THROW(w.write_fields(1, 0.1, short_one), std::invalid_argument);
  measure::FieldAverage bad = make_average(0);
  bad.fraction_large_of_counts.clear();
  EXPECT_THROW(w.write_field_average(bad), std::invalid_argument);
  measure::FieldAverage other_grid = make_average(0);
  other_grid.grid.y1 = 9.0;
  EXPECT_THROW(w.write_field_average(other_grid), std::invalid_argument);
  w.write_fields(1, field_time(1), make_sample(1));
  EXPECT_EQ(w.field_frames(), 2);
  File file(path_);
  EXPECT_EQ(dims_of(file, "/fields/ux/value"), (std::vector<hsize_t>{2, 3, 4}));
  EXPECT_FALSE(exists(file, "/fields_average"));
}

TEST_F(H5mdWriterTest, ObservableAttributesAreSetAndReplaced) {
  {
    H5mdWriter w(path_, test_box(), kSceneJson);
    Grains g = make_grains(2);
    EXPECT_THROW(w.set_observable_attributes("kinetic_energy", {}), std::invalid_argument);
    w.write_frame(0, 0.0, g, observables_of(0));
    w.set_observable_attributes("exit_count", {{{"fit_a", 0.5}, {"fit_b", 2.0}},
                                               {{"fit_model", "b (1 - exp(-a t))"}}});
    w.set_observable_attributes("exit_count", {{{"fit_a", 0.25}}, {{"fit_b", "replaced"}}});
    try {
      w.set_observable_attributes("nonexistent", {{{"x", 1.0}}, {}});
      ADD_FAILURE() << "no exception";
    } catch (const std::invalid_argument& e) {
      EXPECT_NE(std::string(e.what()).find("nonexistent"), std::string::npos) << e.what();
    }
    EXPECT_THROW(w.set_observable_attributes("exit_count", {{{"", 1.0}}, {}}),
                 std::invalid_argument);
    w.write_frame(1, 0.1, g, observables_of(1));  // the writer goes on
  }
  File file(path_);
  const std::string o = "/observables/exit_count";
  EXPECT_EQ(numeric_attribute<double>(file, o, "fit_a", H5T_NATIVE_DOUBLE),
            std::vector<double>{0.25});
  EXPECT_EQ(string_attribute(file, o, "fit_b"), std::vector<std::string>{"replaced"});
  EXPECT_EQ(string_attribute(file, o, "fit_model"),
            std::vector<std::string>{"b (1 - exp(-a t))"});
  EXPECT_EQ(doubles(file, o + "/value"), (std::vector<double>{0.0, 3.0}));
}

TEST_F(H5mdWriterTest, ObservableUnitIsReplaced) {
  {
    H5mdWriter w(path_, test_box(), kSceneJson);
    Grains g = make_grains(2);
    EXPECT_THROW(w.set_observable_unit("exit_count", "deg"), std::invalid_argument);  // no frame
    w.write_frame(0, 0.0, g, observables_of(0));
    w.set_observable_unit("exit_count", "deg");
    EXPECT_THROW(w.set_observable_unit("nonexistent", "deg"), std::invalid_argument);
    EXPECT_THROW(w.set_observable_unit("exit_count", ""), std::invalid_argument);
    w.write_frame(1, 0.1, g, observables_of(1));
  }
  File file(path_);
  EXPECT_EQ(string_attribute(file, "/observables/exit_count/value", "unit"),
            std::vector<std::string>{"deg"});
  EXPECT_EQ(string_attribute(file, "/observables/kinetic_energy/value", "unit"),
            std::vector<std::string>{"reduced"});
  EXPECT_EQ(doubles(file, "/observables/exit_count/value"), (std::vector<double>{0.0, 3.0}));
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

TEST_F(H5mdWriterTest, ScalarsBesideAnAverageGetARowPerWindow) {
  const std::string average_xdmf = xdmf::sidecar_path(path_, ".average.xdmf");
  {
    H5mdWriter w(path_, test_box(), kSceneJson, H5mdOptions{.xdmf = true});
    std::vector<AverageScalars> bad = beside_of(0);
    bad[0].group = "mean";  // a dataset of the average
    EXPECT_THROW(w.write_field_average(make_average(0), bad), std::invalid_argument);
    bad = beside_of(0);
    bad[0].values[1].name = "theta_left_deg";
    EXPECT_THROW(w.write_field_average(make_average(0), bad), std::invalid_argument);
    EXPECT_EQ(w.average_windows(), 0);
    w.write_field_average(make_average(0), beside_of(0));
    w.write_field_average(make_average(1), beside_of(1));
    // Later windows must give what the first gave.
    std::vector<AverageScalars> other = beside_of(2);
    other[0].values.pop_back();
    EXPECT_THROW(w.write_field_average(make_average(2), other), std::invalid_argument);
    EXPECT_THROW(w.write_field_average(make_average(2)), std::invalid_argument);
    EXPECT_EQ(w.average_windows(), 2);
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

TEST_F(H5mdWriterTest, EscapesAreAppendedRowsWithTheSpeciesTable) {
  {
    H5mdWriter w(path_, test_box(), kSceneJson);
    const measure::Escape none[1] = {escape_of(0)};
    EXPECT_THROW(w.append_escapes(none), std::logic_error);  // before create_escapes
    EscapeTable bad = escape_table();
    bad.critical_speeds.pop_back();
    EXPECT_THROW(w.create_escapes(bad), std::invalid_argument);
    w.create_escapes(escape_table());
    EXPECT_THROW(w.create_escapes(escape_table()), std::logic_error);
    const std::vector<measure::Escape> first = {escape_of(0), escape_of(1), escape_of(2)};
    const std::vector<measure::Escape> second = {escape_of(3), escape_of(4)};
    w.append_escapes(first);
    w.append_escapes({});  // nothing seen since the last frame
    EXPECT_EQ(w.escape_rows(), 3);
    w.append_escapes(second);
    EXPECT_EQ(w.escape_rows(), 5);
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

TEST_F(H5mdWriterTest, KilledRunKeepsTheEscapesAppendedBeforeIt) {
  std::fflush(nullptr);
  const pid_t child = ::fork();
  ASSERT_GE(child, 0);
  if (child == 0) {
    try {
      Grains g = make_grains(4);
      H5mdWriter w(path_, test_box(), kSceneJson);
      w.create_escapes(escape_table());
      w.write_frame(step_of(0), time_of(0), g, observables_of(0));
      const std::vector<measure::Escape> rows = {escape_of(0), escape_of(1), escape_of(2)};
      w.append_escapes(rows);
      std::raise(SIGKILL);
    } catch (...) {
    }
    ::_exit(1);
  }
  int status = 0;
  ASSERT_EQ(::waitpid(child, &status, 0), child);
  ASSERT_TRUE(WIFSIGNALED(status)) << "child exited with " << WEXITSTATUS(status);
  File file(path_);
  expect_escapes(file, 3);
}

// Another process (h5py) opens the file while the writer still has it open,
// with lock_file = false (as the CLI writes).
TEST_F(H5mdWriterTest, AnotherProcessReadsWhileAnUnlockedWriterIsOpen) {
  if (std::system("/usr/bin/python3 -c 'import h5py' >/dev/null 2>&1") != 0)
    GTEST_SKIP() << "python3 with h5py not available";
  H5mdWriter w(path_, test_box(), kSceneJson, H5mdOptions{.lock_file = false});
  Grains g = make_grains(4);
  w.write_frame(0, 0.0, g, {});
  w.write_fields(0, 0.0, make_sample(0));
  const std::string command =
      "env -u HDF5_USE_FILE_LOCKING /usr/bin/python3 -c \"import sys, h5py; "
      "f = h5py.File(sys.argv[1], 'r'); "
      "sys.exit(0 if f['fields/ux/value'].shape == (1, 3, 4) else 1)\" " + path_;
  EXPECT_EQ(std::system(command.c_str()), 0) << command;
}

}  // namespace
}  // namespace granflow
