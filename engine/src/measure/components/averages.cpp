// The averages measurement: the binned fields averaged over windows of run
// time (FieldAverager), each with the free surface of its mean solids
// fraction when the scene measures the free surface; written to
// /fields_average (measure/output.hpp has the layout) and listed as the
// collection "fields_average" of OUT.average.xdmf.
#include <spdlog/spdlog.h>

#include <algorithm>

#include "components.hpp"
#include "granflow/units.hpp"

namespace granflow::measure {
namespace {

// The datasets a window's group holds; the derived fields have the first four.
constexpr std::string_view kTaken[] = {"t_first", "t_last",     "samples", "mean",
                                       "sem",     "half_width", "count"};

std::vector<Column> average_columns(const BinGrid& g, const char* unit, bool full) {
  std::vector<Column> c = bins_columns(g, {{"t_first", ColumnType::f64, false, units::kTime},
                                           {"t_last", ColumnType::f64, false, units::kTime},
                                           {"samples", ColumnType::i64, false, nullptr},
                                           {"mean", ColumnType::f64, true, unit}});
  if (full)
    for (Column& more : bins_columns(g, {{"sem", ColumnType::f64, true, unit},
                                         {"half_width", ColumnType::f64, true, unit},
                                         {"count", ColumnType::i64, true, nullptr}}))
      c.push_back(std::move(more));
  return c;
}

// Each averaged group: its name, unit and whether it has sem, half_width, count.
struct AveragedGroup {
  std::string name;
  const char* unit;
  bool full;
};

std::vector<AveragedGroup> averaged_groups() {
  std::vector<AveragedGroup> out;
  for (const Field f : kAllFields) out.push_back({std::string(field_name(f)), field_unit(f), true});
  out.push_back({"shear_rate_of_mean", units::kRate, false});
  out.push_back({"fraction_large_of_counts", units::kOne, false});
  out.push_back({"fraction_small_of_counts", units::kOne, false});
  return out;
}

std::string beside_path(const AverageScalars& b) {
  return "/fields_average/" + std::string(field_name(b.field)) + "/" + b.group;
}

std::vector<Column> beside_columns(const AverageScalars& b) {
  std::vector<Column> c;
  for (const UnitScalar& v : b.values) c.push_back({v.name, ColumnType::f64, {}, v.unit});
  return c;
}

GridSeries averages_series(const Box& box, const BinGrid& g) {
  GridSeries s = grid_series(box, g, ".average", "fields_average");
  for (const AveragedGroup& a : averaged_groups())
    s.arrays.emplace_back(a.name, "/fields_average/" + a.name + "/mean");
  return s;
}

}  // namespace

void AveragesOutput::open(H5mdWriter& out, const std::vector<AverageScalars>& beside) {
  series_ = out.add_grid_series(averages_series(box_, grid_));
  if (!out.exists("/fields_average")) return;
  rows_.clear();
  for (const AveragedGroup& a : averaged_groups())
    rows_.push_back(
        out.open_rows("/fields_average/" + a.name, average_columns(grid_, a.unit, a.full)));
  windows_ = out.row_count(rows_[0]);
  for (const AverageScalars& b : beside) {
    beside_.push_back(out.open_rows(beside_path(b), beside_columns(b)));
    for (const UnitScalar& v : b.values) beside_names_.push_back(beside_path(b) + "/" + v.name);
  }
  const std::vector<double> first = out.read_column(rows_[0], "t_first");
  const std::vector<double> last = out.read_column(rows_[0], "t_last");
  for (std::size_t k = 0; k < first.size() && k < last.size(); ++k)
    out.grid_frame(*series_, 0.5 * (first[k] + last[k]));
}

void AveragesOutput::check_beside(const std::vector<AverageScalars>& beside) const {
  const std::string where = "/fields_average: ";
  std::vector<std::string> names;
  for (std::size_t k = 0; k < beside.size(); ++k) {
    const AverageScalars& b = beside[k];
    if (b.group.empty() || b.group == "." || b.group.find('/') != std::string::npos ||
        std::find(std::begin(kTaken), std::end(kTaken), b.group) != std::end(kTaken))
      throw std::invalid_argument(where + "group name '" + b.group +
                                  "' is empty, '.', has a '/' or is a dataset of the average");
    for (std::size_t j = 0; j < k; ++j)
      if (beside_path(beside[j]) == beside_path(b))
        throw std::invalid_argument(where + beside_path(b) + " given twice");
    for (std::size_t v = 0; v < b.values.size(); ++v) {
      const std::string& n = b.values[v].name;
      if (n.empty() || n == "." || n.find('/') != std::string::npos)
        throw std::invalid_argument(where + "scalar name '" + n + "' in " + beside_path(b) +
                                    " cannot name an HDF5 dataset");
      for (std::size_t u = 0; u < v; ++u)
        if (b.values[u].name == n)
          throw std::invalid_argument(where + "scalar '" + n + "' given twice in " +
                                      beside_path(b));
      names.push_back(beside_path(b) + "/" + n);
    }
    for (const auto& n : b.attributes.numbers)
      if (n.first.empty()) throw std::invalid_argument(where + "empty attribute name");
    for (const auto& t : b.attributes.texts)
      if (t.first.empty()) throw std::invalid_argument(where + "empty attribute name");
  }
  if (!rows_.empty() && names != beside_names_)
    throw std::invalid_argument(where +
                                "the scalars beside the average differ from the first "
                                "window's; they are fixed by it");
}

void AveragesOutput::create(H5mdWriter& out, const FieldAverage& a,
                            const std::vector<AverageScalars>& beside) {
  Attributes root = grid_attributes(box_, grid_);
  root.numbers.emplace_back("confidence", a.confidence);
  out.create_group("/fields_average", root);
  rows_.clear();
  for (const AveragedGroup& g : averaged_groups())
    rows_.push_back(
        out.create_rows("/fields_average/" + g.name, average_columns(grid_, g.unit, g.full)));
  for (const AverageScalars& b : beside) {
    out.create_group(beside_path(b), b.attributes);
    beside_.push_back(out.create_rows(beside_path(b), beside_columns(b)));
    for (const UnitScalar& v : b.values) beside_names_.push_back(beside_path(b) + "/" + v.name);
  }
  if (!series_) series_ = out.add_grid_series(averages_series(box_, grid_));
}

void AveragesOutput::write(H5mdWriter& out, const FieldAverage& a,
                           const std::vector<AverageScalars>& beside) {
  check_grid(out, grid_, a.grid, "/fields_average");
  const std::size_t bins = grid_.size();
  auto expect_size = [&](std::size_t size, std::string_view what) {
    if (size != bins)
      throw std::invalid_argument(
          out.path() + ": /fields_average: " + std::string(what) + " has " +
          std::to_string(size) + " values for " + std::to_string(bins) + " bins");
  };
  for (std::size_t k = 0; k < kFieldCount; ++k) {
    const std::string_view name = field_name(kAllFields[k]);
    expect_size(a.mean[k].size(), name);
    expect_size(a.sem[k].size(), name);
    expect_size(a.half_width[k].size(), name);
    expect_size(a.count[k].size(), name);
  }
  expect_size(a.shear_rate_of_mean.size(), "shear_rate_of_mean");
  expect_size(a.fraction_large_of_counts.size(), "fraction_large_of_counts");
  expect_size(a.fraction_small_of_counts.size(), "fraction_small_of_counts");
  check_beside(beside);
  if (rows_.empty()) create(out, a, beside);
  const auto samples = static_cast<std::int64_t>(a.samples);
  const std::vector<double>* derived[3] = {&a.shear_rate_of_mean, &a.fraction_large_of_counts,
                                           &a.fraction_small_of_counts};
  for (std::size_t k = 0; k < rows_.size(); ++k) {
    if (k >= kFieldCount) {
      out.append_rows(rows_[k], 1,
                      {{&a.t_first, nullptr},
                       {&a.t_last, nullptr},
                       {nullptr, &samples},
                       {derived[k - kFieldCount]->data(), nullptr}});
      continue;
    }
    out.append_rows(rows_[k], 1,
                    {{&a.t_first, nullptr},
                     {&a.t_last, nullptr},
                     {nullptr, &samples},
                     {a.mean[k].data(), nullptr},
                     {a.sem[k].data(), nullptr},
                     {a.half_width[k].data(), nullptr},
                     {nullptr, a.count[k].data()}});
  }
  for (std::size_t k = 0; k < beside_.size(); ++k) {
    std::vector<ColumnData> values;
    for (const UnitScalar& v : beside[k].values) values.push_back({&v.value, nullptr});
    out.append_rows(beside_[k], 1, values);
  }
  out.flush();
  ++windows_;
  out.grid_frame(*series_, 0.5 * (a.t_first + a.t_last));
}

AveragesComponent::AveragesComponent(const Scene& scene, const FieldsComponent& fields,
                                     const FreeSurfaceComponent* surface, const Box& box)
    : fields_(fields),
      surface_(surface),
      averager_(fields.grid()),
      output_(box, fields.grid()),
      window_(scene.measure ? scene.measure->averages.value().window
                            : MeasureSpec::Averages{}.window),
      window_end_(window_) {
  spdlog::info("fields averaged over windows of {:.4g}", window_);
}

void AveragesComponent::open(H5mdWriter& out) {
  std::vector<AverageScalars> beside;
  if (surface_)
    beside.push_back({Field::solids_fraction, "free_surface", surface_->scalars(FreeSurface{}),
                      surface_->attributes()});
  output_.open(out, beside);
}

void AveragesComponent::write(const Simulation& sim, H5mdWriter& out) {
  averager_.add(*fields_.last());
  // A window [k w, (k + 1) w] ends with the first sample at or after its end
  // (to rounding of the clock); the sample at t = 0 opens the first.
  const double tolerance = 1e-9 * std::max(1.0, window_);
  if (sim.time() < window_end_ - tolerance) return;
  write_window(out);
  while (window_end_ <= sim.time() + tolerance) window_end_ += window_;
}

void AveragesComponent::finish(H5mdWriter& out) {
  if (averager_.samples() > 0) write_window(out);
}

void AveragesComponent::save_state(StateWriter& out) const {
  averager_.save_state(out);
  out.f64(window_end_);
}

void AveragesComponent::restore_state(StateReader& in) {
  averager_.restore_state(in);
  window_end_ = in.f64();
}

void AveragesComponent::write_window(H5mdWriter& out) {
  const FieldAverage avg = averager_.average(0.95);
  std::vector<AverageScalars> beside;
  if (surface_) {
    const FreeSurface s = free_surface(avg, surface_->options());
    beside.push_back({Field::solids_fraction, "free_surface", surface_->scalars(s),
                      surface_->attributes()});
    spdlog::info(
        "fields averaged over t [{:.4g}, {:.4g}]: {} samples; free surface theta left {:.3g} "
        "+- {:.2g}, right {:.3g} +- {:.2g} deg",
        avg.t_first, avg.t_last, avg.samples, s.theta_left_deg, s.se_theta_left_deg,
        s.theta_right_deg, s.se_theta_right_deg);
  } else {
    spdlog::info("fields averaged over t [{:.4g}, {:.4g}]: {} samples", avg.t_first, avg.t_last,
                 avg.samples);
  }
  output_.write(out, avg, beside);
  averager_.reset();
}

}  // namespace granflow::measure
