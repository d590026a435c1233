// The H5MD writer's inside (granflow/h5md_writer.hpp has the layout and the
// guarantees): its constants, the element records and H5mdWriter::Impl, shared
// by the writer's parts in this directory:
//   hdf5_helpers.cpp  datasets, attributes, appends and reads on the HDF5 C API
//   writer.cpp        the file, its header, particle frames and observables
//   rows.cpp          measurements' groups: attributes, columns that grow by rows
//   sidecar.cpp       the XDMF sidecars
//   resume.cpp        the layout of a checkpointed file, cutting back and reloading
// Internal to the engine library.
#pragma once

#include <hdf5.h>

#include <algorithm>
#include <array>
#include <chrono>
#include <cmath>
#include <cstring>
#include <filesystem>
#include <iterator>
#include <map>
#include <optional>
#include <stdexcept>
#include <string>
#include <string_view>
#include <utility>
#include <vector>

#include "../hdf5_util.hpp"
#include "granflow/h5md_writer.hpp"
#include "granflow/units.hpp"
#include "granflow/xdmf.hpp"

namespace granflow {
namespace h5md {

using hdf5::Handle;
using hdf5::hdf5_reason;
using hdf5::QuietErrors;

inline constexpr hsize_t kStepChunk = 1024;         // frames per chunk of step, time, scalar value
inline constexpr hsize_t kMaxGrainChunk = 32768;    // grains per chunk of a value, at most: 768 KiB
                                                    // fits the default 1 MiB chunk cache
inline constexpr hsize_t kSmallChunkBytes = 65536;  // per-grain value chunks of few grains: frames
                                                    // are grouped up to this size
using units::kAngularVelocity;
using units::kLength;
using units::kMass;
using units::kTime;
using units::kVelocity;
inline constexpr hsize_t kMaxChunkBytes = 786432;  // 768 KiB: a chunk fits the 1 MiB chunk cache

// Chunk of a column whose rows have `shape`, of 8-byte elements (an int8
// column is chunked as an int64 one): whole rows grouped up to
// kSmallChunkBytes (at most kStepChunk), or one row split along its first
// axis when a row is larger than kMaxChunkBytes.
inline std::vector<hsize_t> row_chunk(const std::vector<hsize_t>& shape) {
  hsize_t row = 8, inner = 8;
  for (std::size_t k = 0; k < shape.size(); ++k) {
    row *= std::max<hsize_t>(shape[k], 1);
    if (k > 0) inner *= std::max<hsize_t>(shape[k], 1);
  }
  std::vector<hsize_t> chunk{1};
  for (const hsize_t d : shape) chunk.push_back(std::max<hsize_t>(d, 1));
  if (row <= kSmallChunkBytes)
    chunk[0] = std::clamp<hsize_t>(kSmallChunkBytes / row, 1, kStepChunk);
  else
    chunk[1] = std::clamp<hsize_t>(kMaxChunkBytes / inner, 1, chunk[1]);
  return chunk;
}

// Grains per chunk for n grains: n split into equal chunks of at most
// kMaxGrainChunk, so the last chunk wastes at most a few rows (a plain cap
// would leave up to a whole chunk of the file unused in every frame).
inline hsize_t grain_chunk(hsize_t n) {
  if (n == 0) return 1;
  const hsize_t chunks = (n + kMaxGrainChunk - 1) / kMaxGrainChunk;
  return (n + chunks - 1) / chunks;
}

// Frames per chunk of a per-grain value whose chunk holds `rows` grains: one
// frame for large scenes; for small ones frames are grouped up to
// kSmallChunkBytes, so that they do not pay HDF5's per-chunk index overhead
// every frame (a partly filled chunk is rewritten by each flush, at most 64 KiB).
inline hsize_t frame_chunk(hsize_t rows) {
  return std::clamp<hsize_t>(kSmallChunkBytes / (rows * 3 * sizeof(double)), 1, kStepChunk);
}

// A time-dependent H5MD element: a group holding step, time and value.
struct Element {
  std::string path;  // e.g. "/particles/all/position"
  Handle group, step, time, value;
};

// A group of columns (H5mdWriter::create_rows): a dataset per column, all
// of `rows` rows.
struct RowsElement {
  std::string path;  // e.g. "/fields/ux"
  std::vector<Column> columns;
  std::vector<std::vector<hsize_t>> shapes;  // each column's row shape
  Handle group;
  std::vector<Handle> datasets;  // in the order of columns
  hsize_t rows = 0;
};

// A grid collection of the sidecars with the times of its frames.
struct SeriesElement {
  GridSeries spec;
  std::vector<double> times;
};

// Non-empty, no '/', not ".": a name HDF5 takes for a link.
inline bool hdf5_name(const std::string& name) {
  return !name.empty() && name != "." && name.find('/') == std::string::npos;
}

}  // namespace h5md

struct H5mdWriter::Impl {
  using Element = h5md::Element;
  using RowsElement = h5md::RowsElement;
  using SeriesElement = h5md::SeriesElement;
  using Handle = hdf5::Handle;

