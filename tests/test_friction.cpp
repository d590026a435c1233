// Friction: a sphere on an incline, and oblique impacts on a wall, against the
// analysis of the tangential spring with a Coulomb cap.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>

#include "scene_builders.hpp"

namespace granflow {
namespace {

using testing::grain;
using testing::sphere_mass;

constexpr double kDeg = std::numbers::pi / 180.0;

// A sphere (d = 1) resting on the floor y = 0, with gravity tilted by theta
// towards +x: the incline without rotating the geometry. Linear law, k_t =
// 2/7 k_n, gamma_n = 50 to settle the normal bounce, no tangential damping.
Simulation incline(double theta, double mu) {
  Scene s = testing::empty_scene();
  s.box.lo = Vec3(-1000, -1, -10), s.box.hi = Vec3(1000, 10, 10);
  s.gravity = Vec3(std::sin(theta), -std::cos(theta), 0);
  s.walls = {{"incline", Vec3(0, 0, 0), Vec3(0, 1, 0)}};
  LinearSpringDashpot l;
  l.k_n = 2e5, l.gamma_n = 50, l.gamma_t = 0, l.mu = mu;
  s.contacts.default_law = l;
  s.run.time_step = 1e-4;
  const double static_overlap = sphere_mass(1.0) * std::cos(theta) / l.k_n;
  s.grains = {grain(Vec3(0, 0.5 - static_overlap, 0), Vec3::Zero())};
  return Simulation(s);
}

// Least-squares acceleration: fit x(t) = x0 + v0 t + a t^2 / 2 on samples.
double fitted_acceleration(Simulation& sim, double t0, double t1) {
  std::vector<double> t, x;
  while (sim.time() < t1) {
    sim.step();
    if (sim.time() >= t0 && sim.step_index() % 10 == 0)
      t.push_back(sim.time()), x.push_back(sim.grains().x[0]);
  }
  // Normal equations of the quadratic fit, centred for conditioning.
  const double tm = (t0 + t1) / 2.0;
  double s[5] = {0, 0, 0, 0, 0}, r[3] = {0, 0, 0};
  for (std::size_t k = 0; k < t.size(); ++k) {
    const double u = t[k] - tm;
    double p = 1.0;
    for (int q = 0; q < 5; ++q) s[q] += p, p *= u;
    r[0] += x[k], r[1] += x[k] * u, r[2] += x[k] * u * u;
  }
  Eigen::Matrix3d m;
  m << s[0], s[1], s[2], s[1], s[2], s[3], s[2], s[3], s[4];
  const Eigen::Vector3d c = m.ldlt().solve(Eigen::Vector3d(r[0], r[1], r[2]));
  return 2.0 * c[2];
}

// tan(theta) < 7/2 mu: rolling without slip, a = 5/7 g sin(theta).
TEST(Incline, RollsWithoutSlipBelowTheFrictionLimit) {
  const double theta = 20 * kDeg, mu = 0.5;
  ASSERT_LT(std::tan(theta), 3.5 * mu);
  Simulation sim = incline(theta, mu);
  // After t = 0.5 the normal bounce (damped in ~ 2 / gamma_n = 0.04) is gone.
  const double a = fitted_acceleration(sim, 0.5, 2.0);
  // The lever arm is r - delta_static, delta_static / r ~ 5e-6; the residual
  // tangential spring oscillation (amplitude ~ f_t / k_t ~ 1e-6) is averaged
  // out by the fit: 1e-3 relative bounds both.
  EXPECT_NEAR(a / (5.0 / 7.0 * std::sin(theta)), 1.0, 1e-3);
  const Grains& g = sim.grains();
  // No slip: the contact point (at -r y) is at rest, v_x + r w_z = 0, up to
  // the undamped (gamma_t = 0) oscillation of the tangential spring, excited
  // when gravity loads it at t = 0: amplitude xi_s = f_t / k_t with the static
  // f_t = 2/7 m g sin(theta), frequency sqrt(k_t / (2/7 m)), so the slip speed
  // swings within xi_s sqrt(k_t / (2/7 m)).
  const double m = sphere_mass(1.0), k_t = 2.0 / 7.0 * 2e5;
  const double f_t = 2.0 / 7.0 * m * std::sin(theta);
  const double swing = f_t / k_t * std::sqrt(k_t / (2.0 / 7.0 * m));
  EXPECT_LT(std::abs(g.vx[0] + 0.5 * g.wz[0]), 1.05 * swing);
  EXPECT_LT(swing, 2e-3 * g.vx[0]);  // and that is negligible beside the rolling speed
}

// tan(theta) > 7/2 mu: sliding with a = g (sin(theta) - mu cos(theta)); the
// friction torque spins the sphere up at dw/dt = mu m g cos(theta) r / I.
TEST(Incline, SlidesAboveTheFrictionLimit) {
  const double theta = 65 * kDeg, mu = 0.5;
  ASSERT_GT(std::tan(theta), 3.5 * mu);
  Simulation sim = incline(theta, mu);
  const double a = fitted_acceleration(sim, 0.5, 2.0);
  EXPECT_NEAR(a / (std::sin(theta) - mu * std::cos(theta)), 1.0, 1e-3);
  const Grains& g = sim.grains();
  const double slip = g.vx[0] + 0.5 * g.wz[0];
  EXPECT_GT(slip, 0.1 * g.vx[0]);  // still sliding
  // w_z(t) = -(mu g cos(theta) r / (2/5 r^2)) t = -(5 mu cos(theta) / (2 r)) t, r = 1/2.
  EXPECT_NEAR(g.wz[0] / (-5.0 * mu * std::cos(theta) * sim.time()), 1.0, 1e-2);
}

// A static body's own material row: the incline named by a contact pair
// (grain, "incline") takes that pair's law, not the default's nor "wall"'s.
// Above the friction limit of its own mu the sphere slides with a = g (sin -
// mu cos) of that mu; with its own mu = 0 it slides with a = g sin(theta)
// and never spins; and the time-step guard lists the body's row.
TEST(Incline, TheBodysOwnFrictionIsItsContactPairs) {
  const double theta = 65 * kDeg;
  auto run = [&](double own_mu) {
    Scene s = testing::empty_scene();
    s.box.lo = Vec3(-1000, -1, -10), s.box.hi = Vec3(1000, 10, 10);
    s.gravity = Vec3(std::sin(theta), -std::cos(theta), 0);
    s.walls = {{"incline", Vec3(0, 0, 0), Vec3(0, 1, 0)}};
    LinearSpringDashpot l;
    l.k_n = 2e5, l.gamma_n = 50, l.gamma_t = 0, l.mu = 0.05;
    s.contacts.default_law = l;
    LinearSpringDashpot wall = l;
    wall.mu = 0.9;  // "wall": every static body, overridden by the body's own pair
    LinearSpringDashpot own = l;
    own.mu = own_mu;
    s.contacts.pairs = {{"grain", "incline", own}, {"wall", "grain", wall}};
    s.run.time_step = 1e-4;
    const double static_overlap = sphere_mass(1.0) * std::cos(theta) / l.k_n;
    s.grains = {grain(Vec3(0, 0.5 - static_overlap, 0), Vec3::Zero())};
    return Simulation(s);
  };
  Simulation sliding = run(0.3);
  ASSERT_GT(std::tan(theta), 3.5 * 0.3);
  EXPECT_NEAR(fitted_acceleration(sliding, 0.5, 2.0) / (std::sin(theta) - 0.3 * std::cos(theta)),
              1.0, 1e-3);
  bool listed = false;
  for (const PairTiming& p : sliding.time_step_report().pairs) listed = listed || p.b == "incline";
  EXPECT_TRUE(listed);
  Simulation ice = run(0.0);
  EXPECT_NEAR(fitted_acceleration(ice, 0.5, 2.0) / std::sin(theta), 1.0, 1e-3);
  EXPECT_EQ(ice.grains().wz[0], 0.0);
}

// Oblique impact on the wall y = 0, elastic in the normal direction
// (gamma_n = 0), no tangential damping, k_t = 2/7 k_n. For a solid sphere the
// tangential motion of the contact point has effective mass m / (1 + m r^2 / I)
// = 2/7 m, so its frequency sqrt(k_t / (2/7 m)) equals the normal one: if the
// spring never reaches the cap, the contact ends after half a tangential
// period and the contact-point velocity v_c = v_x + r w_z is reversed. The
// spring stays below the cap when k_t xi <= mu k_n delta throughout, i.e.
// v_c / v_n <= 7/2 mu. Past v_c / v_n = 7 mu the contact slides throughout and
// the tangential impulse is mu times the normal impulse 2 m v_n.
struct Rebound {
  double vx, vy, wz;
};

Rebound oblique(double vt, double vn, double mu) {
  Scene s = testing::empty_scene();
  s.walls = {{"wall", Vec3(0, 0, 0), Vec3(0, 1, 0)}};
  LinearSpringDashpot l;
  l.k_n = 2e5, l.gamma_n = 0, l.gamma_t = 0, l.mu = mu;
  s.contacts.default_law = l;
  s.run.time_step = 2e-6;  // t_c / 1800
  s.grains = {grain(Vec3(0, 0.5001, 0), Vec3(vt, -vn, 0))};
  Simulation sim(s);
  while (sim.grains().y[0] < 0.5001 || sim.grains().vy[0] < 0) sim.step();
  const Grains& g = sim.grains();
  return {g.vx[0], g.vy[0], g.wz[0]};
}

TEST(ObliqueImpact, StickingReversesTheContactPointVelocity) {
  const double vn = 1.0, vt = 0.5, mu = 0.5, r = 0.5;
  ASSERT_LT(vt / vn, 3.5 * mu);
  const Rebound b = oblique(vt, vn, mu);
  // Tangential impulse J = -4/7 m v_t: v_x' = 3/7 v_t, w_z' = -10/7 v_t / r.
  // dt = t_c / 1800: errors O((omega dt)^2) ~ 3e-6 and the onset step; 1e-3.
  EXPECT_NEAR(b.vy / vn, 1.0, 1e-3);
  EXPECT_NEAR(b.vx / (3.0 / 7.0 * vt), 1.0, 1e-3);
  EXPECT_NEAR(b.wz / (-10.0 / 7.0 * vt / r), 1.0, 1e-3);
  // Rebound angle from the normal: tan = v_x' / v_y' = 3/7 v_t / v_n.
  EXPECT_NEAR(std::atan2(b.vx, b.vy), std::atan(3.0 / 7.0 * vt / vn), 1e-3);
}

TEST(ObliqueImpact, SlidingTakesMuTimesTheNormalImpulse) {
  const double vn = 1.0, vt = 5.0, mu = 0.5, r = 0.5;
  ASSERT_GT(vt / vn, 7.0 * mu);
  const Rebound b = oblique(vt, vn, mu);
  // J_t = -mu 2 m v_n: v_x' = v_t - 2 mu v_n, w_z' = -5 mu v_n / r.
  EXPECT_NEAR(b.vy / vn, 1.0, 1e-3);
  EXPECT_NEAR(b.vx / (vt - 2.0 * mu * vn), 1.0, 1e-3);
  EXPECT_NEAR(b.wz / (-5.0 * mu * vn / r), 1.0, 1e-3);
  EXPECT_NEAR(std::atan2(b.vx, b.vy), std::atan((vt - 2.0 * mu * vn) / vn), 1e-3);
}

// A spinning sphere hitting the wall obliquely, damped (e_n < 1), sliding
// throughout, against rigid-body impact theory with Coulomb friction: the
// normal impulse J_n = m (1 + e) v_n and the tangential one mu J_n against
// the slip, so v_x' = v_x - mu (1 + e) v_n and w_z' = w_z - 5/2 mu (1 + e)
// v_n / r (I = 2/5 m r^2; the contact point's velocity v_c = v_x + r w_z
// falls by 7/2 mu (1 + e) v_n and must stay > 0 for sliding throughout).
// With limit_force the law's friction is mu times a normal force that never
// pulls, so the theory holds up to the tangential spring's loading at the
// start of the contact. Without it (LAMMPS's convention) the force turns
// tensile at the end of the contact and the cap mu |f_n| keeps braking the
// slip there: the tangential impulse exceeds mu J_n by 2 mu times the
// tensile impulse. Both are reported; the theory is asserted with the clamp.
struct SpinningRebound {
  double vx, vy, wz, normal_impulse, tangential_impulse;
};

SpinningRebound spinning_impact(bool limit_force, double vx, double vn, double wz, double mu,
                                double zeta) {
  Scene s = testing::empty_scene();
  s.walls = {{"wall", Vec3(0, 0, 0), Vec3(0, 1, 0)}};
  const double m = sphere_mass(1.0), k = 2e5;
  LinearSpringDashpot l;
  l.k_n = k, l.gamma_n = 2.0 * zeta * std::sqrt(k / m), l.gamma_t = 0, l.mu = mu;
  l.limit_force = limit_force;
  s.contacts.default_law = l;
  s.run.time_step = 2e-6;
  s.grains = {grain(Vec3(0, 0.5001, 0), Vec3(vx, -vn, 0), 1.0, 1.0, Vec3(0, 0, wz))};
  Simulation sim(s);
  while (sim.grains().y[0] < 0.5001 || sim.grains().vy[0] < 0) sim.step();
  const Grains& g = sim.grains();
  return {g.vx[0], g.vy[0], g.wz[0], m * (g.vy[0] + vn), m * (vx - g.vx[0])};
}

TEST(ObliqueImpact, SpinningSphereSlidesAsRigidBodyTheorySays) {
  // Fast spin (v_c = 21 v_n): the spring's loading at the start, where the
  // force is below the cap, costs about mu f_n(0)^2 / (2 k_t v_c) of the
  // tangential impulse, f_n(0) = m gamma_n v_n the damping's jump: 0.6% here.
  const double vx = 1.0, vn = 1.0, wz = 40.0, r = 0.5, mu = 0.3, zeta = 0.3;
  double excess_on = 0.0;
  for (const bool limit_force : {true, false}) {
    const SpinningRebound b = spinning_impact(limit_force, vx, vn, wz, mu, zeta);
    const double e = b.vy / vn;  // the normal restitution this law gives
    const double slip = mu * (1.0 + e) * vn;
    ASSERT_GT(vx + r * wz - 3.5 * slip, 0.0) << "not sliding throughout";
    const double excess = b.tangential_impulse / (mu * b.normal_impulse) - 1.0;
    std::printf("limit_force %-5s: e_n %.5f, J_t / (mu J_n) - 1 = %+.2e, v_x' %.5f (theory %.5f), "
                "w_z' %.5f (theory %.5f)\n",
                limit_force ? "on" : "off", e, excess, b.vx, vx - slip, b.wz,
                wz - 2.5 * slip / r);
    if (limit_force) {
      excess_on = excess;
      EXPECT_LT(std::abs(excess), 1e-2);
      EXPECT_NEAR(b.vx / (vx - slip), 1.0, 1e-2);
      EXPECT_NEAR(b.wz / (wz - 2.5 * slip / r), 1.0, 1e-3);
    } else {
      // The tensile end brakes the slip beyond Coulomb's mu J_n: by 2 mu
      // times the tensile impulse, about 10% of mu J_n at zeta = 0.3.
      EXPECT_GT(excess - excess_on, 5e-2);
    }
  }
}

// The tangential history survives neighbour-list rebuilds (and the grain
// reordering they do): a sticking contact driven through forced rebuilds at
// every step ends exactly as one without.
TEST(TangentialHistory, SurvivesRebuilds) {
  auto run = [](bool rebuild_every_step) {
    Scene s = testing::empty_scene();
    LinearSpringDashpot l;
    l.k_n = 2e5, l.gamma_n = 0, l.mu = 0.5;
    s.contacts.default_law = l;
    s.run.time_step = 2e-6;
    // Two grains meeting off-centre, plus bystanders so that sorting moves indices.
    s.grains = {grain(Vec3(-0.499, 0.02, 0), Vec3(0.5, 0.2, 0)),
                grain(Vec3(0.499, -0.02, 0), Vec3(-0.5, -0.2, 0)),
                grain(Vec3(5, 5, 5), Vec3::Zero()), grain(Vec3(-5, -5, -5), Vec3::Zero())};
    Simulation sim(s);
    for (int k = 0; k < 3000; ++k) {
      sim.step();
      if (rebuild_every_step) sim.rebuild_neighbors();
    }
    return sim.grains().angular_velocity(testing::at(sim, 0));
  };
  const Vec3 plain = run(false), rebuilt = run(true);
  ASSERT_GT(plain.norm(), 0.1);  // friction spun the grain
  EXPECT_LT((plain - rebuilt).norm(), 1e-10 * plain.norm());
}

}  // namespace
}  // namespace granflow
