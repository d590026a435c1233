// Accuracy against the time step: the observed orders of a single collision's
// errors against the closed form (bench/collision_probe.hpp, the same probe
// bench_accuracy prints), and the time step the error models suggest
// (granflow/accuracy.hpp).
#include <gtest/gtest.h>

#include <cmath>
#include <limits>

#include "collision_probe.hpp"
#include "granflow/accuracy.hpp"
#include "granflow/scenefile.hpp"
#include "granflow/v1/scene.pb.h"
#include "scene_builders.hpp"

namespace granflow {
namespace {

struct Orders {
  double restitution, duration;
};

// Log-log slopes of the RMS errors over dt / t_c in [0.001, 0.01].
Orders fine_orders(const collision::Probe& p) {
  std::vector<double> x, e, t;
  for (double ratio : {0.01, 0.005, 0.002, 0.001}) {
    const collision::Errors r = collision::errors(p, ratio);
    x.push_back(ratio), e.push_back(r.restitution_rms), t.push_back(r.duration_rms);
  }
  return {collision::log_log_slope(x, e), collision::log_log_slope(x, t)};
}

// Damped, the scheme is first order in both. The step loop evaluates the
// damping force m_eff gamma_n v at the half-kicked velocity, half a step old:
// on one contact that is the recurrence with the backward difference (x_n -
// x_{n-1}) / dt for the velocity (docs/stability.md), whose roots have the
// product 1 - 2 zeta omega0 dt instead of exp(-2 zeta omega0 dt), so the decay
// per unit time is too strong by a relative zeta omega0 dt: ln e is off by
// ln(e) zeta omega0 dt, first order. And the damping force jumps by m_eff
// gamma_n v where the contact opens and closes, inside a step, which the step
// holding the jump gets wrong by up to a step: first order again. Measured
// (bench_accuracy): 1.01 and 1.09 at the paper's zeta = 0.0101, 1.00 and 1.01
// at zeta = 0.1. The bounds [0.9, 1.2] leave the measured slopes room and
// fail for a second-order scheme (slope 2) or a zeroth-order error.
// (The measured slopes: bench_accuracy's table of orders against zeta.)
TEST(CollisionOrder, DampedRestitutionAndDurationAreFirstOrder) {
  collision::Probe paper;  // small-small at k_n = 2e5, gamma_n = 50: zeta = 0.0101
  ASSERT_NEAR(collision::zeta(paper), 0.0101, 1e-4);
  const Orders o = fine_orders(paper);
  EXPECT_GE(o.restitution, 0.9);
  EXPECT_LE(o.restitution, 1.2);
  EXPECT_GE(o.duration, 0.9);
  EXPECT_LE(o.duration, 1.2);

  collision::Probe p = paper;
  p.gamma_n = 2.0 * 0.1 * collision::omega0(p);  // zeta = 0.1, e = 0.73
  const Orders o2 = fine_orders(p);
  EXPECT_NEAR(o2.restitution, 1.0, 0.1);
  EXPECT_NEAR(o2.duration, 1.0, 0.1);
}

// Undamped, the first-order terms vanish and velocity Verlet's own order
// shows: second, from the force's kink at zero overlap inside a step (the
// scheme's local error is O(dt^3) where the force is smooth, O(dt^2) in the
// step holding the kink, and a contact has two). Measured 2.000 and 2.000.
TEST(CollisionOrder, UndampedOrdersAreVelocityVerlets) {
  collision::Probe p;
  p.gamma_n = 0.0;
  const Orders o = fine_orders(p);
  EXPECT_NEAR(o.restitution, 2.0, 0.15);
  EXPECT_NEAR(o.duration, 2.0, 0.15);
}

// The stored collision models reproduce the probe's measured errors at
// dt / t_s = 0.01 and 0.1 (the paper's step is 0.08) within a factor 1.5 (the
// two-term fit's worst point over the ladder is 0.8 of the measured, at
// dt / t_s = 0.2): constants that no longer describe the integrator fail here.
TEST(ErrorModels, CollisionModelsMatchTheProbe) {
  collision::Probe p;
  const double t_c = collision::duration(p);
  const double t_s = stability_time_scale(collision::omega0(p), collision::zeta(p));
  for (double f : {0.01, 0.1}) {
    const collision::Errors e = collision::errors(p, f * t_s / t_c);
    const double me = error_model("restitution").error(f),
                 mt = error_model("contact_duration").error(f);
    EXPECT_GT(me / e.restitution_rms, 1 / 1.5) << "f = " << f;
    EXPECT_LT(me / e.restitution_rms, 1.5) << "f = " << f;
    EXPECT_GT(mt / e.duration_rms, 1 / 1.5) << "f = " << f;
    EXPECT_LT(mt / e.duration_rms, 1.5) << "f = " << f;
  }
}

Scene channel(double fraction = 0.1) {
  PresetOptions o;
  o.depth = 3;
  Scene s = scene_from_proto(preset_scene("no-insert", o));
  s.run.time_step_fraction = fraction;
  return s;
}

// guard_time_scales places one grain per species instead of the fills; the
// guard's pairs must be those of the whole scene.
TEST(GuardTimeScales, EqualTheAssembledScenes) {
  Scene s = testing::empty_scene();
  s.species = {{"large", 1.0, 1.0}, {"small", 0.5, 2.0}};
  s.walls = {{"floor", Vec3(0, -10, 0), Vec3(0, 1, 0)}};
  RandomFill f;
  f.lo = Vec3(-5, -5, -5), f.hi = Vec3(5, 5, 5);
  f.counts = {{"large", 40}, {"small", 60}};
  s.fills = {f};
  const TimeStepReport whole = Simulation(s).time_step_report();
  const TimeStepReport probe = guard_time_scales(s);
  ASSERT_EQ(whole.pairs.size(), probe.pairs.size());
  EXPECT_EQ(whole.shortest, probe.shortest);
  for (std::size_t k = 0; k < whole.pairs.size(); ++k) {
    EXPECT_EQ(whole.pairs[k].a, probe.pairs[k].a);
    EXPECT_EQ(whole.pairs[k].b, probe.pairs[k].b);
    EXPECT_DOUBLE_EQ(whole.pairs[k].t_limit, probe.pairs[k].t_limit);
    EXPECT_DOUBLE_EQ(whole.pairs[k].m_eff, probe.pairs[k].m_eff);
  }
  EXPECT_DOUBLE_EQ(whole.dt_max(), probe.dt_max());
  // The paper's channel: small-small, t_s = 1.258e-3 (guard.hpp).
  const TimeStepReport c = guard_time_scales(channel());
  EXPECT_EQ(c.pairs[c.shortest].a + "-" + c.pairs[c.shortest].b, "small-small");
  EXPECT_NEAR(c.pairs[c.shortest].t_limit, 1.258e-3, 1e-6);
}

// For every quantity and accuracies from its tightest to 1: the step never
// exceeds the guard's limit, never falls as the accuracy loosens, and its
// predicted error is within the accuracy asked.
TEST(SuggestTimeStep, WithinTheGuardMonotoneAndWithinTheAccuracy) {
  for (double fraction : {0.1, 0.03}) {
    const Scene s = channel(fraction);
    for (const ErrorModel& m : error_models()) {
      double previous = 0.0;
      for (double a = m.tightest(); a <= 1.0; a *= 1.5) {
        const TimeStepSuggestion g = suggest_time_step(s, m.quantity, a);
        EXPECT_LE(g.dt, g.guard_dt_max) << m.quantity << " accuracy " << a;
        EXPECT_GE(g.dt, previous) << m.quantity << " accuracy " << a;
        EXPECT_LE(g.predicted_error, a * (1 + 1e-9)) << m.quantity << " accuracy " << a;
        EXPECT_NEAR(g.dt, g.fraction * g.t_s, 1e-12 * g.dt);
        EXPECT_LE(g.fraction, std::min(fraction, m.f_max) * (1 + 1e-12));
        previous = g.dt;
      }
      // Loose enough, the guard (or the measured range, if it ends below the
      // guard's fraction) sets the step.
      const TimeStepSuggestion loose = suggest_time_step(s, m.quantity, 1.0);
      EXPECT_TRUE(loose.limited_by_guard || loose.limited_by_range) << m.quantity;
    }
  }
  // A tight restitution error is the accuracy's to set, below the guard.
  const TimeStepSuggestion tight = suggest_time_step(channel(), "restitution", 1e-4);
  EXPECT_FALSE(tight.limited_by_guard);
  EXPECT_NEAR(tight.predicted_error, 1e-4, 1e-9);
  EXPECT_LT(tight.dt, tight.guard_dt_max);
}

void expect_refused(const Scene& s, std::string_view quantity, double accuracy,
                    const std::string& field) {
  try {
    suggest_time_step(s, quantity, accuracy);
    ADD_FAILURE() << quantity << " " << accuracy << " was not refused";
  } catch (const SceneError& e) {
    EXPECT_EQ(e.field(), field) << e.what();
  }
}

TEST(SuggestTimeStep, RefusesBadInputNamingTheField) {
  const Scene s = channel();
  const double inf = std::numeric_limits<double>::infinity();
  for (double a : {0.0, -0.01, std::nan(""), inf, -inf})
    expect_refused(s, "restitution", a, "accuracy");
  expect_refused(s, "no-such-quantity", 0.01, "quantity");
  for (const ErrorModel& m : error_models())
    expect_refused(s, m.quantity, 0.5 * m.tightest(), "accuracy");
  Scene bad = s;
  bad.run.time_step_fraction = 2.0;
  expect_refused(bad, "restitution", 0.01, "run.time_step_fraction");
}

}  // namespace
}  // namespace granflow
