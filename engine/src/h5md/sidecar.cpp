// H5mdWriter: the XDMF sidecars (impl.hpp): the particle frames and the grid
// collections measurements add (add_grid_series), a document per suffix.
#include <hdf5.h>

#include "impl.hpp"

namespace granflow {
using namespace h5md;

hsize_t H5mdWriter::Impl::main_frames() const {
  hsize_t n = frames;
  for (const SeriesElement& s : series)
    if (s.spec.document.empty()) n += s.times.size();
  return n;
}

void H5mdWriter::Impl::update_sidecar(bool force) {
  if (!options.xdmf) return;
  const hsize_t total = main_frames();
  const auto now = std::chrono::steady_clock::now();
  if (!force) {
    if (total == sidecar_listed) return;
    const double since = std::chrono::duration<double>(now - sidecar_written).count();
    if (total < 2 * sidecar_listed && since < std::max(kSidecarSeconds, 100.0 * sidecar_cost))
      return;
  }
  write_sidecar("");
  const auto done = std::chrono::steady_clock::now();
  sidecar_cost = std::chrono::duration<double>(done - now).count();
  sidecar_written = done;
  sidecar_listed = total;
}

void H5mdWriter::Impl::write_sidecar(const std::string& suffix) const {
  if (!options.xdmf) return;
  xdmf::Content c;
  c.h5_file = xdmf::file_name(path);
  if (suffix.empty()) {
    c.particles.grains = static_cast<std::int64_t>(grain_count);
    c.particles.times = frame_times;
  }
  for (const SeriesElement& s : series) {
    if (s.spec.document != suffix || s.times.empty()) continue;
    xdmf::FieldSeries f;
    f.name = s.spec.name;
    f.grid = {s.spec.x0, s.spec.y0, s.spec.dx, s.spec.dy, s.spec.nx, s.spec.ny};
    f.z0 = s.spec.z0;
    f.depth = s.spec.depth;
    f.arrays = s.spec.arrays;
    f.times = s.times;
    c.fields.push_back(std::move(f));
  }
  xdmf::write_atomically(xdmf::sidecar_path(path, suffix + ".xdmf"), xdmf::document(c));
}

std::size_t H5mdWriter::add_grid_series(const GridSeries& spec) {
  Impl& m = *impl_;
  if (!spec.document.empty() && !hdf5_name(spec.document))
    throw std::invalid_argument("H5mdWriter: " + m.path + ": add_grid_series: document suffix '" +
                                spec.document + "' is not a file name part");
  if (spec.nx < 1 || spec.ny < 1)
    throw std::invalid_argument("H5mdWriter: " + m.path + ": add_grid_series: " + spec.name +
                                ": a grid of no cells");
  m.series.push_back({spec, {}});
  // A document of another collection lists no frame yet: one left from
  // before a resume would name rows that are gone.
  if (m.options.xdmf && !spec.document.empty()) {
    std::error_code ec;
    std::filesystem::remove(xdmf::sidecar_path(m.path, spec.document + ".xdmf"), ec);
  }
  return m.series.size() - 1;
}

void H5mdWriter::grid_frame(std::size_t handle, double time) {
  Impl& m = *impl_;
  if (handle >= m.series.size())
    throw std::invalid_argument("H5mdWriter: " + m.path + ": no grid collection " +
                                std::to_string(handle));
  m.series[handle].times.push_back(time);
  const std::string& document = m.series[handle].spec.document;
  if (document.empty())
    m.update_sidecar(false);
  else
    m.write_sidecar(document);
}

std::vector<std::string> H5mdWriter::sidecar_paths() const {
  const Impl& m = *impl_;
  std::vector<std::string> out;
  if (!m.options.xdmf) return out;
  out.push_back(m.xdmf_path);
  for (const SeriesElement& s : m.series) {
    if (s.spec.document.empty() || s.times.empty()) continue;
    const std::string p = xdmf::sidecar_path(m.path, s.spec.document + ".xdmf");
    if (std::find(out.begin(), out.end(), p) == out.end()) out.push_back(p);
  }
  return out;
}

}  // namespace granflow
