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

}  // namespace granflow
