// How one run's box is split over R ranks (issue 36's domain decomposition):
// recursive coordinate bisection by grain count. The box, with the grains'
// positions, is cut across its longest side at the coordinate that leaves
// floor(R/2)/R of the grains below the cut, and each half is split again for
// its share of the ranks, so the sub-domains hold equal counts whatever the
// density: the channel's dense bed gets thin sub-domains, its nearly empty
// top a wide one. A cut keeps each side at least `min_width` per rank along
// the cut axis (the interaction range plus the skin, so that a sub-domain's
// ghosts come only from the sub-domains that touch it), moving the cut as
// little as that needs; a side too short for min_width on both sides is cut
// in proportion to the ranks on each side. The imbalance says what either
// cost.
//
// The sub-domains tile the box: every point of it is in exactly one (lo
// inclusive, hi exclusive, the box's own hi in the last sub-domain of each
// cut). A sub-domain at an open face (an axis that is not periodic) reaches
// on beyond it: a grain past the face (one the settling's fill throws above
// the box, which one process's search takes as it comes) is the one at the
// face's. The decomposition is a pure function of the positions, the box and
// R, so every rank computes the same one from the same gathered positions.
#pragma once

#include <cstddef>
#include <span>
#include <vector>

#include "granflow/scene.hpp"

namespace granflow::domain {

struct SubDomain {
  Vec3 lo, hi;
  std::size_t grains = 0;  // grains whose centre lies in [lo, hi)
};

struct Decomposition {
  Box box;
  std::vector<SubDomain> domains;  // one per rank, in rank order

  // The sub-domain holding point p (periodic axes wrapped first; beyond an
  // open face, the sub-domain at the face). Throws std::out_of_range for a
  // coordinate that is not finite.
  int owner(const Vec3& p) const;
  // The distance from coordinate c to sub-domain s along axis a (0 within
  // it), s reaching on beyond the box's open faces it lies at: what ghost
  // planning and the ghost count measure.
  double gap(const SubDomain& s, int a, double c) const;
  // max / mean grains over the sub-domains: 1 for a perfect split; NaN with
  // no grains.
  double imbalance() const;
};

// Throws std::invalid_argument for ranks < 1, arrays of different lengths, a
// min_width that is negative or not finite, or a position that is not finite
// (naming the grain).
Decomposition bisect(const Box& box, std::span<const double> x, std::span<const double> y,
                     std::span<const double> z, int ranks, double min_width);

// What each sub-domain must receive from the others at a step: the grains
// of other sub-domains whose centres lie within `range` of it (across
// periodic faces too, and reaching on beyond open ones), i.e. its ghosts,
// counted per sub-domain.
std::vector<std::size_t> ghost_counts(const Decomposition& d, std::span<const double> x,
                                      std::span<const double> y, std::span<const double> z,
                                      double range);

}  // namespace granflow::domain
