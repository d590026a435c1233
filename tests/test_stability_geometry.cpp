// Stability where the geometry is extreme (issue 7, part 2): grains exactly on a
// periodic face and on the slot's rim, an insert in a jammed bed. Each case
// runs at the guard's own step and asserts what tests/test_stability.cpp says
// every case asserts (tests/stability_checks.hpp: watch()).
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
#include "scene_builders.hpp"
#include "stability_checks.hpp"

namespace granflow {
namespace {

using testing::at;
using testing::expect_guard_protects;
using testing::grain;
using testing::lattice;
using testing::linear;
using testing::Record;
using testing::sphere_mass;
using testing::stable_limit;
using testing::time_scale;
using testing::Watch;
using testing::watch;
using testing::wrap_work;

constexpr double kPi = std::numbers::pi;

// ---- grains exactly on a periodic face and on the slot's rim ---------------

// Zero gravity, periodic in x, y and z ([0, 4)^3), undamped: a grain exactly
// at the corner (0, 0, 0) and one given at the opposite corner (4, 4, 4) (on
// the hi faces: wrapped to (0, 0, 0) + ... when the world is assembled) less
// 1.001 / sqrt(3) along the diagonal, approaching along it: they meet across
// all three faces at once. Closed form: the relative velocity reverses (e = 1
// to within the shadow-energy error (omega0 dt)^2 / 4 of the guard's step),
// momentum is kept exactly up to round-off, and both grains stay in the box.
TEST(Stability, GrainsExactlyOnPeriodicFaces) {
  Scene s = testing::empty_scene();
  s.box.lo = Vec3(0, 0, 0);
  s.box.hi = Vec3(4, 4, 4);
  s.box.periodic = {true, true, true};
  s.contacts.default_law = linear(2e5, 0.0, 0.0);
  const Vec3 u = Vec3(1, 1, 1).normalized();
  const double v0 = 1.0;
  s.grains = {grain(Vec3(0, 0, 0), -0.5 * v0 * u), grain(Vec3(4, 4, 4) - 1.001 * u, 0.5 * v0 * u),
              grain(Vec3(2, 4, 2), Vec3::Zero()), grain(Vec3(4, 2, 0), Vec3::Zero())};
  const double m = sphere_mass(1.0);
  const double t_s = time_scale(2e5, 0.0, m / 2.0);
  s.run.time_step = 0.1 * t_s;
  Simulation sim(s);
  for (std::size_t i = 0; i < 4; ++i)
    for (int a = 0; a < 3; ++a) {
      EXPECT_GE(sim.grains().position(i)[a], 0.0);
      EXPECT_LT(sim.grains().position(i)[a], 4.0) << "grain " << sim.grains().id[i];
    }
  Watch w;
  w.max_overlap = 0.01;  // v0 sqrt(m_eff / k) = 1.1e-3
  w.every = 1;
  w.inside = [](const Grains& g, std::size_t i) {
    // Positions are wrapped at rebuilds: between them a grain strays by less than the skin.
    for (int a = 0; a < 3; ++a)
      if (g.position(i)[a] < -0.1 || g.position(i)[a] >= 4.1) return false;
    return true;
  };
  const Record r = watch(sim, 400, w);
  EXPECT_GT(r.max_overlap, 1e-4) << "they should have met across the faces";
  const Vec3 v_rel = sim.grains().velocity(at(sim, 1)) - sim.grains().velocity(at(sim, 0));
  const double dt = sim.dt(), w0 = std::sqrt(2e5 / (m / 2.0));
  EXPECT_NEAR(v_rel.dot(u) / v0, -1.0, std::pow(w0 * dt, 2) / 4.0);
  Vec3 p = Vec3::Zero();
  for (std::size_t i = 0; i < 4; ++i) p += m * sim.grains().velocity(i);
  EXPECT_LT(p.norm(), 1e-12);
  // The guard refuses a step above its limit. (No forced run here: a single
  // impact at a step past the limit is resolved badly, not unboundedly; the
  // other cases force runs with lasting contacts.)
  expect_guard_protects(s, t_s, "grain-grain", 0.0, 0);
}

// A small channel (2W = 8, slot 2: the rims at x = 3 and 5), the slot open,
// grains resting on the plate under gravity at its equilibrium overlap: one
// exactly over each rim (the face and the edge meet under it: the normal is
// +y either way, it stays), one on the periodic depth's face z = 0, one 1e-3
// inside the slot at each rim (the edge pushes it in, it tips and falls
// through, re-enters at the top through the wrap and falls through again:
// the wrap's input counted), and a stack of two (a lasting grain-grain
// contact). Soft contacts (k_n = 2000, the quick channel's).
TEST(Stability, GrainsOnTheRimOfTheSlot) {
  Scene s;
  s.species = {{"large", 1.0, 1.0}};
  s.contacts.default_law = linear(2000.0, 20.0, 0.5);
  ChannelSpec c;
  c.width = 8, c.height = 12, c.depth = 3, c.slot_width = 2;
  c.counts = {{"large", 7}};
  s.channel = c;
  const double m = sphere_mass(1.0);
  const double t_s = time_scale(2000.0, 20.0, m / 2.0);
  s.run.time_step = 0.1 * t_s;
  Simulation sim(s);
  ChannelProtocol protocol(sim);
  const double eq = 0.5 - m / 2000.0;  // centre height at rest on the plate
  // The stack: the bottom grain carries both weights, 2 m g / k_n into the
  // plate; the top one sits m g / k_n into it.
  const double stack = 0.5 - 2.0 * m / 2000.0;
  const std::vector<Vec3> at_rest = {{3.0, eq, 1.5},
                                     {5.0, eq, 1.5},
                                     {1.0, eq, 0.0},
                                     {3.001, eq, 0.0},
                                     {4.999, eq, 0.0},
                                     {6.5, stack, 1.5},
                                     {6.5, stack + 1.0 - m / 2000.0, 1.5}};
  Grains& g = sim.grains();
  for (std::size_t i = 0; i < g.size(); ++i) {
    g.set_position(i, at_rest[static_cast<std::size_t>(g.id[i])]);
    g.set_velocity(i, Vec3::Zero());
  }
  protocol.open();
  Watch w;
  w.max_overlap =
      0.01;  // resting: m g / k_n = 2.6e-4 d_p; falling through the slot touches nothing
  w.every = 20;
  w.inside = [](const Grains& gr, std::size_t i) { return gr.x[i] > 0.0 && gr.x[i] < 8.0; };
  const Record r = watch(sim, static_cast<long>(8.0 / sim.dt()), w);
  EXPECT_GE(protocol.discharged(), 2) << "the grains inside the rims should have fallen through";
  EXPECT_GT(r.wrap_work, 2.0 * m * 12.0 * 0.99) << "each pass through the wrap adds m g H";
  for (const std::int64_t id : {0, 1, 2, 5, 6}) {
    const std::size_t i = at(sim, id);
    EXPECT_NEAR(g.y[i], at_rest[static_cast<std::size_t>(id)].y(), 1e-6)
        << "grain " << id << " should rest where it was";
  }
  EXPECT_NEAR(g.x[at(sim, 0)], 3.0, 1e-9);
  EXPECT_NEAR(g.x[at(sim, 1)], 5.0, 1e-9);
  Scene forced = s;
  // Forced: grains placed by hand again in a fresh world, then 2% above the
  // stack's grain-grain limit.
  forced.run.time_step = 1.02 * stable_limit(2000.0, 20.0, m / 2.0);
  forced.run.time_step_fraction = 1.0;
  Simulation bad(forced);
  ChannelProtocol bad_protocol(bad);
  Grains& b = bad.grains();
  for (std::size_t i = 0; i < b.size(); ++i) {
    b.set_position(i, at_rest[static_cast<std::size_t>(b.id[i])]);
    b.set_velocity(i, Vec3::Zero());
  }
  bad_protocol.open();
  EXPECT_THROW(bad.advance(20000), HealthError);
  s.run.time_step = 0.1 * t_s * 1.001;
  EXPECT_THROW(Simulation{s}, SceneError);
}

// ---- an insert surrounded by a jammed bed ----------------------------------

// An insert (D = 3, coated with d = 1 spheres on the channel's lattice,
// channel.hpp coat_cylinder) at (4, 3) in a box 8 wide and 2.5 deep (walls at
// x = 0 and 8, a floor, periodic depth); 120 grains of d = 1 and 160 of 0.5
// poured from above it come to rest around, on and under it, jammed between
// the insert, the walls and the floor. k_n = 2e4 and gamma_n = 200 (dt =
// 3.5e-4 at the guard's step; softer than Silbert's to keep the test short).
// No grain gets into the coating: every centre stays outside the circle of
// the coating's centres, D/2 - 1/2 from the axis. The bed's weight, about 7
// layers (3.5 m g per column), presses a contact by about 1e-4 d_p; impacts
// from the fall (v <= 5) by v sqrt(m_eff / k_n) = 0.01 for a small pair, 2%
// of its diameter: the bound 5%.
TEST(Stability, InsertInAJammedBed) {
  const double k = 2e4, gamma_n = 200.0, D = 3.0, depth = 2.5;
  Scene s;
  s.box.lo = Vec3(0, 0, 0);
  s.box.hi = Vec3(8, 20, depth);
  s.box.periodic = {false, false, true};
  s.species = {{"large", 1.0, 1.0}, {"small", 0.5, 1.0}};
  s.walls = {{"left", Vec3(0, 0, 0), Vec3(1, 0, 0)},
             {"right", Vec3(8, 0, 0), Vec3(-1, 0, 0)},
             {"floor", Vec3(0, 0, 0), Vec3(0, 1, 0)}};
  s.contacts.default_law = linear(k, gamma_n, 0.5);
  RandomFill f;
  f.lo = Vec3(0, 5, 0), f.hi = Vec3(8, 18, depth);
  f.counts = {{"large", 120}, {"small", 160}};
  f.seed = 3;
  s.fills = {f};
  const double m_small = sphere_mass(0.5);
  const double t_s = time_scale(k, gamma_n, m_small / 2.0);
  s.run.time_step = 0.1 * t_s;
  Simulation sim(s);
  const Insert ins{4.0, 3.0, D};
  sim.add_body(SphereSetBody{"inserts", coat_cylinder(ins, depth, 1.0), 0.5});
  Watch w;
  w.max_overlap = 0.05;
  w.every = 100;
  const double rc = 0.5 * D - 0.5;
  w.inside = [&](const Grains& g, std::size_t i) {
    return g.x[i] > 0.0 && g.x[i] < 8.0 && g.y[i] > 0.0 &&
           std::hypot(g.x[i] - ins.x, g.y[i] - ins.height) > rc;
  };
  watch(sim, static_cast<long>(14.0 / sim.dt()), w);
  // Jammed: at rest (mean kinetic energy per grain below 1e-3 m g d of a
  // large grain, speeds ~0.04 sqrt(g d); the fall released ~5 m g d per grain),
  // with grains beside, on and under the insert.
  EXPECT_LT(sim.energies().kinetic() / 280.0, 1e-3 * sphere_mass(1.0));
  int beside = 0, on_top = 0, under = 0;
  const Grains& g = sim.grains();
  for (std::size_t i = 0; i < g.size(); ++i) {
    const double dx = std::abs(g.x[i] - ins.x);
    if (std::abs(g.y[i] - ins.height) < 1.0 && dx > 0.5 * D) ++beside;
    if (g.y[i] > ins.height + 0.5 * D && dx < 1.0) ++on_top;
    if (g.y[i] < ins.height - 0.5 * D && dx < 1.0) ++under;
  }
  EXPECT_GT(beside, 20);
  EXPECT_GT(on_top, 10);
  EXPECT_GT(under, 3);
  // The refused step, and the forced one 2% above the small grains' limit
  // against the floor and the coating (m_eff = m): the jammed bed goes bad.
  expect_guard_protects(s, t_s, "small-small", stable_limit(k, gamma_n, m_small), 20000);
}

}  // namespace
}  // namespace granflow
