// Neighbour search: a cell list over the grains and their periodic images.
//
// Periodic boundaries are a halo of image grains (ghosts): at each rebuild,
// every grain within the interaction range of a periodic face gets an image
// shifted by the box length, exactly as a domain-decomposed code keeps ghost
// copies of its neighbours' grains. Contact lists store the image's owner and
// the shift code, so between rebuilds no ghost state has to be updated: the
// force loop forms x_j + shift from the owner's current position.
//
// Positions are wrapped into the box only at rebuilds (the shifts recorded in
// the lists stay valid until the next one), and the grains are reordered by
// cell at a rebuild every `sort_every` rebuilds, so that neighbours sit close in
// memory. A rebuild is due when some grain has moved more than half the skin
// since the last one: then no pair can have come from beyond cutoff + skin.
#pragma once

#include <array>
#include <cmath>
#include <cstdint>
#include <vector>

#include "granflow/scene.hpp"
#include "granflow/vec.hpp"
#include "granflow/world.hpp"

namespace granflow {

// Image shift code: (sx + 1) + 3 (sy + 1) + 9 (sz + 1), s in {-1, 0, 1};
// kNoShift = 13 is the grain itself.
inline constexpr std::uint8_t kNoShift = 13;

// A coordinate outside [lo, lo + l) on a periodic axis of length l, brought
// into it as every rebuild does (a run split over ranks wraps its ghosts so,
// bit for bit what their owners' rebuilds give).
inline double wrapped_into(double c, double lo, double l) {
  c -= l * std::floor((c - lo) / l);
  return c >= lo + l ? lo : c;  // floor round-off at the top face
}

class NeighborSearch {
 public:
  // `range` is the largest interaction distance between centres without the
  // skin (the largest diameter); `skin` is absolute.
  NeighborSearch(const Box& box, double range, double skin, int sort_every);

  // Wraps positions on periodic axes, sorts grains by cell when due (grain
  // indices change: callers must have stashed anything held by index), records
  // reference positions, and bins grains and their images. With allow_sort
  // false the grains keep their order whatever is due (a restored checkpoint,
  // whose grains are already in the order of the rebuild that saved it).
  //
  // The sort is a stable counting sort by cell index over a grid that depends
  // only on the box and the positions, so it is deterministic, and idempotent:
  // sorting grains that a rebuild at the same positions sorted leaves them
  // in their order (tests/test_checkpoint.cpp checks both).
  void rebuild(Grains& grains, bool allow_sort = true);

  // What a checkpoint keeps of the search: the rebuild count (which rebuilds
  // sort) and the wrap counters. The rest (grid, images, reference positions)
  // is rebuilt from the grains.
  struct Counters {
    long rebuilds = 0;
    std::array<std::array<long, 2>, 3> wraps{};
    std::array<std::array<double, 2>, 3> wrap_mass{};
  };
  Counters counters() const { return {rebuilds_, wraps_, wrap_mass_}; }
  void set_counters(const Counters& c) {
    rebuilds_ = c.rebuilds, wraps_ = c.wraps, wrap_mass_ = c.wrap_mass;
  }

  // A new box (a channel's height made periodic); the next rebuild uses it.
  void set_box(const Box& box);

  // Grains carried across each periodic axis by the wrap at rebuilds, from
  // below lo to the top (index 0) and from above hi to the bottom (index 1):
  // counts and masses since the start. For the channel, wraps from below in y
  // are the grains that left through the slot.
  const std::array<std::array<long, 2>, 3>& wrap_counts() const { return wraps_; }
  const std::array<std::array<double, 2>, 3>& wrap_masses() const { return wrap_mass_; }

  // True once some grain has moved more than skin / 2 since the last rebuild.
  bool needs_rebuild(const Grains& grains) const;

  // The points (grains and images) of the 27 cells around one cell, gathered
  // into contiguous arrays in a fixed order (cells dz, dy, dx from -1 to 1,
  // x fastest; points as binned): owner grain, image shift code, position at
  // the rebuild and radius. A caller tests a grain against them all in one
  // vectorised loop, and grains of one cell (consecutive, once sorted) share
  // a gathering.
  struct Near {
    int cell = -1;  // the cell gathered around; -1: none (set it so after a rebuild)
    std::vector<std::int32_t> owner;
    std::vector<std::uint8_t> code;
    std::vector<double> x, y, z, radius;
    std::size_t size() const { return owner.size(); }
  };
  // Fills `near` with the points around grain i's cell, unless it holds
  // them already.
  void gather_near(const Grains& g, std::size_t i, Near& near) const;

  // Half-list filter: whether the pair (i, candidate j with shift code) is
  // counted from i's side. Exactly one side of each pair passes.
  static bool owns_pair(std::int32_t i, std::int32_t j) { return i < j; }

  const Vec3& shift(std::uint8_t code) const { return shifts_[code]; }
  const std::array<Vec3, 27>& shifts() const { return shifts_; }
  double skin() const { return skin_; }
  double range() const { return range_; }
  const Box& box() const { return box_; }
  long rebuild_count() const { return rebuilds_; }
  std::size_t image_count() const { return image_owner_.size(); }

 private:
  void bin(const Grains& g);
  int cell_coord(double v, int axis) const;

  Box box_;
  double range_;
  double skin_;
  int sort_every_;
  long rebuilds_ = 0;
  std::array<Vec3, 27> shifts_;
  std::array<std::array<long, 2>, 3> wraps_{};
  std::array<std::array<double, 2>, 3> wrap_mass_{};

  // Cell grid over grains and images.
  double cell_size_ = 1.0;
  Vec3 origin_{0, 0, 0};
  std::array<int, 3> ncell_{1, 1, 1};
  std::vector<std::int32_t> cell_start_;  // ncells + 1
  std::vector<std::int32_t> cell_items_;  // point ids: < N grains, >= N images
  // Images (ghosts): owner, shift code, and position at the rebuild.
  std::vector<std::int32_t> image_owner_;
  std::vector<std::uint8_t> image_code_;
  std::vector<double> image_x_, image_y_, image_z_;
  // Positions at the last rebuild, for the skin test.
  std::vector<double> x0_, y0_, z0_;
  // Scratch, kept to avoid allocation at each rebuild.
  std::vector<std::int32_t> item_cell_, order_, cursor_;
};

}  // namespace granflow
