// The bed component: the height of the bed and its bulk solids fraction.
#include <limits>

#include "components.hpp"
#include "granflow/measure/bed.hpp"

namespace granflow::measure {

void BedComponent::sample(const Simulation& sim, Observables& out) {
  const std::vector<Insert>& inserts = sim.scene().channel->inserts;
  const double h = bed_height(sim, inserts);
  out.emplace_back("bed_height", h);
  // Bulk solids fraction: between 5 d_p above the plate and 5 d_p below the
  // surface; NaN for a bed too shallow to have that slab 2 d_p thick.
  out.emplace_back("bulk_solids_fraction", h > 12.0
                                               ? slab_solids_fraction(sim, 5.0, h - 5.0, inserts)
                                               : std::numeric_limits<double>::quiet_NaN());
}

// With inserts, says that both are over the room the inserts leave (earlier
// engines divided by the whole slab; the study report reads this).
void BedComponent::write(const Simulation& sim, H5mdWriter& out) {
  if (out.frames() != 1 || sim.scene().channel->inserts.empty()) return;
  Attributes a;
  a.numbers = {{"open_room", 1.0}};
  a.texts = {{"definition",
              "over the channel's width and depth less the inserts' cross-sections (to their "
              "outer diameter): the room open to grains"}};
  for (const char* name : {"bed_height", "bulk_solids_fraction"})
    out.set_observable_attributes(name, a);
}

}  // namespace granflow::measure
