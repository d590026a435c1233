// Stability on stiff and extreme cases (issue 7, part 2), the stability map's
// closed form (part 3), and the run-time health check (part 4).
//
// Every case runs at the guard's own step (dt_max = time_step_fraction 0.1 x
// the stability time scale t_s of the stiffest pair) and asserts, at every
// sample of watch():
// - no NaN or infinity in any position, velocity or angular velocity;
// - no energy growth without input: E(t) <= E(0) + W(t) + 0.1 M(t) + 1e-9 |E|
//   with E = kinetic + elastic + potential, M = kinetic + elastic, and W the
//   potential energy the periodic wrap added (a grain carried by +L along
//   gravity gains m |g| L). The slack: velocity Verlet conserves a shadow
//   energy H with E - H = (dt^2 / 8) |M^(-1/2) K x|^2 <= (omega dt)^2 / 4 x El
//   while a linear contact lasts, and a contact that opens or closes within a
//   step errs by the same order in the energy it hands back (an undamped
//   collision at the guard's step returns 1.002 of its energy); damping and
//   friction only take energy out. At the guard's step omega0 dt <= 0.1 pi
//   for a binary contact, (omega0 dt)^2 / 4 = 0.025: 0.1 M leaves a factor 4
//   for a packing's faster modes and errors of several collisions adding up.
//   An instability grows without bound instead, past any such slack;
// - the largest overlap below the fraction of the smaller diameter each case
//   states, with the estimate it comes from;
// - no grain lost: the count and the ids 0..n-1 are kept, every grain stays
//   where the case's walls keep it;
// and the guard: its limit is the closed form 0.1 t_s of the stiffest pair,
// t_s = (pi / omega0) / (sqrt(1 + zeta^2) + zeta), it refuses a step just
// above it naming run.time_step and the pair, and a step 2% above the
// integrator's stability limit (2 / pi) t_s of a pair the case holds in
// lasting contact, forced past the guard (time_step_fraction 1), makes the run
// go bad, which the health check stops with a HealthError (so the refused
// step really is one the integrator cannot take).
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <functional>
#include <limits>
#include <numeric>
#include <random>
#include <string>
#include <vector>

#include "granflow/channel.hpp"
#include "granflow/channel_geometry.hpp"
#include "stability_checks.hpp"
#include "scene_builders.hpp"