  std::string path;
  H5mdOptions options;
  std::string xdmf_path;  // the main sidecar; empty without options.xdmf
  // Declared before the handles of the objects in it, so closed after them.
  Handle file;
  Handle particles;  // /particles/all
  Element position, velocity, angular_velocity;
  std::vector<std::string> observable_names;  // fixed by the first frame
  std::vector<Element> observable_elements;   // in the order of observable_names
  std::size_t grain_count = 0;                // fixed by the first frame
  hsize_t frames = 0;
  bool broken = false;          // an HDF5 error left the datasets in an unknown state
  std::vector<double> scratch;  // 3 N doubles, reused by every frame
  std::vector<RowsElement> row_groups;  // measurements' groups of columns, by handle
  std::vector<SeriesElement> series;  // grid collections of the sidecars, by handle
  std::vector<double> frame_times;    // what the particle collection describes
  std::vector<std::int64_t> int_scratch;  // an integer column converted, reused

  // `object` + `leaf` is the HDF5 path of the object; they are joined only on
  // failure so that the per-frame path allocates no strings.
  [[noreturn]] void fail(std::string_view operation, std::string_view object,
                         std::string_view leaf) const;
  hid_t check_id(hid_t id, std::string_view operation, std::string_view object,
                 std::string_view leaf = {}) const {
    if (id < 0) fail(operation, object, leaf);
    return id;
  }
  void check(herr_t rc, std::string_view operation, std::string_view object,
             std::string_view leaf = {}) const {
    if (rc < 0) fail(operation, object, leaf);
  }

  // Every write that changes the file goes through these two. Once an HDF5
  // error has left the datasets in an unknown state (`broken`), a write is
  // refused naming what no longer gets written; `write_or_break` runs the
  // HDF5 calls of one record with HDF5's printing off and marks the file
  // broken if they throw.
  void refuse_if_broken(std::string_view refused) const {
    if (broken)
      throw std::runtime_error("H5mdWriter: " + path +
                               ": an earlier HDF5 error left the file inconsistent; no more " +
                               std::string(refused));
  }
  template <class Write>
  void write_or_break(Write&& write) {
    const h5md::QuietErrors quiet;
    try {
      write();
    } catch (...) {
      broken = true;
      throw;
    }
  }
  // An attribute set with an empty key is refused before anything is written.
  void check_attribute_names(const Attributes& attributes) const {
    auto refuse_empty = [&](const auto& list) {
      for (const auto& entry : list)
        if (entry.first.empty())
          throw std::invalid_argument("H5mdWriter: " + path + ": empty attribute name");
    };
    refuse_empty(attributes.arrays), refuse_empty(attributes.text_arrays);
    refuse_empty(attributes.numbers), refuse_empty(attributes.texts);
  }

  // Creation properties of class `cls` (file, group, dataset) without object
  // modification times, which HDF5 stores by default: without them a file is a
  // function of its content, and two runs that write the same data write the
  // same bytes.
  Handle untimed(hid_t cls, std::string_view object) const;

  Handle group(hid_t parent, const std::string& parent_path, const std::string& name) const;

  // Fixed-length, null-terminated ASCII string type of `size` bytes.
  Handle string_type(std::size_t size, const std::string& object) const;

  void attribute(hid_t object, const std::string& object_path, const char* name, hid_t file_type,
                 hid_t mem_type, int rank, const hsize_t* dims, const void* data) const;

  void string_attribute(hid_t object, const std::string& object_path, const char* name,
                        const std::string& value) const;

  void string_array_attribute(hid_t object, const std::string& object_path, const char* name,
                              const std::vector<std::string>& values) const;

