// Normal impacts against the closed forms of the contact laws.
//
// Linear spring-dashpot (LAMMPS convention, f = k delta + m_eff gamma_n
// d(delta)/dt): m_eff delta'' + m_eff gamma_n delta' + k delta = 0, so with
// omega0^2 = k / m_eff, beta = gamma_n / 2, omega = sqrt(omega0^2 - beta^2),
// delta(t) = (v0 / omega) e^{-beta t} sin(omega t): the contact lasts
// t_c = pi / omega and the grains part with e = exp(-beta t_c).
//
// With limit_force (LIGGGHTS limitForce) the normal force is clamped at zero:
// the contact pushes until omega0^2 delta + 2 beta delta' = 0, at
// t_c = (pi - 2 atan(beta / omega)) / omega (underdamped; 2 atanh(kappa /
// beta) / kappa past critical damping, kappa^2 = beta^2 - omega0^2), and the
// grains then fly apart force-free with e = exp(-beta t_c) (Schwager and
// Poeschel, Granular Matter 9, 465, 2007; derived in
// contact/linear_spring_dashpot.hpp).
//
// Hertz (elastic): delta_max = (15 m_eff v0^2 / (16 E* sqrt(R*)))^{2/5},
// f_max = 4/3 E* sqrt(R*) delta_max^{3/2}, t_c = 2.9432 delta_max / v0
// (Johnson, Contact Mechanics, 1985, sec. 11.4).
#include <gtest/gtest.h>

#include <cmath>

#include "scene_builders.hpp"

