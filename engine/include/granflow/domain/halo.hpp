// What one rank sends the others when the neighbour lists are rebuilt
// (issue 36): the grains that left its sub-domain, to their new owners
// (migrants), and then the grains it owns that lie within reach of another
// sub-domain, each with the periodic shift that brings it there (ghosts).
// Between rebuilds the same ghosts are sent again each step with their new
// state, as the neighbour search's own periodic images are (neighbor.hpp):
// the skin keeps every pair within the interaction range among them.
//
// Periodic axes that no cut splits (every sub-domain spans the whole box
// along them) stay periodic on each rank: its own neighbour search makes the
// images there, so ghosts carry no shift on those axes. On a periodic axis
// that is cut, a rank sees the far side only through ghosts shifted by the
// box length.
#pragma once

#include <array>
#include <cstdint>
#include <span>
#include <vector>

#include "granflow/domain/decomposition.hpp"

namespace granflow::domain {

// Axes along which every sub-domain spans the whole box (no cut splits them).
std::array<bool, 3> uncut_axes(const Decomposition& d);

// For the grains a rank holds (centres x, y, z, by local index): [r] lists,
// in index order, those whose centre lies in rank r's sub-domain, for every
// r but `self` (empty for self). Throws std::invalid_argument as bisect()
// does for a centre outside the box on an axis that is not periodic.
std::vector<std::vector<std::uint32_t>> migrants(const Decomposition& d, int self,
                                                 std::span<const double> x,
                                                 std::span<const double> y,
                                                 std::span<const double> z);

// A grain another rank needs: its local index, and the shift to add to its
// position, as the neighbour search's image code ((sx + 1) + 3 (sy + 1) +
// 9 (sz + 1), each s in {-1, 0, 1} box lengths; kNoShift = 13 for none).
struct Ghost {
  std::uint32_t index = 0;
  std::uint8_t shift = 13;
  bool operator==(const Ghost&) const = default;
};

// For the grains rank `self` owns (every centre in its sub-domain, after the
// migrants left): [r] lists, in index order, each grain whose centre, or a
// periodic image of it on a cut axis, lies within `reach` of rank r's
// sub-domain (the distance from the point to the box), for every r but self;
// for self, only the images (a sub-domain within reach of its own far side).
// Throws std::invalid_argument when a grain reaches one sub-domain through
// two images (a sub-domain within reach of both ends of a cut periodic axis:
// the grain would meet two copies of a partner there), naming the rank and
// the axis, and for a reach that is negative or not finite.
std::vector<std::vector<Ghost>> ghosts(const Decomposition& d, int self, std::span<const double> x,
                                       std::span<const double> y, std::span<const double> z,
                                       double reach);

// The shift of an image code, in box lengths per axis.
inline std::array<int, 3> shift_of(std::uint8_t code) {
  return {code % 3 - 1, code / 3 % 3 - 1, code / 9 - 1};
}

}  // namespace granflow::domain
