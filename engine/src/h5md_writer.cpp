// H5MD writer on the HDF5 C API; the layout and the guarantees are in the header.
#include "granflow/h5md_writer.hpp"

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

#include "granflow/xdmf.hpp"
#include "hdf5_util.hpp"

namespace granflow {

namespace {

using hdf5::Handle;
using hdf5::hdf5_reason;
using hdf5::QuietErrors;

constexpr hsize_t kStepChunk = 1024;       // frames per chunk of step, time, scalar value
constexpr hsize_t kMaxGrainChunk = 32768;  // grains per chunk of a value, at most: 768 KiB
                                           // fits the default 1 MiB chunk cache
constexpr hsize_t kSmallChunkBytes = 65536;  // per-grain value chunks of few grains: frames
                                             // are grouped up to this size
constexpr const char* kLength = "d_p";
constexpr const char* kTime = "sqrt(d_p/g)";
constexpr const char* kVelocity = "sqrt(g d_p)";
constexpr const char* kAngularVelocity = "sqrt(g/d_p)";
constexpr const char* kMass = "rho_p d_p^3";
constexpr const char* kRate = "sqrt(g/d_p)";
constexpr const char* kOne = "1";
constexpr hsize_t kMaxChunkBytes = 786432;  // 768 KiB: a chunk fits the 1 MiB chunk cache

using measure::field_unit;

// Chunk of a frames x ny x nx dataset of `bytes`-sized elements: whole frames
// grouped up to kSmallChunkBytes, or one frame split into rows of y when a
// frame is larger than kMaxChunkBytes.
std::array<hsize_t, 3> bins_chunk(hsize_t ny, hsize_t nx, hsize_t bytes) {
  const hsize_t frame = ny * nx * bytes;
  if (frame <= kSmallChunkBytes)
    return {std::clamp<hsize_t>(kSmallChunkBytes / frame, 1, kStepChunk), ny, nx};
  return {1, std::clamp<hsize_t>(kMaxChunkBytes / (nx * bytes), 1, ny), nx};
}

// Grains per chunk for n grains: n split into equal chunks of at most
// kMaxGrainChunk, so the last chunk wastes at most a few rows (a plain cap
// would leave up to a whole chunk of the file unused in every frame).
hsize_t grain_chunk(hsize_t n) {
  if (n == 0) return 1;
  const hsize_t chunks = (n + kMaxGrainChunk - 1) / kMaxGrainChunk;
  return (n + chunks - 1) / chunks;
}

// Frames per chunk of a per-grain value whose chunk holds `rows` grains: one
// frame for large scenes; for small ones frames are grouped up to
// kSmallChunkBytes, so that they do not pay HDF5's per-chunk index overhead
// every frame (a partly filled chunk is rewritten by each flush, at most 64 KiB).
hsize_t frame_chunk(hsize_t rows) {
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
bool hdf5_name(const std::string& name) {
  return !name.empty() && name != "." && name.find('/') == std::string::npos;
}

}  // namespace

struct H5mdWriter::Impl {
  std::string path;
  Box file_box;  // as given to the constructor: the fields' depth and z origin
  H5mdOptions options;
  std::string xdmf_path, xdmf_average_path;  // empty without options.xdmf
  // Declared before the handles of the objects in it, so closed after them.
  Handle file;
  Handle particles;  // /particles/all
  Element position, velocity, angular_velocity;
  std::vector<std::string> observable_names;  // fixed by the first frame
  std::vector<Element> observable_elements;  // in the order of observable_names
  std::size_t grain_count = 0;  // fixed by the first frame
  hsize_t frames = 0;
  bool broken = false;  // an HDF5 error left the datasets in an unknown state
  std::vector<double> scratch;  // 3 N doubles, reused by every frame
  // Binned fields: the grid fixed by the first write_fields or
  // write_field_average, the elements, and the rows written.
  std::optional<measure::BinGrid> grid;
  std::vector<Element> field_elements;          // in kAllFields order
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
                         std::string_view leaf) const {
    const std::string reason = hdf5_reason();
    std::string message = "H5mdWriter: " + path + ": cannot ";
    message.append(operation);
    if (!object.empty() || !leaf.empty()) message.append(" ").append(object).append(leaf);
    message.append(": ");
    throw std::runtime_error(message + reason);
  }
  hid_t check_id(hid_t id, std::string_view operation, std::string_view object,
                 std::string_view leaf = {}) const {
    if (id < 0) fail(operation, object, leaf);
    return id;
  }
  void check(herr_t rc, std::string_view operation, std::string_view object,
             std::string_view leaf = {}) const {
    if (rc < 0) fail(operation, object, leaf);
  }

  // Creation properties of class `cls` (file, group, dataset) without object
  // modification times, which HDF5 stores by default: without them a file is a
  // function of its content, and two runs that write the same data write the
  // same bytes.
  Handle untimed(hid_t cls, std::string_view object) const {
    Handle p{check_id(H5Pcreate(cls), "create property list for", object), H5Pclose};
    check(H5Pset_obj_track_times(p.get(), false), "switch off object times for", object);
    return p;
  }

  Handle group(hid_t parent, const std::string& parent_path, const std::string& name) const {
    const std::string full = parent_path + "/" + name;
    const Handle gcpl = untimed(H5P_GROUP_CREATE, full);
    return {check_id(H5Gcreate2(parent, name.c_str(), H5P_DEFAULT, gcpl.get(), H5P_DEFAULT),
                     "create group", full),
            H5Gclose};
  }

  // Fixed-length, null-terminated ASCII string type of `size` bytes.
  Handle string_type(std::size_t size, const std::string& object) const {
    Handle t{check_id(H5Tcopy(H5T_C_S1), "copy string type for", object), H5Tclose};
    check(H5Tset_size(t.get(), std::max<std::size_t>(size, 1)), "size string type for", object);
    check(H5Tset_strpad(t.get(), H5T_STR_NULLTERM), "pad string type for", object);
    return t;
  }

  void attribute(hid_t object, const std::string& object_path, const char* name, hid_t file_type,
                 hid_t mem_type, int rank, const hsize_t* dims, const void* data) const {
    const std::string full = object_path + "@" + name;
    Handle space{check_id(rank == 0 ? H5Screate(H5S_SCALAR) : H5Screate_simple(rank, dims, nullptr),
                          "create dataspace for", full),
                 H5Sclose};
    Handle attr{check_id(H5Acreate2(object, name, file_type, space.get(), H5P_DEFAULT, H5P_DEFAULT),
                         "create attribute", full),
                H5Aclose};
    check(H5Awrite(attr.get(), mem_type, data), "write attribute", full);
  }

  void string_attribute(hid_t object, const std::string& object_path, const char* name,
                        const std::string& value) const {
    const Handle t = string_type(value.size() + 1, object_path + "@" + name);
    attribute(object, object_path, name, t.get(), t.get(), 0, nullptr, value.c_str());
  }

  void string_array_attribute(hid_t object, const std::string& object_path, const char* name,
                              const std::vector<std::string>& values) const {
    std::size_t width = 1;
    for (const auto& v : values) width = std::max(width, v.size() + 1);
    std::vector<char> packed(width * values.size(), '\0');
    for (std::size_t i = 0; i < values.size(); ++i)
      std::copy(values[i].begin(), values[i].end(), packed.begin() + i * width);
    const Handle t = string_type(width, object_path + "@" + name);
    const hsize_t n = values.size();
    attribute(object, object_path, name, t.get(), t.get(), 1, &n, packed.data());
  }

  // A dataset `group_path/name` extendible along its first (frame) axis,
  // created empty, rows of row_dims[1..] (a fixed axis of 0 may grow too: an
  // axis may not be shorter than its chunk), chunked as `chunk`.
  Handle extendible(hid_t group, const std::string& group_path, const char* name,
                    hid_t file_type, int rank, const hsize_t* row_dims,
                    const hsize_t* chunk) const {
    const std::string full = group_path + "/" + name;
    hsize_t dims[3] = {0, 0, 0}, maxdims[3] = {H5S_UNLIMITED, 0, 0};
    for (int r = 1; r < rank; ++r) {
      dims[r] = row_dims[r];
      maxdims[r] = row_dims[r] == 0 ? H5S_UNLIMITED : row_dims[r];
    }
    Handle space{check_id(H5Screate_simple(rank, dims, maxdims), "create dataspace for", full),
                 H5Sclose};
    const Handle dcpl = untimed(H5P_DATASET_CREATE, full);
    check(H5Pset_chunk(dcpl.get(), rank, chunk), "set chunking of", full);
    return {check_id(H5Dcreate2(group, name, file_type, space.get(), H5P_DEFAULT, dcpl.get(),
                                H5P_DEFAULT),
                     "create dataset", full),
            H5Dclose};
  }

