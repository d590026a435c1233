// The exit component: the composition of the exit region per frame and the
// fit of its (n_l - n_s)(t) at the end.
#include <spdlog/spdlog.h>

#include <cmath>
#include <stdexcept>

#include "components.hpp"
#include "granflow/fit_attributes.hpp"
#include "granflow/measure/exponential_fit.hpp"

namespace granflow::measure {

ExitComponent::ExitComponent(const Scene& scene, const SpeciesClasses& classes)
    : classes_(classes), region_(exit_region(scene)) {
  spdlog::info("exit region x [{:.4g}, {:.4g}) y [{:.4g}, {:.4g})", region_.x0, region_.x1,
               region_.y0, region_.y1);
}

void ExitComponent::sample(const Simulation& sim, Observables& out) {
  const RegionComposition c = region_composition(sim.grains(), classes_, region_);
  out.emplace_back("exit_n_large", static_cast<double>(c.n_large));
  out.emplace_back("exit_n_small", static_cast<double>(c.n_small));
  out.emplace_back("exit_difference", c.difference);
  if (std::isfinite(c.difference)) {
    times_.push_back(sim.time());
    difference_.push_back(c.difference);
  }
}

// (n_l - n_s)(t) = b (1 - e^{-a t}), unweighted over every frame with a
// classified grain in the region. The limits treat frames as independent;
// successive frames are correlated, so they are optimistic.
void ExitComponent::finish(H5mdWriter& out) {
  Attributes a;
  try {
    const fit::ExponentialFit f = fit::fit_saturating_exponential(times_, difference_);
    a = fit_attributes(f);
    spdlog::info(
        "exit region fit (n_l - n_s)(t) = b (1 - e^(-a t)) over {} frames: "
        "a = {:.4g} [{:.4g}, {:.4g}], b = {:.4g} [{:.4g}, {:.4g}] (95%), rss {:.4g}{}",
        f.n, f.a, f.a_lo, f.a_hi, f.b, f.b_lo, f.b_hi, f.rss,
        f.converged ? "" : "; not converged: " + f.reason);
  } catch (const std::invalid_argument& e) {
    a.texts.emplace_back("fit_model", "b (1 - exp(-a t))");
    a.numbers = {{"fit_samples", static_cast<double>(times_.size())}, {"fit_converged", 0.0}};
    a.texts.emplace_back("fit_reason", e.what());
    spdlog::info("exit region: (n_l - n_s)(t) not fitted: {}", e.what());
  }
  out.set_observable_attributes("exit_difference", a);
}

void ExitComponent::save_state(StateWriter& out) const {
  out.array(times_);
  out.array(difference_);
}

void ExitComponent::restore_state(StateReader& in) {
  times_ = in.array<double>();
  difference_ = in.array<double>(times_.size(), "the exit series");
}

}  // namespace granflow::measure