namespace granflow {
namespace {

using testing::at;
using testing::linear;
using testing::stable_limit;
using testing::time_scale;
using testing::wrap_work;
using testing::Watch;
using testing::Record;
using testing::watch;
using testing::expect_guard_protects;
using testing::lattice;
using testing::grain;
using testing::sphere_mass;

constexpr double kPi = std::numbers::pi;

// ---- k_n = 1e8 -------------------------------------------------------------

// A pile of 36 grains (d = 1) falling about 4 d_p onto a floor, periodic in x
// and z, with k_n = 1e8 (500 times Silbert's) at the guard's step: omega0 =
// 1.95e4 for a pair, dt = 1.6e-5. Impacts at v <= sqrt(2 g 5) = 3.2 press a
// pair by at most v sqrt(m_eff / k_n) = 1.6e-4 d_p and a grain on the floor by
// 2.3e-4: the bound 1% leaves a factor 40 for grains hit from above.
Scene stiff_pile(double k_n) {
  Scene s;
  s.box.lo = Vec3(0, 0, 0);
  s.box.hi = Vec3(4, 8, 4);
  s.box.periodic = {true, false, true};
  s.species = {{"grain", 1.0, 1.0}};
  s.walls = {{"floor", Vec3(0, 0, 0), Vec3(0, 1, 0)}};
  s.contacts.default_law = linear(k_n, 50.0, 0.5);
  s.grains = lattice(Vec3(0.6, 0.6, 0.6), Vec3(3.4, 4.6, 3.4), 4.0 / 3.0, 1.0, 1, 0.1);
  return s;
}

TEST(Stability, StiffContactsAtTheGuardsStep) {
  Scene s = stiff_pile(1e8);
  const double m_eff = sphere_mass(1.0) / 2.0;
  const double t_s = time_scale(1e8, 50.0, m_eff);
  s.run.time_step = 0.1 * t_s;
  Simulation sim(s);
  ASSERT_NEAR(sim.dt() / 1.6e-5, 1.0, 0.01);
  Watch w;
  w.max_overlap = 0.01;
  w.every = 50;
  w.inside = [](const Grains& g, std::size_t i) { return g.y[i] > 0.0; };
  const Record r = watch(sim, static_cast<long>(2.5 / sim.dt()), w);
  EXPECT_GT(r.max_overlap, 1e-5) << "the grains should have landed";
  expect_guard_protects(s, t_s, "grain-grain", stable_limit(1e8, 50.0, m_eff), 200000);
}

// ---- restitution near 0 and near 1, damping past critical -------------------

struct ImpactResult {
  std::vector<double> t, overlap;  // per step while in contact or after
  double restitution = 0.0;
  double max_overlap = 0.0;
  double dt = 0.0;
};

// A grain (d = 1) hits a floor at v0 along -y, no gravity, at the guard's
// step (dt_max, set by the scene's stiffest pair); steps until it has left
// (or `steps` pass), sampling the overlap every step.
ImpactResult wall_impact(const LinearSpringDashpot& law, double v0, long steps,
                         double* wall_t_s = nullptr, double dt_scale = 1.0) {
  Scene s = testing::empty_scene();
  s.walls = {{"floor", Vec3(0, -5, 0), Vec3(0, 1, 0)}};
  s.contacts.default_law = law;
  s.grains = {grain(Vec3(0, -4.5, 0), Vec3(0, -v0, 0))};  // touching at t = 0
  s.run.time_step = 1e-7;
  const TimeStepReport probe = Simulation(s).time_step_report();
  if (wall_t_s) *wall_t_s = probe.pairs.back().t_limit;  // grain-wall, the last pair listed
  s.run.time_step = dt_scale * probe.dt_max();
  Simulation sim(s);
  ImpactResult out;
  out.dt = sim.dt();
  bool left = false;
  for (long k = 0; k < steps && !left; ++k) {
    sim.step();
    const double overlap = 0.5 - (sim.grains().y[0] + 5.0);
    out.t.push_back(sim.time());
    out.overlap.push_back(overlap);
    out.max_overlap = std::max(out.max_overlap, overlap);
    left = overlap < 0.0;
  }
  out.restitution = sim.grains().vy[0] / v0;
  return out;
}

// Restitution e and contact time t_c given (each pair gets k = m_eff (omega^2
// + beta^2), gamma_n = 2 beta, beta = -ln(e) / t_c, omega = pi / t_c): e =
// 0.01 is zeta = 0.826 (t_s = 0.471 pi / omega0), e = 0.99 is zeta = 0.0032.
// At the guard's step the grain leaves with the closed-form e up to the error
// of the step in which the contact opens and closes, where the damping force
// jumps by m gamma_n v: at most gamma_n dt (v0 + e v0) in the speed, and
// (omega0 dt)^2 / 4 from the shadow energy: |e_meas - e| <= gamma_n dt (1 + e)
// + (omega0 dt)^2 / 4 (0.28 for e = 0.01: a step of t_s / 10 resolves a
// contact that strongly damped only to that; 0.026 for e = 0.99). The peak
// overlap is (v0 / omega) e^(-beta t*) sin(omega t*), t* = atan(omega / beta)
// / omega, sampled every step: within 1 - cos(omega0 dt) of it, plus the
// integrator's O(dt) error of the damping, bounded the same way.
TEST(Stability, RestitutionNearZeroAndNearOne) {
  for (const double e : {0.01, 0.99}) {
    SCOPED_TRACE("e = " + std::to_string(e));
    const double t_c = 0.01, v0 = 2.0, m = sphere_mass(1.0);
    LinearSpringDashpot law;
    law.restitution = e, law.contact_time = t_c, law.mu = 0.0;
    const double omega = kPi / t_c, beta = -std::log(e) / t_c;
    const double omega0 = std::hypot(omega, beta), gamma_n = 2.0 * beta;
    double t_s = 0.0;
    const ImpactResult r = wall_impact(law, v0, 100000, &t_s);
    EXPECT_NEAR(t_s / time_scale(m * omega0 * omega0, gamma_n, m), 1.0, 1e-12);
    const double dt = r.dt;
    EXPECT_NEAR(dt / (0.1 * t_s), 1.0, 1e-12) << "e and t_c given: every pair has the same t_s";
    const double bound = gamma_n * dt * (1.0 + e) + std::pow(omega0 * dt, 2) / 4.0;
    EXPECT_NEAR(r.restitution, e, bound);
    EXPECT_LE(r.restitution, 1.0 + std::pow(omega0 * dt, 2) / 4.0) << "energy grew in the impact";
    const double ts = std::atan(omega / beta) / omega;
    const double peak = v0 / omega * std::exp(-beta * ts) * std::sin(omega * ts);
    EXPECT_NEAR(r.max_overlap / peak, 1.0, 1.0 - std::cos(omega0 * dt) + bound);
    EXPECT_LT(r.max_overlap, 0.01) << "v0 / omega0 = " << v0 / omega0;
    EXPECT_GT(r.overlap.back(), -0.5) << "left the wall by more than a step";
    // The guard with this law: two grains stacked on a floor under gravity
    // (lasting contacts), forced 2% above the integrator's limit (2 / pi)
    // t_s: the same for every pair, since each gets e and t_c.
    Scene stack = testing::empty_scene();
    stack.gravity = Vec3(0, -1, 0);
    stack.walls = {{"floor", Vec3(0, -5, 0), Vec3(0, 1, 0)}};
    stack.contacts.default_law = law;
    stack.grains = {grain(Vec3(0, -4.5, 0), Vec3::Zero()), grain(Vec3(0, -3.5, 0), Vec3::Zero())};
    expect_guard_protects(stack, t_s, "", 2.0 / kPi * t_s, 20000);
  }
}

// Past critical damping (zeta = 2, 10; k_n and gamma_n given): the contact
// never ends by itself. In the overdamped oscillator delta'' + 2 zeta omega0
// delta' + omega0^2 delta = 0 with delta(0) = 0, delta'(0) = v0, delta(t) = v0
// (e^{s1 t} - e^{s2 t}) / (s1 - s2), s1,2 = omega0 (-zeta +- sqrt(zeta^2 -
// 1)): the grain sinks in, then creeps back, its overlap decaying to zero. The
// guard's step is 0.1 t_s of the scene's stiffest pair (grain-grain, m / 2),
// t_s = (pi / omega0) / (sqrt(1 + zeta^2) + zeta): the old guard, which
// measured steps against the undamped duration whatever the damping,
// admitted 0.1 pi / omega0, which at zeta = 10 is 3.1 times the integrator's
// limit. The step loop takes the damping force at the half-kicked velocity
// v(t - dt/2) = v - (dt/2) a: to first order the damped equation with the
// mass raised by m gamma_n dt / 2, a relative error of about gamma_n dt / 4
// = zeta omega0 dt / 2 in the trajectory (omega0 dt = 0.070 and 0.016 here,
// zeta omega0 dt = 0.14 and 0.16). The departure from the closed form must
// stay below zeta omega0 dt of the peak, and halve with the step (first
// order: within 0.4 to 0.6 at dt / 2).
TEST(Stability, DampingPastCriticalFollowsTheOverdampedClosedForm) {
  for (const double zeta : {2.0, 10.0}) {
    SCOPED_TRACE("zeta = " + std::to_string(zeta));
    const double k = 2e5, m = sphere_mass(1.0), v0 = 1.0;
    const double w = std::sqrt(k / m), gamma_n = 2.0 * zeta * w;
    const double root = std::sqrt(zeta * zeta - 1.0);
    const double s1 = w * (-zeta + root), s2 = w * (-zeta - root);
    auto closed = [&](double t) { return v0 * (std::exp(s1 * t) - std::exp(s2 * t)) / (s1 - s2); };
    double departure[2] = {0.0, 0.0}, dt[2] = {0.0, 0.0}, peak = 0.0;
    for (int half = 0; half < 2; ++half) {
      const ImpactResult r = wall_impact(linear(k, gamma_n, 0.0), v0, 20000 << half, nullptr,
                                         half ? 0.5 : 1.0);
      dt[half] = r.dt;
      for (std::size_t j = 0; j < r.t.size(); ++j) {
        peak = std::max(peak, closed(r.t[j]));
        departure[half] = std::max(departure[half], std::abs(r.overlap[j] - closed(r.t[j])));
      }
      EXPECT_EQ(r.t.size(), static_cast<std::size_t>(20000 << half)) << "the grain left the wall";
      EXPECT_LT(r.overlap.back(), 0.02 * peak) << "it creeps back towards zero overlap";
      EXPECT_GT(r.overlap.back(), 0.0);
    }
    EXPECT_NEAR(dt[0] / (0.1 * time_scale(k, gamma_n, m / 2.0)), 1.0, 1e-12);
    EXPECT_LT(departure[0] / peak, zeta * w * dt[0]);
    EXPECT_NEAR(departure[1] / departure[0], 0.5, 0.1) << "first order in dt";
    // The old guard's step, 0.1 pi / omega0: refused now, and unstable.
    Scene s = testing::empty_scene();
    s.gravity = Vec3(0, -1, 0);
    s.walls = {{"floor", Vec3(0, -5, 0), Vec3(0, 1, 0)}};
    s.contacts.default_law = linear(k, gamma_n, 0.0);
    s.grains = {grain(Vec3(0, -4.5, 0), Vec3::Zero())};  // resting on the floor
    // The scene's stiffest pair is grain-grain (m_eff = m / 2); the floor
    // holds the grain, so the forced step is 2% above the floor's limit.
    expect_guard_protects(s, time_scale(k, gamma_n, m / 2.0), "grain-grain",
                          stable_limit(k, gamma_n, m), 20000);
    if (zeta == 10.0) {
      s.run.time_step = 0.1 * kPi / std::sqrt(k / (m / 2.0));  // the old guard's limit
      s.run.time_step_fraction = 0.1;
      EXPECT_THROW(Simulation{s}, SceneError);
      EXPECT_GT(s.run.time_step, 2.0 * stable_limit(k, gamma_n, m / 2.0));
    }
  }
}

// ---- size ratio 10 ----------------------------------------------------------

// A grain of d = 1 dropped 0.02 onto a floor covered with 144 grains of d =
// 0.1 (a 12 x 12 square layer) in a 1.2 x 1.2 box of walls, mass ratio 1000,
// Silbert's k_n = 2e5: the guard's stiffest pair is small-small (m_eff =
// 2.6e-4, dt = 1.1e-5). The large grain (v = 0.2) lands on about four small
// ones, each squeezed between it and the floor by springs in series: the
// overlap per contact is about v sqrt(m_L / (4 k_n / 2)) / 2 = 1.1e-4, 1.1e-3
// of the small diameter, and the large grain's weight alone presses each by
// m_L g / (4 k_n) = 6.5e-7: the bound 2% of d = 0.1 leaves a factor 18.
TEST(Stability, SizeRatioTen) {
  Scene s;
  s.box.lo = Vec3(0, 0, 0);
  s.box.hi = Vec3(1.2, 3, 1.2);
  s.species = {{"large", 1.0, 1.0}, {"small", 0.1, 1.0}};
  s.walls = {{"left", Vec3(0, 0, 0), Vec3(1, 0, 0)},   {"right", Vec3(1.2, 0, 0), Vec3(-1, 0, 0)},
             {"back", Vec3(0, 0, 0), Vec3(0, 0, 1)},   {"front", Vec3(0, 0, 1.2), Vec3(0, 0, -1)},
             {"floor", Vec3(0, 0, 0), Vec3(0, 1, 0)}};
  s.contacts.default_law = linear(2e5, 50.0, 0.5);
  for (int i = 0; i < 12; ++i)
    for (int k = 0; k < 12; ++k) {
      ExplicitGrain g = grain(Vec3(0.05 + 0.1 * i, 0.05, 0.05 + 0.1 * k), Vec3::Zero(), 0.1);
      g.species = "small";
      s.grains.push_back(g);
    }
  ExplicitGrain big = grain(Vec3(0.6, 0.1 + 0.5 + 0.02, 0.6), Vec3::Zero(), 1.0);
  big.species = "large";
  s.grains.push_back(big);
  const double m_small = sphere_mass(0.1);
  const double t_s = time_scale(2e5, 50.0, m_small / 2.0);
  s.run.time_step = 0.1 * t_s;
  Simulation sim(s);
  ASSERT_EQ(sim.time_step_report().pairs[sim.time_step_report().shortest].a, "small");
  Watch w;
  w.max_overlap = 0.02;
  w.every = 100;
  w.inside = [](const Grains& g, std::size_t i) {
    return g.x[i] > 0 && g.x[i] < 1.2 && g.z[i] > 0 && g.z[i] < 1.2 && g.y[i] > 0;
  };
  // The large grain lands on the small ones and bounces on them (their
  // damping, m_eff gamma_n v with m_eff ~ m_small, hardly slows a grain 1000
  // times heavier), never pushing through: it sits in the hollow between four
  // small grains (centres 0.05 from its axis in x and z), so its centre rests
  // at 0.05 + sqrt(0.55^2 - 2 x 0.05^2) = 0.59545 less the overlaps; it must
  // stay above that less two overlaps of the bound.
  double lowest = 1.0;
  w.observe = [&](const Simulation& m) { lowest = std::min(lowest, m.grains().y[at(m, 144)]); };
  watch(sim, static_cast<long>(0.4 / sim.dt()), w);
  const double nest = 0.05 + std::sqrt(0.55 * 0.55 - 2.0 * 0.05 * 0.05);
  EXPECT_LT(lowest, nest + 1e-3) << "it should have landed";
  EXPECT_GT(lowest, nest - 2.0 * 0.02 * 0.1);
  expect_guard_protects(s, t_s, "small-small", stable_limit(2e5, 50.0, m_small), 40000);
}

// ---- head-on impacts at high speed ------------------------------------------

// Two grains (d = 1) meet head-on at v_rel = 100 sqrt(g d_p), and a grain
// hits a wall at 50: Silbert's k_n = 2e5 and gamma_n = 50 at the guard's step.
// The damped oscillator gives the peak overlap (v / omega) e^(-beta t*)
// sin(omega t*) = 0.111 d_p for the pair and 0.080 for the wall, and e =
// exp(-beta pi / omega); the step errs by the bounds of RestitutionNearZero...
// (here gamma_n dt (1 + e) + (omega0 dt)^2 / 4 = 0.057), the sampled peak by at
// most 1 - cos(omega0 dt). The grains neither pass through each other nor
// stick: they part at the closed-form speed.
TEST(Stability, HeadOnImpactsAtHighSpeed) {
  const double k = 2e5, gamma_n = 50.0;
  for (const bool wall : {false, true}) {
    SCOPED_TRACE(wall ? "grain-wall at 50" : "grain-grain at 100");
    const double v0 = wall ? 50.0 : 100.0;
    const double m_eff = wall ? sphere_mass(1.0) : sphere_mass(1.0) / 2.0;
    Scene s = testing::empty_scene(20.0);
    s.contacts.default_law = linear(k, gamma_n, 0.5);
    if (wall) {
      s.walls = {{"floor", Vec3(0, -5, 0), Vec3(0, 1, 0)}};
      s.grains = {grain(Vec3(0, -4.499, 0), Vec3(0, -v0, 0))};
    } else {
      s.grains = {grain(Vec3(-0.5005, 0, 0), Vec3(0.5 * v0, 0, 0)),
                  grain(Vec3(0.5005, 0, 0), Vec3(-0.5 * v0, 0, 0))};
    }
    // The guard's step for the scene's stiffest pair (grain-grain, m / 2).
    s.run.time_step = 0.1 * time_scale(k, gamma_n, sphere_mass(1.0) / 2.0);
    Simulation sim(s);
    auto overlap = [&](const Simulation& m) {
      return wall ? 0.5 - (m.grains().y[0] + 5.0)
                  : 1.0 - (m.grains().position(at(m, 1)) - m.grains().position(at(m, 0))).norm();
    };
    Watch w;
    w.max_overlap = 0.2;  // the health check's default bound; the peaks are 0.11 and 0.08
    w.every = 1;
    double peak = 0.0;
    bool touched = false;
    w.observe = [&](const Simulation& m) {
      peak = std::max(peak, overlap(m));
      touched = touched || overlap(m) > 0.0;
    };
    watch(sim, 200, w);
    EXPECT_LT(overlap(sim), 0.0) << "still in contact after 200 steps";
    ASSERT_TRUE(touched);
    const double w0 = std::sqrt(k / m_eff), beta = 0.5 * gamma_n,
                 omega = std::sqrt(w0 * w0 - beta * beta);
    const double ts = std::atan(omega / beta) / omega;
    const double expect_peak = v0 / omega * std::exp(-beta * ts) * std::sin(omega * ts);
    const double e = std::exp(-beta * kPi / omega);
    const double dt = sim.dt();
    const double bound = gamma_n * dt * (1.0 + e) + std::pow(w0 * dt, 2) / 4.0;
    EXPECT_NEAR(peak / expect_peak, 1.0, 1.0 - std::cos(w0 * dt) + bound);
    const double v_after = wall ? sim.grains().vy[0]
                                : sim.grains().vx[at(sim, 1)] - sim.grains().vx[at(sim, 0)];
    EXPECT_NEAR(v_after / v0, e, bound) << "closed-form e = " << e;
  }
  // The unstable step, 2% above the pair's limit, is refused; forced, a pair
  // at that speed goes straight through: the overlap check stops it.
  Scene s = testing::empty_scene(20.0);
  s.contacts.default_law = linear(k, gamma_n, 0.5);
  s.gravity = Vec3(0, -1, 0);
  s.walls = {{"floor", Vec3(0, -5, 0), Vec3(0, 1, 0)}};
  s.grains = {grain(Vec3(0, -4.5, 0), Vec3::Zero()), grain(Vec3(0, -3.5, 0), Vec3::Zero())};
  const double m = sphere_mass(1.0);
  expect_guard_protects(s, time_scale(k, gamma_n, m / 2.0), "grain-grain",
                        stable_limit(k, gamma_n, m / 2.0), 20000);
}

// ---- a dense packing under a large overburden ------------------------------

// Seven close-packed (111) layers of 12 grains (d = 1), ABC stacked, in a box
// periodic in x and z (3 x 2 sqrt(3)) on a floor: six of density 1 under a lid
// of density 500 (each lid grain 262, 83 times the six light grains under
// it), released from rest with every contact just touching. Static
// equilibrium in closed form: every grain of a layer carries the same load
// (the lattice's symmetry; the in-plane contacts stay unloaded), each sits on
// three below with the contact normals at cos(theta) = sqrt(2/3) from the
// vertical. The floor presses each bottom grain with the column's weight W0 =
// (6 m + M) g, an overlap W0 / k_n = 1.32e-3 d_p, the largest. Between layers
// L and L + 1 the upper grain sinks by W_{L+1} / (3 (k_n cos^2(theta) + k_t
// sin^2(theta))), W_{L+1} the weight above layer L per column: the sinking
// moves each contact along its normal (the spring k_n) and across it (the
// sticking tangential spring k_t = 2/7 k_n; f_t / f_n = (2/7) tan(theta) =
// 0.20 < mu = 0.5, so it sticks), a link of stiffness 16/7 k_n. So the lid
// sinks by W0 / k_n + sum_L W_{L+1} / (16/7 k_n) = 4.778e-3. Released at
// zero load, the floor overshoots to at most about twice the static overlap
// (a step load on a linear system; 1.78 measured): the bound 2.5 x 1.32e-3.
// gamma_n = 5000 overdamps the light contacts (zeta = 2.9 between light
// grains: the guard's step is a sixth of the undamped one's) and damps the
// lid's slow mode (omega ~ 14) within the run.
TEST(Stability, DensePackingUnderALargeOverburden) {
  const double k = 2e5, gamma_n = 5000.0, m = sphere_mass(1.0), heavy = 500.0;
  const double h = std::sqrt(2.0 / 3.0);  // layer spacing, d = 1
  Scene s;
  s.box.lo = Vec3(0, 0, 0);
  s.box.hi = Vec3(3, 10, 2.0 * std::sqrt(3.0));
  s.box.periodic = {true, false, true};
  s.species = {{"grain", 1.0, 1.0}};
  s.walls = {{"floor", Vec3(0, 0, 0), Vec3(0, 1, 0)}};
  s.contacts.default_law = linear(k, gamma_n, 0.5);
  const int layers = 7;
  for (int l = 0; l < layers; ++l) {
    // ABC: each layer shifted by (1/2, 1/(2 sqrt 3)) in (x, z).
    const double sx = 0.5 * (l % 3), sz = (l % 3) / (2.0 * std::sqrt(3.0));
    for (int row = 0; row < 4; ++row)
      for (int c = 0; c < 3; ++c) {
        const double x = std::fmod(c + 0.5 * (row % 2) + sx + 0.25, 3.0);
        const double z = std::fmod(row * std::sqrt(3.0) / 2.0 + sz + 0.1, 2.0 * std::sqrt(3.0));
        s.grains.push_back(
            grain(Vec3(x, 0.5 + l * h, z), Vec3::Zero(), 1.0, l == layers - 1 ? heavy : 1.0));
      }
  }
  const double t_s = time_scale(k, gamma_n, m / 2.0);
  s.run.time_step = 0.1 * t_s;
  Simulation sim(s);
  const double M = heavy * m, W0 = 6.0 * m + M;
  const double floor_overlap = W0 / k;
  Watch w;
  w.max_overlap = 2.5 * floor_overlap;
  w.every = 100;
  w.inside = [](const Grains& g, std::size_t i) { return g.y[i] > 0.0; };
  const Record r = watch(sim, static_cast<long>(8.0 / sim.dt()), w);
  EXPECT_GT(r.max_overlap, 1.5 * floor_overlap) << "the load should overshoot on the floor";
  // At rest in the static closed form.
  const Grains& g = sim.grains();
  EXPECT_LT(sim.energies().kinetic(), 1e-3 * sim.energies().elastic);
  double sink = W0 / k;
  for (int l = 0; l + 1 < layers; ++l) sink += ((layers - 2 - l) * m + M) / (16.0 / 7.0 * k);
  for (std::size_t i = 0; i < g.size(); ++i) {
    const int layer = static_cast<int>(g.id[i] / 12);
    if (layer == 0) {
      EXPECT_NEAR((0.5 - g.y[i]) / floor_overlap, 1.0, 0.01) << "grain " << g.id[i];
    }
    if (layer == layers - 1) {
      EXPECT_NEAR((0.5 + (layers - 1) * h - g.y[i]) / sink, 1.0, 0.01) << "lid grain " << g.id[i];
    }
  }
  expect_guard_protects(s, t_s, "grain-grain", stable_limit(k, gamma_n, m / 2.0), 20000);
}

}  // namespace
}  // namespace granflow
