// Every dataset and attribute of an HDF5 file as bytes, by path, for tests
// that compare two files for exact equality ("/a/b" for a dataset,
// "/a/b@name" for an attribute; each value is its shape then its raw bytes in
// the native type, variable-length strings as their text).
#pragma once

#include <hdf5.h>

#include <map>
#include <stdexcept>
#include <string>
#include <vector>

namespace granflow::testing {

namespace h5dump_detail {

inline std::string shape_of(hid_t space) {
  const int rank = H5Sget_simple_extent_ndims(space);
  std::vector<hsize_t> d(static_cast<std::size_t>(rank > 0 ? rank : 0));
  if (rank > 0) H5Sget_simple_extent_dims(space, d.data(), nullptr);
  std::string s = "[";
  for (const hsize_t k : d) s += std::to_string(k) + ",";
  return s + "]";
}

// Reads a dataset (is_attr false) or attribute into bytes.
inline std::string read(hid_t obj, bool is_attr) {
  const hid_t type = is_attr ? H5Aget_type(obj) : H5Dget_type(obj);
  const hid_t space = is_attr ? H5Aget_space(obj) : H5Dget_space(obj);
  const hssize_t n = H5Sget_simple_extent_npoints(space);
  std::string out = shape_of(space) + ":";
  if (H5Tget_class(type) == H5T_STRING && H5Tis_variable_str(type) > 0) {
    std::vector<char*> p(static_cast<std::size_t>(n), nullptr);
    if (is_attr) H5Aread(obj, type, p.data());
    else H5Dread(obj, type, H5S_ALL, H5S_ALL, H5P_DEFAULT, p.data());
    for (char* c : p) out += std::string(c ? c : "") + '\0';
    H5Dvlen_reclaim(type, space, H5P_DEFAULT, p.data());
  } else {
    const hid_t native = H5Tget_native_type(type, H5T_DIR_ASCEND);
    const std::size_t size = H5Tget_size(native);
    std::string bytes(static_cast<std::size_t>(n) * size, '\0');
    if (n > 0) {
      if (is_attr) H5Aread(obj, native, bytes.data());
      else H5Dread(obj, native, H5S_ALL, H5S_ALL, H5P_DEFAULT, bytes.data());
    }
    out += bytes;
    H5Tclose(native);
  }
  H5Sclose(space);
  H5Tclose(type);
  return out;
}

}  // namespace h5dump_detail

inline std::map<std::string, std::string> dump_h5(const std::string& path) {
  const hid_t fapl = H5Pcreate(H5P_FILE_ACCESS);
  H5Pset_file_locking(fapl, false, true);
  const hid_t file = H5Fopen(path.c_str(), H5F_ACC_RDONLY, fapl);
  H5Pclose(fapl);
  if (file < 0) throw std::runtime_error("cannot open " + path);
  std::map<std::string, std::string> out;
  auto attrs = [&](hid_t obj, const std::string& where) {
    struct Ctx {
      std::map<std::string, std::string>* out;
      std::string where;
    } ctx{&out, where};
    hsize_t idx = 0;
    H5Aiterate2(
        obj, H5_INDEX_NAME, H5_ITER_INC, &idx,
        [](hid_t loc, const char* name, const H5A_info_t*, void* data) -> herr_t {
          auto* c = static_cast<Ctx*>(data);
          const hid_t a = H5Aopen(loc, name, H5P_DEFAULT);
          (*c->out)[c->where + "@" + name] = h5dump_detail::read(a, true);
          H5Aclose(a);
          return 0;
        },
        &ctx);
  };
  attrs(file, "");
  struct Visit {
    std::map<std::string, std::string>* out;
    decltype(attrs)* add_attrs;
  } v{&out, &attrs};
  H5Lvisit(
      file, H5_INDEX_NAME, H5_ITER_INC,
      [](hid_t group, const char* name, const H5L_info_t*, void* data) -> herr_t {
        auto* vis = static_cast<Visit*>(data);
        const hid_t obj = H5Oopen(group, name, H5P_DEFAULT);
        const std::string p = std::string("/") + name;
        if (H5Iget_type(obj) == H5I_DATASET) (*vis->out)[p] = h5dump_detail::read(obj, false);
        else (*vis->out)[p] = "group";
        (*vis->add_attrs)(obj, p);
        H5Oclose(obj);
        return 0;
      },
      &v);
  H5Fclose(file);
  return out;
}

// The paths at which two dumps differ (present in one only, or other bytes).
inline std::vector<std::string> differences(const std::map<std::string, std::string>& a,
                                            const std::map<std::string, std::string>& b) {
  std::vector<std::string> out;
  for (const auto& [k, v] : a) {
    const auto it = b.find(k);
    if (it == b.end()) out.push_back(k + " (only in the first)");
    else if (it->second != v) out.push_back(k);
  }
  for (const auto& [k, v] : b)
    if (!a.count(k)) out.push_back(k + " (only in the second)");
  return out;
}

}  // namespace granflow::testing
