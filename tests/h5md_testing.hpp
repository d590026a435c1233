// What the H5MD tests share: reading a file back with the HDF5 C API (every
// failure throws, which gtest reports), the data they write (every value a
// function of grain id and frame) and the check of the particle frames.
#pragma once

#include <gtest/gtest.h>
#include <hdf5.h>
#include <sys/wait.h>
#include <unistd.h>

#include <csignal>
#include <cstdio>
#include <functional>
#include <stdexcept>
#include <string>
#include <vector>

#include "granflow/h5md_writer.hpp"

namespace granflow::h5md_testing {

// Runs `write` in a child process, which must end it with
// std::raise(SIGKILL) while its writer is still open (no destructor, no
// H5Fclose, no atexit): the file a killed run leaves. `write` makes no gtest
// assertion (the child's would be lost); one that throws or returns makes the
// child exit 1, which fails the check here. Call it under
// ASSERT_NO_FATAL_FAILURE.
inline void write_then_sigkill(const std::function<void()>& write) {
  std::fflush(nullptr);  // nothing buffered is written twice by the child
  const pid_t child = ::fork();
  ASSERT_GE(child, 0);
  if (child == 0) {
    try {
      write();
    } catch (...) {
    }
    ::_exit(1);
  }
  int status = 0;
  ASSERT_EQ(::waitpid(child, &status, 0), child);
  ASSERT_TRUE(WIFSIGNALED(status)) << "child exited with " << WEXITSTATUS(status);
  ASSERT_EQ(WTERMSIG(status), SIGKILL);
}

// ---- reading helpers: throw on any HDF5 failure, which gtest reports ----------

inline void ok(bool good, const std::string& what) {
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

inline std::vector<hsize_t> dims_of(const File& file, const std::string& path) {
  Id ds(H5Dopen2(file.get(), path.c_str(), H5P_DEFAULT), H5Dclose, "open " + path);
  Id space(H5Dget_space(ds.id), H5Sclose, "space of " + path);
  const int rank = H5Sget_simple_extent_ndims(space.id);
  ok(rank >= 0, "rank of " + path);
  std::vector<hsize_t> dims(static_cast<std::size_t>(rank));
  H5Sget_simple_extent_dims(space.id, dims.data(), nullptr);
  return dims;
}

template <class T>
inline std::vector<T> read(const File& file, const std::string& path, hid_t mem_type) {
  std::size_t n = 1;
  for (const hsize_t d : dims_of(file, path)) n *= d;
  std::vector<T> out(n);
  Id ds(H5Dopen2(file.get(), path.c_str(), H5P_DEFAULT), H5Dclose, "open " + path);
  if (n > 0)
    ok(H5Dread(ds.id, mem_type, H5S_ALL, H5S_ALL, H5P_DEFAULT, out.data()) >= 0, "read " + path);
  return out;
}

inline std::vector<double> doubles(const File& f, const std::string& p) {
  return read<double>(f, p, H5T_NATIVE_DOUBLE);
}
inline std::vector<std::int64_t> int64s(const File& f, const std::string& p) {
  return read<std::int64_t>(f, p, H5T_NATIVE_INT64);
}

inline H5T_class_t stored_type_class(const File& file, const std::string& path) {
  Id ds(H5Dopen2(file.get(), path.c_str(), H5P_DEFAULT), H5Dclose, "open " + path);
  Id type(H5Dget_type(ds.id), H5Tclose, "type of " + path);
  return H5Tget_class(type.id);
}

inline std::size_t stored_type_size(const File& file, const std::string& path) {
  Id ds(H5Dopen2(file.get(), path.c_str(), H5P_DEFAULT), H5Dclose, "open " + path);
  Id type(H5Dget_type(ds.id), H5Tclose, "type of " + path);
  return H5Tget_size(type.id);
}

// Fixed-length string attribute (scalar or 1-D), as the writer stores them.
inline std::vector<std::string> string_attribute(const File& file, const std::string& object,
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
inline std::vector<T> numeric_attribute(const File& file, const std::string& object,
                                        const std::string& name, hid_t mem_type) {
  const std::string what = object + "@" + name;
  Id attr(H5Aopen_by_name(file.get(), object.c_str(), name.c_str(), H5P_DEFAULT, H5P_DEFAULT),
          H5Aclose, "open " + what);
  Id space(H5Aget_space(attr.id), H5Sclose, "space of " + what);
  std::vector<T> out(static_cast<std::size_t>(H5Sget_simple_extent_npoints(space.id)));
  ok(H5Aread(attr.id, mem_type, out.data()) >= 0, "read " + what);
  return out;
}

inline std::string vlen_string(const File& file, const std::string& path) {
  Id ds(H5Dopen2(file.get(), path.c_str(), H5P_DEFAULT), H5Dclose, "open " + path);
  Id type(H5Dget_type(ds.id), H5Tclose, "type of " + path);
  ok(H5Tis_variable_str(type.id) > 0, path + " is a variable-length string");
  char* text = nullptr;
  ok(H5Dread(ds.id, type.id, H5S_ALL, H5S_ALL, H5P_DEFAULT, &text) >= 0, "read " + path);
  std::string out = text == nullptr ? "" : text;
  H5free_memory(text);
  return out;
}

inline bool exists(const File& file, const std::string& path) {
  return H5Lexists(file.get(), path.c_str(), H5P_DEFAULT) > 0;
}

// ---- the data written: every value a function of (id, frame) -------------------

inline Vec3 pos_of(std::int64_t id, int frame) {
  return {1.0 * id + 0.5 * frame, 2.0 * id - 0.25 * frame, -1.0 * id + 0.125 * frame};
}
inline Vec3 vel_of(std::int64_t id, int frame) {
  return {0.1 * id + frame, 0.3 * id - frame, 1e-7 * id * (frame + 1)};
}
inline Vec3 omega_of(std::int64_t id, int frame) {
  return {-3.5 * id, 1.0 / (id + 1.0) + frame, 1e300 * (frame - 1)};
}
inline std::int64_t step_of(int frame) { return 1000 * frame + 7; }
inline double time_of(int frame) { return 1e-4 * static_cast<double>(step_of(frame)); }
inline Observables observables_of(int frame) {
  return {{"kinetic_energy", 0.5 * frame + 0.1}, {"exit_count", 3.0 * frame}};
}

// Grains of alternating diameters 1 and 0.5 and species 0 and 1.
inline Grains make_grains(int n) {
  Grains g;
  for (int k = 0; k < n; ++k)
    g.add(pos_of(k, 0), vel_of(k, 0), omega_of(k, 0), k % 2 == 0 ? 1.0 : 0.5, 1.0 + k, k % 2);
  return g;
}

inline void set_frame_state(Grains& g, int frame) {
  for (std::size_t k = 0; k < g.size(); ++k) {
    const auto i = static_cast<std::size_t>(g.index_of_id[k]);
    const auto id = static_cast<std::int64_t>(k);
    g.set_position(i, pos_of(id, frame));
    g.set_velocity(i, vel_of(id, frame));
    g.set_angular_velocity(i, omega_of(id, frame));
  }
}

inline Box test_box() {
  Box b;
  b.lo = {-1.0, 0.0, 2.5};
  b.hi = {49.0, 60.0, 22.5};
  b.periodic = {false, true, true};
  return b;
}

inline const std::string kSceneJson =
    "{\n  \"name\": \"channel \\\"two inserts\\\"\",\n  \"note\": \"\xc2\xb5-scale, tab\\t\","
    "\n  \"box\": {\"lo\": [-1, 0, 2.5], \"hi\": [49, 60, 22.5]}\n}\n";

// Writes `frames` frames of `n` grains, permuting them before frames 1 and 2.
inline void write_run(H5mdWriter& w, Grains& g, int frames) {
  const std::vector<std::vector<std::int32_t>> orders = {{3, 1, 0, 2}, {2, 0, 3, 1}};
  for (int f = 0; f < frames; ++f) {
    if (f >= 1 && f <= 2 && g.size() == 4) g.permute(orders[f - 1]);
    set_frame_state(g, f);
    w.write_frame(step_of(f), time_of(f), g, observables_of(f));
  }
}

// Expects exactly `frames` frames of the data above, for grains made by make_grains(n).
inline void expect_frames(const std::string& path, int n, int frames) {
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

}  // namespace granflow::h5md_testing
