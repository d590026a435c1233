// H5MD writer on the HDF5 C API; the layout and the guarantees are in the header.
#include "granflow/h5md_writer.hpp"

#include <hdf5.h>

#include <algorithm>
#include <array>
#include <stdexcept>
#include <string_view>
#include <utility>

namespace granflow {

namespace {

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

// Owns one HDF5 identifier and closes it with the matching H5?close.
class Handle {
 public:
  using Close = herr_t (*)(hid_t);
  Handle() = default;
  Handle(hid_t id, Close close) : id_(id), close_(close) {}
  Handle(Handle&& o) noexcept : id_(std::exchange(o.id_, H5I_INVALID_HID)), close_(o.close_) {}
  Handle& operator=(Handle&& o) noexcept {
    if (this != &o) {
      reset();
      id_ = std::exchange(o.id_, H5I_INVALID_HID);
      close_ = o.close_;
    }
    return *this;
  }
  Handle(const Handle&) = delete;
  Handle& operator=(const Handle&) = delete;
  ~Handle() { reset(); }

  hid_t get() const { return id_; }
  void reset() {
    if (id_ >= 0 && close_ != nullptr) close_(id_);
    id_ = H5I_INVALID_HID;
  }

 private:
  hid_t id_ = H5I_INVALID_HID;
  Close close_ = nullptr;
};

// Switches off HDF5's printing of its error stack for the scope and restores
// whatever handler was installed before (other code in the process may want it).
class QuietErrors {
 public:
  QuietErrors() {
    H5Eget_auto2(H5E_DEFAULT, &func_, &data_);
    H5Eset_auto2(H5E_DEFAULT, nullptr, nullptr);
  }
  ~QuietErrors() { H5Eset_auto2(H5E_DEFAULT, func_, data_); }
  QuietErrors(const QuietErrors&) = delete;
  QuietErrors& operator=(const QuietErrors&) = delete;

 private:
  H5E_auto2_t func_ = nullptr;
  void* data_ = nullptr;
};

// HDF5's reason for the last failure, "<API call>: <innermost description>",
// and clears the error stack.
std::string hdf5_reason() {
  struct Walk {
    std::string api;
    std::string innermost;
  } walk;
  // Upward: from the function that detected the error out to the API call.
  H5Ewalk2(
      H5E_DEFAULT, H5E_WALK_UPWARD,
      [](unsigned n, const H5E_error2_t* e, void* data) -> herr_t {
        auto* w = static_cast<Walk*>(data);
        if (n == 0 && e->desc != nullptr) w->innermost = e->desc;
        if (e->func_name != nullptr) w->api = e->func_name;
        return 0;
      },
      &walk);
  H5Eclear2(H5E_DEFAULT);
  if (walk.api.empty() && walk.innermost.empty()) return "no HDF5 error recorded";
  return walk.api + ": " + walk.innermost;
}

// A time-dependent H5MD element: a group holding step, time and value.
struct Element {
  std::string path;  // e.g. "/particles/all/position"
  Handle group, step, time, value;
};

}  // namespace

struct H5mdWriter::Impl {
  std::string path;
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

