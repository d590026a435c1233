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
#include <cstdint>
#include <vector>

#include "granflow/scene.hpp"
#include "granflow/vec.hpp"
#include "granflow/world.hpp"

namespace granflow {

// Image shift code: (sx + 1) + 3 (sy + 1) + 9 (sz + 1), s in {-1, 0, 1};
// kNoShift = 13 is the grain itself.
inline constexpr std::uint8_t kNoShift = 13;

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

  // Calls f(j, code, d2) for every grain or image j within `reach` of grain i's
  // centre whose pair with i is counted from i's side (owns_pair), in a fixed
  // order, where code is the image shift and d2 the squared distance: each
  // unordered pair is visited once. The ownership test comes before the
  // distance: half the candidates cost one integer comparison.
  template <class F>
  void for_each_owned_near(const Grains& g, std::size_t i, double reach, F&& f) const;

  // Half-list filter: whether the pair (i, candidate j with shift code) is
  // counted from i's side. Exactly one side of each pair passes.
  static bool owns_pair(std::size_t i, std::size_t j) { return i < j; }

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

template <class F>
void NeighborSearch::for_each_owned_near(const Grains& g, std::size_t i, double reach, F&& f) const {
  const double xi = g.x[i], yi = g.y[i], zi = g.z[i];
  const int cx = cell_coord(xi, 0), cy = cell_coord(yi, 1), cz = cell_coord(zi, 2);
  const std::int32_t n = static_cast<std::int32_t>(g.size());
  const double reach2 = reach * reach;
  for (int dz = -1; dz <= 1; ++dz) {
    const int kz = cz + dz;
    if (kz < 0 || kz >= ncell_[2]) continue;
    for (int dy = -1; dy <= 1; ++dy) {
      const int ky = cy + dy;
      if (ky < 0 || ky >= ncell_[1]) continue;
      for (int dx = -1; dx <= 1; ++dx) {
        const int kx = cx + dx;
        if (kx < 0 || kx >= ncell_[0]) continue;
        const int c = kx + ncell_[0] * (ky + ncell_[1] * kz);
        for (std::int32_t s = cell_start_[c]; s < cell_start_[c + 1]; ++s) {
          const std::int32_t p = cell_items_[s];
          double px, py, pz;
          std::int32_t j;
          std::uint8_t code;
          if (p < n) {
            if (!owns_pair(i, static_cast<std::size_t>(p))) continue;
            j = p, code = kNoShift, px = g.x[p], py = g.y[p], pz = g.z[p];
          } else {
            const std::int32_t m = p - n;
            j = image_owner_[m];
            if (!owns_pair(i, static_cast<std::size_t>(j))) continue;
            code = image_code_[m];
            px = image_x_[m], py = image_y_[m], pz = image_z_[m];
          }
          const double ddx = xi - px, ddy = yi - py, ddz = zi - pz;
          const double d2 = ddx * ddx + ddy * ddy + ddz * ddz;
          if (d2 < reach2) f(static_cast<std::size_t>(j), code, d2);
        }
      }
    }
  }
}

}  // namespace granflow
