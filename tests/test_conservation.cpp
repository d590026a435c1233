// Energy and grain conservation.
#include <gtest/gtest.h>

#include <cmath>
#include <random>
#include <set>

#include "scene_builders.hpp"

namespace granflow {
namespace {

using testing::grain;

// A gas of 64 frictionless, undamped grains (two sizes) in a closed box of six
// frictionless walls, no gravity: every collision is elastic, so kinetic plus
// elastic energy is conserved by the exact dynamics. Velocity Verlet conserves
// a shadow energy; the deviation of the true energy is bounded and O(dt^2).
double worst_energy_error(double dt_fraction) {
  Scene s = testing::empty_scene(3.0);
  s.species = {{"large", 1.0, 1.0}, {"small", 0.5, 1.0}};
  s.walls = {{"x-", Vec3(-3, 0, 0), Vec3(1, 0, 0)},  {"x+", Vec3(3, 0, 0), Vec3(-1, 0, 0)},
             {"y-", Vec3(0, -3, 0), Vec3(0, 1, 0)},  {"y+", Vec3(0, 3, 0), Vec3(0, -1, 0)},
             {"z-", Vec3(0, 0, -3), Vec3(0, 0, 1)},  {"z+", Vec3(0, 0, 3), Vec3(0, 0, -1)}};
  LinearSpringDashpot l;
  l.k_n = 1e4, l.gamma_n = 0, l.mu = 0;
  s.contacts.default_law = l;
  std::mt19937_64 rng(7);
  std::normal_distribution<double> v(0.0, 1.0);
  for (int i = 0; i < 4; ++i)
    for (int j = 0; j < 4; ++j)
      for (int k = 0; k < 4; ++k) {
        auto gr = grain(Vec3(-2.25 + 1.5 * i, -2.25 + 1.5 * j, -2.25 + 1.5 * k),
                        Vec3(v(rng), v(rng), v(rng)), (i + j + k) % 2 ? 1.0 : 0.5);
        gr.species = (i + j + k) % 2 ? "large" : "small";
        s.grains.push_back(gr);
      }
  // Small-small t_c = pi sqrt(m_eff / k) for d = 0.5.
  const double m_eff = testing::sphere_mass(0.5) / 2.0;
  const double t_c = std::numbers::pi * std::sqrt(m_eff / l.k_n);
  s.run.time_step = t_c * dt_fraction;
  Simulation sim(s);
  const double e0 = sim.energies().total();
  double worst = 0.0;
  long contacts_seen = 0;
  const auto steps = static_cast<long>(3.0 / s.run.time_step);
  for (long k = 0; k < steps; ++k) {
    sim.step();
    if (k % 5 == 0) {
      const Energies e = sim.energies();
      worst = std::max(worst, std::abs(e.total() - e0) / e0);
      contacts_seen += sim.contact_stats().contacts > 0;
    }
  }
  EXPECT_GT(contacts_seen, 50) << "the gas must collide for the test to mean anything";
  return worst;
}

TEST(Energy, UndampedFrictionlessCollisionsConserveEnergyToOrderDtSquared) {
  const double coarse = worst_energy_error(0.05);
  const double fine = worst_energy_error(0.025);
  // Second order: halving dt divides the bound by four; the trajectories are
  // chaotic and differ, so the ratio of the worst deviations scatters about
  // 4; require at least 3 and an absolute bound (dt = t_c / 20: the shadow
  // energy differs from the true one by O((omega dt)^2) ~ 2.5e-2 relative
  // during a contact, on the fraction of energy stored in springs).
  EXPECT_LT(coarse, 2e-2);
  EXPECT_GT(coarse / fine, 3.0) << "coarse " << coarse << " fine " << fine;
}

// A pour of bidisperse grains settles on the floor between two walls,
// periodic in depth: no grain is lost or duplicated, every grain stays in the
// box, and the bed comes to rest.
TEST(Settling, PackingComesToRestAndKeepsEveryGrain) {
  Scene s;
  s.box.lo = Vec3(0, 0, 0), s.box.hi = Vec3(10, 30, 4);
  s.box.periodic = {false, false, true};
  s.species = {{"large", 1.0, 1.0}, {"small", 0.5, 1.0}};
  s.walls = {{"left", Vec3(0, 0, 0), Vec3(1, 0, 0)},
             {"right", Vec3(10, 0, 0), Vec3(-1, 0, 0)},
             {"floor", Vec3(0, 0, 0), Vec3(0, 1, 0)}};
  RandomFill f;
  f.lo = Vec3(0, 0, 0), f.hi = Vec3(10, 25, 4);
  f.counts = {{"large", 200}, {"small", 200}};
  f.seed = 3;
  s.fills = {f};
  // Silbert et al. (2001) springs with ten times their damping, so the bed
  // comes to rest within the test (with gamma_n = 50 small grains rebound with
  // e = 0.97 and the surface keeps boiling for tens of time units).
  LinearSpringDashpot l;
  l.gamma_n = 500, l.gamma_t = 250;
  s.contacts.default_law = l;
  s.run.time_step = 1e-4;
  Simulation sim(s);
  const std::size_t n = sim.grains().size();
  ASSERT_EQ(n, 400u);
  sim.advance(300000);  // 30 time units: a free fall of 25 d_p takes 7

  const Grains& g = sim.grains();
  ASSERT_EQ(g.size(), n);
  std::set<std::int64_t> ids(g.id.begin(), g.id.end());
  EXPECT_EQ(ids.size(), n);
  EXPECT_EQ(*ids.begin(), 0);
  EXPECT_EQ(*ids.rbegin(), static_cast<std::int64_t>(n) - 1);
  for (std::size_t i = 0; i < n; ++i) {
    // Within the walls (up to the overlap) and the periodic depth (positions
    // are wrapped at rebuilds, so they may stray by less than the skin).
    EXPECT_GT(g.x[i], 0.0) << "grain " << g.id[i];
    EXPECT_LT(g.x[i], 10.0) << "grain " << g.id[i];
    EXPECT_GT(g.y[i], 0.0) << "grain " << g.id[i];
    EXPECT_GT(g.z[i], -0.1);
    EXPECT_LT(g.z[i], 4.1);
  }
  // At rest: mean kinetic energy per grain below 1e-4 m_s g d_p (m_s the mass
  // of a small grain: speeds under ~0.014 sqrt(g d_p)), while the fall released
  // ~10 m g d_p per grain. What remains is mostly the spin of rattlers and of
  // grains turning about a contact normal, which this law does not resist.
  const double m_small = testing::sphere_mass(0.5);
  const Energies e = sim.energies();
  EXPECT_LT(e.kinetic() / n, 1e-4 * m_small) << "kinetic energy per grain " << e.kinetic() / n;
  EXPECT_LT(e.translational / n, 2e-5 * m_small);
  EXPECT_LT(sim.contact_stats().max_overlap_ratio, 0.01);  // k_n = 2e5 keeps overlaps ~ 1e-3
}

// The time-step guard refuses a step above the fraction of the shortest
// stability time scale and names the pair.
TEST(Guard, RefusesAStepAboveTheContactDurationFraction) {
  Scene s = testing::empty_scene();
  s.species = {{"large", 1.0, 1.0}, {"small", 0.5, 1.0}};
  auto small = grain(Vec3(0, 0, 0), Vec3::Zero(), 0.5);
  small.species = "small";
  s.grains = {grain(Vec3(2, 0, 0), Vec3::Zero()), small, grain(Vec3(-2, 0, 0), Vec3::Zero(), 0.5)};
  s.grains.back().species = "small";
  // Small-small: m_eff = m(0.5)/2, undamped duration pi / omega0 = pi sqrt(m_eff /
  // 2e5) = 1.2708e-3; gamma_n = 50 gives zeta = 25 / omega0 = 0.0101, so the
  // stability time scale is t_s = (pi / omega0) / (sqrt(1 + zeta^2) + zeta)
  // = 1.2580e-3 (contact/law.hpp).
  const double omega0 = std::sqrt(2e5 / (testing::sphere_mass(0.5) / 2.0));
  const double zeta = 25.0 / omega0;
  const double t_c = std::numbers::pi / omega0 / (std::sqrt(1.0 + zeta * zeta) + zeta);
  s.run.time_step = 0.1 * t_c * 0.999;
  EXPECT_NO_THROW(Simulation{s});
  s.run.time_step = 0.1 * t_c * 1.001;
  try {
    Simulation sim(s);
    FAIL() << "a step above the limit was accepted";
  } catch (const SceneError& e) {
    EXPECT_EQ(e.field(), "run.time_step");
    EXPECT_NE(std::string(e.what()).find("small-small"), std::string::npos) << e.what();
  }
  // A looser fraction admits it.
  s.run.time_step_fraction = 0.2;
  EXPECT_NO_THROW(Simulation{s});
}

}  // namespace
}  // namespace granflow
