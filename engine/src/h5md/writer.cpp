// H5mdWriter: the file, its header, particle frames, observables (impl.hpp).
#include <hdf5.h>

#include "impl.hpp"

namespace granflow {
using namespace h5md;

Handle H5mdWriter::Impl::file_access() const {
  Handle fapl{check_id(H5Pcreate(H5P_FILE_ACCESS), "create file access list", ""), H5Pclose};
  // The 1.8 format (H5MD's recommendation) but not 1.10's: its superblock v3
  // marks the file open for writing, and a killed run would leave it unopenable
  // without h5clear.
  check(H5Pset_libver_bounds(fapl.get(), H5F_LIBVER_V18, H5F_LIBVER_V18), "set file format version",
        "");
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
  file = Handle{
      check_id(H5Fcreate(path.c_str(), H5F_ACC_TRUNC, fcpl.get(), fapl.get()), "create file", ""),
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
  const std::size_t sizes[] = {g.y.size(),          g.z.size(),    g.vx.size(),      g.vy.size(),
                               g.vz.size(),         g.wx.size(),   g.wy.size(),      g.wz.size(),
                               g.radius.size(),     g.mass.size(), g.species.size(), g.id.size(),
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
    throw std::invalid_argument("H5mdWriter: " + path + ": observables changed from " +
                                list(observable_names.begin(), observable_names.end(), self) +
                                " to " + list(observables.begin(), observables.end(), first) +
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

H5mdWriter::H5mdWriter() : impl_(std::make_unique<Impl>()) {}

H5mdWriter::H5mdWriter(const std::string& path, const Box& box, const std::string& scene_json,
                       const H5mdOptions& options)
    : impl_(std::make_unique<Impl>()) {
  const QuietErrors quiet;
  impl_->path = path;
  impl_->options = options;
  if (options.xdmf) {
    impl_->xdmf_path = xdmf::sidecar_path(path, ".xdmf");
  }
  impl_->write_header(box, scene_json);
  impl_->update_sidecar(true);  // an empty Domain until the first frame
}

H5mdWriter::~H5mdWriter() {
  // Closing reports nothing useful to a destructor; keep HDF5 from printing.
  const QuietErrors quiet;
  // close() not called: the sidecar as close() leaves it, if it can be.
  if (impl_ && !impl_->broken && impl_->sidecar_listed != impl_->main_frames()) {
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
  if (m.sidecar_listed != m.main_frames()) m.update_sidecar(true);
}

void H5mdWriter::write_frame(std::int64_t step, double time, const Grains& grains,
                             const Observables& observables) {
  Impl& m = *impl_;
  m.refuse_if_broken("frames");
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
  m.write_or_break([&] {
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
  });
  ++m.frames;
  m.frame_times.push_back(time);
  m.update_sidecar(false);
}

void H5mdWriter::set_observable_attributes(const std::string& name,
                                           const Attributes& attributes) {
  Impl& m = *impl_;
  m.refuse_if_broken("attributes");
  std::size_t index = m.observable_names.size();
  for (std::size_t a = 0; a < m.observable_names.size(); ++a)
    if (m.observable_names[a] == name) index = a;
  if (index == m.observable_names.size())
    throw std::invalid_argument("H5mdWriter: " + m.path + ": no observable '" + name +
                                "' has been written");
  m.check_attribute_names(attributes);
  const Element& e = m.observable_elements[index];
  m.write_or_break([&] {
    m.set_attributes(e.group.get(), e.path, attributes);
    m.flush();
  });
}

void H5mdWriter::set_observable_unit(const std::string& name, const std::string& unit) {
  Impl& m = *impl_;
  m.refuse_if_broken("attributes");
  const auto it = std::find(m.observable_names.begin(), m.observable_names.end(), name);
  if (it == m.observable_names.end())
    throw std::invalid_argument("H5mdWriter: " + m.path + ": no observable '" + name +
                                "' has been written");
  if (unit.empty()) throw std::invalid_argument("H5mdWriter: " + m.path + ": empty unit");
  const Element& e =
      m.observable_elements[static_cast<std::size_t>(it - m.observable_names.begin())];
  m.write_or_break([&] {
    const std::string value_path = e.path + "/value";
    m.clear_attribute(e.value.get(), value_path, "unit");
    m.string_attribute(e.value.get(), value_path, "unit", unit);
    m.flush();
  });
}

std::int64_t H5mdWriter::frames() const { return static_cast<std::int64_t>(impl_->frames); }

const std::string& H5mdWriter::path() const { return impl_->path; }

}  // namespace granflow
