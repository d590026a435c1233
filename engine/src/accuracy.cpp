#include "granflow/accuracy.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>

#include "granflow/simulation.hpp"

namespace granflow {
namespace {

// MODELS-BEGIN
// Fitted by `bench_accuracy --no-channel --fit` (the collision rows) and by
// `bench_accuracy --no-collision --csv docs/accuracy.csv` then
// `scripts/accuracy.py docs/accuracy.csv` (the flow rows); docs/accuracy.md
// has the tables, the runs and when they were made.
// {quantity, definition, a1, a2, q, f_min, f_max, floor}
constexpr ErrorModel kModels[] = {
    {"restitution",
     "|e - e_exact| / e_exact of a binary impact of the stiffest pair (RMS over where in a step "
     "the contact starts and ends)",
     0.02348, 0.3543, 2.0, 0.00101, 0.202, 0.0},
    {"contact_duration", "|t_c - t_c,exact| / t_c,exact of the same impact", 0.01563, 0.4159, 2.0,
     0.00101, 0.202, 0.0},
    // The flow of the reduced channel (no-insert, B = 2.5, 12,500 grains, 0.5 + 2
    // time units of flow after the slot opens), dt = 0.025 .. 0.2 t_s against
    // 0.025 t_s: no quantity's error grew with the step (they are chaos, which
    // the floor of three chaos-only runs underestimates), so each model is
    // flat: the larger of the statistical floor and the largest error the dt
    // group measured (scripts/accuracy.py, docs/accuracy.md).
    {"discharge_rate",
     "|Q - Q_ref| / Q_ref, Q the grains through the slot per unit time and depth over the "
     "window",
     0.0, 0.0, 2.0, 0.025, 0.2, 0.02247},
    {"exit_difference",
     "|X - X_ref|, X the window's mean n_l - n_s in the exit region (absolute: a difference of "
     "number fractions)",
     0.0, 0.0, 2.0, 0.025, 0.2, 0.001366},
    {"solids_fraction", "|phi - phi_ref| / phi_ref, phi the window's mean bulk solids fraction",
     0.0, 0.0, 2.0, 0.025, 0.2, 0.0001535},
    {"uy_profile",
     "||u - u_ref|| / ||u_ref||, u the window's mean u_y across the width over y in [10, 30]",
     0.0, 0.0, 2.0, 0.025, 0.2, 0.0473},
};
// MODELS-END

std::string num(double v) {
  char b[32];
  std::snprintf(b, sizeof b, "%.4g", v);
  return b;
}

std::string known_quantities() {
  std::string s;
  for (const ErrorModel& m : kModels) s += (s.empty() ? "" : ", ") + std::string(m.quantity);
  return s;
}

}  // namespace

double ErrorModel::error(double f) const { return std::max(floor, a1 * f + a2 * std::pow(f, q)); }

std::span<const ErrorModel> error_models() { return kModels; }

const ErrorModel& error_model(std::string_view quantity, const std::string& field) {
  for (const ErrorModel& m : kModels)
    if (m.quantity == quantity) return m;
  throw SceneError(field, "unknown quantity '" + std::string(quantity) + "'; the quantities are " +
                              known_quantities());
}

TimeStepReport guard_time_scales(const Scene& scene) {
  Scene probe = scene;
  validate(probe);
  // One grain of each species a fill places: the guard needs only the
  // smallest mass and radius per species, and every grain of a fill has its
  // species' diameter and density.
  auto one_each = [](std::vector<std::pair<std::string, std::uint64_t>>& counts) {
    for (auto& [name, n] : counts) n = std::min<std::uint64_t>(n, 1);
  };
  if (probe.channel) {
    one_each(probe.channel->counts);
    probe.channel->fill_height = 0.0;
    probe.channel->inserts.clear();
  }
  for (RandomFill& f : probe.fills) one_each(f.counts);
  // A step the guard admits whatever the scene, so that assembly does not
  // refuse, and times that are a few such steps (the probe never runs).
  probe.run.time_step = 1e-300;
  probe.run.duration = 0.0;
  probe.run.output_interval = probe.run.time_step;
  if (probe.channel) probe.channel->settle_max_time = probe.run.time_step;
  probe.run.health.check_interval = 0;
  TimeStepReport r;
  try {
    r = Simulation(std::move(probe)).time_step_report();
  } catch (const SceneError& e) {
    // Even the probe's step is refused: the scene's contacts have a time
    // scale below 1e-300 (a vanishing mass or radius, a stiffness past what
    // doubles hold), and no step can be stable.
    if (e.field() != "run.time_step") throw;
    throw SceneError(
        "run.time_step",
        num(scene.run.time_step) +
            " cannot be stable: the stiffest contact's stability "
            "time scale is below 1e-300 (a grain's mass or radius vanishes, or a stiffness "
            "is past what doubles hold)");
  }
  r.dt = scene.run.time_step;
  return r;
}

TimeStepSuggestion suggest_time_step(const Scene& scene, std::string_view quantity,
                                     double relative_error) {
  const ErrorModel& m = error_model(quantity);
  if (!std::isfinite(relative_error) || !(relative_error > 0.0))
    throw SceneError("accuracy", num(relative_error) +
                                     " must be a finite number > 0 (the relative error of " +
                                     std::string(quantity) + ")");
  if (relative_error < m.tightest())
    throw SceneError(
        "accuracy",
        num(relative_error) + " is tighter than the ladder measured for " + std::string(quantity) +
            ": the smallest error it resolves is " + num(m.tightest()) +
            (m.resolved() ? " (at dt = " + num(m.f_min) + " t_s)"
                       : " (the statistical floor of the flow: chaos, not the time step)") +
            "; ask for at least that (bench_accuracy, docs/accuracy.md)");
  const TimeStepReport r = guard_time_scales(scene);
  TimeStepSuggestion s;
  s.quantity = std::string(quantity);
  s.requested_error = relative_error;
  if (r.pairs.empty()) throw SceneError("scene", "has no contacts to time: no species placed");
  const PairTiming& p = r.pairs[r.shortest];
  s.t_s = p.t_limit;
  s.pair = p.a + "-" + p.b;
  s.guard_dt_max = r.dt_max();
  // The largest f with a1 f + a2 f^q <= error (increasing in f: bisection),
  // within the measured range.
  double f = m.f_max;
  if (m.resolved() && m.error(m.f_max) > relative_error) {
    double lo = m.f_min, hi = m.f_max;
    for (int k = 0; k < 100; ++k) {
      const double mid = 0.5 * (lo + hi);
      (m.error(mid) <= relative_error ? lo : hi) = mid;
    }
    f = lo;
  }
  if (f >= m.f_max) s.limited_by_range = true;
  if (f >= r.fraction) f = r.fraction, s.limited_by_guard = true, s.limited_by_range = false;
  s.fraction = f;
  s.dt = std::min(f * s.t_s, s.guard_dt_max);
  s.predicted_error = m.error(f);
  return s;
}

}  // namespace granflow
