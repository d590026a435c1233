// The time-step guard. For every species pair, and every species against a
// wall, the contact law gives the contact duration t_c and the stability time
// scale t_s (contact/law.hpp, stability_time_scale) for the smallest
// effective mass (and radius) that pair can have; the guard refuses a step
// above time_step_fraction x the shortest t_s.
//
// t_s is the undamped contact duration pi / omega0 shrunk by the factor
// sqrt(1 + zeta^2) - zeta by which damping narrows the integrator's stable
// region: velocity Verlet as the step loop runs it is stable on a linear
// contact exactly when dt < (2 / pi) t_s, at every damping ratio zeta
// (bench/bench_stability_map measures it, tests/test_health checks it).
// Past critical damping (zeta > 1) the contact never rebounds (t_c is
// infinite) and the limit is set by the damping rate: dt < ~1 / (zeta omega0)
// = 2 / gamma_n for the linear law.
//
// The default fraction, 0.1, resolves the stiffest contact with at least ten
// steps, the usual DEM practice (O'Sullivan and Bray 2004, "Selecting a
// suitable time step for discrete element simulations that use the central
// difference time integration scheme", Eng. Comput. 21, 278), and keeps a
// factor 2 / (0.1 pi) = 6.4 from the stability limit. A fraction above
// 2 / pi = 0.64 admits steps the integrator cannot take (stable_dt_max()
// says which; the CLI warns): the run-time health check (health.hpp) then
// stops the run when it goes bad. With the paper's Silbert et al. (2001)
// parameters the stiffest pair is small-small (d = 1/2, pi / omega0 =
// 1.271e-3, zeta = 0.010, t_s = 1.258e-3), and the paper's dt = 1e-4 =
// t_s / 12.6 passes.
#pragma once

#include <string>
#include <vector>

namespace granflow {

struct PairTiming {
  std::string a, b;  // a species; b a species or a static body ("wall": an unnamed wall)
  double m_eff, r_eff;
  double t_c;        // contact duration (damped; infinite when overdamped)
  double t_limit;    // the stability time scale t_s the guard measures the step against
};

struct TimeStepReport {
  std::vector<PairTiming> pairs;
  std::size_t shortest = 0;  // index into pairs
  double fraction = 0.1;
  double dt = 0.0;
  double dt_max() const { return pairs.empty() ? 0.0 : fraction * pairs[shortest].t_limit; }
  // The integrator's own limit, (2 / pi) t_s of the shortest: steps above it
  // grow every contact oscillation (possible only with a fraction > 2 / pi).
  double stable_dt_max() const;
};

// Throws SceneError on "run.time_step" when report.dt exceeds dt_max().
void enforce_time_step(const TimeStepReport& report);

}  // namespace granflow
