// The averages component: the binned fields averaged over windows.
#include <spdlog/spdlog.h>

#include <algorithm>

#include "components.hpp"

namespace granflow::measure {

AveragesComponent::AveragesComponent(const Scene& scene, const FieldsComponent& fields,
                                     const FreeSurfaceComponent* surface)
    : fields_(fields),
      surface_(surface),
      averager_(fields.grid()),
      window_(scene.measure ? scene.measure->averages.value().window
                            : MeasureSpec::Averages{}.window),
      window_end_(window_) {
  spdlog::info("fields averaged over windows of {:.4g}", window_);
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
  out.write_field_average(avg, beside);
  averager_.reset();
}

}  // namespace granflow::measure
