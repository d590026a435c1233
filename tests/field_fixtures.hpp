// What the binned-field tests share: a grain put by hand, a grid given by its
// edges, the two size classes, grains of known velocity statistics.
#pragma once

#include <random>

#include "granflow/measure/fields.hpp"
#include "granflow/world.hpp"

namespace granflow::measure::testing {

// Adds a grain of density 1 with the given diameter and species.
inline void put(Grains& g, double x, double y, double z, double d, int species,
                Vec3 v = {0, 0, 0}) {
  g.add({x, y, z}, v, {0, 0, 0}, d, 1.0, species);
}

inline BinGrid grid(double x0, double x1, double y0, double y1, int nx, int ny, bool px = false,
                    bool py = false) {
  BinGrid g;
  g.x0 = x0, g.x1 = x1, g.y0 = y0, g.y1 = y1, g.nx = nx, g.ny = ny;
  g.periodic_x = px, g.periodic_y = py;
  return g;
}

// Species 0 large, 1 small.
inline const SpeciesClasses kTwo = SpeciesClasses::large_and_small(2, 0, 1);

// Grains of one species (equal masses), `per_bin` at random positions in each
// bin, velocity (U, 0, 0) plus Gaussian noise of variance sigma^2 per component.
inline Grains gaussian_grains(const BinGrid& g, int per_bin, double U, double sigma,
                              std::mt19937_64& rng) {
  std::uniform_real_distribution<double> unit(0.0, 1.0);
  std::normal_distribution<double> noise(0.0, sigma);
  Grains grains;
  for (int j = 0; j < g.ny; ++j)
    for (int i = 0; i < g.nx; ++i)
      for (int n = 0; n < per_bin; ++n) {
        const double x = g.x_edge(i) + 0.25 + 1.5 * unit(rng);
        const double y = g.y_edge(j) + 0.25 + 1.5 * unit(rng);
        put(grains, x, y, 1.0, 0.5, 1, {U + noise(rng), noise(rng), noise(rng)});
      }
  return grains;
}

}  // namespace granflow::measure::testing
