// Whole-file copies of a result (granflow/h5_copy.hpp), on the HDF5 C API.
#include "granflow/h5_copy.hpp"

#include <hdf5.h>

#include <algorithm>
#include <filesystem>
#include <functional>
#include <stdexcept>
#include <string>
#include <vector>

#include "hdf5_util.hpp"

namespace granflow {
namespace {

using hdf5::Handle;

constexpr unsigned kDeflateLevel = 6;
constexpr hsize_t kSlabBytes = hsize_t{64} << 20;  // a dataset is copied this much at a time

struct CopyOptions {
  std::function<bool(const std::string&)> keep;  // object paths, without the leading '/'
  bool deflate = false;  // chunked datasets through shuffle + deflate (else their own filters)
  std::string root_note;  // an attribute `summary_of` on the root when not empty
};

// Opens `path` read-only without HDF5's file lock: a copy only reads, and the
// run driver's own writer holds the output unlocked (h5md_writer.hpp), so that
// a summary of the output while the run writes it (run::Options::
// partial_summary) opens the file with the flags the open file has (HDF5
// shares one open file within a process, and refuses other locking flags).
hid_t open_source(const std::string& path) {
  Handle fapl{H5Pcreate(H5P_FILE_ACCESS), H5Pclose};
  if (fapl.get() < 0) return -1;
#if H5_VERSION_GE(1, 10, 7)
  if (H5Pset_file_locking(fapl.get(), false, true) < 0) return -1;
#endif
  return H5Fopen(path.c_str(), H5F_ACC_RDONLY, fapl.get());
}

class Copier {
 public:
  Copier(std::string source, std::string target, CopyOptions options)
      : source_(std::move(source)), target_(std::move(target)), options_(std::move(options)) {}

  void run() {
    const hdf5::QuietErrors quiet;
    in_ = Handle{check(open_source(source_), "open", ""), H5Fclose};
    // The result's format (1.8, superblock v2), so readers of one read the other.
    Handle fapl{check(H5Pcreate(H5P_FILE_ACCESS), "create a file access list for", ""), H5Pclose};
    check(H5Pset_libver_bounds(fapl.get(), H5F_LIBVER_V18, H5F_LIBVER_V18), "set the format of",
          "");
    const Handle fcpl = untimed(H5P_FILE_CREATE, "");  // the root group's
    out_ = Handle{check(H5Fcreate(target_.c_str(), H5F_ACC_TRUNC, fcpl.get(), fapl.get()),
                        "create", ""),
                  H5Fclose};
    // A summary of a summary: the new note replaces the old.
    copy_attributes(in_.get(), out_.get(), "/", options_.root_note.empty() ? "" : "summary_of");
    if (!options_.root_note.empty()) set_root_note();
    check(H5Ovisit2(in_.get(), H5_INDEX_NAME, H5_ITER_INC, &Copier::visit, this, H5O_INFO_BASIC),
          "walk", "");
    if (!error_.empty()) throw std::runtime_error(error_);
    check(H5Fflush(out_.get(), H5F_SCOPE_GLOBAL), "flush", "");
    out_.reset();
    in_.reset();
  }

 private:
  // Keeps the first error: H5Ovisit's callback must not throw through HDF5.
  static herr_t visit(hid_t, const char* name, const H5O_info_t* info, void* self) {
    auto* c = static_cast<Copier*>(self);
    try {
      const std::string path = name;
      if (path == "." || !c->options_.keep(path)) return 0;
      if (info->type == H5O_TYPE_GROUP) c->copy_group(path);
      else if (info->type == H5O_TYPE_DATASET) c->copy_dataset(path);
      else c->copy_object(path);  // named datatypes (a result has none): as they are
      return 0;
    } catch (const std::exception& e) {
      c->error_ = e.what();
      return -1;
    }
  }

  [[noreturn]] void fail(const std::string& operation, const std::string& object) const {
    const std::string reason = hdf5::hdf5_reason();
    throw std::runtime_error("copy of " + source_ + " into " + target_ + ": cannot " + operation +
                             (object.empty() ? " the file" : " /" + object) + ": " + reason);
  }
  // herr_t and hid_t are distinct types (int and int64_t): one overload each.
  hid_t check(hid_t id, const std::string& operation, const std::string& object) const {
    if (id < 0) fail(operation, object);
    return id;
  }
  void check(herr_t rc, const std::string& operation, const std::string& object) const {
    if (rc < 0) fail(operation, object);
  }

