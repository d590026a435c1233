// The largest stable time step of the step loop on one linear spring-dashpot
// contact, measured with the engine itself (bench_stability_map prints the
// map; tests/test_stability.cpp checks two of its points).
//
// The contact: a grain (d = 1, density 1, m = pi/6) resting on a floor wall
// under gravity g = 1, frictionless, k_n = 2e5 and gamma_n = 2 zeta omega0
// (the LAMMPS convention of the linear law: the damping force is m_eff
// gamma_n v_n, m_eff = m against a wall), omega0 = sqrt(k_n / m). About its
// equilibrium overlap delta_eq = m g / k_n the overlap is the damped
// oscillator x'' + 2 zeta omega0 x' + omega0^2 x = 0 while the grain stays on
// the floor; a grain pair is the same oscillator in the relative coordinate
// with m_eff = m_i m_j / (m_i + m_j). Time steps are given as dt / t_c0,
// t_c0 = pi / omega0 the undamped contact duration. The theory
// (contact/law.hpp, stability_time_scale): stable exactly when
// omega0 dt < 2 (sqrt(1 + zeta^2) - zeta), i.e. dt / t_c0 < 2 / pi = 0.6366
// undamped.
//
// One probe starts the grain at rest at 1.5 delta_eq (amplitude 0.5 delta_eq,
// so a stable oscillation never lifts it off the floor) and runs `steps`
// steps. It counts as unstable when the largest |overlap - delta_eq| over the
// last `window` steps is more than twice that over the first `window` (a
// stable oscillation keeps or loses amplitude; an unstable one grows by a
// fixed factor per step, so that 1e-3 above the limit it has grown by many
// orders of magnitude after 2e4 steps), when the grain leaves the floor, or
// when the state is not finite. The guard admits steps up to
// time_step_fraction (at most 1) x its time scale t_s = (pi / omega0)
// (sqrt(1 + zeta^2) - zeta) of the stiffest pair the scene can form (here a
// grain pair, t_s / sqrt(2) of the wall's), which lies a factor pi / (2
// sqrt(2)) = 1.11 above the theory's limit; the bisection searches [1e-3 t_c0,
// that ceiling] and says when the ceiling itself was stable (the theory would
// then be wrong).
#pragma once

#include <algorithm>
#include <cmath>
#include <numbers>

#include "granflow/simulation.hpp"

namespace granflow::stability {

struct Probe {
  double zeta = 0.0;   // damping ratio beta / omega0
  double k_n = 2e5;
  long steps = 20000;  // steps per probe
  long window = 200;   // steps in each amplitude window
};

inline double grain_mass() { return std::numbers::pi / 6.0; }
inline double omega0(const Probe& p) { return std::sqrt(p.k_n / grain_mass()); }
inline double undamped_duration(const Probe& p) { return std::numbers::pi / omega0(p); }

// The theory: the largest stable dt / t_c0, (2 / pi) (sqrt(1 + zeta^2) - zeta).
inline double theory_ratio(double zeta) {
  return 2.0 / std::numbers::pi / (std::sqrt(1.0 + zeta * zeta) + zeta);
}

inline Scene probe_scene(const Probe& p, double ratio) {
  Scene s;
  s.name = "stability-probe";
  s.box.lo = Vec3(-2, -1, -2);
  s.box.hi = Vec3(2, 3, 2);
  s.gravity = Vec3(0, -1, 0);
  s.species = {{"grain", 1.0, 1.0}};
  s.walls = {{"floor", Vec3(0, 0, 0), Vec3(0, 1, 0)}};
  LinearSpringDashpot law;
  law.k_n = p.k_n;
  law.gamma_n = 2.0 * p.zeta * omega0(p);
  law.mu = 0.0;
  s.contacts.default_law = law;
  const double delta_eq = grain_mass() / p.k_n;
  ExplicitGrain g;
  g.position = Vec3(0, 0.5 - 1.5 * delta_eq, 0);
  s.grains = {g};
  s.run.time_step = ratio * undamped_duration(p);
  s.run.time_step_fraction = 1.0;  // let the probe step past the guard's default
  s.run.health.check_interval = 0;  // the probe judges stability itself
  return s;
}

inline bool stable(const Probe& p, double ratio) {
  Simulation sim(probe_scene(p, ratio));
  const double delta_eq = grain_mass() / p.k_n;
  double first = 0.0, last = 0.0;
  for (long s = 0; s < p.steps; ++s) {
    sim.step();
    const double y = sim.grains().y[0];
    const double overlap = 0.5 - y;
    if (!std::isfinite(y) || overlap <= 0.0) return false;
    const double a = std::abs(overlap - delta_eq);
    if (s < p.window) first = std::max(first, a);
    if (s >= p.steps - p.window) last = std::max(last, a);
  }
  return last <= 2.0 * first;
}

struct Limit {
  double ratio = 0.0;           // largest stable dt / t_c0 found
  bool ceiling_stable = false;  // the guard's ceiling was itself stable
};

// Bisection on dt / t_c0 over [1e-3, the guard's ceiling]; `iterations` halvings.
inline Limit largest_stable_ratio(const Probe& p, int iterations = 24) {
  double lo = 1e-3;
  // The guard's ceiling at time_step_fraction 1 (a hair below, for rounding).
  // It is the time scale of the grain-grain pair the species could form, 1 /
  // sqrt(2) of the wall contact's (m_eff = m / 2), still above the limit.
  double hi = (1.0 - 1e-9) * Simulation(probe_scene(p, lo)).time_step_report().dt_max() /
              undamped_duration(p);
  Limit out;
  if (stable(p, hi)) return {hi, true};
  if (!stable(p, lo)) return {0.0, false};
  for (int k = 0; k < iterations; ++k) {
    const double mid = 0.5 * (lo + hi);
    (stable(p, mid) ? lo : hi) = mid;
  }
  out.ratio = lo;
  return out;
}

}  // namespace granflow::stability
