// Random sequential placement of non-overlapping grains in a box region.
#include <algorithm>
#include <cmath>
#include <random>
#include <string>
#include <unordered_map>

#include "granflow/simulation.hpp"

namespace granflow {
namespace {

// A uniform grid of the placed grains for overlap tests, periodic where the box is.
// Cells of at least `cell` (the largest diameter); grown, as the neighbour
// search's are, until there are at most 8 per grain (plus 4096), so that a
// huge box holding few grains does not make a huge grid.
class PlacementGrid {
 public:
  PlacementGrid(const Box& box, double cell, std::size_t grains) : box_(box), cell_(cell) {
    for (;;) {
      double cells = 1.0, widest = 1.0;
      for (int a = 0; a < 3; ++a) {
        const double n = std::max(1.0, std::floor(box.length()[a] / cell_));
        cells *= n, widest = std::max(widest, n);
      }
      if (cells <= 8.0 * static_cast<double>(grains) + 4096.0 && widest <= 1e9) break;
      cell_ *= 1.5;
    }
    for (int a = 0; a < 3; ++a)
      n_[a] = std::max(1, static_cast<int>(std::floor(box.length()[a] / cell_)));
    cells_.resize(static_cast<std::size_t>(n_[0]) * n_[1] * n_[2]);
  }

  bool overlaps(const Grains& g, const Vec3& p, double r) const {
    const std::array<int, 3> c = coord(p);
    const Vec3 len = box_.length();
    for (int dz = -1; dz <= 1; ++dz)
      for (int dy = -1; dy <= 1; ++dy)
        for (int dx = -1; dx <= 1; ++dx) {
          std::array<int, 3> k{c[0] + dx, c[1] + dy, c[2] + dz};
          bool skip = false;
          for (int a = 0; a < 3 && !skip; ++a) {
            if (k[a] >= 0 && k[a] < n_[a]) continue;
            if (box_.periodic[a]) k[a] = (k[a] + n_[a]) % n_[a];
            else skip = true;
          }
          if (skip) continue;
          for (std::int32_t j : cells_[index(k)]) {
            Vec3 d = p - g.position(j);
            for (int a = 0; a < 3; ++a)
              if (box_.periodic[a]) d[a] -= len[a] * std::round(d[a] / len[a]);
            const double rs = r + g.radius[j];
            if (d.squaredNorm() < rs * rs) return true;
          }
        }
    return false;
  }
  // With n < 3 cells on a periodic axis the stencil would visit a cell twice:
  // harmless, since it only answers whether some grain overlaps.
  void insert(const Vec3& p, std::int32_t i) { cells_[index(coord(p))].push_back(i); }

 private:
  std::array<int, 3> coord(const Vec3& p) const {
    std::array<int, 3> c;
    for (int a = 0; a < 3; ++a)
      c[a] = std::clamp(static_cast<int>(std::floor((p[a] - box_.lo[a]) / cell_)), 0, n_[a] - 1);
    return c;
  }
  std::size_t index(const std::array<int, 3>& k) const {
    return static_cast<std::size_t>(k[0]) + n_[0] * (static_cast<std::size_t>(k[1]) + n_[1] * k[2]);
  }
  Box box_;
  double cell_;
  std::array<int, 3> n_;
  std::vector<std::vector<std::int32_t>> cells_;
};

}  // namespace

void place_grains(const Scene& scene, const Layout& layout, Grains& g) {
  double dmax = 0.0;
  for (const auto& e : layout.grains) dmax = std::max(dmax, e.diameter);
  for (const auto& s : scene.species) dmax = std::max(dmax, s.diameter);
  std::size_t grains = layout.grains.size();
  for (const RandomFill& f : layout.fills)
    for (const auto& [name, count] : f.counts) grains += count;
  PlacementGrid grid(layout.box, std::max(dmax, 1e-12), grains);

  for (const auto& e : layout.grains) {
    const std::size_t i = g.add(e.position, e.velocity, e.angular_velocity, e.diameter, e.density,
                                species_index(scene, e.species));
    grid.insert(e.position, static_cast<std::int32_t>(i));
  }

  // Per fill: the largest grains first (they are the hardest to place), in a
  // shuffled order within each species so ids do not encode position.
  constexpr int kAttempts = 2000;
  for (std::size_t f = 0; f < layout.fills.size(); ++f) {
    const RandomFill& fill = layout.fills[f];
    std::mt19937_64 rng(fill.seed);
    std::vector<int> todo;
    for (const auto& [name, count] : fill.counts)
      todo.insert(todo.end(), count, species_index(scene, name));
    std::shuffle(todo.begin(), todo.end(), rng);
    std::stable_sort(todo.begin(), todo.end(), [&](int a, int b) {
      return scene.species[a].diameter > scene.species[b].diameter;
    });
    for (std::size_t placed = 0; placed < todo.size(); ++placed) {
      const Species& sp = scene.species[todo[placed]];
      const double r = 0.5 * sp.diameter;
      std::uniform_real_distribution<double> ux(fill.lo.x() + r, fill.hi.x() - r);
      std::uniform_real_distribution<double> uy(fill.lo.y() + r, fill.hi.y() - r);
      std::uniform_real_distribution<double> uz(fill.lo.z() + r, fill.hi.z() - r);
      bool done = false;
      for (int attempt = 0; attempt < kAttempts && !done; ++attempt) {
        const Vec3 p(ux(rng), uy(rng), uz(rng));
        if (grid.overlaps(g, p, r)) continue;
        const std::size_t i =
            g.add(p, Vec3::Zero(), Vec3::Zero(), sp.diameter, sp.density, todo[placed]);
        grid.insert(p, static_cast<std::int32_t>(i));
        done = true;
      }
      if (!done)
        throw SceneError("fills[" + std::to_string(f) + "]",
                         "placed " + std::to_string(placed) + " of " + std::to_string(todo.size()) +
                             " grains, then found no free spot for a " + sp.name + " grain in " +
                             std::to_string(kAttempts) +
                             " random tries: the region is too dense for random placement "
                             "(random sequential addition stalls near solids fraction 0.3-0.38); "
                             "enlarge the region or let the grains settle from a looser fill");
    }
  }
}

std::size_t placed_count(const Layout& layout) {
  std::size_t n = layout.grains.size();
  for (const RandomFill& f : layout.fills)
    for (const auto& [name, count] : f.counts) n += count;
  return n;
}

}  // namespace granflow
