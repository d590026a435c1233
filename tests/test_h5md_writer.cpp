// H5mdWriter: every dataset read back with the HDF5 C API and compared exactly
// (values are copied, never computed, so equality is the right test), grains
// permuted between frames to check id ordering, a run killed by SIGKILL, and
// the errors; observable attributes and units, the measurements' generic
// groups of rows and attributes, the XDMF sidecars, and no file lock. The
// measurements' own layouts: test_measure_output.cpp.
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
#include "h5md_testing.hpp"

namespace granflow {
namespace {

using namespace h5md_testing;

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
  ASSERT_NO_FATAL_FAILURE(write_then_sigkill([&] {
    Grains g = make_grains(4);
    H5mdWriter w(path_, test_box(), kSceneJson);
    write_run(w, g, 2);
    std::raise(SIGKILL);  // the writer still open
  }));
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
      else if (!refused([&] { w.create_rows("/counts", {{"n", ColumnType::i64, {}, ""}}); },
                        "rows"))
        code = 7;
      else if (!refused([&] { w.set_attributes("/particles", {{{"a", 1.0}}, {}}); },
                        "attributes"))
        code = 8;
      else if (w.frames() != frames)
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

TEST_F(H5mdWriterTest, AttributesAreSetAndReplaced) {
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

// ---- measurements' groups: attributes and columns that grow by rows -------------

TEST_F(H5mdWriterTest, RowsOfColumnsAreAppendedReadBackAndReopened) {
  const std::vector<Column> columns = {{"time", ColumnType::f64, {}, "sqrt(d_p/g)"},
                                       {"kind", ColumnType::i8, {}, ""},
                                       {"bins", ColumnType::f64, {2, 3}, "1"},
                                       {"counts", ColumnType::i64, {2, 3}, ""}};
  H5mdLayout layout;
  {
    H5mdWriter w(path_, test_box(), kSceneJson);
    Attributes a;
    a.numbers = {{"depth", 20.0}};
    a.texts = {{"definition", "test"}};
    a.arrays = {{"x_edges", {0.0, 1.0, 2.0}}};
    a.text_arrays = {{"names", {"left", "right"}}};
    w.create_group("/table", a);
    const std::size_t r = w.create_rows("/table", columns);
    EXPECT_EQ(w.row_count(r), 0);
    const std::vector<double> t = {0.5, 1.5}, bins(12, 0.25);
    const std::vector<std::int64_t> kind = {0, 1}, counts = {1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12};
    w.append_rows(r, 2, {{t.data(), nullptr}, {nullptr, kind.data()}, {bins.data(), nullptr},
                         {nullptr, counts.data()}});
    w.append_rows(r, 0, {{}, {}, {}, {}});  // nothing: no data needed
    w.flush();
    EXPECT_EQ(w.row_count(r), 2);
    EXPECT_EQ(w.read_column(r, "time"), t);
    EXPECT_THROW(w.read_column(r, "absent"), std::invalid_argument);
    EXPECT_TRUE(w.exists("/table/bins"));
    EXPECT_FALSE(w.exists("/table/absent/deeper"));
    layout = w.layout();
    const std::vector<double> more = {2.5};
    const std::vector<std::int64_t> one = {1};
    w.append_rows(r, 1, {{more.data(), nullptr}, {nullptr, one.data()}, {bins.data(), nullptr},
                         {nullptr, counts.data()}});
    w.flush();
  }
  {
    File file(path_);
    EXPECT_EQ(dims_of(file, "/table/bins"), (std::vector<hsize_t>{3, 2, 3}));
    EXPECT_EQ(int64s(file, "/table/counts").size(), 18u);
    EXPECT_EQ(stored_type_size(file, "/table/kind"), 1u);
    EXPECT_EQ(string_attribute(file, "/table/time", "unit"),
              std::vector<std::string>{"sqrt(d_p/g)"});
    EXPECT_FALSE(H5Aexists_by_name(file.get(), "/table/kind", "unit", H5P_DEFAULT) > 0);
    EXPECT_EQ(numeric_attribute<double>(file, "/table", "x_edges", H5T_NATIVE_DOUBLE),
              (std::vector<double>{0.0, 1.0, 2.0}));
    EXPECT_EQ(string_attribute(file, "/table", "names"),
              (std::vector<std::string>{"left", "right"}));
    EXPECT_EQ(string_attribute(file, "/table", "definition"), std::vector<std::string>{"test"});
  }
  // Reopened at the layout of two rows: the third is gone, and appends go on after row 2.
  auto w = H5mdWriter::reopen(path_, layout);
  std::vector<Column> other = columns;
  other[2].shape = {3, 2};
  EXPECT_THROW(w->open_rows("/table", other), std::invalid_argument);
  EXPECT_THROW(w->open_rows("/absent", columns), std::invalid_argument);
  const std::size_t r = w->open_rows("/table", columns);
  EXPECT_EQ(w->row_count(r), 2);
  EXPECT_EQ(w->read_column(r, "time"), (std::vector<double>{0.5, 1.5}));
}

TEST_F(H5mdWriterTest, BadGroupsAndRowsThrowNamingThemAndTheWriterGoesOn) {
  H5mdWriter w(path_, test_box(), kSceneJson);
  auto message = [](auto&& call) {
    try {
      call();
    } catch (const std::invalid_argument& e) {
      return std::string(e.what());
    }
    return std::string("no exception");
  };
  EXPECT_NE(message([&] { w.create_group("relative"); }).find("'relative'"), std::string::npos);
  EXPECT_NE(message([&] { w.create_group("/a//b"); }).find("'/a//b'"), std::string::npos);
  EXPECT_NE(message([&] { w.create_group("/no/parent"); }).find("its parent /no"),
            std::string::npos);
  EXPECT_NE(message([&] { w.create_group("/particles"); }).find("exists"), std::string::npos);
  EXPECT_NE(message([&] { w.create_group("/g", {{{"", 1.0}}, {}}); }).find("empty attribute"),
            std::string::npos);
  EXPECT_NE(message([&] {
              w.create_rows("/t", {{"x", ColumnType::f64, {}, ""}, {"x", ColumnType::f64, {}, ""}});
            }).find("'x' given twice"),
            std::string::npos);
  EXPECT_NE(message([&] { w.create_rows("/t", {{"a/b", ColumnType::f64, {}, ""}}); })
                .find("'a/b'"),
            std::string::npos);
  const std::size_t r = w.create_rows("/t", {{"x", ColumnType::f64, {}, ""}});
  EXPECT_NE(message([&] { w.append_rows(r, 1, {}); }).find("0 columns of data"),
            std::string::npos);
  EXPECT_NE(message([&] { w.append_rows(r, 1, {{nullptr, nullptr}}); }).find("no float data"),
            std::string::npos);
  EXPECT_NE(message([&] { w.append_rows(r + 1, 1, {}); }).find("no group of rows"),
            std::string::npos);
  EXPECT_NE(message([&] { w.set_attributes("/absent", {}); }).find("/absent"), std::string::npos);
  const double x = 1.0;
  w.append_rows(r, 1, {{&x, nullptr}});
  w.flush();
  EXPECT_EQ(w.row_count(r), 1);
}

// Another process (h5py) opens the file while the writer still has it open,
// with lock_file = false (as the CLI writes).
TEST_F(H5mdWriterTest, AnotherProcessReadsWhileAnUnlockedWriterIsOpen) {
  if (std::system("/usr/bin/python3 -c 'import h5py' >/dev/null 2>&1") != 0)
    GTEST_SKIP() << "python3 with h5py not available";
  H5mdWriter w(path_, test_box(), kSceneJson, H5mdOptions{.lock_file = false});
  Grains g = make_grains(4);
  w.write_frame(0, 0.0, g, {});
  const std::size_t rows = w.create_rows("/bins", {{"value", ColumnType::f64, {3, 4}, "1"}});
  const std::vector<double> frame(12, 0.5);
  w.append_rows(rows, 1, {{frame.data(), nullptr}});
  w.flush();
  const std::string command =
      "env -u HDF5_USE_FILE_LOCKING /usr/bin/python3 -c \"import sys, h5py; "
      "f = h5py.File(sys.argv[1], 'r'); "
      "sys.exit(0 if f['bins/value'].shape == (1, 3, 4) else 1)\" " + path_;
  EXPECT_EQ(std::system(command.c_str()), 0) << command;
}

}  // namespace
}  // namespace granflow
