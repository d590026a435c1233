// The stability map's closed form (issue 7, part 3) and the run-time health
// check (part 4): an unstable step, an overlap past its bound and a state
// that is not finite each stop the run with a HealthError naming the step and
// the grains; the energy check counts the periodic wrap's work.
#include <gtest/gtest.h>

#include <cmath>
#include <limits>
#include <string>
#include <vector>

#include "scene_builders.hpp"
#include "stability_checks.hpp"
#include "stability_probe.hpp"

namespace granflow {
namespace {

using testing::at;
using testing::grain;
using testing::linear;
using testing::sphere_mass;
using testing::stable_limit;
using testing::time_scale;
using testing::wrap_work;

constexpr double kPi = std::numbers::pi;

// ---- the stability map's closed form ----------------------------------------

// bench_stability_map measures, with the engine, the largest stable dt /
// t_c0 of a grain resting on a floor against the damping ratio. The undamped
// limit is the classic omega0 dt = 2, dt / t_c0 = 2 / pi; at critical damping
// the closed form (contact/law.hpp) gives 2 (sqrt(2) - 1) / pi = 0.2637. The
// bisection (14 halvings of [1e-3, 0.7]: 4e-5) and the growth test (a factor
// 2 over 4000 steps, which a step 1e-3 above the limit exceeds by far) find
// each within 1%.
TEST(StabilityMap, UndampedLimitIsTwoOverPiAndCriticalDampingShrinksIt) {
  stability::Probe p;
  p.steps = 4000;
  p.zeta = 0.0;
  const stability::Limit undamped = stability::largest_stable_ratio(p, 14);
  EXPECT_FALSE(undamped.ceiling_stable);
  EXPECT_NEAR(undamped.ratio / (2.0 / kPi), 1.0, 0.01) << undamped.ratio;
  p.zeta = 1.0;
  const stability::Limit critical = stability::largest_stable_ratio(p, 14);
  EXPECT_NEAR(critical.ratio / (2.0 * (std::sqrt(2.0) - 1.0) / kPi), 1.0, 0.01) << critical.ratio;
  // The probe itself: a step 5% below the limit is stable, 5% above is not.
  p.zeta = 0.0;
  EXPECT_TRUE(stability::stable(p, 0.95 * 2.0 / kPi));
  EXPECT_FALSE(stability::stable(p, 1.05 * 2.0 / kPi));
}

// ---- the run-time health check ----------------------------------------------

// Each quantity trips on a real run gone bad, with the step, the grains and
// the value in the diagnostic; a healthy run of the same scene passes.
Scene resting_pair(double dt, double fraction) {
  Scene s = testing::empty_scene();
  s.gravity = Vec3(0, -1, 0);
  s.walls = {{"floor", Vec3(0, -5, 0), Vec3(0, 1, 0)}};
  s.contacts.default_law = linear(2e5, 50.0, 0.5);
  s.grains = {grain(Vec3(0, -4.5, 0), Vec3::Zero()), grain(Vec3(0, -3.5, 0), Vec3::Zero())};
  s.run.time_step = dt;
  s.run.time_step_fraction = fraction;
  return s;
}

TEST(Health, UnstableStepTripsTheEnergyOrOverlapCheckNamingStepAndGrains) {
  const double m = sphere_mass(1.0);
  const double limit = stable_limit(2e5, 50.0, m / 2.0);
  // Healthy at the guard's step: 2000 steps, 20 checks.
  Simulation ok(resting_pair(0.1 * time_scale(2e5, 50.0, m / 2.0), 0.1));
  EXPECT_NO_THROW(ok.advance(2000));
  EXPECT_EQ(ok.health().checks(), 20);
  // 10% above the pair's limit: the stack's contact oscillation grows by a
  // factor per step, and a check stops the run within a few hundred steps.
  Simulation bad(resting_pair(1.1 * limit, 1.0));
  try {
    bad.advance(5000);
    FAIL() << "the unstable run was not stopped";
  } catch (const HealthError& e) {
    const HealthDiagnostic& d = e.diagnostic();
    EXPECT_TRUE(d.quantity == HealthQuantity::energy || d.quantity == HealthQuantity::overlap ||
                d.quantity == HealthQuantity::non_finite);
    EXPECT_EQ(d.step % 100, 0);
    EXPECT_GE(d.last_good_step, 0);
    EXPECT_LT(d.last_good_step, d.step);
    EXPECT_LT(d.step, 1000) << e.what();
    EXPECT_GT(d.value, d.bound) << e.what();
    ASSERT_FALSE(d.grains.empty());
    for (std::int64_t id : d.grains) EXPECT_TRUE(id == 0 || id == 1) << e.what();
    const std::string what = e.what();
    EXPECT_NE(what.find("at step " + std::to_string(d.step)), std::string::npos) << what;
    EXPECT_NE(what.find("stability limit"), std::string::npos) << what;
  }
}

// Overlap: grains placed overlapping by 30% of a diameter. The pair is pushed
// apart at once, but the first check (step 1 here) sees the overlap and names
// the pair. With the bound raised to 0.5 the same run passes that check.
TEST(Health, OverlapPastTheBoundNamesThePair) {
  Scene s = testing::empty_scene();
  s.contacts.default_law = linear(2e5, 50.0, 0.0);
  s.grains = {grain(Vec3(0, 0, 0), Vec3::Zero()), grain(Vec3(0.7, 0, 0), Vec3::Zero()),
              grain(Vec3(5, 0, 0), Vec3::Zero())};
  s.run.time_step = 1e-5;
  s.run.health.check_interval = 1;
  {
    Simulation sim(s);
    try {
      sim.step();
      FAIL() << "an overlap of 0.3 d passed the check";
    } catch (const HealthError& e) {
      const HealthDiagnostic& d = e.diagnostic();
      EXPECT_EQ(d.quantity, HealthQuantity::overlap);
      EXPECT_EQ(d.step, 1);
      EXPECT_NEAR(d.value, 0.3, 0.01);
      EXPECT_EQ(d.bound, 0.2);
      std::vector<std::int64_t> pair = d.grains;
      std::sort(pair.begin(), pair.end());
      EXPECT_EQ(pair, (std::vector<std::int64_t>{0, 1}));
      EXPECT_NE(std::string(e.what()).find("grains "), std::string::npos) << e.what();
      EXPECT_NE(std::string(e.what()).find("run.health.max_overlap = 0.2"), std::string::npos)
          << e.what();
    }
  }
  s.run.health.max_overlap = 0.5;
  Simulation sim(s);
  EXPECT_NO_THROW(sim.step());
}

// Non-finite: two grains squeezed between a floor and a roof 1.99 d_p apart
// at 1.5 times the integrator's limit, checked only every 1200 steps: their
// contacts cannot open, the oscillation grows by a factor of about 7 per step
// and overflows to infinity and NaN within some 400 steps. The neighbour
// search must not hang on grains at infinity (the run would never reach the
// check), and the check names both grains.
TEST(Health, NonFiniteStateNamesTheGrains) {
  Scene s = resting_pair(1.0, 1.0);
  s.walls.push_back({"roof", Vec3(0, -3.01, 0), Vec3(0, -1, 0)});
  const double m = sphere_mass(1.0);
  s.run.time_step = 1.5 * stable_limit(2e5, 50.0, m / 2.0);
  s.run.health.check_interval = 1200;
  Simulation sim(s);
  try {
    sim.advance(5000);
    FAIL() << "the run did not go bad";
  } catch (const HealthError& e) {
    const HealthDiagnostic& d = e.diagnostic();
    EXPECT_EQ(d.quantity, HealthQuantity::non_finite) << e.what();
    EXPECT_EQ(d.step, 1200);
    EXPECT_EQ(d.last_good_step, -1);
    EXPECT_EQ(d.value, 2.0);
    std::vector<std::int64_t> ids = d.grains;
    std::sort(ids.begin(), ids.end());
    EXPECT_EQ(ids, (std::vector<std::int64_t>{0, 1}));
    EXPECT_NE(std::string(e.what()).find("2 grains have a state that is NaN or infinite"),
              std::string::npos)
        << e.what();
  }
}

// Energy: the definition accounts for the wrap. A grain falls freely through a
// box periodic along gravity (height 10): every wrap adds m g 10 of potential
// energy, and the check, which subtracts it, passes through 20 wraps. The
// same fall with an energy kick the world cannot explain (the grain's speed
// doubled by hand between checks, as a broken integrator might) trips it.
TEST(Health, EnergyCheckCountsTheWrapAndCatchesAGain) {
  Scene s = testing::empty_scene();
  s.box.lo = Vec3(0, 0, 0), s.box.hi = Vec3(4, 10, 4);
  s.box.periodic = {true, true, true};
  s.gravity = Vec3(0, -1, 0);
  s.grains = {grain(Vec3(2, 5, 2), Vec3::Zero())};
  s.run.time_step = 3e-4;  // under the guard's limit for a pair of these grains
  s.run.health.check_interval = 10;
  {
    Simulation sim(s);
    // v grows to 20 in 20 time units, the fall is 200 = 20 wraps.
    EXPECT_NO_THROW(sim.advance(static_cast<long>(20.0 / 3e-4) / 10 * 10));  // ends at a check
    EXPECT_GE(sim.neighbor_search().wrap_counts()[1][0], 19);
    EXPECT_NEAR(sim.health().wrap_work(),
                sphere_mass(1.0) * 10.0 * sim.neighbor_search().wrap_counts()[1][0], 1e-9);
  }
  Simulation sim(s);
  sim.advance(static_cast<long>(5.0 / 3e-4) / 10 * 10);  // v = 5, at a check
  sim.grains().vy[0] *= 2.0;                             // kinetic energy x 4 with no input
  try {
    sim.advance(10);
    FAIL() << "the energy gain passed the check";
  } catch (const HealthError& e) {
    EXPECT_EQ(e.diagnostic().quantity, HealthQuantity::energy);
    EXPECT_NEAR(e.diagnostic().value, 4.0, 0.05);  // M now / (M - G) = 4 KE / KE
    EXPECT_EQ(e.diagnostic().grains, (std::vector<std::int64_t>{0}));
    EXPECT_NE(std::string(e.what()).find("run.health.energy_growth = 2"), std::string::npos)
        << e.what();
  }
}

}  // namespace
}  // namespace granflow