  // Rank 1 for step, time and scalar values, rank 3 (F x n x 3) for per-grain vectors.
  Handle series_dataset(const Element& e, const char* name, hid_t file_type, int rank,
                        hsize_t n) const {
    const hsize_t rows = grain_chunk(n);
    const hsize_t row_dims[3] = {0, n, 3};
    const hsize_t chunk[3] = {rank == 1 ? kStepChunk : frame_chunk(rows), rows, 3};
    return extendible(e.group.get(), e.path, name, file_type, rank, row_dims, chunk);
  }

  // A frames x ny x nx dataset of the bins of `grid`.
  Handle bins_dataset(hid_t group, const std::string& group_path, const char* name,
                      hid_t file_type, const measure::BinGrid& g, const char* unit) const {
    const auto ny = static_cast<hsize_t>(g.ny), nx = static_cast<hsize_t>(g.nx);
    const hsize_t row_dims[3] = {0, ny, nx};
    const std::array<hsize_t, 3> chunk = bins_chunk(ny, nx, 8);
    Handle ds = extendible(group, group_path, name, file_type, 3, row_dims, chunk.data());
    if (unit != nullptr) string_attribute(ds.get(), group_path + "/" + name, "unit", unit);
    return ds;
  }

  // A rank-1 series (one value per window) in `group`.
  Handle scalar_series(hid_t group, const std::string& group_path, const char* name,
                       hid_t file_type, const char* unit) const {
    const hsize_t row_dims[1] = {0};
    const hsize_t chunk[1] = {kStepChunk};
    Handle ds = extendible(group, group_path, name, file_type, 1, row_dims, chunk);
    if (unit != nullptr) string_attribute(ds.get(), group_path + "/" + name, "unit", unit);
    return ds;
  }

  // Creates the element group `parent_path/name` with its step, time and a
  // value of rank `value_rank` (1: a scalar per frame, 3: F x grains x 3).
  Element element(hid_t parent, const std::string& parent_path, const std::string& name,
                  int value_rank, hsize_t grains, const char* value_unit) const {
    Element e;
    e.path = parent_path + "/" + name;
    e.group = group(parent, parent_path, name);
    e.step = series_dataset(e, "step", H5T_STD_I64LE, 1, 0);
    e.time = series_dataset(e, "time", H5T_IEEE_F64LE, 1, 0);
    string_attribute(e.time.get(), e.path + "/time", "unit", kTime);
    e.value = series_dataset(e, "value", H5T_IEEE_F64LE, value_rank, grains);
    string_attribute(e.value.get(), e.path + "/value", "unit", value_unit);
    return e;
  }

  // Writes the row `data` (row_rank dims, row_dims) as row `row` (the last
  // row so far, extending the dataset to row + 1 rows) of the dataset `ds`
  // named object + leaf.
  void append(const Handle& ds, hsize_t row, std::string_view object, std::string_view leaf,
              int row_rank, const hsize_t* row_dims, hid_t mem_type, const void* data) const {
    hsize_t dims[3] = {row + 1, 0, 0};
    hsize_t start[3] = {row, 0, 0};
    hsize_t count[3] = {1, 0, 0};
    hsize_t elements = 1;
    for (int r = 0; r < row_rank; ++r) {
      dims[r + 1] = count[r + 1] = row_dims[r];
      elements *= row_dims[r];
    }
    const int rank = row_rank + 1;
    check(H5Dset_extent(ds.get(), dims), "extend", object, leaf);
    if (elements == 0) return;  // a frame of no grains: the extent is all there is
    Handle file_space{check_id(H5Dget_space(ds.get()), "get dataspace of", object, leaf),
                      H5Sclose};
    check(H5Sselect_hyperslab(file_space.get(), H5S_SELECT_SET, start, nullptr, count, nullptr),
          "select frame in", object, leaf);
    Handle mem_space{check_id(H5Screate_simple(rank, count, nullptr), "create memory space for",
                              object, leaf),
                     H5Sclose};
    check(H5Dwrite(ds.get(), mem_type, mem_space.get(), file_space.get(), H5P_DEFAULT, data),
          "write", object, leaf);
  }

  // Appends `n` values (`data`) to the rank-1 dataset `ds`, which holds
  // `first` rows so far.
  void append_rows(const Handle& ds, hsize_t first, hsize_t n, std::string_view object,
                   std::string_view leaf, hid_t mem_type, const void* data) const {
    const hsize_t dims[1] = {first + n};
    check(H5Dset_extent(ds.get(), dims), "extend", object, leaf);
    if (n == 0) return;
    Handle file_space{check_id(H5Dget_space(ds.get()), "get dataspace of", object, leaf), H5Sclose};
    const hsize_t start[1] = {first}, count[1] = {n};
    check(H5Sselect_hyperslab(file_space.get(), H5S_SELECT_SET, start, nullptr, count, nullptr),
          "select rows in", object, leaf);
    Handle mem_space{
        check_id(H5Screate_simple(1, count, nullptr), "create memory space for", object, leaf),
        H5Sclose};
    check(H5Dwrite(ds.get(), mem_type, mem_space.get(), file_space.get(), H5P_DEFAULT, data),
          "write", object, leaf);
  }

  // Replaces the attribute `key` of `object` (path `object_path`), whatever
  // its type was, with a float64 or a string.
  void clear_attribute(hid_t object, const std::string& object_path, const std::string& key) const {
    const htri_t exists = H5Aexists(object, key.c_str());
    check(exists < 0 ? -1 : 0, "look up attribute", object_path + "@" + key);
    if (exists > 0)
      check(H5Adelete(object, key.c_str()), "delete attribute", object_path + "@" + key);
  }
  void set_attributes(hid_t object, const std::string& object_path,
                      const ObservableAttributes& attributes) const {
    for (const auto& [key, value] : attributes.numbers) {
      clear_attribute(object, object_path, key);
      attribute(object, object_path, key.c_str(), H5T_IEEE_F64LE, H5T_NATIVE_DOUBLE, 0, nullptr,
                &value);
    }
    for (const auto& [key, value] : attributes.texts) {
      clear_attribute(object, object_path, key);
      string_attribute(object, object_path, key.c_str(), value);
    }
  }

  void append_time(const Element& e, hsize_t row, std::int64_t step, double time) const {
    append(e.step, row, e.path, "/step", 0, nullptr, H5T_NATIVE_INT64, &step);
    append(e.time, row, e.path, "/time", 0, nullptr, H5T_NATIVE_DOUBLE, &time);
  }

  // Appends one frame of bins (ny x nx values in `data`) as row `row`.
  void append_bins(const Handle& ds, hsize_t row, std::string_view object, std::string_view leaf,
                   hid_t mem_type, const void* data) const {
    const hsize_t bins[2] = {static_cast<hsize_t>(grid->ny), static_cast<hsize_t>(grid->nx)};
    append(ds, row, object, leaf, 2, bins, mem_type, data);
  }

  // A time-independent per-grain dataset /particles/all/<name> of n values.
  void fixed_dataset(const char* name, hid_t file_type, hid_t mem_type, hsize_t n,
                     const void* data, const char* unit) const {
    const std::string full = std::string("/particles/all/") + name;
    Handle space{check_id(H5Screate_simple(1, &n, nullptr), "create dataspace for", full),
                 H5Sclose};
    const Handle dcpl = untimed(H5P_DATASET_CREATE, full);
    Handle ds{check_id(H5Dcreate2(particles.get(), name, file_type, space.get(), H5P_DEFAULT,
                                  dcpl.get(), H5P_DEFAULT),
                       "create dataset", full),
              H5Dclose};
    if (n > 0) check(H5Dwrite(ds.get(), mem_type, H5S_ALL, H5S_ALL, H5P_DEFAULT, data), "write",
                     full);
    if (unit != nullptr) string_attribute(ds.get(), full, "unit", unit);
  }

