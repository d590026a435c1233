// The fields measurement: the binned fields of every frame (FieldSampler),
// written to /fields (measure/output.hpp has the layout) and listed in the
// main sidecar as the collection "fields".
#include <spdlog/spdlog.h>

#include <stdexcept>

#include "components.hpp"
#include "granflow/units.hpp"

namespace granflow::measure {
namespace {

// Bins of the asked size over the box; stretched (and said so) when the box is
// not a whole number of them.
BinGrid bin_grid(const Box& box, double size) {
  try {
    return make_bin_grid(box, size, BinFit::exact);
  } catch (const std::invalid_argument&) {
    const BinGrid g = make_bin_grid(box, size, BinFit::stretch);
    spdlog::warn("bin size {:.4g} does not divide the box {:.4g} x {:.4g}: bins of {:.4g} x {:.4g}",
                 size, box.length().x(), box.length().y(), g.dx(), g.dy());
    return g;
  }
}

double bin_size(const Scene& scene) {
  return scene.measure ? scene.measure->fields.value().bin_size : MeasureSpec::Fields{}.bin_size;
}

}  // namespace

Attributes grid_attributes(const Box& box, const BinGrid& g) {
  std::vector<double> x(static_cast<std::size_t>(g.nx) + 1), y(static_cast<std::size_t>(g.ny) + 1);
  for (int i = 0; i <= g.nx; ++i) x[static_cast<std::size_t>(i)] = g.x_edge(i);
  for (int j = 0; j <= g.ny; ++j) y[static_cast<std::size_t>(j)] = g.y_edge(j);
  Attributes a;
  a.arrays = {{"x_edges", std::move(x)}, {"y_edges", std::move(y)}, {"bin_size", {g.dx(), g.dy()}}};
  a.numbers = {{"depth", box.length().z()}};
  return a;
}

GridSeries grid_series(const Box& box, const BinGrid& g, std::string document, std::string name) {
  GridSeries s;
  s.document = std::move(document);
  s.name = std::move(name);
  s.x0 = g.x0, s.y0 = g.y0, s.dx = g.dx(), s.dy = g.dy(), s.nx = g.nx, s.ny = g.ny;
  s.z0 = box.lo.z(), s.depth = box.length().z();
  return s;
}

void check_grid(const H5mdWriter& out, const BinGrid& ours, const BinGrid& given,
                const char* what) {
  given.validate();
  if (!(ours == given))
    throw std::invalid_argument(out.path() + ": " + what + ": the bin grid (" +
                                std::to_string(given.nx) + " x " + std::to_string(given.ny) +
                                " bins) differs from the output's (" + std::to_string(ours.nx) +
                                " x " + std::to_string(ours.ny) + "); it is fixed for a file");
}

std::vector<Column> bins_columns(const BinGrid& g, std::initializer_list<BinsColumn> columns) {
  std::vector<Column> out;
  const std::vector<std::size_t> bins{static_cast<std::size_t>(g.ny),
                                      static_cast<std::size_t>(g.nx)};
  for (const BinsColumn& c : columns)
    out.push_back({c.name, c.type, c.bins ? bins : std::vector<std::size_t>{},
                   c.unit ? c.unit : ""});
  return out;
}

namespace {

std::vector<Column> field_columns(const BinGrid& g, Field f) {
  return bins_columns(g, {{"step", ColumnType::i64, false, nullptr},
                          {"time", ColumnType::f64, false, units::kTime},
                          {"value", ColumnType::f64, true, field_unit(f)}});
}

GridSeries fields_series(const Box& box, const BinGrid& g) {
  GridSeries s = grid_series(box, g, "", "fields");
  for (const Field f : kAllFields)
    s.arrays.emplace_back(field_name(f), "/fields/" + std::string(field_name(f)) + "/value");
  return s;
}

}  // namespace

void FieldsOutput::open(H5mdWriter& out) {
  if (!out.exists("/fields")) return;
  rows_.clear();
  for (const Field f : kAllFields)
    rows_.push_back(
        out.open_rows("/fields/" + std::string(field_name(f)), field_columns(grid_, f)));
  series_ = out.add_grid_series(fields_series(box_, grid_));
  for (const double t : out.read_column(rows_[0], "time")) out.grid_frame(*series_, t);
  frames_ = out.row_count(rows_[0]);
}

void FieldsOutput::write(H5mdWriter& out, std::int64_t step, double time,
                         const FieldSample& sample) {
  check_grid(out, grid_, sample.grid, "/fields");
  for (const Field f : kAllFields)
    if (sample[f].size() != grid_.size())
      throw std::invalid_argument(out.path() + ": /fields: " +
                                  std::string(field_name(f)) + " has " +
                                  std::to_string(sample[f].size()) + " values for " +
                                  std::to_string(grid_.size()) + " bins");
  if (rows_.empty()) {
    out.create_group("/fields", grid_attributes(box_, grid_));
    for (const Field f : kAllFields)
      rows_.push_back(
          out.create_rows("/fields/" + std::string(field_name(f)), field_columns(grid_, f)));
    series_ = out.add_grid_series(fields_series(box_, grid_));
  }
  for (std::size_t k = 0; k < kFieldCount; ++k)
    out.append_rows(rows_[k], 1,
                    {{nullptr, &step}, {&time, nullptr}, {sample[kAllFields[k]].data(), nullptr}});
  out.flush();
  ++frames_;
  out.grid_frame(*series_, time);
}

FieldsComponent::FieldsComponent(const Scene& scene, const Box& box, const SpeciesClasses& classes)
    : sampler_(bin_grid(box, bin_size(scene)), classes, box.length().z()),
      output_(box, sampler_.grid()) {
  const BinGrid& g = sampler_.grid();
  spdlog::info("fields: {} x {} bins of {:.4g} x {:.4g}", g.nx, g.ny, g.dx(), g.dy());
}

void FieldsComponent::sample(const Simulation& sim, Observables&) {
  sample_ = &sampler_.sample(sim.grains(), sim.time());
}

void FieldsComponent::write(const Simulation& sim, H5mdWriter& out) {
  output_.write(out, sim.step_index(), sim.time(), *sample_);
}

}  // namespace granflow::measure
