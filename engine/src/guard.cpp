#include "granflow/guard.hpp"

#include <cmath>
#include <cstdio>
#include <numbers>

#include "granflow/scene.hpp"

namespace granflow {

double TimeStepReport::stable_dt_max() const {
  return pairs.empty() ? 0.0 : 2.0 / std::numbers::pi * pairs[shortest].t_limit;
}

void enforce_time_step(const TimeStepReport& r) {
  // A time scale that is not a finite number > 0 (parameters whose products
  // overflow, or underflow to nothing) admits no step: NaN compares false
  // with everything, so it is refused here by name, not by a comparison.
  for (const PairTiming& p : r.pairs)
    if (!(std::isfinite(p.t_limit) && p.t_limit > 0.0)) {
      char msg[640];
      std::snprintf(msg, sizeof msg,
                    "the stability time scale of %s-%s contacts is %g (m_eff = %.4g): the contact "
                    "parameters or the grain sizes are out of the range where a time step can be "
                    "set; no step is stable",
                    p.a.c_str(), p.b.c_str(), p.t_limit, p.m_eff);
      throw SceneError("run.time_step", msg);
    }
  if (r.pairs.empty() || r.dt <= r.dt_max()) return;
  const PairTiming& p = r.pairs[r.shortest];
  char msg[640];
  std::snprintf(msg, sizeof msg,
                "time step %.4g exceeds the guard's limit %.4g = time_step_fraction %.3g x the "
                "stability time scale %.4g of %s-%s contacts (m_eff = %.4g; the undamped contact "
                "duration shortened by the damping; velocity Verlet is unstable above 2/pi of "
                "it, %.4g); use at most %.4g, or soften the contact",
                r.dt, r.dt_max(), r.fraction, p.t_limit, p.a.c_str(), p.b.c_str(), p.m_eff,
                r.stable_dt_max(), r.dt_max());
  throw SceneError("run.time_step", msg);
}

}  // namespace granflow
