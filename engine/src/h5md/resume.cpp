// H5mdWriter: resuming. The layout of a checkpointed file, cutting back, reloading the writer's
// state (impl.hpp).
#include <hdf5.h>

#include "impl.hpp"

namespace granflow {
using namespace h5md;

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

// The writer's state from the file as cut back: handles, counts and times of
// the particle frames and observables (the measurements open their own groups).
void H5mdWriter::Impl::load() {
  particles = open_group("/particles/all");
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
}

std::unique_ptr<H5mdWriter> H5mdWriter::reopen(const std::string& path, const H5mdLayout& layout,
                                               const H5mdOptions& options) {
  std::unique_ptr<H5mdWriter> w(new H5mdWriter());
  Impl& m = *w->impl_;
  const QuietErrors quiet;
  m.path = path;
  m.options = options;
  if (options.xdmf) {
    m.xdmf_path = xdmf::sidecar_path(path, ".xdmf");
  }
  const Handle fapl = m.file_access();
  m.file = Handle{m.check_id(H5Fopen(path.c_str(), H5F_ACC_RDWR, fapl.get()), "reopen file", ""),
                  H5Fclose};
  m.cut_back(layout);
  m.load();
  m.update_sidecar(true);  // the measurements add their collections again
  return w;
}

H5mdLayout H5mdWriter::layout() const {
  const QuietErrors quiet;
  return impl_->walk();
}

}  // namespace granflow