namespace granflow {
namespace {

using testing::at;
using testing::grain;
using testing::sphere_mass;

struct ImpactRecord {
  double duration = 0.0;     // from the interpolated start to the interpolated end of overlap
  double restitution = 0.0;  // separation speed / approach speed
  double max_overlap = 0.0;
  double max_force = 0.0;
};

// Runs a head-on impact along x and records it. `overlap(sim)` and `speed(sim)`
// give the current overlap and the approach speed (positive when closing).
template <class Overlap, class Speed, class Force>
ImpactRecord run_impact(Simulation& sim, double v0, Overlap overlap, Speed speed, Force force) {
  ImpactRecord rec;
  double prev = overlap(sim);
  double t_start = -1.0, t_end = -1.0;
  const double dt = sim.dt();
  for (int s = 0; s < 10'000'000 && t_end < 0.0; ++s) {
    sim.step();
    const double now = overlap(sim);
    // Linear interpolation of the zero crossings of the overlap.
    if (prev <= 0.0 && now > 0.0 && t_start < 0.0) t_start = sim.time() - dt * now / (now - prev);
    if (prev > 0.0 && now <= 0.0 && t_start >= 0.0) t_end = sim.time() - dt * now / (now - prev);
    rec.max_overlap = std::max(rec.max_overlap, now);
    rec.max_force = std::max(rec.max_force, force(sim));
    prev = now;
  }
  EXPECT_GT(t_start, 0.0);
  EXPECT_GT(t_end, t_start);
  rec.duration = t_end - t_start;
  rec.restitution = -speed(sim) / v0;
  return rec;
}

LinearSpringDashpot linear(double k_n, double gamma_n) {
  LinearSpringDashpot l;
  l.k_n = k_n;
  l.gamma_n = gamma_n;
  l.mu = 0.0;  // frictionless: a head-on impact has no tangential part anyway
  return l;
}

// Damping given as the damping ratio zeta = beta / omega0, so that the same
// cases hold for both effective masses.
struct LinearCase {
  double zeta;
};

struct Expected {
  double t_c, e;
};

Expected linear_closed_form(double k, double m_eff, double zeta) {
  const double omega0 = std::sqrt(k / m_eff);
  const double omega = omega0 * std::sqrt(1.0 - zeta * zeta);
  const double t_c = std::numbers::pi / omega;
  return {t_c, std::exp(-zeta * omega0 * t_c)};
}

ImpactRecord grain_grain_impact(double k, double gamma, double dt, double v0) {
  Scene s = testing::empty_scene();
  s.contacts.default_law = linear(k, gamma);
  s.run.time_step = dt;
  s.grains = {grain(Vec3(-0.5005, 0, 0), Vec3(0.5 * v0, 0, 0)),
              grain(Vec3(0.5005, 0, 0), Vec3(-0.5 * v0, 0, 0))};
  Simulation sim(s);
  return run_impact(
      sim, v0,
      [](const Simulation& m) {
        return 1.0 - (m.grains().position(at(m, 1)) - m.grains().position(at(m, 0))).norm();
      },
      [](const Simulation& m) { return m.grains().vx[at(m, 0)] - m.grains().vx[at(m, 1)]; },
      [](const Simulation& m) { return std::abs(m.grains().fx[at(m, 0)]); });
}

ImpactRecord grain_wall_impact(double k, double gamma, double dt, double v0) {
  Scene s = testing::empty_scene();
  s.walls = {{"floor", Vec3(0, -5, 0), Vec3(0, 1, 0)}};
  s.contacts.default_law = linear(k, gamma);
  s.run.time_step = dt;
  s.grains = {grain(Vec3(0, -4.4995, 0), Vec3(0, -v0, 0))};
  Simulation sim(s);
  return run_impact(
      sim, v0, [](const Simulation& m) { return 0.5 - (m.grains().y[0] + 5.0); },
      [](const Simulation& m) { return -m.grains().vy[0]; },
      [](const Simulation& m) { return std::abs(m.grains().fy[0]); });
}

class LinearImpact : public ::testing::TestWithParam<LinearCase> {
 protected:
  // Checks one body pair at dt = t_c / 1000 and t_c / 2000. Undamped, the
  // scheme is second order and the force continuous: the errors are
  // O((omega dt)^2) ~ 1e-5 and 1e-3 bounds them. Damped, the force jumps by
  // m_eff gamma v when the contact opens (v = v0) and closes (v = e v0), and
  // the step in which that happens gets it wrong by up to a whole step: the
  // separation speed is off by at most gamma dt (v0 + e v0), a relative error
  // in e of at most gamma dt (1 + 1/e), first order in dt. Both runs must stay
  // under that bound, which halves with the step.
  template <class Impact>
  void check(Impact impact, double m_eff) {
    const double k = 2e5, v0 = 1.0, zeta = GetParam().zeta;
    const double gamma = 2.0 * zeta * std::sqrt(k / m_eff);
    const Expected x = linear_closed_form(k, m_eff, zeta);
    for (double dt : {x.t_c / 1000.0, x.t_c / 2000.0}) {
      const ImpactRecord r = impact(k, gamma, dt, v0);
      EXPECT_NEAR(r.duration / x.t_c, 1.0, 1e-3) << "dt = " << dt;
      const double bound = zeta == 0.0 ? 1e-3 : gamma * dt * (1.0 + 1.0 / x.e) + 1e-5;
      EXPECT_NEAR(r.restitution / x.e, 1.0, bound) << "dt = " << dt;
    }
  }
};

// Grain-grain: m_eff = m / 2.
TEST_P(LinearImpact, GrainGrainMatchesDampedOscillator) {
  check(grain_grain_impact, sphere_mass(1.0) / 2.0);
}

// Grain-wall: the wall has infinite mass, m_eff = m.
TEST_P(LinearImpact, GrainWallMatchesDampedOscillator) {
  check(grain_wall_impact, sphere_mass(1.0));
}

// Undamped; Silbert's gamma_n = 50 for two d = 1 grains (zeta = 0.029);
// e = 0.37 (zeta = 0.3); e = 0.046 (zeta = 0.7).
INSTANTIATE_TEST_SUITE_P(Damping, LinearImpact,
                         ::testing::Values(LinearCase{0.0}, LinearCase{0.0286}, LinearCase{0.3},
                                           LinearCase{0.7}));

TEST(LinearImpact, RestitutionAndContactTimeParameterisation) {
  // Given e and t_c directly, every pair (here small-large, grain-grain) has them.
  const double e = 0.7, t_c = 5e-3, v0 = 0.8;
  LinearSpringDashpot l;
  l.restitution = e;
  l.contact_time = t_c;
  l.mu = 0.0;
  Scene s = testing::empty_scene();
  s.species = {{"large", 1.0, 1.0}, {"small", 0.5, 2.0}};
  s.contacts.default_law = l;
  s.run.time_step = t_c / 1000.0;
  auto a = grain(Vec3(-0.5005, 0, 0), Vec3(0.5 * v0, 0, 0), 1.0, 1.0);
  auto b = grain(Vec3(0.2505, 0, 0), Vec3(-0.5 * v0, 0, 0), 0.5, 2.0);
  a.species = "large", b.species = "small";
  s.grains = {a, b};
  Simulation sim(s);
  const auto rec = run_impact(
      sim, v0,
      [](const Simulation& m) {
        return 0.75 - (m.grains().position(at(m, 1)) - m.grains().position(at(m, 0))).norm();
      },
      [](const Simulation& m) { return m.grains().vx[at(m, 0)] - m.grains().vx[at(m, 1)]; },
      [](const Simulation& m) { return std::abs(m.grains().fx[at(m, 0)]); });
  EXPECT_NEAR(rec.duration / t_c, 1.0, 1e-3);
  EXPECT_NEAR(rec.restitution / e, 1.0, 1e-3);
}

// A damping constant xi_n not scaled by the pair's mass (Cundall and Strack):
// the same law for two large grains, two small ones and a large-small pair,
// each against the damped oscillator with beta = xi_n / (2 m_eff). xi_n is
// chosen to give e = 0.7 for the large pair; the lighter pairs are damped
// more (e = 0.35 for two small grains). A mass-scaled gamma_n does the
// opposite: beta = gamma_n / 2 for every pair, and a light pair's shorter
// contact loses less (Silbert's set: e = 0.91 large, 0.97 small).
TEST(LinearImpact, DampingConstantNotScaledByMass) {
  const double k = 2e5, v0 = 0.8, m_large = sphere_mass(1.0);
  // e = exp(-pi beta / omega) = 0.7 for the large pair, solved for beta.
  const double m_ll = 0.5 * m_large, q = -std::log(0.7) / std::numbers::pi;
  const double xi = 2.0 * m_ll * q * std::sqrt(k / m_ll) / std::sqrt(1.0 + q * q);
  LinearSpringDashpot l = linear(k, 0.0);
  l.gamma_n.reset();  // absent: 0 when xi_n is given
  l.xi_n = xi;
  EXPECT_EQ(LinearSpringDashpot::params(l).gamma_n, 0.0);
  struct Pair {
    double d_a, d_b, e_expected_approx;
  };
  for (const Pair& pair : {Pair{1.0, 1.0, 0.70}, Pair{0.5, 0.5, 0.35}, Pair{1.0, 0.5, 0.46}}) {
    const double m_a = sphere_mass(pair.d_a), m_b = sphere_mass(pair.d_b);
    const double m_eff = m_a * m_b / (m_a + m_b);
    const Expected x = linear_closed_form(k, m_eff, xi / (2.0 * m_eff) / std::sqrt(k / m_eff));
    Scene s = testing::empty_scene();
    s.contacts.default_law = l;
    s.run.time_step = x.t_c / 2000.0;
    const double gap = 0.5 * (pair.d_a + pair.d_b);
    s.grains = {grain(Vec3(-0.5 * gap - 1e-4, 0, 0), Vec3(0.5 * v0, 0, 0), pair.d_a),
                grain(Vec3(0.5 * gap + 1e-4, 0, 0), Vec3(-0.5 * v0, 0, 0), pair.d_b)};
    Simulation sim(s);
    const auto rec = run_impact(
        sim, v0,
        [gap](const Simulation& m) {
          return gap - (m.grains().position(at(m, 1)) - m.grains().position(at(m, 0))).norm();
        },
        [](const Simulation& m) { return m.grains().vx[at(m, 0)] - m.grains().vx[at(m, 1)]; },
        [](const Simulation& m) { return std::abs(m.grains().fx[at(m, 0)]); });
    const std::string what =
        "d " + std::to_string(pair.d_a) + " with d " + std::to_string(pair.d_b);
    EXPECT_NEAR(rec.duration / x.t_c, 1.0, 2e-3) << what;
    EXPECT_NEAR(rec.restitution / x.e, 1.0, 2e-3) << what;
    EXPECT_NEAR(x.e, pair.e_expected_approx, 0.01) << what;
  }
  // xi_n with restitution and contact_time is refused (they set the damping per pair).
  l.restitution = 0.7, l.contact_time = 3e-3;
  EXPECT_THROW(LinearSpringDashpot::validate(l, "law"), SceneError);
}

// ---- limit_force: the clamped normal force ----

// Schwager and Poeschel's closed form, written out here from its derivation
// (not through the law's own helpers, which it checks).
Expected limited_closed_form(double k, double m_eff, double zeta) {
  const double omega0 = std::sqrt(k / m_eff), beta = zeta * omega0;
  // tan(omega t_c) = -2 beta omega / (omega^2 - beta^2), its first root
  // omega t_c = pi - 2 atan(beta / omega) = 2 atan(omega / beta) (the form
  // without cancellation near critical damping); tanh(kappa t_c) = 2 beta
  // kappa / (beta^2 + kappa^2) past it, kappa t_c = 2 atanh(kappa / beta).
  double t_c = 2.0 / beta;  // critical: both limits
  if (zeta < 1.0) {
    const double omega = omega0 * std::sqrt(1.0 - zeta * zeta);
    t_c = 2.0 * std::atan2(omega, beta) / omega;
  } else if (zeta > 1.0) {
    const double kappa = omega0 * std::sqrt(zeta * zeta - 1.0);
    t_c = 2.0 * std::atanh(kappa / beta) / kappa;
  }
  return {t_c, std::exp(-beta * t_c)};
}

struct Pushing {
  double duration = 0.0;     // while the normal force is > 0
  double restitution = 0.0;  // once the grain has left the wall
  double min_force = 0.0;    // the least normal force seen (never < 0 with limit_force)
};

// A sphere dropped on the floor at v0 with the linear law; the force's
// duration from its first to its last step above zero.
Pushing wall_push(LinearSpringDashpot law, double dt, double v0) {
  Scene s = testing::empty_scene();
  s.walls = {{"floor", Vec3(0, -5, 0), Vec3(0, 1, 0)}};
  law.mu = 0.0;
  s.contacts.default_law = law;
  s.run.time_step = dt;
  s.grains = {grain(Vec3(0, -4.4995, 0), Vec3(0, -v0, 0))};
  Simulation sim(s);
  Pushing p;
  double first = -1.0, last = -1.0;
  for (int i = 0; i < 10'000'000; ++i) {
    sim.step();
    const double f = sim.grains().fy[0], overlap = 0.5 - (sim.grains().y[0] + 5.0);
    if (overlap > 0.0) p.min_force = std::min(p.min_force, f);
    if (f > 0.0) {
      if (first < 0.0) first = sim.time();
      last = sim.time();
    }
    if (first >= 0.0 && overlap <= 0.0) break;
  }
  p.duration = last - first + dt;  // the steps with a force, each dt long
  p.restitution = sim.grains().vy[0] / v0;
  return p;
}

struct LimitedCase {
  double zeta;
};
class LimitForceImpact : public ::testing::TestWithParam<LimitedCase> {};

// k_n and gamma_n given: the clamped contact against the closed form, for
// damping from none to past critical (zeta 1.5: without the clamp such
// grains never part). The force no longer jumps when the contact ends (it
// falls to zero continuously); it still jumps by m gamma v0 when it starts,
// which costs up to gamma dt of e; the duration is counted in whole steps
// (a step at either end).
TEST_P(LimitForceImpact, GrainWallMatchesSchwagerPoeschel) {
  const double k = 2e5, v0 = 1.0, m = sphere_mass(1.0), zeta = GetParam().zeta;
  LinearSpringDashpot law;
  law.k_n = k;
  law.gamma_n = 2.0 * zeta * std::sqrt(k / m);
  law.limit_force = true;
  const Expected x = limited_closed_form(k, m, zeta);
  for (double dt : {x.t_c / 1000.0, x.t_c / 2000.0}) {
    const Pushing p = wall_push(law, dt, v0);
    EXPECT_NEAR(p.duration / x.t_c, 1.0, 2.5 * dt / x.t_c) << "dt = " << dt;
    EXPECT_NEAR(p.restitution / x.e, 1.0, *law.gamma_n * dt + 1e-4) << "dt = " << dt;
    EXPECT_GE(p.min_force, 0.0) << "dt = " << dt;
  }
  // And the same law without the clamp pulls at the end (a damped contact),
  // and parts with LAMMPS's e = exp(-beta pi / omega) where it parts at all.
  if (zeta > 0.0 && zeta < 1.0) {
    law.limit_force = false;
    const Pushing p = wall_push(law, x.t_c / 1000.0, v0);
    EXPECT_LT(p.min_force, 0.0);
    EXPECT_NEAR(p.restitution / linear_closed_form(k, m, zeta).e, 1.0,
                *law.gamma_n * x.t_c / 1000.0 * (1.0 + 1.0 / x.e) + 1e-4);
  }
}

INSTANTIATE_TEST_SUITE_P(Damping, LimitForceImpact,
                         ::testing::Values(LimitedCase{0.0}, LimitedCase{0.0286},
                                           LimitedCase{0.3}, LimitedCase{0.7},
                                           LimitedCase{1.0}, LimitedCase{1.5}));

// restitution and contact_time given with limit_force: the stiffness and
// damping from the inverted closed form, so that every pair (here grains of
// two sizes and densities against the wall) has that e and pushes for t_c,
// from nearly elastic through b = -ln(e) = 2 (critical damping) to e = 0.05.
TEST(LimitForceImpact, RestitutionAndContactTimeParameterisation) {
  const double t_c = 5e-3, v0 = 0.8;
  for (double e : {0.95, 0.7, 0.3, std::exp(-2.0), 0.05}) {
    LinearSpringDashpot law;
    law.restitution = e;
    law.contact_time = t_c;
    law.limit_force = true;
    const LinearSpringDashpot::Params p = LinearSpringDashpot::params(law);
    for (const double m : {sphere_mass(1.0), 8.0 * sphere_mass(1.0)}) {
      // The derived oscillator has the closed form's t_c and e ...
      const double omega0 = std::sqrt(p.k_n_per_mass), zeta = 0.5 * p.gamma_n / omega0;
      const Expected x = limited_closed_form(p.k_n_per_mass * m, m, zeta);
      EXPECT_NEAR(x.t_c / t_c, 1.0, 1e-12) << "e = " << e;
      EXPECT_NEAR(x.e / e, 1.0, 1e-12) << "e = " << e;
      EXPECT_NEAR(LinearSpringDashpot::timing(p, m, 0.5, v0).t_c / t_c, 1.0, 1e-12);
    }
    // ... and a simulated impact shows them.
    const Pushing r = wall_push(law, t_c / 2000.0, v0);
    EXPECT_NEAR(r.duration / t_c, 1.0, 2.5 / 2000.0) << "e = " << e;
    EXPECT_NEAR(r.restitution / e, 1.0, p.gamma_n * t_c / 2000.0 + 1e-4) << "e = " << e;
  }
}

// The clamp off (the default) is LAMMPS's law bit for bit: the same impact
// with limit_force false and with the field left alone give the same numbers.
TEST(LimitForceImpact, OffIsTheDefault) {
  LinearSpringDashpot plain;
  plain.k_n = 2e5, plain.gamma_n = 60.0;
  LinearSpringDashpot off = plain;
  off.limit_force = false;
  const Pushing a = wall_push(plain, 1e-5, 1.0), b = wall_push(off, 1e-5, 1.0);
  EXPECT_EQ(a.restitution, b.restitution);
  EXPECT_EQ(a.min_force, b.min_force);
  EXPECT_LT(a.min_force, 0.0);
}

// Elastic Hertz impact of two equal spheres and of a sphere on a wall.
struct HertzCase {
  bool wall;
};
class HertzImpact : public ::testing::TestWithParam<HertzCase> {};

TEST_P(HertzImpact, ElasticImpactMatchesHertzTheory) {
  const bool wall = GetParam().wall;
  HertzMindlin h;
  h.youngs_modulus = 1e7;
  h.poisson_ratio = 0.3;
  h.restitution = 1.0;
  h.mu = 0.0;
  const double e_star = h.youngs_modulus / (2.0 * (1.0 - h.poisson_ratio * h.poisson_ratio));
  const double m_eff = wall ? sphere_mass(1.0) : sphere_mass(1.0) / 2.0;
  const double r_eff = wall ? 0.5 : 0.25;
  const double v0 = 1.0;
  const double delta_max =
      std::pow(15.0 * m_eff * v0 * v0 / (16.0 * e_star * std::sqrt(r_eff)), 0.4);
  const double f_max = 4.0 / 3.0 * e_star * std::sqrt(r_eff) * std::pow(delta_max, 1.5);
  const double t_c = 2.9432 * delta_max / v0;

  Scene s = testing::empty_scene();
  s.contacts.default_law = h;
  s.run.time_step = t_c / 2000.0;
  s.run.guard_impact_speed = v0;
  ImpactRecord rec;
  if (wall) {
    s.walls = {{"floor", Vec3(0, -5, 0), Vec3(0, 1, 0)}};
    s.grains = {grain(Vec3(0, -4.4999, 0), Vec3(0, -v0, 0))};
    Simulation sim(s);
    rec = run_impact(
        sim, v0, [](const Simulation& m) { return 0.5 - (m.grains().y[0] + 5.0); },
        [](const Simulation& m) { return -m.grains().vy[0]; },
        [](const Simulation& m) { return std::abs(m.grains().fy[0]); });
  } else {
    s.grains = {grain(Vec3(-0.50005, 0, 0), Vec3(0.5 * v0, 0, 0)),
                grain(Vec3(0.50005, 0, 0), Vec3(-0.5 * v0, 0, 0))};
    Simulation sim(s);
    rec = run_impact(
        sim, v0,
        [](const Simulation& m) {
          return 1.0 - (m.grains().position(at(m, 1)) - m.grains().position(at(m, 0))).norm();
        },
        [](const Simulation& m) { return m.grains().vx[at(m, 0)] - m.grains().vx[at(m, 1)]; },
        [](const Simulation& m) { return std::abs(m.grains().fx[at(m, 0)]); });
  }
  // The constant 2.9432 is given to 5 digits; the sampled peak is within
  // (pi dt / t_c)^2 ~ 2.5e-6 of the true peak; 1e-3 covers both.
  EXPECT_NEAR(rec.max_overlap / delta_max, 1.0, 1e-3);
  EXPECT_NEAR(rec.max_force / f_max, 1.0, 1e-3);
  EXPECT_NEAR(rec.duration / t_c, 1.0, 1e-3);
  EXPECT_NEAR(rec.restitution, 1.0, 1e-4);  // elastic: energy comes back
}

INSTANTIATE_TEST_SUITE_P(Bodies, HertzImpact, ::testing::Values(HertzCase{false}, HertzCase{true}));

}  // namespace
}  // namespace granflow
