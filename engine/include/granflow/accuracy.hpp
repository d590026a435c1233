// Accuracy against the time step: the error models that bench_accuracy fitted
// (docs/accuracy.md), and the time step they suggest for a requested error.
//
// Every model is in terms of f = dt / t_s, the time step as a fraction of the
// guard's stability time scale t_s of the scene's stiffest pair (guard.hpp;
// the fraction the guard limits with run.time_step_fraction). Each quantity
// has error(f) = max(floor, a1 f + a2 f^q) over the range [f_min, f_max] the
// ladder measured:
//   - the collision quantities (restitution, contact_duration) of a binary
//     impact of the stiffest pair against its closed form, a1 and a2 fitted.
//     The first-order term is the damping's: the step loop takes the damping
//     force at the half-kicked velocity, a velocity half a step old, and the
//     force jumps by m_eff gamma_n v where a contact opens and closes, inside
//     a step. Undamped the errors are second order (q = 2), velocity
//     Verlet's own with the force's kink at zero overlap; at the paper's
//     damping ratio (0.0101 for small-small) the two terms are equal near
//     f = 0.05, and the apparent order over f in [0.02, 0.1] is 1.4-1.5;
//   - the flow quantities of the reduced channel (discharge_rate,
//     exit_difference, solids_fraction, uy_profile) against the ladder's most
//     refined run: where the measured errors never rose above twice the
//     statistical floor (the RMS difference of runs that differ only by
//     chaos: one grain moved by 1e-9 d_p, another Verlet skin) a1 = a2 = 0
//     and the error is the floor at every f measured; a request tighter than
//     the floor cannot be promised by any time step and is refused.
// A suggestion never leaves the measured range (no extrapolation to larger
// steps than were measured) nor exceeds the guard's limit.
#pragma once

#include <span>
#include <string>
#include <string_view>

#include "granflow/guard.hpp"
#include "granflow/scene.hpp"

namespace granflow {

struct ErrorModel {
  std::string_view quantity;    // "restitution", "discharge_rate", ...
  std::string_view definition;  // what its error is, in words
  double a1 = 0.0, a2 = 0.0;    // error = max(floor, a1 f + a2 f^q); both 0: the floor only
  double q = 2.0;
  double f_min = 0.0, f_max = 0.0;  // the fractions dt / t_s the ladder measured
  double floor = 0.0;               // the smallest error the ladder resolves
  double error(double f) const;     // max(floor, a1 f + a2 f^q)
  bool resolved() const { return a1 > 0.0 || a2 > 0.0; }
  // The smallest error the model can promise: at f_min (or the floor).
  double tightest() const { return error(f_min); }
};

// The fitted models, one per quantity (the table in accuracy.cpp).
std::span<const ErrorModel> error_models();
// The model of a quantity; throws SceneError at `field` naming the known ones.
const ErrorModel& error_model(std::string_view quantity, const std::string& field = "quantity");

// The guard's report for a scene without placing its fills (a fill's grains
// are all of its species' diameter and density, so one grain per species
// gives the same smallest masses): validates the scene (SceneError naming the
// field). report.dt is the scene's run.time_step, unchecked.
TimeStepReport guard_time_scales(const Scene& scene);

struct TimeStepSuggestion {
  std::string quantity;
  double requested_error = 0.0;
  double dt = 0.0;                  // the suggested run.time_step
  double fraction = 0.0;            // dt / t_s
  double predicted_error = 0.0;     // the model at that fraction
  double t_s = 0.0;                 // the guard's stability time scale of the stiffest pair
  std::string pair;                 // that pair, "small-small"
  double guard_dt_max = 0.0;        // the guard's limit, run.time_step_fraction x t_s
  bool limited_by_guard = false;    // the guard's limit, not the accuracy, set dt
  bool limited_by_range = false;    // the largest measured fraction set dt
};

// The largest time step whose predicted error of `quantity` is at most
// `relative_error` (its definition: ErrorModel::definition). Throws SceneError
// at "accuracy" for an error that is not a finite number > 0 or is tighter
// than the model's tightest(), at "quantity" for an unknown quantity, and the
// scene's own errors.
TimeStepSuggestion suggest_time_step(const Scene& scene, std::string_view quantity,
                                     double relative_error);

}  // namespace granflow
