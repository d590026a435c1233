// The coordination component: contacts per grain, per frame.
#include "granflow/measure/coordination.hpp"

#include "components.hpp"

namespace granflow::measure {

void CoordinationComponent::sample(const Simulation& sim, Observables& out) {
  const Coordination c = coordination(sim);
  out.emplace_back("coordination_number", c.number());
  out.emplace_back("body_contacts_per_grain", c.bodies_per_grain());
}

void CoordinationComponent::write(const Simulation&, H5mdWriter& out) {
  if (out.frames() != 1) return;
  const std::pair<const char*, const char*> definitions[] = {
      {"coordination_number",
       "Z = 2 C / N: C touching grain-grain pairs (overlap > 0) among the N grains in the box"},
      {"body_contacts_per_grain",
       "C_b / N: touching contacts of grains with the walls, the plate and the inserts"}};
  for (const auto& [name, definition] : definitions) {
    out.set_observable_unit(name, "1");
    Attributes a;
    a.texts = {{"definition", definition}};
    out.set_observable_attributes(name, a);
  }
}

}  // namespace granflow::measure
