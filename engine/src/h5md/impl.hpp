// The H5MD writer's inside (granflow/h5md_writer.hpp has the layout and the
// guarantees): its constants, the element records and H5mdWriter::Impl, shared
// by the writer's parts in this directory:
//   hdf5_helpers.cpp  datasets, attributes, appends and reads on the HDF5 C API
//   writer.cpp        the file, its header, particle frames and observables
//   fields.cpp        binned fields, their window averages and the scalars beside them
//   escapes.cpp       the /escapes table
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
inline constexpr const char* kLength = "d_p";
inline constexpr const char* kTime = "sqrt(d_p/g)";
inline constexpr const char* kVelocity = "sqrt(g d_p)";
inline constexpr const char* kAngularVelocity = "sqrt(g/d_p)";
inline constexpr const char* kMass = "rho_p d_p^3";
inline constexpr const char* kRate = "sqrt(g/d_p)";
inline constexpr const char* kOne = "1";
inline constexpr hsize_t kMaxChunkBytes = 786432;  // 768 KiB: a chunk fits the 1 MiB chunk cache

using measure::field_unit;

// Chunk of a frames x ny x nx dataset of `bytes`-sized elements: whole frames
// grouped up to kSmallChunkBytes, or one frame split into rows of y when a
// frame is larger than kMaxChunkBytes.
inline std::array<hsize_t, 3> bins_chunk(hsize_t ny, hsize_t nx, hsize_t bytes) {
  const hsize_t frame = ny * nx * bytes;
  if (frame <= kSmallChunkBytes)
    return {std::clamp<hsize_t>(kSmallChunkBytes / frame, 1, kStepChunk), ny, nx};
  return {1, std::clamp<hsize_t>(kMaxChunkBytes / (nx * bytes), 1, ny), nx};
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

// One field's group in /fields_average: a row per window in each dataset. The
// derived fields have no sem, half_width, count (their handles stay empty).
struct AverageElement {
  std::string path;  // e.g. "/fields_average/ux"
  Handle group, t_first, t_last, samples, mean, sem, half_width, count;
};

// A group of scalars beside one field's average (AverageScalars), a row per window.
struct BesideElement {
  std::string path;  // e.g. "/fields_average/solids_fraction/free_surface"
  std::vector<std::string> names;
  Handle group;
  std::vector<Handle> values;  // in the order of names
};

// /escapes: one row per escape in each dataset.
struct EscapeElement {
  Handle group, time, id, species, edge, x, y, vx, surface;
};

// Non-empty, no '/', not ".": a name HDF5 takes for a link.
inline bool hdf5_name(const std::string& name) {
  return !name.empty() && name != "." && name.find('/') == std::string::npos;
}

// "/fields_average/<field>/<name>" of a group of scalars beside a field's average.
std::string beside_path(const AverageScalars& b);

}  // namespace h5md

struct H5mdWriter::Impl {
  using Element = h5md::Element;
  using AverageElement = h5md::AverageElement;
  using BesideElement = h5md::BesideElement;
  using EscapeElement = h5md::EscapeElement;
  using Handle = hdf5::Handle;

