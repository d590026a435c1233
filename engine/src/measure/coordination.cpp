#include "granflow/measure/coordination.hpp"

#include <limits>

namespace granflow::measure {

double Coordination::number() const {
  return grains ? 2.0 * static_cast<double>(grain_contacts) / static_cast<double>(grains)
                : std::numeric_limits<double>::quiet_NaN();
}

double Coordination::bodies_per_grain() const {
  return grains ? static_cast<double>(body_contacts) / static_cast<double>(grains)
                : std::numeric_limits<double>::quiet_NaN();
}

Coordination coordination(const Simulation& sim) {
  Coordination c;
  c.grains = sim.grains().size();
  for (const auto& term : sim.terms()) {
    const std::size_t n = term->stats(sim.grains()).contacts;
    (term->between_grains() ? c.grain_contacts : c.body_contacts) += n;
  }
  return c;
}

}  // namespace granflow::measure
