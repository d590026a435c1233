// The coordination measurement (granflow/measure/coordination.hpp) against
// the lattices' coordination numbers, and its place in the measure section.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <string>
#include <vector>

#include "granflow/measure/component.hpp"
#include "granflow/measure/coordination.hpp"
#include "granflow/scenefile.hpp"
#include "granflow/v1/scene.pb.h"
#include "scene_builders.hpp"

namespace granflow {
namespace {

using testing::grain;

// Grains of diameter 1 at the sites of a cubic lattice of `cells`^3 cells of
// side a, a cell's sites given as fractions of a, in a box periodic on every
// axis: the lattice repeats across the faces, so every grain has the
// lattice's own neighbours.
Scene lattice(const std::vector<Vec3>& basis, double a, int cells) {
  Scene s = testing::empty_scene();
  s.box.lo = Vec3::Zero();
  s.box.hi = Vec3::Constant(a * cells);
  s.box.periodic = {true, true, true};
  for (int i = 0; i < cells; ++i)
    for (int j = 0; j < cells; ++j)
      for (int k = 0; k < cells; ++k)
        for (const Vec3& b : basis)
          s.grains.push_back(grain((Vec3(i, j, k) + b + Vec3::Constant(0.25)) * a, Vec3::Zero()));
  return s;
}

const std::vector<Vec3> kSimpleCubic = {Vec3::Zero()};
const std::vector<Vec3> kFaceCentred = {Vec3::Zero(), Vec3(0.5, 0.5, 0), Vec3(0.5, 0, 0.5),
                                        Vec3(0, 0.5, 0.5)};

// Nearest neighbours 0.998 apart (an overlap of 0.002 d): simple cubic has 6,
// face-centred cubic 12; 1.002 apart none touches, though all are in the
// neighbour list's skin.
TEST(Coordination, LatticesHaveTheirCoordinationNumbers) {
  struct Case {
    const char* name;
    const std::vector<Vec3>& basis;
    double cell_per_neighbour;  // cell side / nearest-neighbour distance
    double z;
  };
  for (const Case& c : {Case{"simple cubic", kSimpleCubic, 1.0, 6.0},
                        Case{"face-centred cubic", kFaceCentred, std::sqrt(2.0), 12.0}}) {
    for (const double spacing : {0.998, 1.002}) {
      const Scene s = lattice(c.basis, spacing * c.cell_per_neighbour, 4);
      const Simulation sim(s);
      const measure::Coordination got = measure::coordination(sim);
      const double z = spacing < 1.0 ? c.z : 0.0;
      EXPECT_EQ(got.grains, s.grains.size()) << c.name;
      EXPECT_EQ(got.grain_contacts, static_cast<std::size_t>(z * s.grains.size() / 2))
          << c.name << " at " << spacing;
      EXPECT_DOUBLE_EQ(got.number(), z) << c.name << " at " << spacing;
      EXPECT_EQ(got.body_contacts, 0u) << c.name;
    }
  }
}

// A layer of grains 1.5 apart resting on a plane wall, each pressing into it
// by 0.001: one contact with a body per grain, none between grains. A second
// layer stacked exactly on the first adds one grain contact per stacked pair.
TEST(Coordination, ContactsWithBodiesAreCountedApart) {
  for (const bool stacked : {false, true}) {
    Scene s = testing::empty_scene();
    s.box.lo = Vec3(0, 0, 0), s.box.hi = Vec3(6, 6, 6);
    s.box.periodic = {true, false, true};
    s.walls = {{"floor", Vec3(0, 0, 0), Vec3(0, 1, 0)}, {"roof", Vec3(0, 6, 0), Vec3(0, -1, 0)}};
    for (int i = 0; i < 4; ++i)
      for (int k = 0; k < 4; ++k) {
        s.grains.push_back(grain(Vec3(0.75 + 1.5 * i, 0.499, 0.75 + 1.5 * k), Vec3::Zero()));
        if (stacked)
          s.grains.push_back(grain(Vec3(0.75 + 1.5 * i, 1.497, 0.75 + 1.5 * k), Vec3::Zero()));
      }
    const Simulation sim(s);
    const measure::Coordination got = measure::coordination(sim);
    const double n = static_cast<double>(s.grains.size());
    EXPECT_EQ(got.body_contacts, 16u);
    EXPECT_DOUBLE_EQ(got.bodies_per_grain(), 16.0 / n);
    EXPECT_EQ(got.grain_contacts, stacked ? 16u : 0u);
    EXPECT_DOUBLE_EQ(got.number(), stacked ? 2.0 * 16.0 / n : 0.0);
  }
}

TEST(Coordination, NoGrainsHaveNoCoordinationNumber) {
  const measure::Coordination none;
  EXPECT_TRUE(std::isnan(none.number()));
  EXPECT_TRUE(std::isnan(none.bodies_per_grain()));
}

// Not a measurement of the paper: an absent measure section, or one made
// explicit for a setting, leaves it out; a section that names it has it.
TEST(Coordination, IsMeasuredOnlyWhenAskedFor) {
  const std::vector<std::string> paper = measure::asked(MeasureSpec{});
  EXPECT_EQ(std::count(paper.begin(), paper.end(), "coordination"), 0);
  PresetOptions o;
  o.depth = 3.0;
  v1::Scene p = preset_scene("no-insert", o);
  p.clear_measure();
  EXPECT_FALSE(scene_from_proto(p).measure.value_or(MeasureSpec{}).coordination);
  explicit_measure(p);
  EXPECT_FALSE(p.measure().has_coordination());
  EXPECT_TRUE(p.measure().has_bed());
  p.mutable_measure()->mutable_coordination();
  const Scene asked = scene_from_proto(p);
  ASSERT_TRUE(asked.measure.has_value());
  EXPECT_TRUE(asked.measure->coordination);
  const std::vector<std::string> names = measure::asked(*asked.measure);
  EXPECT_EQ(names.back(), "coordination");
}

}  // namespace
}  // namespace granflow