  // Reopening (see "Resuming" in the header).
  bool observables_pending = false;  // /observables exists; opened by the next frame's names
  bool beside_pending = false;       // windows exist; the next window's scalars open theirs
  bool grid_from_file = false;       // grid was read from the file's edges; the next
                                     // write's grid replaces it once its edges agree
  Handle file_access() const;
  H5mdLayout walk() const;
  void cut_back(const H5mdLayout& saved);
  void load();
  Handle open_group(const std::string& full) const {
    return {check_id(H5Gopen2(file.get(), full.c_str(), H5P_DEFAULT), "open group", full),
            H5Gclose};
  }
  Handle open_dataset(const std::string& full) const {
    return {check_id(H5Dopen2(file.get(), full.c_str(), H5P_DEFAULT), "open dataset", full),
            H5Dclose};
  }
  bool exists(const std::string& full) const {
    // Each parent must exist for H5Lexists on a path.
    std::size_t at = 0;
    while ((at = full.find('/', at + 1)) != std::string::npos)
      if (H5Lexists(file.get(), full.substr(0, at).c_str(), H5P_DEFAULT) <= 0) return false;
    return H5Lexists(file.get(), full.c_str(), H5P_DEFAULT) > 0;
  }
  std::vector<hsize_t> dims(const Handle& ds, const std::string& full) const {
    Handle space{check_id(H5Dget_space(ds.get()), "get dataspace of", full), H5Sclose};
    const int rank = H5Sget_simple_extent_ndims(space.get());
    if (rank < 0) fail("get rank of", full, "");
    std::vector<hsize_t> d(static_cast<std::size_t>(rank));
    if (rank > 0)
      check(H5Sget_simple_extent_dims(space.get(), d.data(), nullptr), "get dims of", full);
    return d;
  }
  std::vector<double> read_doubles(const Handle& ds, const std::string& full) const {
    const std::vector<hsize_t> d = dims(ds, full);
    hsize_t n = 1;
    for (const hsize_t k : d) n *= k;
    std::vector<double> v(n);
    if (n > 0)
      check(H5Dread(ds.get(), H5T_NATIVE_DOUBLE, H5S_ALL, H5S_ALL, H5P_DEFAULT, v.data()), "read",
            full);
    return v;
  }
  std::vector<double> read_double_attribute(hid_t object, const std::string& full,
                                            const char* name) const {
    const std::string where = full + "@" + name;
    Handle attr{check_id(H5Aopen(object, name, H5P_DEFAULT), "open attribute", where), H5Aclose};
    Handle space{check_id(H5Aget_space(attr.get()), "get dataspace of", where), H5Sclose};
    const hssize_t n = H5Sget_simple_extent_npoints(space.get());
    if (n < 0) fail("count", where, "");
    std::vector<double> v(static_cast<std::size_t>(n));
    if (n > 0) check(H5Aread(attr.get(), H5T_NATIVE_DOUBLE, v.data()), "read", where);
    return v;
  }
  Element open_element(const std::string& full) const {
    Element e;
    e.path = full;
    e.group = open_group(full);
    e.step = open_dataset(full + "/step");
    e.time = open_dataset(full + "/time");
    e.value = open_dataset(full + "/value");
    return e;
  }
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

Handle H5mdWriter::Impl::file_access() const {
  Handle fapl{check_id(H5Pcreate(H5P_FILE_ACCESS), "create file access list", ""), H5Pclose};
  // The 1.8 format (H5MD's recommendation) but not 1.10's: its superblock v3
  // marks the file open for writing, and a killed run would leave it unopenable
  // without h5clear.
  check(H5Pset_libver_bounds(fapl.get(), H5F_LIBVER_V18, H5F_LIBVER_V18),
        "set file format version", "");
#if H5_VERSION_GE(1, 10, 7)
  // Without a lock, other processes open the file while the run writes it
  // (HDF5 1.10 holds an exclusive lock until close otherwise).
  if (!options.lock_file)
    check(H5Pset_file_locking(fapl.get(), false, true), "switch off file locking", "");
#endif
  return fapl;
}

void H5mdWriter::Impl::write_header(const Box& box, const std::string& scene_json) {
  const Handle fapl = file_access();
  const Handle fcpl = untimed(H5P_FILE_CREATE, "");  // the root group's
  file = Handle{check_id(H5Fcreate(path.c_str(), H5F_ACC_TRUNC, fcpl.get(), fapl.get()),
                         "create file", ""),
                H5Fclose};
  const hid_t f = file.get();

  Handle h5md = group(f, "", "h5md");
  const std::int32_t version[2] = {1, 1};
  const hsize_t two = 2;
  attribute(h5md.get(), "/h5md", "version", H5T_STD_I32LE, H5T_NATIVE_INT32, 1, &two, version);
  Handle author = group(h5md.get(), "/h5md", "author");
  string_attribute(author.get(), "/h5md/author", "name", "granflow");
  Handle creator = group(h5md.get(), "/h5md", "creator");
  string_attribute(creator.get(), "/h5md/creator", "name", "granflow");
  string_attribute(creator.get(), "/h5md/creator", "version", "0.1.0");

  Handle particles_root = group(f, "", "particles");
  particles = group(particles_root.get(), "/particles", "all");
  Handle box_group = group(particles.get(), "/particles/all", "box");
  const std::string box_path = "/particles/all/box";
  const std::int32_t dimension = 3;
  attribute(box_group.get(), box_path, "dimension", H5T_STD_I32LE, H5T_NATIVE_INT32, 0, nullptr,
            &dimension);
  std::vector<std::string> boundary;
  for (const bool p : box.periodic) boundary.emplace_back(p ? "periodic" : "none");
  string_array_attribute(box_group.get(), box_path, "boundary", boundary);
  const hsize_t three = 3;
  const std::array<double, 3> lo{box.lo.x(), box.lo.y(), box.lo.z()};
  attribute(box_group.get(), box_path, "lo", H5T_IEEE_F64LE, H5T_NATIVE_DOUBLE, 1, &three,
            lo.data());
  const Vec3 length = box.length();
  const std::array<double, 3> edges{length.x(), length.y(), length.z()};
  {
    const std::string full = box_path + "/edges";
    Handle space{check_id(H5Screate_simple(1, &three, nullptr), "create dataspace for", full),
                 H5Sclose};
    const Handle dcpl = untimed(H5P_DATASET_CREATE, full);
    Handle ds{check_id(H5Dcreate2(box_group.get(), "edges", H5T_IEEE_F64LE, space.get(),
                                  H5P_DEFAULT, dcpl.get(), H5P_DEFAULT),
                       "create dataset", full),
              H5Dclose};
    check(H5Dwrite(ds.get(), H5T_NATIVE_DOUBLE, H5S_ALL, H5S_ALL, H5P_DEFAULT, edges.data()),
          "write", full);
    string_attribute(ds.get(), full, "unit", kLength);
  }

  Handle parameters = group(f, "", "parameters");
  {
    const std::string full = "/parameters/scene";
    Handle t{check_id(H5Tcopy(H5T_C_S1), "copy string type for", full), H5Tclose};
    check(H5Tset_size(t.get(), H5T_VARIABLE), "size string type for", full);
    check(H5Tset_cset(t.get(), H5T_CSET_UTF8), "set character set for", full);
    Handle space{check_id(H5Screate(H5S_SCALAR), "create dataspace for", full), H5Sclose};
    const Handle dcpl = untimed(H5P_DATASET_CREATE, full);
    Handle ds{check_id(H5Dcreate2(parameters.get(), "scene", t.get(), space.get(), H5P_DEFAULT,
                                  dcpl.get(), H5P_DEFAULT),
                       "create dataset", full),
              H5Dclose};
    const char* text = scene_json.c_str();
    check(H5Dwrite(ds.get(), t.get(), H5S_ALL, H5S_ALL, H5P_DEFAULT, &text), "write", full);
  }
  // A run killed before its first frame still leaves a file that opens.
  check(H5Fflush(f, H5F_SCOPE_GLOBAL), "flush file", "");
}

void H5mdWriter::Impl::validate(const Grains& g, const Observables& observables) const {
  const std::size_t n = g.size();
  if (frames > 0 && n != grain_count)
    throw std::invalid_argument("H5mdWriter: " + path + ": grain count changed from " +
                                std::to_string(grain_count) + " in the first frame to " +
                                std::to_string(n) + "; the count is fixed for a file");
  const std::size_t sizes[] = {g.y.size(),  g.z.size(),  g.vx.size(),     g.vy.size(),
                               g.vz.size(), g.wx.size(), g.wy.size(),     g.wz.size(),
                               g.radius.size(), g.mass.size(), g.species.size(), g.id.size(),
                               g.index_of_id.size()};
  for (const std::size_t s : sizes)
    if (s != n)
      throw std::invalid_argument("H5mdWriter: " + path + ": grain arrays differ in length (" +
                                  std::to_string(s) + " and " + std::to_string(n) + ")");
  for (std::size_t k = 0; k < n; ++k) {
    const std::int32_t i = g.index_of_id[k];
    if (i < 0 || static_cast<std::size_t>(i) >= n || g.id[i] != static_cast<std::int64_t>(k))
      throw std::invalid_argument("H5mdWriter: " + path + ": index_of_id[" + std::to_string(k) +
                                  "] = " + std::to_string(i) + " is not the index of id " +
                                  std::to_string(k));
  }
  if (frames == 0) {
    for (std::size_t a = 0; a < observables.size(); ++a) {
      const std::string& name = observables[a].first;
      if (name.empty() || name == "." || name.find('/') != std::string::npos)
        throw std::invalid_argument("H5mdWriter: " + path + ": observable name '" + name +
                                    "' cannot name an HDF5 group (empty, '.' or with '/')");
      for (std::size_t b = 0; b < a; ++b)
        if (observables[b].first == name)
          throw std::invalid_argument("H5mdWriter: " + path + ": observable '" + name +
                                      "' given twice");
    }
    return;
  }
  bool same = observables.size() == observable_names.size();
  for (std::size_t a = 0; same && a < observables.size(); ++a)
    same = observables[a].first == observable_names[a];
  if (!same) {
    auto list = [](auto begin, auto end, auto name_of) {
      std::string s = "[";
      for (auto it = begin; it != end; ++it) s += (it == begin ? "" : ", ") + name_of(*it);
      return s + "]";
    };
    const auto self = [](const std::string& s) { return s; };
    const auto first = [](const std::pair<std::string, double>& o) { return o.first; };
    throw std::invalid_argument(
        "H5mdWriter: " + path + ": observables changed from " +
        list(observable_names.begin(), observable_names.end(), self) + " to " +
        list(observables.begin(), observables.end(), first) +
        "; they are fixed by the first frame");
  }
}

void H5mdWriter::Impl::first_frame(const Grains& g, const Observables& observables) {
  const std::size_t n = g.size();
  grain_count = n;
  scratch.assign(3 * n, 0.0);
  position = element(particles.get(), "/particles/all", "position", 3, n, kLength);
  velocity = element(particles.get(), "/particles/all", "velocity", 3, n, kVelocity);
  angular_velocity =
      element(particles.get(), "/particles/all", "angular_velocity", 3, n, kAngularVelocity);

  // Time-independent per-grain data, in id order; the one place besides the
  // scratch buffer that allocates per grain, once per file.
  std::vector<std::int64_t> ids(n);
  std::vector<std::int32_t> species(n);
  for (std::size_t k = 0; k < n; ++k) {
    const auto i = static_cast<std::size_t>(g.index_of_id[k]);
    ids[k] = g.id[i];
    species[k] = g.species[i];
  }
  fixed_dataset("id", H5T_STD_I64LE, H5T_NATIVE_INT64, n, ids.data(), nullptr);
  fixed_dataset("species", H5T_STD_I32LE, H5T_NATIVE_INT32, n, species.data(), nullptr);
  for (std::size_t k = 0; k < n; ++k) scratch[k] = 2.0 * g.radius[g.index_of_id[k]];
  fixed_dataset("diameter", H5T_IEEE_F64LE, H5T_NATIVE_DOUBLE, n, scratch.data(), kLength);
  for (std::size_t k = 0; k < n; ++k) scratch[k] = g.mass[g.index_of_id[k]];
  fixed_dataset("mass", H5T_IEEE_F64LE, H5T_NATIVE_DOUBLE, n, scratch.data(), kMass);

  if (observables.empty()) return;
  Handle root = group(file.get(), "", "observables");
  for (const auto& o : observables) {
    observable_names.push_back(o.first);
    observable_elements.push_back(element(root.get(), "/observables", o.first, 1, 0, "reduced"));
  }
}

void H5mdWriter::Impl::append_vectors(const Element& e, const Grains& g,
                                      const std::vector<double>& a, const std::vector<double>& b,
                                      const std::vector<double>& c) {
  const std::size_t n = grain_count;
  for (std::size_t k = 0; k < n; ++k) {
    const auto i = static_cast<std::size_t>(g.index_of_id[k]);
    scratch[3 * k] = a[i];
    scratch[3 * k + 1] = b[i];
    scratch[3 * k + 2] = c[i];
  }
  const hsize_t row[2] = {n, 3};
  append(e.value, frames, e.path, "/value", 2, row, H5T_NATIVE_DOUBLE, scratch.data());
}

void H5mdWriter::Impl::check_grid(const measure::BinGrid& g, const char* what) const {
  g.validate();
  if (grid && !(*grid == g))
    throw std::invalid_argument("H5mdWriter: " + path + ": " + what + ": the bin grid (" +
                                std::to_string(g.nx) + " x " + std::to_string(g.ny) +
                                " bins) differs from the file's (" + std::to_string(grid->nx) +
                                " x " + std::to_string(grid->ny) + "); it is fixed for a file");
}

void H5mdWriter::Impl::grid_attributes(hid_t group, const std::string& group_path) const {
  const measure::BinGrid& g = *grid;
  std::vector<double> x(static_cast<std::size_t>(g.nx) + 1), y(static_cast<std::size_t>(g.ny) + 1);
  for (int i = 0; i <= g.nx; ++i) x[static_cast<std::size_t>(i)] = g.x_edge(i);
  for (int j = 0; j <= g.ny; ++j) y[static_cast<std::size_t>(j)] = g.y_edge(j);
  const hsize_t nx = x.size(), ny = y.size(), two = 2;
  attribute(group, group_path, "x_edges", H5T_IEEE_F64LE, H5T_NATIVE_DOUBLE, 1, &nx, x.data());
  attribute(group, group_path, "y_edges", H5T_IEEE_F64LE, H5T_NATIVE_DOUBLE, 1, &ny, y.data());
  const double size[2] = {g.dx(), g.dy()};
  attribute(group, group_path, "bin_size", H5T_IEEE_F64LE, H5T_NATIVE_DOUBLE, 1, &two, size);
  const double depth = file_box.length().z();
  attribute(group, group_path, "depth", H5T_IEEE_F64LE, H5T_NATIVE_DOUBLE, 0, nullptr, &depth);
}

void H5mdWriter::Impl::create_fields() {
  Handle root = group(file.get(), "", "fields");
  grid_attributes(root.get(), "/fields");
  for (const measure::Field f : measure::kAllFields) {
    Element e;
    const std::string name(measure::field_name(f));
    e.path = "/fields/" + name;
    e.group = group(root.get(), "/fields", name);
    e.step = series_dataset(e, "step", H5T_STD_I64LE, 1, 0);
    e.time = series_dataset(e, "time", H5T_IEEE_F64LE, 1, 0);
    string_attribute(e.time.get(), e.path + "/time", "unit", kTime);
    e.value = bins_dataset(e.group.get(), e.path, "value", H5T_IEEE_F64LE, *grid, field_unit(f));
    field_elements.push_back(std::move(e));
  }
}

void H5mdWriter::Impl::create_averages(double confidence) {
  Handle root = group(file.get(), "", "fields_average");
  grid_attributes(root.get(), "/fields_average");
  attribute(root.get(), "/fields_average", "confidence", H5T_IEEE_F64LE, H5T_NATIVE_DOUBLE, 0,
            nullptr, &confidence);
  auto make = [&](const std::string& name, const char* unit, bool full) {
    AverageElement e;
    e.path = "/fields_average/" + name;
    e.group = group(root.get(), "/fields_average", name);
    const hid_t g = e.group.get();
    e.t_first = scalar_series(g, e.path, "t_first", H5T_IEEE_F64LE, kTime);
    e.t_last = scalar_series(g, e.path, "t_last", H5T_IEEE_F64LE, kTime);
    e.samples = scalar_series(g, e.path, "samples", H5T_STD_I64LE, nullptr);
    e.mean = bins_dataset(g, e.path, "mean", H5T_IEEE_F64LE, *grid, unit);
    if (full) {
      e.sem = bins_dataset(g, e.path, "sem", H5T_IEEE_F64LE, *grid, unit);
      e.half_width = bins_dataset(g, e.path, "half_width", H5T_IEEE_F64LE, *grid, unit);
      e.count = bins_dataset(g, e.path, "count", H5T_STD_I64LE, *grid, nullptr);
    }
    average_elements.push_back(std::move(e));
  };
  for (const measure::Field f : measure::kAllFields)
    make(std::string(measure::field_name(f)), field_unit(f), true);
  make("shear_rate_of_mean", kRate, false);
  make("fraction_large_of_counts", kOne, false);
  make("fraction_small_of_counts", kOne, false);
}

std::string beside_path(const AverageScalars& b) {
  return "/fields_average/" + std::string(measure::field_name(b.field)) + "/" + b.group;
}

void H5mdWriter::Impl::check_beside(const std::vector<AverageScalars>& beside) const {
  const std::string where = "H5mdWriter: " + path + ": write_field_average: ";
  if (windows > 0) {
    // Fixed by the first window: the same groups and names in the same order.
    bool same = beside.size() == beside_elements.size();
    for (std::size_t k = 0; same && k < beside.size(); ++k) {
      const BesideElement& e = beside_elements[k];
      same = beside_path(beside[k]) == e.path && beside[k].values.size() == e.names.size();
      for (std::size_t v = 0; same && v < e.names.size(); ++v)
        same = beside[k].values[v].name == e.names[v];
    }
    if (!same)
      throw std::invalid_argument(where +
                                  "the scalars beside the average differ from the first "
                                  "window's; they are fixed by it");
    return;
  }
  static constexpr std::string_view kTaken[] = {"t_first", "t_last",     "samples", "mean",
                                                "sem",     "half_width", "count"};
  for (std::size_t k = 0; k < beside.size(); ++k) {
    const AverageScalars& b = beside[k];
    if (!hdf5_name(b.group) ||
        std::find(std::begin(kTaken), std::end(kTaken), b.group) != std::end(kTaken))
      throw std::invalid_argument(where + "group name '" + b.group +
                                  "' is empty, '.', has a '/' or is a dataset of the average");
    for (std::size_t j = 0; j < k; ++j)
      if (beside_path(beside[j]) == beside_path(b))
        throw std::invalid_argument(where + beside_path(b) + " given twice");
    for (std::size_t v = 0; v < b.values.size(); ++v) {
      if (!hdf5_name(b.values[v].name))
        throw std::invalid_argument(where + "scalar name '" + b.values[v].name + "' in " +
                                    beside_path(b) + " cannot name an HDF5 dataset");
      for (std::size_t u = 0; u < v; ++u)
        if (b.values[u].name == b.values[v].name)
          throw std::invalid_argument(where + "scalar '" + b.values[v].name + "' given twice in " +
                                      beside_path(b));
    }
    for (const auto& n : b.attributes.numbers)
      if (n.first.empty()) throw std::invalid_argument(where + "empty attribute name");
    for (const auto& t : b.attributes.texts)
      if (t.first.empty()) throw std::invalid_argument(where + "empty attribute name");
  }
}

void H5mdWriter::Impl::create_beside(const std::vector<AverageScalars>& beside) {
  for (const AverageScalars& b : beside) {
    std::size_t k = 0;
    while (k + 1 < measure::kFieldCount && measure::kAllFields[k] != b.field) ++k;
    const AverageElement& parent = average_elements[k];
    BesideElement e;
    e.path = beside_path(b);
    e.group = group(parent.group.get(), parent.path, b.group);
    set_attributes(e.group.get(), e.path, b.attributes);
    for (const UnitScalar& v : b.values) {
      e.names.push_back(v.name);
      e.values.push_back(scalar_series(e.group.get(), e.path, v.name.c_str(), H5T_IEEE_F64LE,
                                       v.unit.empty() ? nullptr : v.unit.c_str()));
    }
    beside_elements.push_back(std::move(e));
  }
}

void H5mdWriter::Impl::update_sidecar(bool force) {
  if (!options.xdmf) return;
  const hsize_t total = frames + field_frames;
  const auto now = std::chrono::steady_clock::now();
  if (!force) {
    if (total == sidecar_listed) return;
    const double since = std::chrono::duration<double>(now - sidecar_written).count();
    if (total < 2 * sidecar_listed && since < std::max(kSidecarSeconds, 100.0 * sidecar_cost)) return;
  }
  write_sidecars(false);
  const auto done = std::chrono::steady_clock::now();
  sidecar_cost = std::chrono::duration<double>(done - now).count();
  sidecar_written = done;
  sidecar_listed = total;
}

void H5mdWriter::Impl::write_sidecars(bool average) const {
  if (!options.xdmf) return;
  const std::string h5 = xdmf::file_name(path);
  xdmf::FieldSeries fields;
  if (grid) {
    fields.grid = *grid;
    fields.z0 = file_box.lo.z();
    fields.depth = file_box.length().z();
  }
  if (!average) {
    xdmf::Content c;
    c.h5_file = h5;
    c.particles.grains = static_cast<std::int64_t>(grain_count);
    c.particles.times = frame_times;
    if (!field_times.empty()) {
      fields.name = "fields";
      for (const Element& e : field_elements)
        fields.arrays.emplace_back(e.path.substr(e.path.rfind('/') + 1), e.path + "/value");
      fields.times = field_times;
      c.fields.push_back(fields);
    }
    xdmf::write_atomically(xdmf_path, xdmf::document(c));
    return;
  }
  xdmf::Content c;
  c.h5_file = h5;
  fields.name = "fields_average";
  for (const AverageElement& e : average_elements)
    fields.arrays.emplace_back(e.path.substr(e.path.rfind('/') + 1), e.path + "/mean");
  fields.times = window_times;
  c.fields.push_back(fields);
  xdmf::write_atomically(xdmf_average_path, xdmf::document(c));
}

// ---------------------------------------------------------------------------
// Resuming: the layout, cutting back, reloading the writer's state

void H5mdLayout::save_state(StateWriter& out) const {
  out.u64(objects.size());
  for (const Object& o : objects) {
    out.str(o.path);
    out.boolean(o.dataset);
    out.i64(o.rows);
    out.u64(o.attributes.size());
    for (const std::string& a : o.attributes) out.str(a);
  }
}

H5mdLayout H5mdLayout::restore_state(StateReader& in) {
  H5mdLayout l;
  const std::uint64_t n = in.u64();
  for (std::uint64_t k = 0; k < n; ++k) {
    Object o;
    o.path = in.str();
    o.dataset = in.boolean();
    o.rows = in.i64();
    const std::uint64_t na = in.u64();
    for (std::uint64_t a = 0; a < na; ++a) o.attributes.push_back(in.str());
    l.objects.push_back(std::move(o));
  }
  return l;
}

H5mdLayout H5mdWriter::Impl::walk() const {
  struct Walk {
    const Impl* self;
    H5mdLayout layout;
  } w{this, {}};
  const herr_t rc = H5Lvisit(
      file.get(), H5_INDEX_NAME, H5_ITER_INC,
      [](hid_t group, const char* name, const H5L_info_t* info, void* data) -> herr_t {
        auto* walk = static_cast<Walk*>(data);
        if (info->type != H5L_TYPE_HARD) return 0;
        const hid_t obj = H5Oopen(group, name, H5P_DEFAULT);
        if (obj < 0) return -1;
        H5mdLayout::Object o;
        o.path = std::string("/") + name;
        const H5I_type_t type = H5Iget_type(obj);
        o.dataset = type == H5I_DATASET;
        if (o.dataset) {
          const hid_t space = H5Dget_space(obj);
          hsize_t d[8], maxd[8];
          const int rank = space >= 0 ? H5Sget_simple_extent_dims(space, d, maxd) : -1;
          if (space >= 0) H5Sclose(space);
          if (rank > 0 && maxd[0] == H5S_UNLIMITED) o.rows = static_cast<std::int64_t>(d[0]);
        }
        hsize_t idx = 0;
        H5Aiterate2(
            obj, H5_INDEX_NAME, H5_ITER_INC, &idx,
            [](hid_t, const char* attr, const H5A_info_t*, void* names) -> herr_t {
              static_cast<std::vector<std::string>*>(names)->emplace_back(attr);
              return 0;
            },
            &o.attributes);
        H5Oclose(obj);
        walk->layout.objects.push_back(std::move(o));
        return 0;
      },
      &w);
  check(rc, "list the objects of", "/");
  return std::move(w.layout);
}

void H5mdWriter::Impl::cut_back(const H5mdLayout& saved) {
  std::map<std::string, const H5mdLayout::Object*> want;
  for (const auto& o : saved.objects) want[o.path] = &o;
  const H5mdLayout now = walk();
  std::map<std::string, const H5mdLayout::Object*> have;
  for (const auto& o : now.objects) have[o.path] = &o;
  for (const auto& [p, o] : want)
    if (!have.count(p))
      throw std::runtime_error("H5mdWriter: " + path + ": cannot resume: " + p +
                               " is missing from the file (it was there at the checkpoint)");
  std::string deleted;  // the last group deleted: its members went with it
  for (const auto& o : now.objects) {
    if (!deleted.empty() && o.path.rfind(deleted + "/", 0) == 0) continue;
    const auto it = want.find(o.path);
    if (it == want.end()) {
      check(H5Ldelete(file.get(), o.path.c_str(), H5P_DEFAULT), "delete", o.path);
      deleted = o.path;
      continue;
    }
    const H5mdLayout::Object& w = *it->second;
    if (w.dataset != o.dataset)
      throw std::runtime_error("H5mdWriter: " + path + ": cannot resume: " + o.path +
                               " is not the kind of object it was at the checkpoint");
    if (w.rows >= 0) {
      if (o.rows < w.rows)
        throw std::runtime_error("H5mdWriter: " + path + ": cannot resume: " + o.path + " has " +
                                 std::to_string(o.rows) + " rows, the checkpoint counted " +
                                 std::to_string(w.rows) + " (an older file?)");
      if (o.rows > w.rows) {
        const Handle ds = open_dataset(o.path);
        std::vector<hsize_t> d = dims(ds, o.path);
        d[0] = static_cast<hsize_t>(w.rows);
        check(H5Dset_extent(ds.get(), d.data()), "truncate", o.path);
      }
    }
    for (const std::string& a : o.attributes)
      if (std::find(w.attributes.begin(), w.attributes.end(), a) == w.attributes.end())
        check(H5Adelete_by_name(file.get(), o.path.c_str(), a.c_str(), H5P_DEFAULT),
              "delete attribute", o.path + "@" + a);
  }
  flush();
}

// The writer's state from the file as cut back: handles, counts and times.
void H5mdWriter::Impl::load() {
  const std::string box_path = "/particles/all/box";
  particles = open_group("/particles/all");
  {
    const Handle box_group = open_group(box_path);
    const std::vector<double> lo = read_double_attribute(box_group.get(), box_path, "lo");
    const Handle edges_ds = open_dataset(box_path + "/edges");
    const std::vector<double> edges = read_doubles(edges_ds, box_path + "/edges");
    if (lo.size() != 3 || edges.size() != 3)
      throw std::runtime_error("H5mdWriter: " + path + ": " + box_path + " is not a 3-D box");
    const std::string where = box_path + "@boundary";
    Handle attr{
        check_id(H5Aopen(box_group.get(), "boundary", H5P_DEFAULT), "open attribute", where),
        H5Aclose};
    Handle type{check_id(H5Aget_type(attr.get()), "get type of", where), H5Tclose};
    const std::size_t width = H5Tget_size(type.get());
    std::vector<char> text(3 * width + 1, '\0');
    check(H5Aread(attr.get(), type.get(), text.data()), "read", where);
    for (int a = 0; a < 3; ++a) {
      file_box.lo[a] = lo[static_cast<std::size_t>(a)];
      file_box.hi[a] = lo[static_cast<std::size_t>(a)] + edges[static_cast<std::size_t>(a)];
      file_box.periodic[static_cast<std::size_t>(a)] =
          std::string(text.data() + a * width, strnlen(text.data() + a * width, width)) ==
          "periodic";
    }
  }
  if (exists("/particles/all/position")) {
    position = open_element("/particles/all/position");
    velocity = open_element("/particles/all/velocity");
    angular_velocity = open_element("/particles/all/angular_velocity");
    frame_times = read_doubles(position.time, position.path + "/time");
    frames = frame_times.size();
    grain_count = dims(position.value, position.path + "/value").at(1);
    scratch.assign(3 * grain_count, 0.0);
    observables_pending = exists("/observables");
  }
  auto grid_of = [&](const std::string& group_path) {
    const Handle g = open_group(group_path);
    const std::vector<double> x = read_double_attribute(g.get(), group_path, "x_edges");
    const std::vector<double> y = read_double_attribute(g.get(), group_path, "y_edges");
    if (x.size() < 2 || y.size() < 2)
      throw std::runtime_error("H5mdWriter: " + path + ": " + group_path + " has no bin edges");
    measure::BinGrid b;
    b.x0 = x.front(), b.x1 = x.back(), b.y0 = y.front(), b.y1 = y.back();
    b.nx = static_cast<int>(x.size() - 1), b.ny = static_cast<int>(y.size() - 1);
    b.periodic_x = file_box.periodic[0], b.periodic_y = file_box.periodic[1];
    grid = b;
    grid_from_file = true;
  };
  if (exists("/fields")) {
    grid_of("/fields");
    for (const measure::Field f : measure::kAllFields)
      field_elements.push_back(open_element("/fields/" + std::string(measure::field_name(f))));
    field_times = read_doubles(field_elements[0].time, field_elements[0].path + "/time");
    field_frames = field_times.size();
  }
  if (exists("/fields_average")) {
    if (!grid) grid_of("/fields_average");
    auto open = [&](const std::string& name, bool full) {
      AverageElement e;
      e.path = "/fields_average/" + name;
      e.group = open_group(e.path);
      e.t_first = open_dataset(e.path + "/t_first");
      e.t_last = open_dataset(e.path + "/t_last");
      e.samples = open_dataset(e.path + "/samples");
      e.mean = open_dataset(e.path + "/mean");
      if (full) {
        e.sem = open_dataset(e.path + "/sem");
        e.half_width = open_dataset(e.path + "/half_width");
        e.count = open_dataset(e.path + "/count");
      }
      average_elements.push_back(std::move(e));
    };
    for (const measure::Field f : measure::kAllFields)
      open(std::string(measure::field_name(f)), true);
    open("shear_rate_of_mean", false);
    open("fraction_large_of_counts", false);
    open("fraction_small_of_counts", false);
    const AverageElement& e = average_elements[0];
    const std::vector<double> first = read_doubles(e.t_first, e.path + "/t_first");
    const std::vector<double> last = read_doubles(e.t_last, e.path + "/t_last");
    for (std::size_t k = 0; k < first.size() && k < last.size(); ++k)
      window_times.push_back(0.5 * (first[k] + last[k]));
    windows = window_times.size();
    beside_pending = windows > 0;
  }
  if (exists("/escapes")) {
    EscapeElement e;
    e.group = open_group("/escapes");
    e.time = open_dataset("/escapes/time");
    e.id = open_dataset("/escapes/id");
    e.species = open_dataset("/escapes/species");
    e.edge = open_dataset("/escapes/edge");
    e.x = open_dataset("/escapes/x");
    e.y = open_dataset("/escapes/y");
    e.vx = open_dataset("/escapes/vx");
    e.surface = open_dataset("/escapes/surface");
    escape_rows = dims(e.time, "/escapes/time").at(0);
    escapes = std::move(e);
  }
}

// After reopening: the first grid written replaces the one read from the
// file's edges, once they agree (the file keeps no periodicity of the grid).
void H5mdWriter::Impl::adopt_grid(const measure::BinGrid& g) {
  if (!grid_from_file) return;
  const measure::BinGrid& f = *grid;
  bool same = f.nx == g.nx && f.ny == g.ny;
  for (int i = 0; same && i <= g.nx; ++i) same = f.x_edge(i) == g.x_edge(i);
  for (int j = 0; same && j <= g.ny; ++j) same = f.y_edge(j) == g.y_edge(j);
  if (!same)
    throw std::invalid_argument("H5mdWriter: " + path + ": the bin grid (" + std::to_string(g.nx) +
                                " x " + std::to_string(g.ny) +
                                " bins) differs from the reopened file's (" + std::to_string(f.nx) +
                                " x " + std::to_string(f.ny) + ")");
  grid = g;
  grid_from_file = false;
}

H5mdWriter::H5mdWriter() : impl_(std::make_unique<Impl>()) {}

std::unique_ptr<H5mdWriter> H5mdWriter::reopen(const std::string& path, const H5mdLayout& layout,
                                               const H5mdOptions& options) {
  std::unique_ptr<H5mdWriter> w(new H5mdWriter());
  Impl& m = *w->impl_;
  const QuietErrors quiet;
  m.path = path;
  m.options = options;
  if (options.xdmf) {
    m.xdmf_path = xdmf::sidecar_path(path, ".xdmf");
    m.xdmf_average_path = xdmf::sidecar_path(path, ".average.xdmf");
  }
  const Handle fapl = m.file_access();
  m.file = Handle{m.check_id(H5Fopen(path.c_str(), H5F_ACC_RDWR, fapl.get()), "reopen file", ""),
                  H5Fclose};
  m.cut_back(layout);
  m.load();
  m.update_sidecar(true);
  if (m.windows > 0) {
    m.write_sidecars(true);
  } else if (options.xdmf) {
    std::error_code ec;  // a sidecar of windows that are gone
    std::filesystem::remove(m.xdmf_average_path, ec);
  }
  return w;
}

H5mdLayout H5mdWriter::layout() const {
  const QuietErrors quiet;
  return impl_->walk();
}

H5mdWriter::H5mdWriter(const std::string& path, const Box& box, const std::string& scene_json,
                       const H5mdOptions& options)
    : impl_(std::make_unique<Impl>()) {
  const QuietErrors quiet;
  impl_->path = path;
  impl_->file_box = box;
  impl_->options = options;
  if (options.xdmf) {
    impl_->xdmf_path = xdmf::sidecar_path(path, ".xdmf");
    impl_->xdmf_average_path = xdmf::sidecar_path(path, ".average.xdmf");
  }
  impl_->write_header(box, scene_json);
  impl_->update_sidecar(true);  // an empty Domain until the first frame
}

H5mdWriter::~H5mdWriter() {
  // Closing reports nothing useful to a destructor; keep HDF5 from printing.
  const QuietErrors quiet;
  // close() not called: the sidecar as close() leaves it, if it can be.
  if (impl_ && !impl_->broken && impl_->sidecar_listed != impl_->frames + impl_->field_frames) {
    try {
      impl_->update_sidecar(true);
    } catch (...) {
    }
  }
  impl_.reset();
  H5Eclear2(H5E_DEFAULT);
}

void H5mdWriter::close() {
  Impl& m = *impl_;
  const QuietErrors quiet;
  m.flush();
  if (m.sidecar_listed != m.frames + m.field_frames) m.update_sidecar(true);
}

void H5mdWriter::write_frame(std::int64_t step, double time, const Grains& grains,
                             const Observables& observables) {
  Impl& m = *impl_;
  if (m.broken)
    throw std::runtime_error("H5mdWriter: " + m.path +
                             ": an earlier HDF5 error left the file inconsistent; no more frames");
  if (m.observables_pending) {
    const QuietErrors quiet;
    Handle root = m.open_group("/observables");
    H5G_info_t info;
    m.check(H5Gget_info(root.get(), &info), "count the members of", "/observables");
    std::vector<Element> elements;
    std::vector<std::string> names;
    for (const auto& o : observables) {
      const std::string full = "/observables/" + o.first;
      if (o.first.empty() || o.first.find('/') != std::string::npos || !m.exists(full))
        throw std::invalid_argument("H5mdWriter: " + m.path +
                                    ": the reopened file has no observable '" + o.first + "'");
      elements.push_back(m.open_element(full));
      names.push_back(o.first);
    }
    if (info.nlinks != observables.size())
      throw std::invalid_argument("H5mdWriter: " + m.path + ": the reopened file has " +
                                  std::to_string(info.nlinks) + " observables, the frame " +
                                  std::to_string(observables.size()));
    m.observable_elements = std::move(elements);
    m.observable_names = std::move(names);
    m.observables_pending = false;
  }
  m.validate(grains, observables);
  const QuietErrors quiet;
  try {
    if (m.frames == 0) m.first_frame(grains, observables);
    const hsize_t row = m.frames;
    m.append_time(m.position, row, step, time);
    m.append_vectors(m.position, grains, grains.x, grains.y, grains.z);
    m.append_time(m.velocity, row, step, time);
    m.append_vectors(m.velocity, grains, grains.vx, grains.vy, grains.vz);
    m.append_time(m.angular_velocity, row, step, time);
    m.append_vectors(m.angular_velocity, grains, grains.wx, grains.wy, grains.wz);
    for (std::size_t a = 0; a < m.observable_elements.size(); ++a) {
      const Element& e = m.observable_elements[a];
      m.append_time(e, row, step, time);
      m.append(e.value, row, e.path, "/value", 0, nullptr, H5T_NATIVE_DOUBLE,
               &observables[a].second);
    }
    m.flush();
  } catch (...) {
    m.broken = true;
    throw;
  }
  ++m.frames;
  m.frame_times.push_back(time);
  m.update_sidecar(false);
}

void H5mdWriter::write_fields(std::int64_t step, double time, const measure::FieldSample& sample) {
  Impl& m = *impl_;
  if (m.broken)
    throw std::runtime_error("H5mdWriter: " + m.path +
                             ": an earlier HDF5 error left the file inconsistent; no more fields");
  m.adopt_grid(sample.grid);
  m.check_grid(sample.grid, "write_fields");
  const measure::BinGrid& g = m.grid ? *m.grid : sample.grid;
  for (const measure::Field f : measure::kAllFields)
    if (sample[f].size() != g.size())
      throw std::invalid_argument("H5mdWriter: " + m.path + ": write_fields: " +
                                  std::string(measure::field_name(f)) + " has " +
                                  std::to_string(sample[f].size()) + " values for " +
                                  std::to_string(g.size()) + " bins");
  const QuietErrors quiet;
  try {
    if (!m.grid) m.grid = sample.grid;
    if (m.field_elements.empty()) m.create_fields();
    const hsize_t row = m.field_frames;
    for (std::size_t k = 0; k < measure::kFieldCount; ++k) {
      const Element& e = m.field_elements[k];
      m.append_time(e, row, step, time);
      m.append_bins(e.value, row, e.path, "/value", H5T_NATIVE_DOUBLE,
                    sample[measure::kAllFields[k]].data());
    }
    m.flush();
  } catch (...) {
    m.broken = true;
    throw;
  }
  ++m.field_frames;
  m.field_times.push_back(time);
  m.update_sidecar(false);
}

void H5mdWriter::write_field_average(const measure::FieldAverage& a,
                                     const std::vector<AverageScalars>& beside) {
  Impl& m = *impl_;
  if (m.broken)
    throw std::runtime_error("H5mdWriter: " + m.path +
                             ": an earlier HDF5 error left the file inconsistent; no more windows");
  m.adopt_grid(a.grid);
  m.check_grid(a.grid, "write_field_average");
  const std::size_t bins = a.grid.size();
  auto expect_size = [&](std::size_t size, std::string_view what) {
    if (size != bins)
      throw std::invalid_argument("H5mdWriter: " + m.path + ": write_field_average: " +
                                  std::string(what) + " has " + std::to_string(size) +
                                  " values for " + std::to_string(bins) + " bins");
  };
  for (std::size_t k = 0; k < measure::kFieldCount; ++k) {
    const std::string_view name = measure::field_name(measure::kAllFields[k]);
    expect_size(a.mean[k].size(), name);
    expect_size(a.sem[k].size(), name);
    expect_size(a.half_width[k].size(), name);
    expect_size(a.count[k].size(), name);
  }
  expect_size(a.shear_rate_of_mean.size(), "shear_rate_of_mean");
  expect_size(a.fraction_large_of_counts.size(), "fraction_large_of_counts");
  expect_size(a.fraction_small_of_counts.size(), "fraction_small_of_counts");
  if (m.beside_pending) {
    // Reopened: the scalars beside the average were fixed by its first window.
    const QuietErrors quiet;
    std::vector<BesideElement> elements;
    for (const AverageScalars& b : beside) {
      BesideElement e;
      e.path = beside_path(b);
      if (!m.exists(e.path))
        throw std::invalid_argument("H5mdWriter: " + m.path + ": the reopened file has no " +
                                    e.path);
      e.group = m.open_group(e.path);
      for (const UnitScalar& v : b.values) {
        if (!hdf5_name(v.name) || !m.exists(e.path + "/" + v.name))
          throw std::invalid_argument("H5mdWriter: " + m.path + ": the reopened file has no " +
                                      e.path + "/" + v.name);
        e.names.push_back(v.name);
        e.values.push_back(m.open_dataset(e.path + "/" + v.name));
      }
      elements.push_back(std::move(e));
    }
    m.beside_elements = std::move(elements);
    m.beside_pending = false;
  }
  m.check_beside(beside);
  const QuietErrors quiet;
  try {
    if (!m.grid) m.grid = a.grid;
    if (m.average_elements.empty()) {
      m.create_averages(a.confidence);
      m.create_beside(beside);
    }
    const hsize_t row = m.windows;
    const auto samples = static_cast<std::int64_t>(a.samples);
    const std::vector<double>* derived[3] = {&a.shear_rate_of_mean, &a.fraction_large_of_counts,
                                             &a.fraction_small_of_counts};
    for (std::size_t k = 0; k < m.average_elements.size(); ++k) {
      const AverageElement& e = m.average_elements[k];
      m.append(e.t_first, row, e.path, "/t_first", 0, nullptr, H5T_NATIVE_DOUBLE, &a.t_first);
      m.append(e.t_last, row, e.path, "/t_last", 0, nullptr, H5T_NATIVE_DOUBLE, &a.t_last);
      m.append(e.samples, row, e.path, "/samples", 0, nullptr, H5T_NATIVE_INT64, &samples);
      if (k >= measure::kFieldCount) {
        m.append_bins(e.mean, row, e.path, "/mean", H5T_NATIVE_DOUBLE,
                      derived[k - measure::kFieldCount]->data());
        continue;
      }
      m.append_bins(e.mean, row, e.path, "/mean", H5T_NATIVE_DOUBLE, a.mean[k].data());
      m.append_bins(e.sem, row, e.path, "/sem", H5T_NATIVE_DOUBLE, a.sem[k].data());
      m.append_bins(e.half_width, row, e.path, "/half_width", H5T_NATIVE_DOUBLE,
                    a.half_width[k].data());
      m.append_bins(e.count, row, e.path, "/count", H5T_NATIVE_INT64, a.count[k].data());
    }
    for (std::size_t k = 0; k < m.beside_elements.size(); ++k) {
      const BesideElement& e = m.beside_elements[k];
      for (std::size_t v = 0; v < e.values.size(); ++v)
        m.append(e.values[v], row, e.path, "/" + e.names[v], 0, nullptr, H5T_NATIVE_DOUBLE,
                 &beside[k].values[v].value);
    }
    m.flush();
  } catch (...) {
    m.broken = true;
    throw;
  }
  ++m.windows;
  m.window_times.push_back(0.5 * (a.t_first + a.t_last));
  m.write_sidecars(true);
}

void H5mdWriter::set_observable_attributes(const std::string& name,
                                           const ObservableAttributes& attributes) {
  Impl& m = *impl_;
  if (m.broken)
    throw std::runtime_error("H5mdWriter: " + m.path +
                             ": an earlier HDF5 error left the file inconsistent");
  std::size_t index = m.observable_names.size();
  for (std::size_t a = 0; a < m.observable_names.size(); ++a)
    if (m.observable_names[a] == name) index = a;
  if (index == m.observable_names.size())
    throw std::invalid_argument("H5mdWriter: " + m.path + ": no observable '" + name +
                                "' has been written");
  for (const auto& n : attributes.numbers)
    if (n.first.empty())
      throw std::invalid_argument("H5mdWriter: " + m.path + ": empty attribute name");
  for (const auto& t : attributes.texts)
    if (t.first.empty())
      throw std::invalid_argument("H5mdWriter: " + m.path + ": empty attribute name");
  const QuietErrors quiet;
  const Element& e = m.observable_elements[index];
  try {
    m.set_attributes(e.group.get(), e.path, attributes);
    m.flush();
  } catch (...) {
    m.broken = true;
    throw;
  }
}

void H5mdWriter::set_observable_unit(const std::string& name, const std::string& unit) {
  Impl& m = *impl_;
  if (m.broken)
    throw std::runtime_error("H5mdWriter: " + m.path +
                             ": an earlier HDF5 error left the file inconsistent");
  const auto it = std::find(m.observable_names.begin(), m.observable_names.end(), name);
  if (it == m.observable_names.end())
    throw std::invalid_argument("H5mdWriter: " + m.path + ": no observable '" + name +
                                "' has been written");
  if (unit.empty()) throw std::invalid_argument("H5mdWriter: " + m.path + ": empty unit");
  const QuietErrors quiet;
  const Element& e =
      m.observable_elements[static_cast<std::size_t>(it - m.observable_names.begin())];
  try {
    const std::string value_path = e.path + "/value";
    m.clear_attribute(e.value.get(), value_path, "unit");
    m.string_attribute(e.value.get(), value_path, "unit", unit);
    m.flush();
  } catch (...) {
    m.broken = true;
    throw;
  }
}

void H5mdWriter::create_escapes(const EscapeTable& table) {
  Impl& m = *impl_;
  if (m.broken)
    throw std::runtime_error("H5mdWriter: " + m.path +
                             ": an earlier HDF5 error left the file inconsistent");
  if (m.escapes) throw std::logic_error("H5mdWriter: " + m.path + ": /escapes exists already");
  const std::size_t n = table.species_names.size();
  if (table.species_diameters.size() != n || table.critical_speeds.size() != n)
    throw std::invalid_argument("H5mdWriter: " + m.path +
                                ": create_escapes: species names, diameters and critical speeds "
                                "differ in number");
  for (const auto& a : table.attributes.numbers)
    if (a.first.empty())
      throw std::invalid_argument("H5mdWriter: " + m.path + ": empty attribute name");
  for (const auto& a : table.attributes.texts)
    if (a.first.empty())
      throw std::invalid_argument("H5mdWriter: " + m.path + ": empty attribute name");
  const QuietErrors quiet;
  try {
    const std::string p = "/escapes";
    EscapeElement e;
    e.group = m.group(m.file.get(), "", "escapes");
    const hid_t g = e.group.get();
    const hsize_t species = n;
    m.string_array_attribute(g, p, "species_names", table.species_names);
    m.attribute(g, p, "species_diameters", H5T_IEEE_F64LE, H5T_NATIVE_DOUBLE, 1, &species,
                table.species_diameters.data());
    m.attribute(g, p, "critical_speeds", H5T_IEEE_F64LE, H5T_NATIVE_DOUBLE, 1, &species,
                table.critical_speeds.data());
    m.string_array_attribute(g, p, "edge_names", {"left", "right"});
    m.set_attributes(g, p, table.attributes);
    e.time = m.scalar_series(g, p, "time", H5T_IEEE_F64LE, kTime);
    e.id = m.scalar_series(g, p, "id", H5T_STD_I64LE, nullptr);
    e.species = m.scalar_series(g, p, "species", H5T_STD_I32LE, nullptr);
    e.edge = m.scalar_series(g, p, "edge", H5T_STD_I8LE, nullptr);
    e.x = m.scalar_series(g, p, "x", H5T_IEEE_F64LE, kLength);
    e.y = m.scalar_series(g, p, "y", H5T_IEEE_F64LE, kLength);
    e.vx = m.scalar_series(g, p, "vx", H5T_IEEE_F64LE, kVelocity);
    e.surface = m.scalar_series(g, p, "surface", H5T_IEEE_F64LE, kLength);
    m.escapes = std::move(e);
    m.flush();
  } catch (...) {
    m.broken = true;
    throw;
  }
}

void H5mdWriter::append_escapes(std::span<const measure::Escape> rows) {
  Impl& m = *impl_;
  if (m.broken)
    throw std::runtime_error("H5mdWriter: " + m.path +
                             ": an earlier HDF5 error left the file inconsistent; no more escapes");
  if (!m.escapes)
    throw std::logic_error("H5mdWriter: " + m.path + ": append_escapes before create_escapes");
  if (rows.empty()) return;
  const QuietErrors quiet;
  const EscapeElement& e = *m.escapes;
  const hsize_t first = m.escape_rows, n = rows.size();
  std::vector<double>& d = m.escape_doubles;
  std::vector<std::int64_t>& ints = m.escape_ints;
  d.resize(rows.size());
  ints.resize(rows.size());
  // One column at a time through the reused buffers; int32 and int8 columns
  // are converted by HDF5 from int64 in memory.
  auto doubles = [&](const Handle& ds, const char* leaf, auto member) {
    for (std::size_t k = 0; k < rows.size(); ++k) d[k] = rows[k].*member;
    m.append_rows(ds, first, n, "/escapes/", leaf, H5T_NATIVE_DOUBLE, d.data());
  };
  auto integers = [&](const Handle& ds, const char* leaf, auto value_of) {
    for (std::size_t k = 0; k < rows.size(); ++k) ints[k] = value_of(rows[k]);
    m.append_rows(ds, first, n, "/escapes/", leaf, H5T_NATIVE_INT64, ints.data());
  };
  using measure::Escape;
  try {
    doubles(e.time, "time", &Escape::time);
    integers(e.id, "id", [](const Escape& r) { return r.id; });
    integers(e.species, "species", [](const Escape& r) { return std::int64_t{r.species}; });
    integers(e.edge, "edge",
             [](const Escape& r) { return std::int64_t{r.edge == measure::Edge::left ? 0 : 1}; });
    doubles(e.x, "x", &Escape::x);
    doubles(e.y, "y", &Escape::y);
    doubles(e.vx, "vx", &Escape::vx);
    doubles(e.surface, "surface", &Escape::surface);
    m.flush();
  } catch (...) {
    m.broken = true;
    throw;
  }
  m.escape_rows += n;
}

std::int64_t H5mdWriter::escape_rows() const {
  return static_cast<std::int64_t>(impl_->escape_rows);
}

std::int64_t H5mdWriter::frames() const { return static_cast<std::int64_t>(impl_->frames); }
std::int64_t H5mdWriter::field_frames() const {
  return static_cast<std::int64_t>(impl_->field_frames);
}
std::int64_t H5mdWriter::average_windows() const {
  return static_cast<std::int64_t>(impl_->windows);
}

const std::string& H5mdWriter::path() const { return impl_->path; }
const std::string& H5mdWriter::xdmf_path() const { return impl_->xdmf_path; }
const std::string& H5mdWriter::xdmf_average_path() const { return impl_->xdmf_average_path; }

}  // namespace granflow