  // Object creation without modification times: the same file each time.
  Handle untimed(hid_t cls, const std::string& object) const {
    Handle p{check(H5Pcreate(cls), "create a property list for", object), H5Pclose};
    check(H5Pset_obj_track_times(p.get(), false), "switch off times for", object);
    return p;
  }

  void copy_group(const std::string& path) {
    const Handle gcpl = untimed(H5P_GROUP_CREATE, path);
    Handle from{check(H5Gopen2(in_.get(), path.c_str(), H5P_DEFAULT), "open group", path),
                H5Gclose};
    Handle to{check(H5Gcreate2(out_.get(), path.c_str(), H5P_DEFAULT, gcpl.get(), H5P_DEFAULT),
                    "create group", path),
              H5Gclose};
    copy_attributes(from.get(), to.get(), path);
  }

  void copy_object(const std::string& path) {
    check(H5Ocopy(in_.get(), path.c_str(), out_.get(), path.c_str(), H5P_DEFAULT, H5P_DEFAULT),
          "copy", path);
  }

  // The new dataset's creation properties: the source's own (chunks, filters,
  // fill value) without times; for a summary, chunked ones deflated instead.
  Handle creation(hid_t from, const std::string& path) const {
    Handle own{check(H5Dget_create_plist(from), "read the creation properties of", path), H5Pclose};
    if (options_.deflate && H5Pget_layout(own.get()) == H5D_CHUNKED) {
      const int rank = H5Pget_chunk(own.get(), 0, nullptr);
      std::vector<hsize_t> chunk(static_cast<std::size_t>(std::max(rank, 1)));
      if (rank < 1 || H5Pget_chunk(own.get(), rank, chunk.data()) < 0)
        fail("read the chunks of", path);
      Handle dcpl = untimed(H5P_DATASET_CREATE, path);
      check(H5Pset_chunk(dcpl.get(), rank, chunk.data()), "set the chunks of", path);
      check(H5Pset_shuffle(dcpl.get()), "set the shuffle filter of", path);
      check(H5Pset_deflate(dcpl.get(), kDeflateLevel), "set the deflate filter of", path);
      return dcpl;
    }
    check(H5Pset_obj_track_times(own.get(), false), "switch off times for", path);
    return own;
  }

  // Same type, shape and maximum shape; the values in slabs along the first
  // axis (a result's particle frames can be gigabytes); variable-length values
  // (the scene's JSON) whole, through HDF5's buffers, reclaimed after.
  void copy_dataset(const std::string& path) {
    Handle from{check(H5Dopen2(in_.get(), path.c_str(), H5P_DEFAULT), "open dataset", path),
                H5Dclose};
    Handle type{check(H5Dget_type(from.get()), "read the type of", path), H5Tclose};
    Handle space{check(H5Dget_space(from.get()), "read the shape of", path), H5Sclose};
    const Handle dcpl = creation(from.get(), path);
    Handle to{check(H5Dcreate2(out_.get(), path.c_str(), type.get(), space.get(), H5P_DEFAULT,
                               dcpl.get(), H5P_DEFAULT),
                    "create dataset", path),
              H5Dclose};
    const hssize_t n = H5Sget_simple_extent_npoints(space.get());
    if (n < 0) fail("count the elements of", path);
    const bool variable =
        H5Tdetect_class(type.get(), H5T_VLEN) > 0 || H5Tis_variable_str(type.get()) > 0;
    const int rank = H5Sget_simple_extent_ndims(space.get());
    const std::size_t element = H5Tget_size(type.get());
    if (n > 0 && (variable || rank < 1)) {
      std::vector<unsigned char> buf(static_cast<std::size_t>(n) * element);
      check(H5Dread(from.get(), type.get(), H5S_ALL, H5S_ALL, H5P_DEFAULT, buf.data()), "read",
            path);
      const herr_t written =
          H5Dwrite(to.get(), type.get(), H5S_ALL, H5S_ALL, H5P_DEFAULT, buf.data());
      if (variable) H5Dvlen_reclaim(type.get(), space.get(), H5P_DEFAULT, buf.data());
      check(written, "write", path);
    } else if (n > 0) {
      std::vector<hsize_t> dims(static_cast<std::size_t>(rank));
      check(H5Sget_simple_extent_dims(space.get(), dims.data(), nullptr), "read the shape of",
            path);
      const hsize_t row = static_cast<hsize_t>(n) / dims[0] * element;  // bytes per first-axis row
      const hsize_t rows = std::max<hsize_t>(1, kSlabBytes / std::max<hsize_t>(row, 1));
      std::vector<unsigned char> buf(static_cast<std::size_t>(std::min(rows, dims[0]) * row));
      for (hsize_t first = 0; first < dims[0]; first += rows) {
        std::vector<hsize_t> start(dims.size(), 0), count = dims;
        start[0] = first;
        count[0] = std::min(rows, dims[0] - first);
        Handle mem{check(H5Screate_simple(rank, count.data(), nullptr), "make a slab for", path),
                   H5Sclose};
        Handle in_slab{check(H5Scopy(space.get()), "copy the shape of", path), H5Sclose};
        check(H5Sselect_hyperslab(in_slab.get(), H5S_SELECT_SET, start.data(), nullptr,
                                  count.data(), nullptr),
              "select a slab of", path);
        check(H5Dread(from.get(), type.get(), mem.get(), in_slab.get(), H5P_DEFAULT, buf.data()),
              "read", path);
        check(H5Dwrite(to.get(), type.get(), mem.get(), in_slab.get(), H5P_DEFAULT, buf.data()),
              "write", path);
      }
    }
    copy_attributes(from.get(), to.get(), path);
  }

