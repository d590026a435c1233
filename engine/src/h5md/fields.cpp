// H5mdWriter: binned fields, their window averages and the scalars beside them (impl.hpp).
#include <hdf5.h>

#include "impl.hpp"

namespace granflow {
using namespace h5md;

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

std::string h5md::beside_path(const AverageScalars& b) {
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

void H5mdWriter::write_fields(std::int64_t step, double time, const measure::FieldSample& sample) {
  Impl& m = *impl_;
  m.refuse_if_broken("fields");
  m.adopt_grid(sample.grid);
  m.check_grid(sample.grid, "write_fields");
  const measure::BinGrid& g = m.grid ? *m.grid : sample.grid;
  for (const measure::Field f : measure::kAllFields)
    if (sample[f].size() != g.size())
      throw std::invalid_argument("H5mdWriter: " + m.path +
                                  ": write_fields: " + std::string(measure::field_name(f)) +
                                  " has " + std::to_string(sample[f].size()) + " values for " +
                                  std::to_string(g.size()) + " bins");
  m.write_or_break([&] {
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
  });
  ++m.field_frames;
  m.field_times.push_back(time);
  m.update_sidecar(false);
}

void H5mdWriter::write_field_average(const measure::FieldAverage& a,
                                     const std::vector<AverageScalars>& beside) {
  Impl& m = *impl_;
  m.refuse_if_broken("windows");
  m.adopt_grid(a.grid);
  m.check_grid(a.grid, "write_field_average");
  const std::size_t bins = a.grid.size();
  auto expect_size = [&](std::size_t size, std::string_view what) {
    if (size != bins)
      throw std::invalid_argument(
          "H5mdWriter: " + m.path + ": write_field_average: " + std::string(what) + " has " +
          std::to_string(size) + " values for " + std::to_string(bins) + " bins");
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
  m.write_or_break([&] {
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
  });
  ++m.windows;
  m.window_times.push_back(0.5 * (a.t_first + a.t_last));
  m.write_sidecars(true);
}

}  // namespace granflow
