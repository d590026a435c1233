// What one rank sends the others when the neighbour lists are rebuilt
// (issue 36): the grains that left its sub-domain, to their new owners
// (migrants), and then the grains it owns that lie within reach of another
// sub-domain, each with the periodic shift that brings it there (ghosts).
// Between rebuilds the same ghosts are sent again each step with their new
// state, as the neighbour search's own periodic images are (neighbor.hpp):
// the skin keeps every pair within the interaction range among them.
//
// On a periodic axis that no cut splits (every sub-domain spans the whole
// box along it) no image decides anything: every rank holds the whole axis.
// On one that a cut splits, a grain near one face is a ghost of the ranks
// whose sub-domains touch the other; they receive it where it is and image
// it themselves.
#pragma once

#include <array>
#include <cstdint>
#include <span>
#include <vector>

#include "granflow/domain/decomposition.hpp"
#include "granflow/world.hpp"

namespace granflow::domain {

// Axes along which every sub-domain spans the whole box (no cut splits them).
std::array<bool, 3> uncut_axes(const Decomposition& d);

// For the grains a rank holds (centres x, y, z, by local index): [r] lists,
// in index order, those whose centre lies in rank r's sub-domain, for every
// r but `self` (empty for self). Throws std::invalid_argument as bisect()
// does for a centre that is not finite.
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
// sub-domain (the distance from the point to it, the sub-domain reaching on
// beyond the box's open faces it lies at: Decomposition), for every r but self
// (empty for self), with the shift of the first such image in code order.
// A rank keeps the box periodic (Exchange sends ghosts unshifted): its own
// neighbour search makes every image of a ghost, and of its own grains,
// that lies within reach. Throws std::invalid_argument for a reach that is
// negative or not finite, or a centre that is not finite.
std::vector<std::vector<Ghost>> ghosts(const Decomposition& d, int self, std::span<const double> x,
                                       std::span<const double> y, std::span<const double> z,
                                       double reach);

// A rank's grains keep their run-wide ids (index_of_id sized by the run's
// grain count, -1 for the grains held elsewhere). drop_grains() removes the
// grains with drop[i] set, keeping the others in order and their ids;
// append_grains() adds `more` after them, every array, ids kept. Throws
// std::invalid_argument for a drop mask of another length, or an id that is
// negative or already here.
void drop_grains(Grains& g, const std::vector<char>& drop);
void append_grains(Grains& g, const Grains& more);

// The shift of an image code, in box lengths per axis.
inline std::array<int, 3> shift_of(std::uint8_t code) {
  return {code % 3 - 1, code / 3 % 3 - 1, code / 9 - 1};
}

}  // namespace granflow::domain