  struct AttributeCopy {
    Copier* copier;
    hid_t to;
    const std::string* path;
    const std::string* skip;
    std::string error;
  };

  // Every attribute of `from` but the one named `skip`.
  void copy_attributes(hid_t from, hid_t to, const std::string& path,
                       const std::string& skip = "") {
    AttributeCopy copy{this, to, &path, &skip, {}};
    hsize_t index = 0;
    const herr_t rc = H5Aiterate2(
        from, H5_INDEX_NAME, H5_ITER_INC, &index,
        [](hid_t object, const char* name, const H5A_info_t*, void* data) -> herr_t {
          auto* a = static_cast<AttributeCopy*>(data);
          try {
            if (*a->skip == name) return 0;
            a->copier->copy_attribute(object, a->to, name, *a->path);
            return 0;
          } catch (const std::exception& e) {
            a->error = e.what();
            return -1;
          }
        },
        &copy);
    if (!copy.error.empty()) throw std::runtime_error(copy.error);
    check(rc, "copy the attributes of", path == "/" ? "" : path);
  }

  // Fixed-size types are copied as bytes; variable-length ones (none in a
  // result today) through HDF5's own buffers, reclaimed after.
  void copy_attribute(hid_t from, hid_t to, const char* name, const std::string& path) {
    const std::string where = (path == "/" ? "" : path) + "@" + name;
    Handle attr{check(H5Aopen(from, name, H5P_DEFAULT), "open attribute", where), H5Aclose};
    Handle type{check(H5Aget_type(attr.get()), "read the type of", where), H5Tclose};
    Handle space{check(H5Aget_space(attr.get()), "read the shape of", where), H5Sclose};
    Handle copy{check(H5Acreate2(to, name, type.get(), space.get(), H5P_DEFAULT, H5P_DEFAULT),
                      "create attribute", where),
                H5Aclose};
    const hssize_t n = H5Sget_simple_extent_npoints(space.get());
    if (n < 0) fail("count the elements of", where);
    std::vector<unsigned char> buf(static_cast<std::size_t>(n) * H5Tget_size(type.get()) + 1);
    check(H5Aread(attr.get(), type.get(), buf.data()), "read", where);
    const herr_t written = H5Awrite(copy.get(), type.get(), buf.data());
    if (H5Tdetect_class(type.get(), H5T_VLEN) > 0 || H5Tis_variable_str(type.get()) > 0)
      H5Dvlen_reclaim(type.get(), space.get(), H5P_DEFAULT, buf.data());
    check(written, "write", where);
  }

  void set_root_note() {
    const std::string& text = options_.root_note;
    Handle type{check(H5Tcopy(H5T_C_S1), "make a string type for", ""), H5Tclose};
    check(H5Tset_size(type.get(), text.size() + 1), "size a string type for", "");
    Handle space{check(H5Screate(H5S_SCALAR), "make a scalar for", ""), H5Sclose};
    Handle attr{check(H5Acreate2(out_.get(), "summary_of", type.get(), space.get(), H5P_DEFAULT,
                                 H5P_DEFAULT),
                      "create attribute summary_of on", ""),
                H5Aclose};
    check(H5Awrite(attr.get(), type.get(), text.c_str()), "write attribute summary_of on", "");
  }

