// The coordination of a packing: touching contacts per grain at the current
// step, counted by the contact terms themselves (ContactTerm::stats), so a
// contact here is one that exerts a force in the next step.
#pragma once

#include <cstddef>

#include "granflow/simulation.hpp"

namespace granflow::measure {

struct Coordination {
  std::size_t grains = 0;          // N
  std::size_t grain_contacts = 0;  // touching grain-grain pairs C
  std::size_t body_contacts = 0;   // touching grain-body contacts C_b (walls, plate, inserts)

  // Z = 2 C / N, the mean coordination number: a pair counts for both of its
  // grains. NaN without grains.
  double number() const;
  // C_b / N: the contacts with static bodies per grain. NaN without grains.
  double bodies_per_grain() const;
};

Coordination coordination(const Simulation& sim);

}  // namespace granflow::measure
