// The bed component: the height of the bed and its bulk solids fraction.
#include <limits>

#include "components.hpp"
#include "granflow/channel.hpp"

namespace granflow::measure {

void BedComponent::sample(const Simulation& sim, Observables& out) {
  const double h = bed_height(sim);
  out.emplace_back("bed_height", h);
  // Bulk solids fraction: between 5 d_p above the plate and 5 d_p below the
  // surface; NaN for a bed too shallow to have that slab 2 d_p thick.
  out.emplace_back("bulk_solids_fraction", h > 12.0 ? slab_solids_fraction(sim, 5.0, h - 5.0)
                                                    : std::numeric_limits<double>::quiet_NaN());
}

}  // namespace granflow::measure