  std::string source_, target_;
  CopyOptions options_;
  Handle in_, out_;
  std::string error_;  // the first failure inside H5Ovisit's callback
};

// Copies `from` into `to` + ".tmp", then renames that over `to`.
void copy_through_tmp(const std::string& from, const std::string& to, CopyOptions options) {
  const std::string tmp = to + ".tmp";
  try {
    Copier(from, tmp, std::move(options)).run();
  } catch (...) {
    std::error_code ignored;
    std::filesystem::remove(tmp, ignored);
    throw;
  }
  std::error_code ec;
  std::filesystem::rename(tmp, to, ec);
  if (ec) {
    std::filesystem::remove(tmp, ec);
    throw std::runtime_error("copy of " + from + ": cannot rename " + tmp + " to " + to + ": " +
                             ec.message());
  }
}

// The names of the per-frame binned fields of `path`: the groups in /fields,
// in name order; empty when the file has no /fields.
std::vector<std::string> frame_field_names(const std::string& path) {
  const hdf5::QuietErrors quiet;
  Handle file{open_source(path), H5Fclose};
  if (file.get() < 0)
    throw std::runtime_error("summary of " + path +
                             ": cannot open the file: " + hdf5::hdf5_reason());
  std::vector<std::string> names;
  if (H5Lexists(file.get(), "fields", H5P_DEFAULT) <= 0) return names;
  Handle group{H5Gopen2(file.get(), "fields", H5P_DEFAULT), H5Gclose};
  if (group.get() < 0)
    throw std::runtime_error("summary of " + path +
                             ": cannot open /fields: " + hdf5::hdf5_reason());
  hsize_t index = 0;
  const herr_t rc = H5Literate(
      group.get(), H5_INDEX_NAME, H5_ITER_INC, &index,
      [](hid_t g, const char* name, const H5L_info_t*, void* data) -> herr_t {
        H5O_info_t info;
        if (H5Oget_info_by_name2(g, name, &info, H5O_INFO_BASIC, H5P_DEFAULT) < 0) return -1;
        if (info.type == H5O_TYPE_GROUP)
          static_cast<std::vector<std::string>*>(data)->push_back(name);
        return 0;
      },
      &names);
  if (rc < 0)
    throw std::runtime_error("summary of " + path +
                             ": cannot list /fields: " + hdf5::hdf5_reason());
  return names;
}

}  // namespace

void write_summary(const std::string& result, const std::string& summary,
                   const SummaryOptions& options) {
  CopyOptions o;
  o.root_note = "result file without the grains' data (/particles/all but its box)";
  // The per-frame fields left out, when only some are asked for.
  std::vector<std::string> dropped;
  if (!options.frame_fields.empty()) {
    const std::vector<std::string> have = frame_field_names(result);
    for (const std::string& name : options.frame_fields) {
      if (std::find(have.begin(), have.end(), name) != have.end()) continue;
      std::string list;
      for (const std::string& h : have) list += (list.empty() ? "" : ", ") + h;
      throw SummaryRequestError("frame_fields: the result has no per-frame field '" + name + "'" +
                                (have.empty() ? std::string(" (it has no /fields)")
                                              : "; it has " + list));
    }
    std::vector<std::string> kept;
    for (const std::string& h : have) {
      if (std::find(options.frame_fields.begin(), options.frame_fields.end(), h) ==
          options.frame_fields.end())
        dropped.push_back("fields/" + h);
      else
        kept.push_back(h);
    }
    std::string list;
    for (const std::string& k : kept) list += (list.empty() ? "" : ", ") + k;
    o.root_note += "; of the per-frame fields (/fields) only " + list;
  }
  // Everything but the grains' data: of /particles only the groups down to
  // the simulation box, which H5MD keeps there and readers need for the geometry.
  o.keep = [dropped](const std::string& path) {
    for (const std::string& d : dropped)
      if (path == d || (path.starts_with(d) && path[d.size()] == '/')) return false;
    if (!path.starts_with("particles")) return true;
    return path == "particles" || path == "particles/all" || path == "particles/all/box" ||
           path.starts_with("particles/all/box/");
  };
  o.deflate = true;
  copy_through_tmp(result, summary, std::move(o));
}

void rewrite_canonical(const std::string& path) {
  CopyOptions o;
  o.keep = [](const std::string&) { return true; };
  copy_through_tmp(path, path, std::move(o));
}

void hdf5_no_close_at_exit() { H5dont_atexit(); }

}  // namespace granflow