  // A dataset `group_path/name` extendible along its first (frame) axis,
  // created empty, rows of row_dims[1..] (a fixed axis of 0 may grow too: an
  // axis may not be shorter than its chunk), chunked as `chunk`.
  Handle extendible(hid_t group, const std::string& group_path, const char* name, hid_t file_type,
                    int rank, const hsize_t* row_dims, const hsize_t* chunk) const;

  // Rank 1 for step, time and scalar values, rank 3 (F x n x 3) for per-grain vectors.
  Handle series_dataset(const Element& e, const char* name, hid_t file_type, int rank,
                        hsize_t n) const;

  // A rank-1 series (one value per row) in `group`: step, time, an observable's value.
  Handle scalar_series(hid_t group, const std::string& group_path, const char* name,
                       hid_t file_type, const char* unit) const;

  // Creates the element group `parent_path/name` with its step, time and a
  // value of rank `value_rank` (1: a scalar per frame, 3: F x grains x 3).
  Element element(hid_t parent, const std::string& parent_path, const std::string& name,
                  int value_rank, hsize_t grains, const char* value_unit) const;

  // Writes the row `data` (row_rank dims, row_dims) as row `row` (the last
  // row so far, extending the dataset to row + 1 rows) of the dataset `ds`
  // named object + leaf.
  void append(const Handle& ds, hsize_t row, std::string_view object, std::string_view leaf,
              int row_rank, const hsize_t* row_dims, hid_t mem_type, const void* data) const;

  // Appends `n` rows of `row_dims` (`data`) to the dataset `ds`, which holds
  // `first` rows so far.
  void append_rows(const Handle& ds, hsize_t first, hsize_t n, const std::vector<hsize_t>& row_dims,
                   std::string_view object, std::string_view leaf, hid_t mem_type,
                   const void* data) const;

  // Replaces the attribute `key` of `object` (path `object_path`), whatever
  // its type was, with a float64 or a string.
  void clear_attribute(hid_t object, const std::string& object_path, const std::string& key) const;
  void set_attributes(hid_t object, const std::string& object_path,
                      const Attributes& attributes) const;

  void append_time(const Element& e, hsize_t row, std::int64_t step, double time) const;

  // A time-independent per-grain dataset /particles/all/<name> of n values.
  void fixed_dataset(const char* name, hid_t file_type, hid_t mem_type, hsize_t n, const void* data,
                     const char* unit) const;

  // Reopening (see "Resuming" in the header).
  bool observables_pending = false;  // /observables exists; opened by the next frame's names
  Handle file_access() const;
  H5mdLayout walk() const;
  void cut_back(const H5mdLayout& saved);
  void load();
  Handle open_group(const std::string& full) const;
  Handle open_dataset(const std::string& full) const;
  bool exists(const std::string& full) const;
  std::vector<hsize_t> dims(const Handle& ds, const std::string& full) const;
  std::vector<double> read_doubles(const Handle& ds, const std::string& full) const;
  Element open_element(const std::string& full) const;
  void check_path(const std::string& full, const char* what) const;
  const RowsElement& rows_at(std::size_t handle) const;

  void write_header(const Box& box, const std::string& scene_json);
  void first_frame(const Grains& grains, const Observables& observables);
  void validate(const Grains& grains, const Observables& observables) const;
  void flush() const { check(H5Fflush(file.get(), H5F_SCOPE_GLOBAL), "flush file", ""); }
  // The frames the main sidecar lists (particle frames and those of its grid
  // collections).
  hsize_t main_frames() const;
  // The document `suffix` ("" the main one) with every frame so far.
  void write_sidecar(const std::string& suffix) const;
  // The main sidecar (particle and grid frames) is rewritten when the
  // frames it lists have doubled, when kSidecarSeconds of wall time have
  // passed (and at least 100 times what the last rewrite took, so it never
  // costs more than 1% of the run), and at close(): O(frames) in all, where
  // a rewrite after every frame was O(frames^2). `force`: now.
  void update_sidecar(bool force);
  static constexpr double kSidecarSeconds = 10.0;
  hsize_t sidecar_listed = 0;  // main_frames() in the main sidecar
  std::chrono::steady_clock::time_point sidecar_written{};
  double sidecar_cost = 0.0;  // seconds the last rewrite took
  void append_vectors(const Element& e, const Grains& g, const std::vector<double>& a,
                      const std::vector<double>& b, const std::vector<double>& c);
};

}  // namespace granflow
