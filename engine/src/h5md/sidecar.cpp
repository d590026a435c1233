// H5mdWriter: the XDMF sidecars (impl.hpp).
#include <hdf5.h>

#include "impl.hpp"

namespace granflow {
using namespace h5md;

void H5mdWriter::Impl::update_sidecar(bool force) {
  if (!options.xdmf) return;
  const hsize_t total = frames + field_frames;
  const auto now = std::chrono::steady_clock::now();
  if (!force) {
    if (total == sidecar_listed) return;
    const double since = std::chrono::duration<double>(now - sidecar_written).count();
    if (total < 2 * sidecar_listed && since < std::max(kSidecarSeconds, 100.0 * sidecar_cost))
      return;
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
  // One series of binned fields: each element's dataset `leaf` at `times`.
  auto series = [&](const char* name, const auto& elements, const char* leaf,
                    const std::vector<double>& times) {
    xdmf::FieldSeries s = fields;
    s.name = name;
    for (const auto& e : elements)
      s.arrays.emplace_back(e.path.substr(e.path.rfind('/') + 1), e.path + leaf);
    s.times = times;
    return s;
  };
  xdmf::Content c;
  c.h5_file = h5;
  if (!average) {
    c.particles.grains = static_cast<std::int64_t>(grain_count);
    c.particles.times = frame_times;
    if (!field_times.empty())
      c.fields.push_back(series("fields", field_elements, "/value", field_times));
    xdmf::write_atomically(xdmf_path, xdmf::document(c));
    return;
  }
  c.fields.push_back(series("fields_average", average_elements, "/mean", window_times));
  xdmf::write_atomically(xdmf_average_path, xdmf::document(c));
}

}  // namespace granflow
