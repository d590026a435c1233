// The time-step guard. For every species pair, and every species against a
// wall, the contact law gives the contact duration t_c for the smallest
// effective mass (and radius) that pair can have; the guard refuses a step
// above time_step_fraction x the shortest such time scale.
//
// The default fraction, 0.1, resolves the stiffest contact with at least ten
// steps, the usual DEM practice (O'Sullivan and Bray 2004, "Selecting a
// suitable time step for discrete element simulations that use the central
// difference time integration scheme", Eng. Comput. 21, 278). The stability
// limit of velocity Verlet on an undamped spring is dt < 2 / omega0 =
// (2 / pi) t_c, so the default keeps a factor of about six from it. With the
// paper's Silbert et al. (2001) parameters the stiffest pair is small-small
// (d = 1/2, t_c = 1.27e-3), and the paper's dt = 1e-4 = t_c / 12.7 passes.
#pragma once

#include <string>
#include <vector>

namespace granflow {

struct PairTiming {
  std::string a, b;  // species names; b == "wall" for walls
  double m_eff, r_eff;
  double t_c;        // contact duration (damped; infinite when overdamped)
  double t_limit;    // the time scale the guard measures the step against
};

struct TimeStepReport {
  std::vector<PairTiming> pairs;
  std::size_t shortest = 0;  // index into pairs
  double fraction = 0.1;
  double dt = 0.0;
  double dt_max() const { return pairs.empty() ? 0.0 : fraction * pairs[shortest].t_limit; }
};

// Throws SceneError on "run.time_step" when report.dt exceeds dt_max().
void enforce_time_step(const TimeStepReport& report);

}  // namespace granflow
