// The writer's HDF5 helpers (impl.hpp): datasets, attributes, appends and reads.
#include <hdf5.h>

#include "impl.hpp"

namespace granflow {
using namespace h5md;

void H5mdWriter::Impl::fail(std::string_view operation, std::string_view object,
                            std::string_view leaf) const {
  const std::string reason = hdf5_reason();
  std::string message = "H5mdWriter: " + path + ": cannot ";
  message.append(operation);
  if (!object.empty() || !leaf.empty()) message.append(" ").append(object).append(leaf);
  message.append(": ");
  throw std::runtime_error(message + reason);
}

Handle H5mdWriter::Impl::untimed(hid_t cls, std::string_view object) const {
  Handle p{check_id(H5Pcreate(cls), "create property list for", object), H5Pclose};
  check(H5Pset_obj_track_times(p.get(), false), "switch off object times for", object);
  return p;
}

Handle H5mdWriter::Impl::group(hid_t parent, const std::string& parent_path,
                               const std::string& name) const {
  const std::string full = parent_path + "/" + name;
  const Handle gcpl = untimed(H5P_GROUP_CREATE, full);
  return {check_id(H5Gcreate2(parent, name.c_str(), H5P_DEFAULT, gcpl.get(), H5P_DEFAULT),
                   "create group", full),
          H5Gclose};
}

Handle H5mdWriter::Impl::string_type(std::size_t size, const std::string& object) const {
  Handle t{check_id(H5Tcopy(H5T_C_S1), "copy string type for", object), H5Tclose};
  check(H5Tset_size(t.get(), std::max<std::size_t>(size, 1)), "size string type for", object);
  check(H5Tset_strpad(t.get(), H5T_STR_NULLTERM), "pad string type for", object);
  return t;
}

void H5mdWriter::Impl::attribute(hid_t object, const std::string& object_path, const char* name,
                                 hid_t file_type, hid_t mem_type, int rank, const hsize_t* dims,
                                 const void* data) const {
  const std::string full = object_path + "@" + name;
  Handle space{check_id(rank == 0 ? H5Screate(H5S_SCALAR) : H5Screate_simple(rank, dims, nullptr),
                        "create dataspace for", full),
               H5Sclose};
  Handle attr{check_id(H5Acreate2(object, name, file_type, space.get(), H5P_DEFAULT, H5P_DEFAULT),
                       "create attribute", full),
              H5Aclose};
  check(H5Awrite(attr.get(), mem_type, data), "write attribute", full);
}

void H5mdWriter::Impl::string_attribute(hid_t object, const std::string& object_path,
                                        const char* name, const std::string& value) const {
  const Handle t = string_type(value.size() + 1, object_path + "@" + name);
  attribute(object, object_path, name, t.get(), t.get(), 0, nullptr, value.c_str());
}

void H5mdWriter::Impl::string_array_attribute(hid_t object, const std::string& object_path,
                                              const char* name,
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

Handle H5mdWriter::Impl::extendible(hid_t group, const std::string& group_path, const char* name,
                                    hid_t file_type, int rank, const hsize_t* row_dims,
                                    const hsize_t* chunk) const {
  const std::string full = group_path + "/" + name;
  std::vector<hsize_t> dims(static_cast<std::size_t>(rank), 0), maxdims(dims.size(), 0);
  maxdims[0] = H5S_UNLIMITED;
  for (std::size_t r = 1; r < dims.size(); ++r) {
    dims[r] = row_dims[r];
    maxdims[r] = row_dims[r] == 0 ? H5S_UNLIMITED : row_dims[r];
  }
  Handle space{
      check_id(H5Screate_simple(rank, dims.data(), maxdims.data()), "create dataspace for", full),
      H5Sclose};
  const Handle dcpl = untimed(H5P_DATASET_CREATE, full);
  check(H5Pset_chunk(dcpl.get(), rank, chunk), "set chunking of", full);
  return {check_id(
              H5Dcreate2(group, name, file_type, space.get(), H5P_DEFAULT, dcpl.get(), H5P_DEFAULT),
              "create dataset", full),
          H5Dclose};
}

Handle H5mdWriter::Impl::series_dataset(const Element& e, const char* name, hid_t file_type,
                                        int rank, hsize_t n) const {
  const hsize_t rows = grain_chunk(n);
  const hsize_t row_dims[3] = {0, n, 3};
  const hsize_t chunk[3] = {rank == 1 ? kStepChunk : frame_chunk(rows), rows, 3};
  return extendible(e.group.get(), e.path, name, file_type, rank, row_dims, chunk);
}

Handle H5mdWriter::Impl::scalar_series(hid_t group, const std::string& group_path, const char* name,
                                       hid_t file_type, const char* unit) const {
  const hsize_t row_dims[1] = {0};
  const hsize_t chunk[1] = {kStepChunk};
  Handle ds = extendible(group, group_path, name, file_type, 1, row_dims, chunk);
  if (unit != nullptr) string_attribute(ds.get(), group_path + "/" + name, "unit", unit);
  return ds;
}

Element H5mdWriter::Impl::element(hid_t parent, const std::string& parent_path,
                                  const std::string& name, int value_rank, hsize_t grains,
                                  const char* value_unit) const {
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

void H5mdWriter::Impl::append(const Handle& ds, hsize_t row, std::string_view object,
                              std::string_view leaf, int row_rank, const hsize_t* row_dims,
                              hid_t mem_type, const void* data) const {
  append_rows(ds, row, 1, std::vector<hsize_t>(row_dims, row_dims + row_rank), object, leaf,
              mem_type, data);
}

void H5mdWriter::Impl::append_rows(const Handle& ds, hsize_t first, hsize_t n,
                                   const std::vector<hsize_t>& row_dims, std::string_view object,
                                   std::string_view leaf, hid_t mem_type, const void* data) const {
  std::vector<hsize_t> dims{first + n}, start{first}, count{n};
  hsize_t elements = n;
  for (const hsize_t d : row_dims) {
    dims.push_back(d), start.push_back(0), count.push_back(d);
    elements *= d;
  }
  const int rank = static_cast<int>(dims.size());
  check(H5Dset_extent(ds.get(), dims.data()), "extend", object, leaf);
  if (elements == 0) return;  // no rows, or rows of no grains: the extent is all there is
  Handle file_space{check_id(H5Dget_space(ds.get()), "get dataspace of", object, leaf), H5Sclose};
  check(H5Sselect_hyperslab(file_space.get(), H5S_SELECT_SET, start.data(), nullptr, count.data(),
                            nullptr),
        "select rows in", object, leaf);
  Handle mem_space{check_id(H5Screate_simple(rank, count.data(), nullptr),
                            "create memory space for", object, leaf),
                   H5Sclose};
  check(H5Dwrite(ds.get(), mem_type, mem_space.get(), file_space.get(), H5P_DEFAULT, data), "write",
        object, leaf);
}

void H5mdWriter::Impl::clear_attribute(hid_t object, const std::string& object_path,
                                       const std::string& key) const {
  const htri_t exists = H5Aexists(object, key.c_str());
  check(exists < 0 ? -1 : 0, "look up attribute", object_path + "@" + key);
  if (exists > 0)
    check(H5Adelete(object, key.c_str()), "delete attribute", object_path + "@" + key);
}

void H5mdWriter::Impl::set_attributes(hid_t object, const std::string& object_path,
                                      const Attributes& attributes) const {
  for (const auto& [key, values] : attributes.arrays) {
    clear_attribute(object, object_path, key);
    const hsize_t n = values.size();
    attribute(object, object_path, key.c_str(), H5T_IEEE_F64LE, H5T_NATIVE_DOUBLE, 1, &n,
              values.data());
  }
  for (const auto& [key, values] : attributes.text_arrays) {
    clear_attribute(object, object_path, key);
    string_array_attribute(object, object_path, key.c_str(), values);
  }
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

void H5mdWriter::Impl::append_time(const Element& e, hsize_t row, std::int64_t step,
                                   double time) const {
  append(e.step, row, e.path, "/step", 0, nullptr, H5T_NATIVE_INT64, &step);
  append(e.time, row, e.path, "/time", 0, nullptr, H5T_NATIVE_DOUBLE, &time);
}

void H5mdWriter::Impl::fixed_dataset(const char* name, hid_t file_type, hid_t mem_type, hsize_t n,
                                     const void* data, const char* unit) const {
  const std::string full = std::string("/particles/all/") + name;
  Handle space{check_id(H5Screate_simple(1, &n, nullptr), "create dataspace for", full), H5Sclose};
  const Handle dcpl = untimed(H5P_DATASET_CREATE, full);
  Handle ds{check_id(H5Dcreate2(particles.get(), name, file_type, space.get(), H5P_DEFAULT,
                                dcpl.get(), H5P_DEFAULT),
                     "create dataset", full),
            H5Dclose};
  if (n > 0)
    check(H5Dwrite(ds.get(), mem_type, H5S_ALL, H5S_ALL, H5P_DEFAULT, data), "write", full);
  if (unit != nullptr) string_attribute(ds.get(), full, "unit", unit);
}

Handle H5mdWriter::Impl::open_group(const std::string& full) const {
  return {check_id(H5Gopen2(file.get(), full.c_str(), H5P_DEFAULT), "open group", full), H5Gclose};
}

Handle H5mdWriter::Impl::open_dataset(const std::string& full) const {
  return {check_id(H5Dopen2(file.get(), full.c_str(), H5P_DEFAULT), "open dataset", full),
          H5Dclose};
}

bool H5mdWriter::Impl::exists(const std::string& full) const {
  // Each parent must exist for H5Lexists on a path.
  std::size_t at = 0;
  while ((at = full.find('/', at + 1)) != std::string::npos)
    if (H5Lexists(file.get(), full.substr(0, at).c_str(), H5P_DEFAULT) <= 0) return false;
  return H5Lexists(file.get(), full.c_str(), H5P_DEFAULT) > 0;
}

std::vector<hsize_t> H5mdWriter::Impl::dims(const Handle& ds, const std::string& full) const {
  Handle space{check_id(H5Dget_space(ds.get()), "get dataspace of", full), H5Sclose};
  const int rank = H5Sget_simple_extent_ndims(space.get());
  if (rank < 0) fail("get rank of", full, "");
  std::vector<hsize_t> d(static_cast<std::size_t>(rank));
  if (rank > 0)
    check(H5Sget_simple_extent_dims(space.get(), d.data(), nullptr), "get dims of", full);
  return d;
}

std::vector<double> H5mdWriter::Impl::read_doubles(const Handle& ds,
                                                   const std::string& full) const {
  const std::vector<hsize_t> d = dims(ds, full);
  hsize_t n = 1;
  for (const hsize_t k : d) n *= k;
  std::vector<double> v(n);
  if (n > 0)
    check(H5Dread(ds.get(), H5T_NATIVE_DOUBLE, H5S_ALL, H5S_ALL, H5P_DEFAULT, v.data()), "read",
          full);
  return v;
}

Element H5mdWriter::Impl::open_element(const std::string& full) const {
  Element e;
  e.path = full;
  e.group = open_group(full);
  e.step = open_dataset(full + "/step");
  e.time = open_dataset(full + "/time");
  e.value = open_dataset(full + "/value");
  return e;
}

}  // namespace granflow