  std::string path;
  Box file_box;  // as given to the constructor: the fields' depth and z origin
  H5mdOptions options;
  std::string xdmf_path, xdmf_average_path;  // empty without options.xdmf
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
  // Binned fields: the grid fixed by the first write_fields or
  // write_field_average, the elements, and the rows written.
  std::optional<measure::BinGrid> grid;
  std::vector<Element> field_elements;           // in kAllFields order
  std::vector<AverageElement> average_elements;  // kAllFields order, then the derived
  hsize_t field_frames = 0, windows = 0;
  std::vector<BesideElement> beside_elements;  // fixed by the first window
  std::optional<EscapeElement> escapes;        // from create_escapes
  hsize_t escape_rows = 0;
  std::vector<double> escape_doubles;  // one column of a batch of escapes, reused
  std::vector<std::int64_t> escape_ints;
  // What the XDMF sidecars describe: times of every row written.
  std::vector<double> frame_times, field_times, window_times;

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
  void check_attribute_names(const ObservableAttributes& attributes) const {
    for (const auto& n : attributes.numbers)
      if (n.first.empty())
        throw std::invalid_argument("H5mdWriter: " + path + ": empty attribute name");
    for (const auto& t : attributes.texts)
      if (t.first.empty())
        throw std::invalid_argument("H5mdWriter: " + path + ": empty attribute name");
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

  // A frames x ny x nx dataset of the bins of `grid`.
  Handle bins_dataset(hid_t group, const std::string& group_path, const char* name, hid_t file_type,
                      const measure::BinGrid& g, const char* unit) const;

  // A rank-1 series (one value per window) in `group`.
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

  // Appends `n` values (`data`) to the rank-1 dataset `ds`, which holds
  // `first` rows so far.
  void append_rows(const Handle& ds, hsize_t first, hsize_t n, std::string_view object,
                   std::string_view leaf, hid_t mem_type, const void* data) const;

  // Replaces the attribute `key` of `object` (path `object_path`), whatever
  // its type was, with a float64 or a string.
  void clear_attribute(hid_t object, const std::string& object_path, const std::string& key) const;
  void set_attributes(hid_t object, const std::string& object_path,
                      const ObservableAttributes& attributes) const;

  void append_time(const Element& e, hsize_t row, std::int64_t step, double time) const;

  // Appends one frame of bins (ny x nx values in `data`) as row `row`.
  void append_bins(const Handle& ds, hsize_t row, std::string_view object, std::string_view leaf,
                   hid_t mem_type, const void* data) const;

  // A time-independent per-grain dataset /particles/all/<name> of n values.
  void fixed_dataset(const char* name, hid_t file_type, hid_t mem_type, hsize_t n, const void* data,
                     const char* unit) const;

  // Reopening (see "Resuming" in the header).
  bool observables_pending = false;  // /observables exists; opened by the next frame's names
  bool beside_pending = false;       // windows exist; the next window's scalars open theirs
  bool grid_from_file = false;       // grid was read from the file's edges; the next
                                     // write's grid replaces it once its edges agree
  Handle file_access() const;
  H5mdLayout walk() const;
  void cut_back(const H5mdLayout& saved);
  void load();
  Handle open_group(const std::string& full) const;
  Handle open_dataset(const std::string& full) const;
  bool exists(const std::string& full) const;
  std::vector<hsize_t> dims(const Handle& ds, const std::string& full) const;
  std::vector<double> read_doubles(const Handle& ds, const std::string& full) const;
  std::vector<double> read_double_attribute(hid_t object, const std::string& full,
                                            const char* name) const;
  Element open_element(const std::string& full) const;
  void adopt_grid(const measure::BinGrid& g);

  void write_header(const Box& box, const std::string& scene_json);
  void first_frame(const Grains& grains, const Observables& observables);
  void validate(const Grains& grains, const Observables& observables) const;
  void check_grid(const measure::BinGrid& g, const char* what) const;
  void grid_attributes(hid_t group, const std::string& group_path) const;
  void create_fields();
  void create_averages(double confidence);
  void create_beside(const std::vector<AverageScalars>& beside);
  void check_beside(const std::vector<AverageScalars>& beside) const;
  void flush() const { check(H5Fflush(file.get(), H5F_SCOPE_GLOBAL), "flush file", ""); }
  void write_sidecars(bool average) const;
  // The particle sidecar (particle and field frames) is rewritten when the
  // frames it lists have doubled, when kSidecarSeconds of wall time have
  // passed (and at least 100 times what the last rewrite took, so it never
  // costs more than 1% of the run), and at close(): O(frames) in all, where
  // a rewrite after every frame was O(frames^2). `force`: now.
  void update_sidecar(bool force);
  static constexpr double kSidecarSeconds = 10.0;
  hsize_t sidecar_listed = 0;  // frames + field frames in the sidecar
  std::chrono::steady_clock::time_point sidecar_written{};
  double sidecar_cost = 0.0;  // seconds the last rewrite took
  void append_vectors(const Element& e, const Grains& g, const std::vector<double>& a,
                      const std::vector<double>& b, const std::vector<double>& c);
};

}  // namespace granflow
