// Small scenes built in C++ for the physics tests.
#pragma once

#include <cmath>
#include <numbers>

#include "granflow/simulation.hpp"

namespace granflow::testing {

inline double sphere_mass(double d, double rho = 1.0) {
  return rho * std::numbers::pi / 6.0 * d * d * d;
}

// An open box with no gravity, no walls and one species of diameter 1.
inline Scene empty_scene(double half = 10.0) {
  Scene s;
  s.box.lo = Vec3(-half, -half, -half);
  s.box.hi = Vec3(half, half, half);
  s.gravity = Vec3::Zero();
  s.species = {{"grain", 1.0, 1.0}};
  s.run.time_step = 1e-5;
  return s;
}

inline ExplicitGrain grain(const Vec3& x, const Vec3& v, double d = 1.0, double rho = 1.0,
                           const Vec3& w = Vec3::Zero()) {
  ExplicitGrain g;
  g.position = x;
  g.velocity = v;
  g.angular_velocity = w;
  g.diameter = d;
  g.density = rho;
  return g;
}

// Index of the grain with id k (grains are reordered by the neighbour search).
inline std::size_t at(const Simulation& sim, std::int64_t id) {
  return static_cast<std::size_t>(sim.grains().index_of_id[id]);
}

}  // namespace granflow::testing