  Handle group(hid_t parent, const std::string& parent_path, const std::string& name) const {
    const std::string full = parent_path + "/" + name;
    return {check_id(H5Gcreate2(parent, name.c_str(), H5P_DEFAULT, H5P_DEFAULT, H5P_DEFAULT),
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

  // A dataset extendible along its first (frame) axis, created empty: rank 1
  // for step, time and scalar values, rank 3 (F x n x 3) for per-grain vectors.
  Handle series_dataset(const Element& e, const char* name, hid_t file_type, int rank,
                        hsize_t n) const {
    const std::string full = e.path + "/" + name;
    const hsize_t dims[3] = {0, n, 3};
    // A fixed axis may not be shorter than its chunk; with no grains let it grow.
    const hsize_t maxdims[3] = {H5S_UNLIMITED, n == 0 ? H5S_UNLIMITED : n, 3};
    const hsize_t rows = grain_chunk(n);
    const hsize_t chunk[3] = {rank == 1 ? kStepChunk : frame_chunk(rows), rows, 3};
    Handle space{check_id(H5Screate_simple(rank, dims, maxdims), "create dataspace for", full),
                 H5Sclose};
    Handle dcpl{check_id(H5Pcreate(H5P_DATASET_CREATE), "create property list for", full),
                H5Pclose};
    check(H5Pset_chunk(dcpl.get(), rank, chunk), "set chunking of", full);
    return {check_id(H5Dcreate2(e.group.get(), name, file_type, space.get(), H5P_DEFAULT,
                                dcpl.get(), H5P_DEFAULT),
                     "create dataset", full),
            H5Dclose};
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

  // Appends the row `data` (row_rank dims, row_dims) at frame `frames` to the
  // dataset `ds` named object + leaf.
  void append(const Handle& ds, std::string_view object, std::string_view leaf, int row_rank,
              const hsize_t* row_dims, hid_t mem_type, const void* data) const {
    hsize_t dims[3] = {frames + 1, 0, 0};
    hsize_t start[3] = {frames, 0, 0};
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

  void append_time(const Element& e, std::int64_t step, double time) const {
    append(e.step, e.path, "/step", 0, nullptr, H5T_NATIVE_INT64, &step);
    append(e.time, e.path, "/time", 0, nullptr, H5T_NATIVE_DOUBLE, &time);
  }

  // A time-independent per-grain dataset /particles/all/<name> of n values.
  void fixed_dataset(const char* name, hid_t file_type, hid_t mem_type, hsize_t n,
                     const void* data, const char* unit) const {
    const std::string full = std::string("/particles/all/") + name;
    Handle space{check_id(H5Screate_simple(1, &n, nullptr), "create dataspace for", full),
                 H5Sclose};
    Handle ds{check_id(H5Dcreate2(particles.get(), name, file_type, space.get(), H5P_DEFAULT,
                                  H5P_DEFAULT, H5P_DEFAULT),
                       "create dataset", full),
              H5Dclose};
    if (n > 0) check(H5Dwrite(ds.get(), mem_type, H5S_ALL, H5S_ALL, H5P_DEFAULT, data), "write",
                     full);
    if (unit != nullptr) string_attribute(ds.get(), full, "unit", unit);
  }

  void write_header(const Box& box, const std::string& scene_json);
  void first_frame(const Grains& grains, const Observables& observables);
  void validate(const Grains& grains, const Observables& observables) const;
  void append_vectors(const Element& e, const Grains& g, const std::vector<double>& a,
                      const std::vector<double>& b, const std::vector<double>& c);
};

void H5mdWriter::Impl::write_header(const Box& box, const std::string& scene_json) {
  Handle fapl{check_id(H5Pcreate(H5P_FILE_ACCESS), "create file access list", ""), H5Pclose};
  // The 1.8 format (H5MD's recommendation) but not 1.10's: its superblock v3
  // marks the file open for writing, and a killed run would leave it unopenable
  // without h5clear.
  check(H5Pset_libver_bounds(fapl.get(), H5F_LIBVER_V18, H5F_LIBVER_V18),
        "set file format version", "");
  file = Handle{check_id(H5Fcreate(path.c_str(), H5F_ACC_TRUNC, H5P_DEFAULT, fapl.get()),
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
    Handle ds{check_id(H5Dcreate2(box_group.get(), "edges", H5T_IEEE_F64LE, space.get(),
                                  H5P_DEFAULT, H5P_DEFAULT, H5P_DEFAULT),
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
    Handle ds{check_id(H5Dcreate2(parameters.get(), "scene", t.get(), space.get(), H5P_DEFAULT,
                                  H5P_DEFAULT, H5P_DEFAULT),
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
  append(e.value, e.path, "/value", 2, row, H5T_NATIVE_DOUBLE, scratch.data());
}

H5mdWriter::H5mdWriter(const std::string& path, const Box& box, const std::string& scene_json)
    : impl_(std::make_unique<Impl>()) {
  const QuietErrors quiet;
  impl_->path = path;
  impl_->write_header(box, scene_json);
}

H5mdWriter::~H5mdWriter() {
  // Closing reports nothing useful to a destructor; keep HDF5 from printing.
  const QuietErrors quiet;
  impl_.reset();
  H5Eclear2(H5E_DEFAULT);
}

void H5mdWriter::write_frame(std::int64_t step, double time, const Grains& grains,
                             const Observables& observables) {
  Impl& m = *impl_;
  if (m.broken)
    throw std::runtime_error("H5mdWriter: " + m.path +
                             ": an earlier HDF5 error left the file inconsistent; no more frames");
  m.validate(grains, observables);
  const QuietErrors quiet;
  try {
    if (m.frames == 0) m.first_frame(grains, observables);
    m.append_time(m.position, step, time);
    m.append_vectors(m.position, grains, grains.x, grains.y, grains.z);
    m.append_time(m.velocity, step, time);
    m.append_vectors(m.velocity, grains, grains.vx, grains.vy, grains.vz);
    m.append_time(m.angular_velocity, step, time);
    m.append_vectors(m.angular_velocity, grains, grains.wx, grains.wy, grains.wz);
    for (std::size_t a = 0; a < m.observable_elements.size(); ++a) {
      const Element& e = m.observable_elements[a];
      m.append_time(e, step, time);
      m.append(e.value, e.path, "/value", 0, nullptr, H5T_NATIVE_DOUBLE, &observables[a].second);
    }
    m.check(H5Fflush(m.file.get(), H5F_SCOPE_GLOBAL), "flush file", "");
  } catch (...) {
    m.broken = true;
    throw;
  }
  ++m.frames;
}

std::int64_t H5mdWriter::frames() const { return static_cast<std::int64_t>(impl_->frames); }

const std::string& H5mdWriter::path() const { return impl_->path; }

}  // namespace granflow
