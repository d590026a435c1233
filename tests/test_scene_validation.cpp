// validate(): every way a scene can be wrong is refused with the field's schema
// path and a message that states the bound; a sound scene passes unchanged
// except for the normalisations validate() promises.
#include <gtest/gtest.h>

#include <cmath>
#include <limits>
#include <string>
#include <vector>

#include "granflow/scene.hpp"

#include "scene_errors.hpp"

namespace granflow {
namespace {

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();
constexpr double kInf = std::numeric_limits<double>::infinity();

// A small sound scene: a 20 x 20 x 5 box periodic in z, two side walls and a
// floor, two species, one explicit grain and one fill.
Scene valid_scene() {
  Scene s;
  s.name = "valid";
  s.box.lo = {0, 0, 0};
  s.box.hi = {20, 20, 5};
  s.box.periodic = {false, false, true};
  s.species = {{"large", 1.0, 1.0}, {"small", 0.5, 1.0}};
  s.walls = {{"left", {0, 0, 0}, {1, 0, 0}},
             {"right", {20, 0, 0}, {-1, 0, 0}},
             {"floor", {0, 0, 0}, {0, 1, 0}}};
  s.contacts.default_law = LinearSpringDashpot{};
  s.contacts.pairs = {{"large", "small", LinearSpringDashpot{}},
                      {"small", "wall", LinearSpringDashpot{}}};
  ExplicitGrain g;
  g.position = {10, 15, 2.5};
  g.diameter = 1.0;
  g.species = "large";
  s.grains = {g};
  RandomFill f;
  f.lo = {0, 0, 0};
  f.hi = {20, 10, 5};
  f.counts = {{"large", 100}, {"small", 100}};
  s.fills = {f};
  return s;
}

Scene hertz_scene() {
  Scene s = valid_scene();
  s.contacts.default_law = HertzMindlin{};
  s.contacts.pairs = {{"large", "small", HertzMindlin{}}};
  return s;
}

LinearSpringDashpot& linear_default(Scene& s) {
  return std::get<LinearSpringDashpot>(s.contacts.default_law);
}

HertzMindlin& hertz_default(Scene& s) { return std::get<HertzMindlin>(s.contacts.default_law); }

// validate(s) throws a SceneError whose field() is `field` and whose message
// contains every one of `parts`.
::testing::AssertionResult refuses(Scene s, const std::string& field,
                                   const std::vector<std::string>& parts) {
  return testing::throws_scene_error([&] { validate(s); }, field, parts);
}

TEST(SceneValidation, ValidScenePasses) {
  Scene s = valid_scene();
  s.walls[2].normal = {0, 2, 0};
  s.walls.push_back({"slope", {0, 0, 0}, {3, 4, 0}});
  ASSERT_NO_THROW(validate(s));
  EXPECT_EQ(s.walls[2].normal, Vec3(0, 1, 0));
  EXPECT_NEAR(s.walls[3].normal.x(), 0.6, 1e-15);
  EXPECT_NEAR(s.walls[3].normal.y(), 0.8, 1e-15);
  EXPECT_EQ(s.species.size(), 2u);
  // Validating twice changes nothing more.
  const Scene once = s;
  ASSERT_NO_THROW(validate(s));
  EXPECT_EQ(s.walls[3].normal, once.walls[3].normal);
}

TEST(SceneValidation, HertzScenePasses) {
  Scene s = hertz_scene();
  EXPECT_NO_THROW(validate(s));
}

TEST(SceneValidation, NoSpeciesGetsDefault) {
  Scene s = valid_scene();
  s.species.clear();
  s.contacts.pairs.clear();
  s.fills.clear();
  s.grains[0].species = "";
  ASSERT_NO_THROW(validate(s));
  ASSERT_EQ(s.species.size(), 1u);
  EXPECT_EQ(s.species[0].name, "default");
  EXPECT_EQ(s.species[0].diameter, 1.0);
  EXPECT_EQ(s.species[0].density, 1.0);
}

TEST(SceneValidation, SpeciesIndex) {
  Scene s = valid_scene();
  EXPECT_EQ(species_index(s, ""), 0);
  EXPECT_EQ(species_index(s, "large"), 0);
  EXPECT_EQ(species_index(s, "small"), 1);
  try {
    species_index(s, "medium");
    FAIL() << "no error for an unknown species";
  } catch (const SceneError& e) {
    EXPECT_NE(std::string(e.what()).find("\"medium\""), std::string::npos) << e.what();
  }
}

TEST(SceneValidation, Box) {
  Scene s = valid_scene();
  s.box.lo.y() = 5;
  s.box.hi.y() = 0;
  EXPECT_TRUE(refuses(s, "box.hi.y", {"box.hi.y: 0 must exceed box.lo.y = 5"}));
  s = valid_scene();
  s.box.hi.x() = 0;
  EXPECT_TRUE(refuses(s, "box.hi.x", {"0 must exceed box.lo.x = 0"}));
  s = valid_scene();
  s.box.lo.x() = kNaN;
  EXPECT_TRUE(refuses(s, "box.lo.x", {"finite"}));
  s = valid_scene();
  s.box.hi.z() = kInf;
  EXPECT_TRUE(refuses(s, "box.hi.z", {"inf", "finite"}));
}

TEST(SceneValidation, Gravity) {
  Scene s = valid_scene();
  s.gravity.y() = -kInf;
  EXPECT_TRUE(refuses(s, "gravity.y", {"-inf must be a finite number"}));
}

TEST(SceneValidation, PeriodicLengthMustExceedTwiceTheCutoff) {
  Scene s = valid_scene();
  s.box.hi.z() = 2.2;  // 2 x (1 x (1 + 0.1)) = 2.2: not greater
  s.fills[0].hi.z() = 2.2;
  s.grains[0].position.z() = 1;
  EXPECT_TRUE(refuses(
      s, "box.hi.z",
      {"periodic length 2.2", "largest diameter 1", "run.skin 0.1", "= 2.2", "periodic images"}));
  s.box.hi.z() = 2.3;
  EXPECT_NO_THROW(validate(s));
  // An explicit grain larger than every species sets the cutoff.
  s.grains[0].diameter = 1.5;
  EXPECT_TRUE(refuses(s, "box.hi.z", {"largest diameter 1.5", "= 3.3"}));
  // A non-periodic axis has no such bound.
  s = valid_scene();
  s.box.periodic = {false, false, false};
  s.box.hi.z() = 2;
  s.fills[0].hi.z() = 2;
  s.grains[0].position.z() = 1;
  EXPECT_NO_THROW(validate(s));
}

TEST(SceneValidation, Species) {
  Scene s = valid_scene();
  s.species[1].diameter = 0;
  EXPECT_TRUE(refuses(s, "species[1].diameter", {"0 must be > 0"}));
  s = valid_scene();
  s.species[0].density = -1;
  EXPECT_TRUE(refuses(s, "species[0].density", {"-1 must be > 0"}));
  s = valid_scene();
  s.species[1].diameter = kNaN;
  EXPECT_TRUE(refuses(s, "species[1].diameter", {"finite"}));
  s = valid_scene();
  s.species[1].name = "";
  EXPECT_TRUE(refuses(s, "species[1].name", {"must not be empty"}));
  s = valid_scene();
  s.species[1].name = "large";
  EXPECT_TRUE(refuses(s, "species[1].name", {"\"large\"", "species[0]", "unique"}));
  s = valid_scene();
  s.species[0].name = "wall";
  EXPECT_TRUE(refuses(s, "species[0].name", {"reserved"}));
}

TEST(SceneValidation, Walls) {
  Scene s = valid_scene();
  s.walls[1].normal = {0, 0, 0};
  EXPECT_TRUE(refuses(s, "walls[1].normal", {"(0, 0, 0)", "non-zero"}));
  s = valid_scene();
  s.walls[0].point.z() = kNaN;
  EXPECT_TRUE(refuses(s, "walls[0].point.z", {"finite"}));
  s = valid_scene();
  s.walls[2].normal.x() = kInf;
  EXPECT_TRUE(refuses(s, "walls[2].normal.x", {"finite"}));
  s = valid_scene();
  s.walls[2].name = "left";
  EXPECT_TRUE(refuses(s, "walls[2].name", {"\"left\"", "walls[0]", "unique"}));
  // Unnamed walls need no unique names.
  s = valid_scene();
  s.walls[0].name = s.walls[1].name = "";
  EXPECT_NO_THROW(validate(s));
}

TEST(SceneValidation, LinearLawParameters) {
  const std::string p = "contacts.default_law.linear.";
  Scene s = valid_scene();
  linear_default(s).k_n = 0;
  EXPECT_TRUE(refuses(s, p + "k_n", {"0 must be > 0"}));
  s = valid_scene();
  linear_default(s).k_t = -1;
  EXPECT_TRUE(refuses(s, p + "k_t", {"-1 must be >= 0"}));
  s = valid_scene();
  linear_default(s).gamma_n = -2;
  EXPECT_TRUE(refuses(s, p + "gamma_n", {"-2 must be >= 0"}));
  s = valid_scene();
  linear_default(s).gamma_t = -3;
  EXPECT_TRUE(refuses(s, p + "gamma_t", {"-3 must be >= 0"}));
  s = valid_scene();
  linear_default(s).mu = -0.1;
  EXPECT_TRUE(refuses(s, p + "mu", {"-0.1 must be >= 0"}));
  s = valid_scene();
  linear_default(s).mu = kNaN;
  EXPECT_TRUE(refuses(s, p + "mu", {"finite"}));
  s = valid_scene();
  linear_default(s).tangential_stiffness_ratio = -0.5;
  EXPECT_TRUE(refuses(s, p + "tangential_stiffness_ratio", {"-0.5 must be >= 0"}));
}

TEST(SceneValidation, LinearLawRestitutionAndContactTime) {
  const std::string p = "contacts.default_law.linear.";
  Scene s = valid_scene();
  linear_default(s).restitution = 0.9;
  linear_default(s).contact_time = 1e-3;
  EXPECT_NO_THROW(validate(s));
  linear_default(s).restitution = 1.0;
  EXPECT_NO_THROW(validate(s));
  linear_default(s).restitution = 1.5;
  EXPECT_TRUE(refuses(s, p + "restitution", {"1.5 must be in (0, 1]"}));
  linear_default(s).restitution = 0.0;
  EXPECT_TRUE(refuses(s, p + "restitution", {"0 must be in (0, 1]"}));
  linear_default(s).restitution = 0.9;
  linear_default(s).contact_time = 0.0;
  EXPECT_TRUE(refuses(s, p + "contact_time", {"0 must be > 0"}));
  linear_default(s).contact_time.reset();
  EXPECT_TRUE(refuses(s, p + "contact_time", {"missing", "restitution = 0.9", "together"}));
  linear_default(s).restitution.reset();
  linear_default(s).contact_time = 2e-3;
  EXPECT_TRUE(refuses(s, p + "restitution", {"missing", "contact_time = 0.002", "together"}));
}

TEST(SceneValidation, HertzMindlinParameters) {
  const std::string p = "contacts.default_law.hertz_mindlin.";
  Scene s = hertz_scene();
  hertz_default(s).youngs_modulus = 0;
  EXPECT_TRUE(refuses(s, p + "youngs_modulus", {"0 must be > 0"}));
  s = hertz_scene();
  hertz_default(s).poisson_ratio = 0.5;
  EXPECT_TRUE(refuses(s, p + "poisson_ratio", {"0.5 must be in (-1, 0.5)"}));
  hertz_default(s).poisson_ratio = -1;
  EXPECT_TRUE(refuses(s, p + "poisson_ratio", {"-1 must be in (-1, 0.5)"}));
  hertz_default(s).poisson_ratio = -0.99;
  EXPECT_NO_THROW(validate(s));
  s = hertz_scene();
  hertz_default(s).restitution = 0;
  EXPECT_TRUE(refuses(s, p + "restitution", {"0 must be in (0, 1]"}));
  s = hertz_scene();
  hertz_default(s).mu = -1;
  EXPECT_TRUE(refuses(s, p + "mu", {"-1 must be >= 0"}));
}

TEST(SceneValidation, ContactPairs) {
  Scene s = valid_scene();
  s.contacts.pairs[0].a = "big";
  EXPECT_TRUE(
      refuses(s, "contacts.pairs[0].a", {"\"big\" names no species", "\"large\"", "\"small\""}));
  s = valid_scene();
  s.contacts.pairs[1].b = "";
  EXPECT_TRUE(refuses(s, "contacts.pairs[1].b", {"species, \"wall\" or a static body"}));
  s = valid_scene();
  s.contacts.pairs[1].a = "wall";
  EXPECT_TRUE(refuses(s, "contacts.pairs[1]", {"two static bodies never touch"}));
  s = valid_scene();
  s.contacts.pairs.push_back({"small", "large", LinearSpringDashpot{}});
  EXPECT_TRUE(refuses(s, "contacts.pairs[2]", {"listed twice"}));
  s = valid_scene();
  std::get<LinearSpringDashpot>(s.contacts.pairs[1].law).mu = -1;
  EXPECT_TRUE(refuses(s, "contacts.pairs[1].law.linear.mu", {"-1 must be >= 0"}));
  s = hertz_scene();
  std::get<HertzMindlin>(s.contacts.pairs[0].law).youngs_modulus = -5;
  EXPECT_TRUE(refuses(s, "contacts.pairs[0].law.hertz_mindlin.youngs_modulus", {"-5 must be > 0"}));
}

// A pair may name a static body (a named wall; a channel's left, right, plate,
// inserts): never two of them, never one that is not there, and a wall may
// not take a species' name.
TEST(SceneValidation, ContactPairsNamingStaticBodies) {
  Scene s = valid_scene();  // walls left, right, floor
  s.contacts.pairs.push_back({"large", "floor", LinearSpringDashpot{}});
  EXPECT_NO_THROW(validate(s));
  s.contacts.pairs.back().a = "wall";
  EXPECT_TRUE(refuses(s, "contacts.pairs[2]", {"two static bodies never touch"}));
  s.contacts.pairs.back() = {"large", "plate", LinearSpringDashpot{}};
  EXPECT_TRUE(refuses(s, "contacts.pairs[2].b",
                      {"\"plate\" names no species", "no static body", "\"floor\""}));
  s = valid_scene();
  s.walls[0].name = "small";
  EXPECT_TRUE(refuses(s, "walls[0].name", {"a species' name"}));
  Scene c = valid_scene();
  c.walls.clear();
  c.grains.clear();
  c.fills.clear();
  c.box = Box{};
  c.channel = ChannelSpec{};
  c.channel->counts = {{"large", 100}};
  for (const char* body : {"left", "right", "plate", "inserts"})
    c.contacts.pairs.push_back({"small", body, LinearSpringDashpot{}});
  EXPECT_NO_THROW(validate(c));
}

TEST(SceneValidation, OneLawKindPerScene) {
  Scene s = valid_scene();
  s.contacts.pairs[1].law = HertzMindlin{};
  EXPECT_TRUE(refuses(s, "contacts.pairs[1].law",
                      {"is hertz_mindlin but contacts.default_law is linear", "one kind"}));
  s = hertz_scene();
  s.contacts.pairs[0].law = LinearSpringDashpot{};
  EXPECT_TRUE(
      refuses(s, "contacts.pairs[0].law", {"is linear but contacts.default_law is hertz_mindlin"}));
  // limit_force is one for the scene, like the kind of law.
  s = valid_scene();
  std::get<LinearSpringDashpot>(s.contacts.pairs[1].law).limit_force = true;
  EXPECT_TRUE(refuses(s, "contacts.pairs[1].law.linear.limit_force",
                      {"true but contacts.default_law.linear.limit_force is false", "for none"}));
  linear_default(s).limit_force = true;
  for (auto& pair : s.contacts.pairs) std::get<LinearSpringDashpot>(pair.law).limit_force = true;
  EXPECT_NO_THROW(validate(s));
}

TEST(SceneValidation, ExplicitGrains) {
  Scene s = valid_scene();
  s.grains[0].diameter = 0;
  EXPECT_TRUE(refuses(s, "grains[0].diameter", {"0 must be > 0"}));
  s = valid_scene();
  s.grains[0].density = -1;
  EXPECT_TRUE(refuses(s, "grains[0].density", {"-1 must be > 0"}));
  s = valid_scene();
  s.grains[0].species = "medium";
  EXPECT_TRUE(refuses(s, "grains[0].species", {"\"medium\" names no species"}));
  s = valid_scene();
  s.grains[0].position.x() = 25;
  EXPECT_TRUE(refuses(s, "grains[0].position.x", {"25 is outside the box [0, 20]", "x"}));
  s = valid_scene();
  s.grains[0].position.y() = -0.5;
  EXPECT_TRUE(refuses(s, "grains[0].position.y", {"-0.5 is outside the box [0, 20]"}));
  s = valid_scene();
  s.grains[0].velocity.y() = kNaN;
  EXPECT_TRUE(refuses(s, "grains[0].velocity.y", {"finite"}));
  s = valid_scene();
  s.grains[0].angular_velocity.z() = kInf;
  EXPECT_TRUE(refuses(s, "grains[0].angular_velocity.z", {"finite"}));
  // On the periodic axis a grain outside the box is wrapped later, but a
  // non-finite position cannot be.
  s = valid_scene();
  s.grains[0].position.z() = 12.5;
  EXPECT_NO_THROW(validate(s));
  s.grains[0].position.z() = kNaN;
  EXPECT_TRUE(refuses(s, "grains[0].position.z", {"finite"}));
  // An empty species name means species 0.
  s = valid_scene();
  s.grains[0].species = "";
  EXPECT_NO_THROW(validate(s));
}

TEST(SceneValidation, GrainBehindWall) {
  Scene s = valid_scene();
  s.walls.push_back({"step", {2, 0, 0}, {1, 0, 0}});
  s.fills.clear();
  s.grains[0].position = {1, 5, 2};
  EXPECT_TRUE(refuses(s, "grains[0].position", {"behind wall \"step\" (walls[3])", "-1"}));
  s.grains[0].position = {2, 5, 2};  // on the plane is inside
  EXPECT_NO_THROW(validate(s));
}

TEST(SceneValidation, FillRegion) {
  Scene s = valid_scene();
  s.fills[0].hi.x() = 0;
  EXPECT_TRUE(refuses(s, "fills[0].hi.x", {"0 must exceed fills[0].lo.x = 0", "empty"}));
  s = valid_scene();
  s.fills[0].lo.y() = -1;
  EXPECT_TRUE(refuses(s, "fills[0].lo.y", {"-1 is outside the box", "box.lo.y = 0"}));
  s = valid_scene();
  s.fills[0].hi.z() = 6;
  EXPECT_TRUE(refuses(s, "fills[0].hi.z", {"6 is outside the box", "box.hi.z = 5"}));
  s = valid_scene();
  s.fills[0].lo.x() = kNaN;
  EXPECT_TRUE(refuses(s, "fills[0].lo.x", {"finite"}));
  s = valid_scene();
  s.fills[0].lo.z() = 4.5;  // 0.5 deep, but holds grains of diameter 1
  EXPECT_TRUE(refuses(s, "fills[0].hi.z", {"0.5 wide along z", "largest grain diameter 1"}));
  s = valid_scene();
  s.walls.push_back({"slope", {0, 5, 0}, {0, 1, 0}});
  EXPECT_TRUE(refuses(s, "fills[0]", {"region corner (0, 0, 0) is behind wall \"slope\""}));
}

TEST(SceneValidation, FillCounts) {
  Scene s = valid_scene();
  s.fills[0].counts.push_back({"medium", 3});
  EXPECT_TRUE(refuses(s, "fills[0].counts[2].species", {"\"medium\" names no species"}));
  s = valid_scene();
  s.fills[0].counts[0].first = "";
  EXPECT_TRUE(refuses(s, "fills[0].counts[0].species", {"must name a species"}));
  s = valid_scene();
  s.fills[0].counts = {{"large", 0}, {"small", 0}};
  EXPECT_TRUE(refuses(s, "fills[0].counts", {"no grains"}));
  s = valid_scene();
  s.fills[0].counts.clear();
  EXPECT_TRUE(refuses(s, "fills[0].counts", {"no grains"}));
}

TEST(SceneValidation, FillBeyondRandomLoosePacking) {
  // Region 20 x 10 x 5 = 1000; 0.58 x 1000 = 580 holds 1107 unit spheres
  // (pi/6 each = 0.5236), not 1108.
  Scene s = valid_scene();
  s.fills[0].counts = {{"large", 1107}};
  EXPECT_NO_THROW(validate(s));
  s.fills[0].counts = {{"large", 1108}};
  EXPECT_TRUE(refuses(s, "fills[0].counts",
                      {"region volume 1000", "= 580", "0.58", "random loose packing"}));
  // Small grains count by their own volume: 8 small = 1 large.
  s.fills[0].counts = {{"large", 1000}, {"small", 856}};  // 1107 large equivalents
  EXPECT_NO_THROW(validate(s));
  s.fills[0].counts = {{"large", 1000}, {"small", 864}};  // 1108
  EXPECT_TRUE(refuses(s, "fills[0].counts", {"random loose packing"}));
}

TEST(SceneValidation, Run) {
  struct Case {
    void (*set)(RunSpec&);
    const char* field;
    const char* bound;
  };
  const Case cases[] = {
      {[](RunSpec& r) { r.time_step = 0; }, "run.time_step", "0 must be > 0"},
      {[](RunSpec& r) { r.time_step = kNaN; }, "run.time_step", "finite"},
      {[](RunSpec& r) { r.duration = -1; }, "run.duration", "-1 must be >= 0"},
      {[](RunSpec& r) { r.output_interval = 0; }, "run.output_interval", "0 must be > 0"},
      {[](RunSpec& r) { r.skin = 0; }, "run.skin", "0 must be > 0"},
      {[](RunSpec& r) { r.time_step_fraction = 0; }, "run.time_step_fraction",
       "0 must be in (0, 1]"},
      {[](RunSpec& r) { r.time_step_fraction = 1.5; }, "run.time_step_fraction",
       "1.5 must be in (0, 1]"},
      {[](RunSpec& r) { r.guard_impact_speed = -2; }, "run.guard_impact_speed", "-2 must be > 0"},
      {[](RunSpec& r) { r.sort_every_rebuilds = -1; }, "run.sort_every_rebuilds",
       "-1 must be >= 0"},
      {[](RunSpec& r) { r.health.check_interval = -5; }, "run.health.check_interval",
       "-5 must be >= 0"},
      {[](RunSpec& r) { r.health.max_overlap = 0; }, "run.health.max_overlap",
       "0 must be in (0, 1]"},
      {[](RunSpec& r) { r.health.max_overlap = 1.5; }, "run.health.max_overlap",
       "1.5 must be in (0, 1]"},
      {[](RunSpec& r) { r.health.max_overlap = kNaN; }, "run.health.max_overlap", "finite"},
      {[](RunSpec& r) { r.health.energy_growth = 1; }, "run.health.energy_growth",
       "1 must be > 1"},
  };
  for (const Case& c : cases) {
    Scene s = valid_scene();
    c.set(s.run);
    EXPECT_TRUE(refuses(s, c.field, {c.bound}));
  }
  Scene s = valid_scene();
  s.run.duration = 0;
  s.run.time_step_fraction = 1;
  s.run.sort_every_rebuilds = 0;
  s.run.health = {0, 1.0, 1.01};  // off, the widest overlap, the tightest growth
  EXPECT_NO_THROW(validate(s));
}

}  // namespace
}  // namespace granflow
