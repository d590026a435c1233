// Window averages of the binned fields: see granflow/measure/fields.hpp
// (FieldAverager).
#include <array>
#include <cmath>
#include <limits>
#include <string>

#include "granflow/measure/exponential_fit.hpp"  // student_t_quantile
#include "granflow/measure/fields.hpp"
#include "granflow/state_io.hpp"

namespace granflow::measure {
namespace {

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

std::size_t slot(Field f) { return static_cast<std::size_t>(f); }

}  // namespace

FieldAverager::FieldAverager(const BinGrid& grid) : grid_(grid), t_first_(kNaN), t_last_(kNaN) {
  grid_.validate();
  const std::size_t nb = grid_.size();
  for (std::size_t f = 0; f < kFieldCount; ++f) {
    n_[f].assign(nb, 0);
    mean_[f].assign(nb, 0.0);
    m2_[f].assign(nb, 0.0);
  }
}

void FieldAverager::add(const FieldSample& sample) {
  if (!(sample.grid == grid_))
    throw std::invalid_argument("FieldAverager: sample grid differs from the averager's");
  const std::size_t nb = grid_.size();
  for (std::size_t f = 0; f < kFieldCount; ++f) {
    const std::vector<double>& x = sample.values[f];
    if (x.size() != nb) throw std::invalid_argument("FieldAverager: sample field size differs");
    for (std::size_t b = 0; b < nb; ++b) {
      if (!std::isfinite(x[b])) continue;
      // Welford: mean_n = mean_{n-1} + d / n, M2_n = M2_{n-1} + d (x - mean_n).
      const double d = x[b] - mean_[f][b];
      const std::int64_t k = ++n_[f][b];
      mean_[f][b] += d / static_cast<double>(k);
      m2_[f][b] += d * (x[b] - mean_[f][b]);
    }
  }
  if (samples_ == 0) t_first_ = sample.time;
  t_last_ = sample.time;
  ++samples_;
}

void FieldAverager::reset() {
  for (std::size_t f = 0; f < kFieldCount; ++f) {
    std::fill(n_[f].begin(), n_[f].end(), 0);
    std::fill(mean_[f].begin(), mean_[f].end(), 0.0);
    std::fill(m2_[f].begin(), m2_[f].end(), 0.0);
  }
  samples_ = 0;
  t_first_ = t_last_ = kNaN;
}

// u64 nx, ny; f64 x0, x1, y0, y1 (checked); u64 samples; f64 t_first, t_last;
// per field i64[bins] n, f64[bins] mean, f64[bins] m2.
void FieldAverager::save_state(StateWriter& out) const {
  out.u64(static_cast<std::uint64_t>(grid_.nx));
  out.u64(static_cast<std::uint64_t>(grid_.ny));
  out.f64(grid_.x0), out.f64(grid_.x1), out.f64(grid_.y0), out.f64(grid_.y1);
  out.u64(samples_);
  out.f64(t_first_), out.f64(t_last_);
  // Each field under its name, so that an engine with other fields refuses
  // the checkpoint naming the field rather than misreading the arrays.
  out.u64(kFieldCount);
  for (std::size_t f = 0; f < kFieldCount; ++f) {
    out.str(field_name(kAllFields[f]));
    out.array(n_[f]);
    out.array(mean_[f]);
    out.array(m2_[f]);
  }
}

void FieldAverager::restore_state(StateReader& in) {
  const std::uint64_t nx = in.u64(), ny = in.u64();
  const double x0 = in.f64(), x1 = in.f64(), y0 = in.f64(), y1 = in.f64();
  if (nx != static_cast<std::uint64_t>(grid_.nx) || ny != static_cast<std::uint64_t>(grid_.ny) ||
      x0 != grid_.x0 || x1 != grid_.x1 || y0 != grid_.y0 || y1 != grid_.y1)
    in.fail("the averaged fields' grid " + std::to_string(nx) + " x " + std::to_string(ny) +
            " over x [" + std::to_string(x0) + ", " + std::to_string(x1) + "), y [" +
            std::to_string(y0) + ", " + std::to_string(y1) + ") differs from this run's " +
            std::to_string(grid_.nx) + " x " + std::to_string(grid_.ny) + " (another --bin-size?)");
  const std::size_t nb = grid_.size();
  samples_ = in.u64();
  t_first_ = in.f64(), t_last_ = in.f64();
  const std::uint64_t fields = in.u64();
  std::array<bool, kFieldCount> restored{};
  for (std::uint64_t k = 0; k < fields; ++k) {
    const std::string name = in.str();
    std::size_t f = 0;
    while (f < kFieldCount && field_name(kAllFields[f]) != name) ++f;
    if (f == kFieldCount)
      in.fail("the averages hold a field '" + name + "' that this engine does not measure");
    if (restored[f]) in.fail("the averages hold field '" + name + "' twice");
    restored[f] = true;
    n_[f] = in.array<std::int64_t>(nb, "a field's sample counts");
    mean_[f] = in.array<double>(nb, "a field's means");
    m2_[f] = in.array<double>(nb, "a field's M2");
  }
  for (std::size_t f = 0; f < kFieldCount; ++f)
    if (!restored[f])
      in.fail("the averages lack field '" + std::string(field_name(kAllFields[f])) +
              "' (a checkpoint of an engine without it; start the run again)");
}

FieldAverage FieldAverager::average(double confidence) const {
  if (!(confidence > 0.0 && confidence < 1.0))
    throw std::invalid_argument("FieldAverager: confidence must be in (0, 1)");
  FieldAverage out;
  out.grid = grid_;
  out.samples = samples_;
  out.t_first = t_first_;
  out.t_last = t_last_;
  out.confidence = confidence;
  // t quantiles by sample count, computed once per count that occurs.
  std::vector<double> t_of_n(samples_ + 1, kNaN);
  const double p = 0.5 * (1.0 + confidence);
  const std::size_t nb = grid_.size();
  for (std::size_t f = 0; f < kFieldCount; ++f) {
    out.count[f] = n_[f];
    out.mean[f].assign(nb, kNaN);
    out.sem[f].assign(nb, kNaN);
    out.half_width[f].assign(nb, kNaN);
    for (std::size_t b = 0; b < nb; ++b) {
      const std::int64_t k = n_[f][b];
      if (k == 0) continue;
      out.mean[f][b] = mean_[f][b];
      if (k < 2) continue;
      const double kd = static_cast<double>(k);
      const double sem = std::sqrt(std::max(0.0, m2_[f][b]) / (kd - 1.0) / kd);
      double& t = t_of_n[static_cast<std::size_t>(k)];
      if (std::isnan(t)) t = fit::student_t_quantile(p, kd - 1.0);
      out.sem[f][b] = sem;
      out.half_width[f][b] = t * sem;
    }
  }
  out.fraction_large_of_counts.assign(nb, kNaN);
  out.fraction_small_of_counts.assign(nb, kNaN);
  for (std::size_t b = 0; b < nb; ++b) {
    const double nl = out.mean[slot(Field::count_large)][b];
    const double ns = out.mean[slot(Field::count_small)][b];
    if (nl + ns > 0.0) {  // false for NaN (no samples) too
      out.fraction_large_of_counts[b] = nl / (nl + ns);
      out.fraction_small_of_counts[b] = ns / (nl + ns);
    }
  }
  out.shear_rate_of_mean.assign(nb, kNaN);
  shear_rate(grid_, out.mean[slot(Field::ux)], out.mean[slot(Field::uy)], out.shear_rate_of_mean);
  return out;
}

}  // namespace granflow::measure
