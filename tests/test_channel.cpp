// The channel scene: the plate and its slot, the feed stream through the
// periodic wrap, the inserts and their coating, and the discharge rate.
#include <gtest/gtest.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <numbers>
#include <set>
#include <string>
#include <variant>
#include <vector>

#include "granflow/channel.hpp"
#include "granflow/channel_geometry.hpp"
#include "granflow/measure/bed.hpp"
#include "scene_builders.hpp"

namespace granflow {
namespace {

// A small channel: 2W = 16, H = 30, B = 3, d_E = 6, 2400 grains (1:1).
Scene small_channel(std::uint64_t per_species = 1200) {
  Scene s;
  s.species = {{"large", 1.0, 1.0}, {"small", 0.5, 1.0}};
  ChannelSpec c;
  c.width = 16, c.height = 30, c.depth = 3, c.slot_width = 6;
  c.counts = {{"large", per_species}, {"small", per_species}};
  c.seed = 4;
  c.settle_kinetic_energy = 1e-3;
  c.settle_max_time = 100;
  s.channel = c;
  s.run.time_step = 1e-4;
  return s;
}

void expect_all_grains_accounted(const Simulation& sim, std::size_t n) {
  const Grains& g = sim.grains();
  ASSERT_EQ(g.size(), n);
  std::set<std::int64_t> ids(g.id.begin(), g.id.end());
  ASSERT_EQ(ids.size(), n) << "a grain was duplicated";
  EXPECT_EQ(*ids.rbegin(), static_cast<std::int64_t>(n) - 1);
  const Box& box = sim.box();
  // Positions are wrapped at rebuilds; between them a grain strays by less
  // than half the skin (0.05) beyond a periodic face.
  for (std::size_t i = 0; i < n; ++i) {
    ASSERT_TRUE(std::isfinite(g.x[i]) && std::isfinite(g.y[i]) && std::isfinite(g.z[i]));
    EXPECT_GT(g.x[i], box.lo.x()) << "grain " << g.id[i] << " left through a wall";
    EXPECT_LT(g.x[i], box.hi.x()) << "grain " << g.id[i] << " left through a wall";
    EXPECT_GT(g.y[i], box.lo.y() - 0.05);
    EXPECT_LT(g.y[i], box.hi.y() + 0.05);
    EXPECT_GT(g.z[i], box.lo.z() - 0.05);
    EXPECT_LT(g.z[i], box.hi.z() + 0.05);
  }
}

TEST(Channel, ClosedPlateHoldsTheBedAndTheFlowKeepsEveryGrain) {
  Simulation sim(small_channel());
  const std::size_t n = sim.grains().size();
  ASSERT_EQ(n, 2400u);
  ChannelProtocol protocol(sim);
  const SettleReport settled = protocol.settle();
  // Closed: nothing passed the plate, and the bed rests on it.
  for (double y : sim.grains().y) ASSERT_GT(y, 0.0) << "a grain fell through the closed plate";
  EXPECT_LT(settled.kinetic_per_grain, settled.threshold);
  // The bed: 2400 grains of volume 1200 pi/6 (1 + 1/8) = 706.9 over 16 x 3
  // at a random packing fraction 0.58-0.64 stands 23.0-25.4 high.
  EXPECT_GT(settled.bed_height, 21.5);
  EXPECT_LT(settled.bed_height, 26.5);
  expect_all_grains_accounted(sim, n);

  protocol.open();
  sim.advance(100000);  // 10 time units of flow
  EXPECT_GT(protocol.discharged(), 100) << "grains must leave through the slot";
  expect_all_grains_accounted(sim, n);
}

// The fill (2400 grains at solids fraction 0.25 over 16 x 3: 59 high) starts
// above H = 30. The roof closes at the first check at which every grain is
// below H - d: the box takes the height H, periodic, slot still closed, so the
// closed plate is floor and roof. From then on no grain crosses H: the roof
// turns back what the last of the fill splashes up (without it a grain passing
// H would wrap to the bottom and the wrap counter would count it).
TEST(Channel, RoofClosesOnceTheFillIsBelowHAndNothingCrossesIt) {
  Simulation sim(small_channel());
  ChannelProtocol protocol(sim);
  const double H = 30.0, d = 1.0;
  ASSERT_FALSE(protocol.covered());
  ASSERT_GT(sim.box().hi.y(), H) << "the fill must start above H for this test";
  auto top = [&] {
    return *std::max_element(sim.grains().y.begin(), sim.grains().y.end());
  };
  SettleReport rep;
  bool settled = false;
  int open_checks = 0, covered_checks = 0;
  // The fill lands and splashes within ~5 time units of the roof closing: 20
  // checks (5 time units) of it, or the whole settling if that is shorter.
  while (!settled && covered_checks < 20) {
    sim.advance(protocol.settle_check_steps());
    const double top_before = top();
    const bool was = protocol.covered();
    settled = protocol.settle_check(rep);
    EXPECT_EQ(rep.covered, protocol.covered());
    if (!protocol.covered()) {
      EXPECT_GE(top_before, H - d) << "the roof must close once every grain is below H - d";
      EXPECT_FALSE(settled);
      ++open_checks;
      continue;
    }
    if (!was) {
      EXPECT_LT(top_before, H - d);
      EXPECT_DOUBLE_EQ(sim.box().hi.y(), H);
      EXPECT_TRUE(sim.box().periodic[1]);
      EXPECT_FALSE(sim.boundary_state().slot_open);
    }
    ++covered_checks;
    for (double y : sim.grains().y) {
      ASSERT_GT(y, 0.0) << "a grain passed the closed plate";
      ASSERT_LT(y, H) << "a grain passed the roof";
    }
  }
  EXPECT_GT(open_checks, 0);
  EXPECT_GT(covered_checks, 1);
  const auto& wraps = sim.neighbor_search().wrap_counts()[1];
  EXPECT_EQ(wraps[0], 0) << "a grain crossed the closed plate or the roof";
  EXPECT_EQ(wraps[1], 0) << "a grain crossed the closed plate or the roof";
  expect_all_grains_accounted(sim, 2400);
}

// The inserts' cross-sections are no room for grains: a disk's area between two
// heights is the integral of its chord (the whole disk pi r^2, a half pi r^2 / 2,
// a segment of height h = r/2: r^2 acos(1/2) - (r/2) sqrt(3/4) r), and the slab
// solids fraction and the bed height with inserts divide by the open room only.
TEST(Channel, InsertsCrossSectionsAreNoRoomForGrains) {
  const double pi = std::numbers::pi, r = 2.0;
  EXPECT_NEAR(disk_area_in_slab(r, 5.0, 0.0, 10.0), pi * r * r, 1e-12);
  EXPECT_NEAR(disk_area_in_slab(r, 5.0, 5.0, 10.0), 0.5 * pi * r * r, 1e-12);
  EXPECT_NEAR(disk_area_in_slab(r, 5.0, 6.0, 9.0),
              r * r * std::acos(0.5) - 0.5 * r * std::sqrt(0.75) * r, 1e-12);
  EXPECT_EQ(disk_area_in_slab(r, 5.0, 7.5, 9.0), 0.0);
  EXPECT_EQ(disk_area_in_slab(r, 5.0, 4.0, 4.0), 0.0);

  Simulation sim(small_channel());  // the grains as placed, before they fall
  const std::vector<Insert> inserts = {{5.0, 8.0, 4.0}};
  const Vec3 len = sim.box().length();
  const double whole = len.x() * len.z() * 12.0;
  const double open = whole - len.z() * disk_area_in_slab(2.0, 8.0, 3.0, 15.0);
  EXPECT_NEAR(slab_solids_fraction(sim, 3.0, 15.0, inserts),
              slab_solids_fraction(sim, 3.0, 15.0) * whole / open, 1e-12);
  // An insert wholly above the bed changes nothing below it; the bed's top
  // is found the same.
  const std::vector<Insert> above = {{5.0, bed_height(sim) + 10.0, 4.0}};
  EXPECT_EQ(bed_height(sim, above), bed_height(sim));
}

// Beverloo's law for a slot of width d_E and length B (the 2-D form, e.g.
// Nedderman, Statics and Kinematics of Granular Materials, 1992, ch. 10):
//   Q = C rho_b sqrt(g) B (d_E - k d)^{3/2},
// rho_b the bulk density (solids fraction x grain density). The free-fall arch
// argument behind it (grains fall freely from an arch of span d_E, reaching
// sqrt(g d_E)) gives C = 1 for a flat exit velocity profile and 2/3 for a
// parabolic one; fits report k of 1 to 2 grain diameters (Beverloo et al.
// 1961). With d the number-mean diameter 0.75 and k = 1.5 the measured C must
// fall in [0.5, 1.2]: wide, because d_E = 6 d is small, the mixture bidisperse
// and the channel narrow, all of which the law ignores.
TEST(Channel, DischargeRateSettlesNearBeverloo) {
  Scene s = small_channel();
  Simulation sim(s);
  ChannelProtocol protocol(sim);
  protocol.settle();
  const double phi = slab_solids_fraction(sim, 3.0, 15.0);
  protocol.open();
  sim.advance(50000);  // 5 time units for the flow to start
  std::vector<double> rates;
  for (int w = 0; w < 4; ++w) {
    const double m0 = protocol.discharged_mass(), t0 = sim.time();
    sim.advance(25000);
    rates.push_back((protocol.discharged_mass() - m0) / (sim.time() - t0));
  }
  // Steady: the windows agree within 25% (each holds ~100 grains, a
  // counting noise of ~10%, and the bed lowers by only ~2 d_p meanwhile).
  const double mean = (rates[0] + rates[1] + rates[2] + rates[3]) / 4.0;
  for (double r : rates) EXPECT_NEAR(r / mean, 1.0, 0.25) << "rate " << r << " mean " << mean;
  const double d = 0.75, k = 1.5;
  const double beverloo = phi * std::sqrt(1.0) * 3.0 * std::pow(6.0 - k * d, 1.5);
  const double c = mean / beverloo;
  EXPECT_GT(c, 0.5) << "mass rate " << mean << ", bulk fraction " << phi;
  EXPECT_LT(c, 1.2) << "mass rate " << mean << ", bulk fraction " << phi;
}

// A grain falling through the open slot close to its rim touches the rim: it
// is pushed towards the slot centre and passes without hitting a face.
TEST(Channel, GrainPassingTheSlotTouchesTheRim) {
  Scene s = small_channel(1);
  s.channel->counts = {{"large", 1}};
  Simulation sim(s);
  ChannelProtocol protocol(sim);
  Grains& g = sim.grains();
  // The rim at x = 8 - 3 = 5; centre 0.2 inside the opening, radius 0.5.
  g.set_position(0, Vec3(5.2, 1.0, 1.5));
  g.set_velocity(0, Vec3(0, -1, 0));
  protocol.open();
  bool touched = false, passed = false;
  for (int k = 0; k < 30000 && !passed; ++k) {
    sim.step();
    touched = touched || sim.contact_stats().contacts > 0;
    // Through the slot it falls below y = 0 and re-enters at the top.
    passed = g.y[0] < -0.6 || g.y[0] > 15.0;
  }
  EXPECT_TRUE(touched);
  EXPECT_TRUE(passed) << "the grain did not pass the slot";
  EXPECT_GT(g.vx[0], 0.0) << "the rim pushes the grain towards the slot centre";
}

TEST(Insert, CoatingIsAHexagonalLatticeWithoutSeams) {
  const double d = 1.0, depth = 5.0;
  const Insert ins{25.0, 15.0, 15.0};
  const std::vector<Vec3> c = coat_cylinder(ins, depth, d);
  const double rc = 0.5 * ins.diameter - 0.5 * d;
  for (const Vec3& p : c) {
    EXPECT_NEAR(std::hypot(p.x() - ins.x, p.y() - ins.height), rc, 1e-12);
    EXPECT_GE(p.z(), 0.0);
    EXPECT_LT(p.z(), depth);
  }
  // Every sphere has six neighbours at d to 1.03 d, counting across the z
  // seam (periodic depth) and the angular seam: a close-packed lattice
  // wrapped without a gap. Spacing along z is exactly depth / 5 = d.
  for (std::size_t i = 0; i < c.size(); ++i) {
    int near = 0;
    double closest = 1e9;
    for (std::size_t j = 0; j < c.size(); ++j) {
      if (i == j) continue;
      Vec3 dv = c[i] - c[j];
      dv.z() -= depth * std::round(dv.z() / depth);
      const double r = dv.norm();
      closest = std::min(closest, r);
      if (r < 1.03 * d) ++near;
    }
    EXPECT_EQ(near, 6) << "sphere " << i;
    EXPECT_GE(closest, d - 1e-9) << "coating spheres overlap";
  }
  // Count per unit area of the cylinder through the centres: a close-packed
  // layer of spacing d holds 2 / (sqrt(3) d^2); the wrapped one is stretched
  // by at most 3% in each direction.
  const double density = c.size() / (2.0 * std::numbers::pi * rc * depth);
  EXPECT_NEAR(density / (2.0 / (std::sqrt(3.0) * d * d)), 1.0, 0.04);
}

TEST(Insert, StaysPutAndKeepsTheFlowOut) {
  Scene s = small_channel();
  s.channel->inserts = {{8.0, 10.0, 7.0}};
  Simulation sim(s);
  ChannelProtocol protocol(sim);
  protocol.settle();
  const std::size_t before = sim.grains().size();
  const std::size_t removed = protocol.place_inserts();
  EXPECT_GT(removed, 0u);
  EXPECT_EQ(sim.grains().size(), before - removed);
  const Insert ins = s.channel->inserts[0];
  // Removal: no grain centre within D/2 + 0.5 of the axis.
  for (std::size_t i = 0; i < sim.grains().size(); ++i)
    ASSERT_GE(std::hypot(sim.grains().x[i] - ins.x, sim.grains().y[i] - ins.height),
              0.5 * ins.diameter + 0.5);
  const std::vector<Vec3> coating = coat_cylinder(ins, s.channel->depth, 1.0);
  protocol.open();
  sim.advance(50000);
  expect_all_grains_accounted(sim, before - removed);
  // The coating has not moved (it is never integrated) and no grain got
  // through it. The closest a grain can come is a small one (r = 1/4) nested
  // in the dimple of three coating spheres (r = 1/2) whose centres lie on the
  // cylinder of radius rc = D/2 - 1/2 about 1.06 apart: its centre is
  // sqrt(0.75^2 - 0.61^2) = 0.43 outside that cylinder. A grain squeezed
  // between two coating spheres into the core would be closer than 0.3.
  const Grains& g = sim.grains();
  const double rc = 0.5 * ins.diameter - 0.5;
  for (std::size_t i = 0; i < g.size(); ++i)
    ASSERT_GT(std::hypot(g.x[i] - ins.x, g.y[i] - ins.height), rc + 0.3) << "grain " << g.id[i];
  bool found = false;
  for (const auto& t : sim.terms())
    if (std::string(t->name()) == "grain-insert") found = true;
  EXPECT_TRUE(found);
  EXPECT_EQ(coating, coat_cylinder(ins, s.channel->depth, 1.0));
}

// A scene without inserts has no insert term at all.
TEST(Insert, SceneWithoutInsertsHasNoInsertCode) {
  Simulation sim(small_channel(10));
  std::set<std::string> names;
  for (const auto& t : sim.terms()) names.insert(t->name());
  EXPECT_EQ(names, (std::set<std::string>{"grain-grain", "grain-wall", "grain-plate"}));
}

// The channel is expanded once, into its layout: the fill box, the walls
// "left" and "right", the plate with its slot, the fill; the covered box and
// the inserts' coating for the protocol. The scene stays as it was given
// (validated): no box, walls or fills of its own, through the whole protocol.
TEST(Layout, ChannelIsExpandedOnceAndTheSceneIsNotChanged) {
  Scene s = small_channel(50);
  s.channel->inserts = {{4.0, 8.0, 3.0}, {12.0, 8.0, 3.0}};
  Scene given = s;
  validate(given);
  Simulation sim(s);
  const Layout& layout = sim.layout();
  ASSERT_EQ(layout.bodies.size(), 2u);
  const auto* walls = std::get_if<PlaneWallsBody>(&layout.bodies[0]);
  ASSERT_NE(walls, nullptr);
  EXPECT_EQ(walls->names(), (std::vector<std::string>{"left", "right"}));
  EXPECT_EQ(walls->walls[1].point, Vec3(16, 0, 0));
  const auto* plate = std::get_if<SlotPlateBody>(&layout.bodies[1]);
  ASSERT_NE(plate, nullptr);
  EXPECT_EQ(plate->slot_centre, 8.0);
  EXPECT_EQ(plate->slot_width, 6.0);
  ASSERT_EQ(layout.fills.size(), 1u);
  // The fill at a solids fraction of 0.25: 50 grains of each size, volume
  // 50 pi/6 (1 + 1/8), over 16 x 3; the box at least H high.
  EXPECT_NEAR(layout.fills[0].hi.y(), 50.0 * std::numbers::pi / 6.0 * 1.125 / (0.25 * 16 * 3),
              1e-12);
  EXPECT_EQ(layout.box.hi, Vec3(16, 30, 3));
  EXPECT_EQ(layout.box.periodic, (std::array<bool, 3>{false, false, true}));
  ASSERT_TRUE(layout.covered_box && layout.inserts);
  EXPECT_EQ(layout.covered_box->hi.y(), 30.0);
  EXPECT_TRUE(layout.covered_box->periodic[1]);
  std::vector<Vec3> coating = coat_cylinder(s.channel->inserts[0], 3.0, 1.0);
  const std::vector<Vec3> second = coat_cylinder(s.channel->inserts[1], 3.0, 1.0);
  coating.insert(coating.end(), second.begin(), second.end());
  EXPECT_EQ(layout.inserts->centres, coating);
  EXPECT_EQ(layout.inserts->radius, 0.5);
  // Every body the layout names may be named by a contact pair, and only those.
  std::vector<std::string> named;
  for (const StaticBody& b : layout.bodies)
    for (const std::string& n : body_names(b)) named.push_back(n);
  for (const std::string& n : layout.inserts->names()) named.push_back(n);
  EXPECT_EQ(named, static_body_names(given));

  ChannelProtocol protocol(sim);
  protocol.settle();
  protocol.place_inserts();
  protocol.open();
  sim.advance(10);
  EXPECT_TRUE(sim.scene().walls.empty());
  EXPECT_TRUE(sim.scene().fills.empty());
  EXPECT_EQ(sim.scene().box.hi, given.box.hi);
  EXPECT_EQ(sim.box().hi.y(), 30.0);
  // The guard has a row per species and body, the inserts' with the kind's
  // effective radius r R / (r + R).
  bool inserts_row = false;
  for (const PairTiming& p : sim.time_step_report().pairs)
    if (p.b == "inserts" && p.a == "small") {
      inserts_row = true;
      EXPECT_DOUBLE_EQ(p.r_eff, 0.25 * 0.5 / 0.75);
    }
  EXPECT_TRUE(inserts_row);
}

// A body added during a run is saved with its kind in the checkpoint and
// rebuilt from it; a kind this engine does not know is refused by name.
TEST(Layout, AddedBodiesSurviveACheckpointByKind) {
  Scene s = small_channel(50);
  s.channel->inserts = {{8.0, 8.0, 3.0}};
  Simulation a(s);
  ChannelProtocol pa(a);
  pa.place_inserts();
  a.advance(20);
  StateWriter w;
  a.save_state(w);
  Simulation b(s);
  StateReader r(w.bytes(), "SIM");
  b.restore_state(r);
  ASSERT_EQ(b.terms().size(), a.terms().size());
  EXPECT_EQ(std::string(b.terms().back()->name()), "grain-insert");
  a.advance(20), b.advance(20);
  EXPECT_EQ(a.grains().x, b.grains().x);

  StateWriter bad;
  bad.str("cone");
  StateReader rb(bad.bytes(), "SIM");
  try {
    restore_body(rb);
    ADD_FAILURE() << "an unknown kind was restored";
  } catch (const StateError& e) {
    EXPECT_NE(std::string(e.what()).find("kind 'cone'"), std::string::npos) << e.what();
  }
}

// A frictionless scene keeps no tangential history anywhere; a frictional one
// keeps one entry per listed contact.
TEST(Assembly, FrictionlessSceneKeepsNoTangentialHistory) {
  for (double mu : {0.0, 0.5}) {
    Scene s = small_channel(50);
    s.channel->inserts = {{8.0, 10.0, 5.0}};
    LinearSpringDashpot l;
    l.mu = mu;
    s.contacts.default_law = l;
    Simulation sim(s);
    ChannelProtocol protocol(sim);
    protocol.place_inserts();
    sim.advance(2000);
    EXPECT_EQ(sim.frictional(), mu > 0.0);
    for (const auto& t : sim.terms()) {
      if (mu == 0.0) EXPECT_EQ(t->history_size(), 0u) << t->name();
      else EXPECT_EQ(t->history_size(), t->list_size()) << t->name();
    }
  }
}

}  // namespace
}  // namespace granflow
