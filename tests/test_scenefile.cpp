// Scene files: the proto schema's JSON form converted into the engine scene.
// Round trips keep every field, absent fields take the engine defaults (not
// zero), and misspelt fields, wrong types and unreadable files are SceneErrors
// naming where.
#include <google/protobuf/util/message_differencer.h>
#include <gtest/gtest.h>
#include <unistd.h>

#include <algorithm>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <set>
#include <sstream>
#include <string>

#include "granflow/measure/component.hpp"
#include "granflow/measure/fields.hpp"
#include "granflow/scene_fields.hpp"
#include "granflow/scenefile.hpp"
#include "granflow/v1/scene.pb.h"

#include "scene_errors.hpp"

namespace granflow {
namespace {

void set(v1::Vec3* v, double x, double y, double z) {
  v->set_x(x);
  v->set_y(y);
  v->set_z(z);
}

// Every message and field of the schema set, with the linear law.
v1::Scene full_linear_scene() {
  v1::Scene p;
  p.set_name("full");
  set(p.mutable_box()->mutable_lo(), -1, 0, 0);
  set(p.mutable_box()->mutable_hi(), 19, 30, 6);
  p.mutable_box()->add_periodic(false);
  p.mutable_box()->add_periodic(true);
  p.mutable_box()->add_periodic(true);
  set(p.mutable_gravity(), 0.1, -2, 0);

  auto* large = p.add_species();
  large->set_name("large");
  large->set_diameter(1.0);
  large->set_density(2.5);
  auto* small = p.add_species();
  small->set_name("small");
  small->set_diameter(0.5);
  small->set_density(1.5);

  auto* left = p.add_walls();
  left->set_name("left");
  set(left->mutable_point(), -1, 0, 0);
  set(left->mutable_normal(), 3, 0, 0);
  auto* right = p.add_walls();
  right->set_name("right");
  set(right->mutable_point(), 19, 0, 0);
  set(right->mutable_normal(), -1, 0, 0);

  auto* law = p.mutable_contacts()->mutable_default_law()->mutable_linear();
  law->set_k_n(1e5);
  law->set_k_t(3e4);
  law->set_gamma_n(40);
  law->set_gamma_t(10);
  law->set_mu(0.4);
  law->set_tangential_stiffness_ratio(0.25);
  auto* pair = p.mutable_contacts()->add_pairs();
  pair->set_a("small");
  pair->set_b("wall");
  auto* pl = pair->mutable_law()->mutable_linear();
  pl->set_restitution(0.8);
  pl->set_contact_time(2e-3);
  pl->set_mu(0.0);
  pl->set_limit_force(true);
  auto* pair2 = p.mutable_contacts()->add_pairs();
  pair2->set_a("large");
  pair2->set_b("small");
  pair2->mutable_law()->mutable_linear()->set_k_n(3e5);
  // The clamp is the scene's: on in every linear law or in none.
  law->set_limit_force(true);
  pair2->mutable_law()->mutable_linear()->set_limit_force(true);

  auto* g = p.add_grains();
  set(g->mutable_position(), 5, 25, 3);
  set(g->mutable_velocity(), 1, -1, 0.5);
  set(g->mutable_angular_velocity(), 0, 0, 2);
  g->set_diameter(0.7);
  g->set_density(3);
  g->set_species("small");
  auto* g2 = p.add_grains();  // diameter and density from its species
  set(g2->mutable_position(), 8, 25, 3);
  g2->set_species("small");

  auto* f = p.add_fills();
  set(f->mutable_lo(), -1, 0, 0);
  set(f->mutable_hi(), 19, 20, 6);
  auto* c = f->add_counts();
  c->set_species("large");
  c->set_count(300);
  c = f->add_counts();
  c->set_species("small");
  c->set_count(400);
  f->set_seed(42);

  auto* run = p.mutable_run();
  run->set_time_step(5e-5);
  run->set_duration(12.5);
  run->set_output_interval(0.25);
  run->set_skin(0.2);
  run->set_time_step_fraction(0.05);
  run->set_guard_impact_speed(3);
  run->set_sort_every_rebuilds(0);
  run->mutable_health()->set_check_interval(0);
  run->mutable_health()->set_max_overlap(0.05);
  run->mutable_health()->set_energy_growth(1.5);
  return p;
}

v1::Scene full_hertz_scene() {
  v1::Scene p = full_linear_scene();
  auto* law = p.mutable_contacts()->mutable_default_law()->mutable_hertz_mindlin();
  law->set_youngs_modulus(5e6);
  law->set_poisson_ratio(0.25);
  law->set_restitution(0.7);
  law->set_mu(0.3);
  p.mutable_contacts()->clear_pairs();
  auto* pair = p.mutable_contacts()->add_pairs();
  pair->set_a("large");
  pair->set_b("wall");
  pair->mutable_law()->mutable_hertz_mindlin()->set_poisson_ratio(-0.2);
  return p;
}

v1::Scene round_trip(const v1::Scene& p) { return parse_scene_json(scene_to_json(p)); }

// scene_from_json(json) throws a SceneError whose field() is `field` and whose
// message contains `part`.
::testing::AssertionResult refuses(const std::string& json, const std::string& field,
                                   const std::string& part) {
  return testing::throws_scene_error([&] { scene_from_json(json); }, field, {part});
}

TEST(SceneFile, LinearSceneRoundTripsAndConverts) {
  const v1::Scene p = full_linear_scene();
  const std::string json = scene_to_json(p);
  EXPECT_NE(json.find("\"time_step_fraction\""), std::string::npos) << json;
  EXPECT_NE(json.find("\"default_law\""), std::string::npos) << json;
  const v1::Scene back = parse_scene_json(json);
  EXPECT_TRUE(google::protobuf::util::MessageDifferencer::Equals(p, back))
      << p.DebugString() << "\nvs\n"
      << back.DebugString();

  const Scene s = scene_from_json(json);
  EXPECT_EQ(s.name, "full");
  EXPECT_EQ(s.box.lo, Vec3(-1, 0, 0));
  EXPECT_EQ(s.box.hi, Vec3(19, 30, 6));
  EXPECT_EQ(s.box.periodic, (std::array<bool, 3>{false, true, true}));
  EXPECT_EQ(s.gravity, Vec3(0.1, -2, 0));
  ASSERT_EQ(s.species.size(), 2u);
  EXPECT_EQ(s.species[1].name, "small");
  EXPECT_EQ(s.species[1].diameter, 0.5);
  EXPECT_EQ(s.species[1].density, 1.5);
  ASSERT_EQ(s.walls.size(), 2u);
  EXPECT_EQ(s.walls[0].name, "left");
  EXPECT_EQ(s.walls[0].normal, Vec3(1, 0, 0));  // normalised by validate()
  EXPECT_EQ(s.walls[1].point, Vec3(19, 0, 0));

  const auto& law = std::get<LinearSpringDashpot>(s.contacts.default_law);
  EXPECT_EQ(law.k_n, 1e5);
  EXPECT_EQ(law.k_t, 3e4);
  EXPECT_EQ(law.gamma_n, 40);
  EXPECT_EQ(law.gamma_t, 10);
  EXPECT_EQ(law.mu, 0.4);
  EXPECT_FALSE(law.restitution);
  EXPECT_EQ(law.tangential_stiffness_ratio, 0.25);
  EXPECT_TRUE(law.limit_force);
  ASSERT_EQ(s.contacts.pairs.size(), 2u);
  EXPECT_EQ(s.contacts.pairs[0].a, "small");
  EXPECT_EQ(s.contacts.pairs[0].b, "wall");
  const auto& pl = std::get<LinearSpringDashpot>(s.contacts.pairs[0].law);
  EXPECT_EQ(pl.restitution, 0.8);
  EXPECT_EQ(pl.contact_time, 2e-3);
  EXPECT_EQ(pl.mu, 0.0);   // given as zero: zero, not the default 0.5
  EXPECT_TRUE(pl.limit_force);
  EXPECT_EQ(pl.k_n, 2e5);  // absent: the default
  EXPECT_EQ(std::get<LinearSpringDashpot>(s.contacts.pairs[1].law).k_n, 3e5);

  ASSERT_EQ(s.grains.size(), 2u);
  EXPECT_EQ(s.grains[0].position, Vec3(5, 25, 3));
  EXPECT_EQ(s.grains[0].velocity, Vec3(1, -1, 0.5));
  EXPECT_EQ(s.grains[0].angular_velocity, Vec3(0, 0, 2));
  EXPECT_EQ(s.grains[0].diameter, 0.7);
  EXPECT_EQ(s.grains[0].density, 3);
  EXPECT_EQ(s.grains[0].species, "small");
  EXPECT_EQ(s.grains[1].diameter, 0.5);  // from species "small"
  EXPECT_EQ(s.grains[1].density, 1.5);
  EXPECT_EQ(s.grains[1].velocity, Vec3(0, 0, 0));

  ASSERT_EQ(s.fills.size(), 1u);
  EXPECT_EQ(s.fills[0].lo, Vec3(-1, 0, 0));
  EXPECT_EQ(s.fills[0].hi, Vec3(19, 20, 6));
  ASSERT_EQ(s.fills[0].counts.size(), 2u);
  EXPECT_EQ(s.fills[0].counts[1], (std::pair<std::string, std::uint64_t>{"small", 400}));
  EXPECT_EQ(s.fills[0].seed, 42u);

  EXPECT_EQ(s.run.time_step, 5e-5);
  EXPECT_EQ(s.run.duration, 12.5);
  EXPECT_EQ(s.run.output_interval, 0.25);
  EXPECT_EQ(s.run.skin, 0.2);
  EXPECT_EQ(s.run.time_step_fraction, 0.05);
  EXPECT_EQ(s.run.guard_impact_speed, 3);
  EXPECT_EQ(s.run.sort_every_rebuilds, 0);  // given as zero: zero, not the default 1
  EXPECT_EQ(s.run.health.check_interval, 0);  // given as zero: the check off
  EXPECT_EQ(s.run.health.max_overlap, 0.05);
  EXPECT_EQ(s.run.health.energy_growth, 1.5);
}

TEST(SceneFile, HertzSceneRoundTripsAndConverts) {
  const v1::Scene p = full_hertz_scene();
  const v1::Scene back = round_trip(p);
  EXPECT_TRUE(google::protobuf::util::MessageDifferencer::Equals(p, back));
  const Scene s = scene_from_proto(back);
  const auto& law = std::get<HertzMindlin>(s.contacts.default_law);
  EXPECT_EQ(law.youngs_modulus, 5e6);
  EXPECT_EQ(law.poisson_ratio, 0.25);
  EXPECT_EQ(law.restitution, 0.7);
  EXPECT_EQ(law.mu, 0.3);
  ASSERT_EQ(s.contacts.pairs.size(), 1u);
  const auto& pl = std::get<HertzMindlin>(s.contacts.pairs[0].law);
  EXPECT_EQ(pl.poisson_ratio, -0.2);
  EXPECT_EQ(pl.youngs_modulus, 1e7);  // absent: the default
  EXPECT_EQ(pl.restitution, 0.9);
}

TEST(SceneFile, MixedLawKindsRefused) {
  v1::Scene p = full_linear_scene();
  p.mutable_contacts()->mutable_pairs(1)->mutable_law()->mutable_hertz_mindlin();
  const std::string json = scene_to_json(p);
  EXPECT_TRUE(refuses(json, "contacts.pairs[1].law", "is hertz_mindlin but"));
}

TEST(SceneFile, AbsentFieldsTakeEngineDefaults) {
  const Scene s = scene_from_json("{}");
  EXPECT_EQ(s.name, "scene");
  EXPECT_EQ(s.box.lo, Vec3(0, 0, 0));
  EXPECT_EQ(s.box.hi, Vec3(1, 1, 1));
  EXPECT_EQ(s.box.periodic, (std::array<bool, 3>{false, false, false}));
  EXPECT_EQ(s.gravity, Vec3(0, -1, 0));
  ASSERT_EQ(s.species.size(), 1u);
  EXPECT_EQ(s.species[0].name, "default");
  const auto& law = std::get<LinearSpringDashpot>(s.contacts.default_law);
  EXPECT_EQ(law.k_n, 2e5);
  EXPECT_FALSE(law.k_t);
  EXPECT_FALSE(law.gamma_n);  // 50, or 0 when xi_n is given
  EXPECT_EQ(LinearSpringDashpot::params(law).gamma_n, 50);
  EXPECT_EQ(law.gamma_t, 0);
  EXPECT_FALSE(law.xi_n);
  EXPECT_EQ(law.xi_t, 0);
  EXPECT_EQ(law.mu, 0.5);
  EXPECT_EQ(law.tangential_stiffness_ratio, 2.0 / 7.0);
  EXPECT_FALSE(law.limit_force);  // LAMMPS's convention unless asked
  EXPECT_TRUE(s.contacts.pairs.empty());
  EXPECT_EQ(s.run.time_step, 1e-4);
  EXPECT_EQ(s.run.duration, 1.0);
  EXPECT_EQ(s.run.output_interval, 0.1);
  EXPECT_EQ(s.run.skin, 0.1);
  EXPECT_EQ(s.run.time_step_fraction, 0.1);
  EXPECT_EQ(s.run.guard_impact_speed, 10.0);
  EXPECT_EQ(s.run.sort_every_rebuilds, 1);
  EXPECT_EQ(s.run.health.check_interval, 100);
  EXPECT_EQ(s.run.health.max_overlap, 0.2);
  EXPECT_EQ(s.run.health.energy_growth, 2.0);
}

TEST(SceneFile, AbsentFieldsInsideGivenMessages) {
  const Scene s = scene_from_json(R"({
    "box": {"hi": {"x": 10, "y": 10, "z": 10}},
    "species": [{"name": "a"}, {"name": "b", "diameter": 0.5}],
    "walls": [{"name": "floor"}],
    "contacts": {"defaultLaw": {"linear": {"kN": 1000, "gammaN": 0}}},
    "grains": [{"position": {"x": 1, "y": 2, "z": 3}, "species": "b"}],
    "fills": [{"counts": [{"species": "a", "count": 10}]}],
    "run": {"skin": 0.3}
  })");
  EXPECT_EQ(s.box.lo, Vec3(0, 0, 0));
  EXPECT_EQ(s.species[0].diameter, 1.0);
  EXPECT_EQ(s.species[1].diameter, 0.5);
  EXPECT_EQ(s.species[1].density, 1.0);
  EXPECT_EQ(s.walls[0].normal, Vec3(0, 0, 1));
  const auto& law = std::get<LinearSpringDashpot>(s.contacts.default_law);
  EXPECT_EQ(law.k_n, 1000);
  EXPECT_EQ(law.gamma_n, 0);
  EXPECT_EQ(law.mu, 0.5);
  EXPECT_EQ(s.grains[0].diameter, 0.5);     // species b's
  EXPECT_EQ(s.fills[0].lo, Vec3(0, 0, 0));  // absent region: the box
  EXPECT_EQ(s.fills[0].hi, Vec3(10, 10, 10));
  EXPECT_EQ(s.fills[0].seed, 1u);
  EXPECT_EQ(s.run.skin, 0.3);
  EXPECT_EQ(s.run.time_step_fraction, 0.1);
  // A given but empty gravity is zero gravity, not the default.
  EXPECT_EQ(scene_from_json(R"({"gravity": {}})").gravity, Vec3(0, 0, 0));
  // An empty law message is that law with its defaults.
  const Scene h = scene_from_json(R"({"contacts": {"default_law": {"hertz_mindlin": {}}}})");
  EXPECT_EQ(std::get<HertzMindlin>(h.contacts.default_law).youngs_modulus, 1e7);
  EXPECT_EQ(std::get<HertzMindlin>(h.contacts.default_law).poisson_ratio, 0.3);
}

TEST(SceneFile, CamelCaseAndSnakeCaseBothAccepted) {
  const Scene a = scene_from_json(R"({"run": {"timeStep": 2e-5, "sortEveryRebuilds": 4}})");
  const Scene b = scene_from_json(R"({"run": {"time_step": 2e-5, "sort_every_rebuilds": 4}})");
  EXPECT_EQ(a.run.time_step, 2e-5);
  EXPECT_EQ(b.run.time_step, 2e-5);
  EXPECT_EQ(a.run.sort_every_rebuilds, 4);
  EXPECT_EQ(b.run.sort_every_rebuilds, 4);
}

TEST(SceneFile, MisspeltFieldNamed) {
  EXPECT_TRUE(refuses(R"({"walls": [{"name": "a"}, {"nromal": {"x": 1}}]})", "walls[1].nromal",
                      "Cannot find field"));
  EXPECT_TRUE(refuses(R"({"fills": [{"counts": [{"species": "a"}, {"speceis": "b"}]}]})",
                      "fills[0].counts[1].speceis", "Cannot find field"));
  EXPECT_TRUE(refuses(R"({"bx": {}})", "bx", "Cannot find field"));
  EXPECT_TRUE(refuses(R"({"contacts": {"defaultLaw": {"linaer": {}}}})",
                      "contacts.default_law.linaer", "Cannot find field"));
}

TEST(SceneFile, WrongTypesNamed) {
  EXPECT_TRUE(refuses(R"({"run": {"timeStep": "abc"}})", "run.time_step", "abc"));
  EXPECT_TRUE(refuses(R"({"run": {"sortEveryRebuilds": 1.5}})", "run.sort_every_rebuilds", "1.5"));
  EXPECT_TRUE(refuses(R"({"box": {"periodic": [true, 2, false]}})", "box.periodic[1]", "2"));
  EXPECT_TRUE(
      refuses(R"({"fills": [{"counts": [{"count": -1}]}]})", "fills[0].counts[0].count", "-1"));
  EXPECT_TRUE(refuses(R"({"walls": [{"point": [1, 2, 3]}]})", "walls[0].point", "not repeating"));
  EXPECT_TRUE(refuses(R"({"name": 5})", "name", "5"));
  EXPECT_TRUE(refuses(R"({"contacts": {"defaultLaw": {"linear": {}, "hertzMindlin": {}}}})",
                      "contacts.default_law", "already set"));
}

TEST(SceneFile, SyntaxErrorHasNoField) {
  EXPECT_TRUE(refuses(R"({"walls": [)", "", "invalid scene JSON"));
  EXPECT_TRUE(refuses("", "", "invalid scene JSON"));
}

TEST(SceneFile, ConversionErrorsNamed) {
  EXPECT_TRUE(refuses(R"({"box": {"periodic": [true, false]}})", "box.periodic",
                      "has 2 entries: give three"));
  EXPECT_TRUE(refuses(R"({"contacts": {"pairs": [{"a": "default", "b": "wall"}]}})",
                      "contacts.pairs[0].law", "missing"));
  EXPECT_TRUE(refuses(R"({"contacts": {"default_law": {}}})", "contacts.default_law",
                      "set one of linear, hertz_mindlin"));
}

TEST(SceneFile, ValidationErrorsCarrySchemaPaths) {
  EXPECT_TRUE(refuses(R"({"walls": [{}, {"normal": {}}]})", "walls[1].normal", "non-zero"));
  EXPECT_TRUE(refuses(R"({"contacts": {"default_law": {"linear": {"k_n": 0}}}})",
                      "contacts.default_law.linear.k_n", "0 must be > 0"));
  EXPECT_TRUE(refuses(R"({"gravity": {"y": "-Infinity"}})", "gravity.y", "finite"));
  EXPECT_TRUE(refuses(R"({"run": {"health": {"max_overlap": 2}}})", "run.health.max_overlap",
                      "2 must be in (0, 1]"));
  EXPECT_TRUE(refuses(R"({"box": {"hi": {"x": 4, "y": 4, "z": 4}},
                         "species": [{"name": "a"}],
                         "fills": [{"counts": [{"species": "b", "count": 1}]}]})",
                      "fills[0].counts[0].species", "\"b\" names no species"));
}

// A channel scene with every channel field set.
v1::Scene full_channel_scene() {
  v1::Scene p;
  p.set_name("channel");
  auto* large = p.add_species();
  large->set_name("large");
  auto* small = p.add_species();
  small->set_name("small");
  small->set_diameter(0.5);
  auto* c = p.mutable_channel();
  c->set_width(40);
  c->set_height(50);
  c->set_depth(8);
  c->set_slot_width(6);
  auto* insert = c->add_inserts();
  insert->set_x(10);
  insert->set_height(20);
  insert->set_diameter(12);
  insert = c->add_inserts();
  insert->set_x(30);
  insert->set_height(35);
  insert->set_diameter(8);
  c->set_coating_diameter(0.8);
  c->set_removal_margin(0.25);
  auto* n = c->add_counts();
  n->set_species("large");
  n->set_count(2000);
  n = c->add_counts();
  n->set_species("small");
  n->set_count(3000);
  c->set_fill_height(30);
  c->set_seed(9);
  c->set_settle_kinetic_energy(1e-5);
  c->set_settle_max_time(100);
  c->set_settle_check_interval(0.5);
  return p;
}

TEST(SceneFile, ChannelSceneRoundTripsAndConverts) {
  const v1::Scene p = full_channel_scene();
  const v1::Scene back = round_trip(p);
  EXPECT_TRUE(google::protobuf::util::MessageDifferencer::Equals(p, back))
      << p.DebugString() << "\nvs\n"
      << back.DebugString();
  const Scene s = scene_from_proto(back);
  ASSERT_TRUE(s.channel);
  const ChannelSpec& c = *s.channel;
  EXPECT_EQ(c.width, 40);
  EXPECT_EQ(c.height, 50);
  EXPECT_EQ(c.depth, 8);
  EXPECT_EQ(c.slot_width, 6);
  ASSERT_EQ(c.inserts.size(), 2u);
  EXPECT_EQ(c.inserts[0].x, 10);
  EXPECT_EQ(c.inserts[0].height, 20);
  EXPECT_EQ(c.inserts[0].diameter, 12);
  EXPECT_EQ(c.inserts[1].x, 30);
  EXPECT_EQ(c.inserts[1].height, 35);
  EXPECT_EQ(c.inserts[1].diameter, 8);
  EXPECT_EQ(c.coating_diameter, 0.8);
  EXPECT_EQ(c.removal_margin, 0.25);
  ASSERT_EQ(c.counts.size(), 2u);
  EXPECT_EQ(c.counts[0], (std::pair<std::string, std::uint64_t>{"large", 2000}));
  EXPECT_EQ(c.counts[1], (std::pair<std::string, std::uint64_t>{"small", 3000}));
  EXPECT_EQ(c.fill_height, 30);
  EXPECT_EQ(c.seed, 9u);
  EXPECT_EQ(c.settle_kinetic_energy, 1e-5);
  EXPECT_EQ(c.settle_max_time, 100);
  EXPECT_EQ(c.settle_check_interval, 0.5);
  // The channel derives the rest: the converter leaves box, walls and fills alone.
  EXPECT_EQ(s.box.hi, Vec3(1, 1, 1));
  EXPECT_TRUE(s.walls.empty());
  EXPECT_TRUE(s.fills.empty());
  // No channel: none.
  EXPECT_FALSE(scene_from_json("{}").channel);
}

TEST(SceneFile, ChannelAbsentFieldsTakeEngineDefaults) {
  const Scene s = scene_from_json(R"({
    "species": [{"name": "large"}],
    "channel": {"inserts": [{}, {"x": 40, "height": 45}],
                "counts": [{"species": "large", "count": 100}],
                "removal_margin": 0}
  })");
  ASSERT_TRUE(s.channel);
  const ChannelSpec& c = *s.channel;
  const ChannelSpec defaults;
  EXPECT_EQ(c.width, defaults.width);
  EXPECT_EQ(c.height, defaults.height);
  EXPECT_EQ(c.depth, defaults.depth);
  EXPECT_EQ(c.slot_width, defaults.slot_width);
  EXPECT_EQ(c.coating_diameter, defaults.coating_diameter);
  EXPECT_EQ(c.removal_margin, 0);  // given as zero: zero, not the default 0.5
  EXPECT_EQ(c.fill_height, 0);
  EXPECT_EQ(c.seed, defaults.seed);
  EXPECT_EQ(c.settle_kinetic_energy, defaults.settle_kinetic_energy);
  EXPECT_EQ(c.settle_max_time, defaults.settle_max_time);
  EXPECT_EQ(c.settle_check_interval, defaults.settle_check_interval);
  ASSERT_EQ(c.inserts.size(), 2u);
  const Insert insert;
  EXPECT_EQ(c.inserts[0].x, insert.x);
  EXPECT_EQ(c.inserts[0].height, insert.height);
  EXPECT_EQ(c.inserts[0].diameter, insert.diameter);
  EXPECT_EQ(c.inserts[1].x, 40);
  EXPECT_EQ(c.inserts[1].height, 45);
  EXPECT_EQ(c.inserts[1].diameter, insert.diameter);
  // camelCase as well.
  EXPECT_EQ(scene_from_json(R"({"species": [{"name": "a"}],
                               "channel": {"slotWidth": 4, "fillHeight": 60,
                                           "counts": [{"species": "a", "count": 10}]}})")
                .channel->slot_width,
            4);
}

// The measure section: absent, every measurement with the engine's defaults;
// given, only its members, each absent setting the default; explicit_measure
// makes the absent section's meaning explicit; and every setting checked.
TEST(SceneFile, MeasureSectionChoosesTheMeasurements) {
  const std::string channel = R"("species": [{"name": "large"}, {"name": "small", "diameter": 0.5}],
    "channel": {"counts": [{"species": "large", "count": 100}]})";
  const Scene all = scene_from_json("{" + channel + "}");
  EXPECT_FALSE(all.measure);  // absent: MeasureSpec{}, every one

  const Scene some = scene_from_json("{" + channel + R"(, "measure": {"fields": {},
      "averages": {"window": 50}, "exit": {"y1": 4}}})");
  ASSERT_TRUE(some.measure);
  const MeasureSpec& m = *some.measure;
  ASSERT_TRUE(m.fields && m.averages && m.exit);
  EXPECT_EQ(m.fields->bin_size, MeasureSpec::Fields{}.bin_size);
  EXPECT_EQ(m.averages->window, 50);
  EXPECT_FALSE(m.exit->x0);
  EXPECT_EQ(m.exit->y1, 4);
  EXPECT_FALSE(m.free_surface || m.escapes || m.bed);
  const measure::Region r = measure::exit_region(some);
  const measure::Region d = measure::default_exit_region(*some.channel);
  EXPECT_EQ(r.x0, d.x0);
  EXPECT_EQ(r.x1, d.x1);
  EXPECT_EQ(r.y0, d.y0);
  EXPECT_EQ(r.y1, 4);

  const Scene none = scene_from_json("{" + channel + R"(, "measure": {}})");
  ASSERT_TRUE(none.measure);
  EXPECT_FALSE(none.measure->fields || none.measure->averages || none.measure->exit ||
               none.measure->free_surface || none.measure->escapes || none.measure->bed);

  v1::Scene p = parse_scene_json("{" + channel + "}");
  explicit_measure(p).mutable_fields()->set_bin_size(4);
  const Scene made = scene_from_proto(p);
  ASSERT_TRUE(made.measure);
  EXPECT_TRUE(made.measure->fields && made.measure->averages && made.measure->exit &&
              made.measure->free_surface && made.measure->escapes && made.measure->bed);
  EXPECT_EQ(made.measure->fields->bin_size, 4);
  p = parse_scene_json("{" + channel + R"(, "measure": {"exit": {}}})");
  EXPECT_FALSE(explicit_measure(p).has_fields());  // a given section stays as it is

  const auto refused = [&](const std::string& measure, const char* field, const char* what) {
    return refuses("{" + channel + ", \"measure\": " + measure + "}", field, what);
  };
  EXPECT_TRUE(
      refused(R"({"fields": {"bin_size": 0}})", "measure.fields.bin_size", "0 must be > 0"));
  EXPECT_TRUE(refused(R"({"fields": {"bin_size": 1e-5}})", "measure.fields.bin_size",
                      "bins of the channel's 50 x 60; at most"));
  EXPECT_TRUE(refused(R"({"fields": {}, "averages": {"window": 0.01}})", "measure.averages.window",
                      "shorter than run.output_interval 0.1"));
  EXPECT_TRUE(refused(R"({"averages": {}})", "measure.averages", "needs measure.fields too"));
  EXPECT_TRUE(refused(R"({"free_surface": {}})", "measure.free_surface", "needs measure.fields"));
  EXPECT_TRUE(refused(R"({"fields": {}, "escapes": {}})", "measure.escapes",
                      "needs measure.free_surface"));
  EXPECT_TRUE(refused(R"({"exit": {"x0": "NaN"}})", "measure.exit.x0", "finite"));
  EXPECT_TRUE(refused(R"({"exit": {"y0": 20}})", "measure.exit", "y0 20 must be < y1 10"));
  EXPECT_TRUE(refuses(R"({"measure": {}})", "measure", "give a channel or remove measure"));
}

class TempFile {
 public:
  explicit TempFile(const std::string& text)
      : path_(std::filesystem::temp_directory_path() /
              ("granflow_scene_" + std::to_string(::getpid()) + ".json")) {
    std::ofstream(path_) << text;
  }
  ~TempFile() { std::filesystem::remove(path_); }
  std::string path() const { return path_.string(); }

 private:
  std::filesystem::path path_;
};

TEST(SceneFile, LoadsFile) {
  TempFile file(scene_to_json(full_hertz_scene()));
  const Scene s = load_scene_file(file.path());
  EXPECT_EQ(s.name, "full");
  EXPECT_EQ(std::get<HertzMindlin>(s.contacts.default_law).youngs_modulus, 5e6);
}

TEST(SceneFile, UnreadableFileNamesPath) {
  const std::string path = "/nonexistent/granflow/scene.json";
  try {
    load_scene_file(path);
    FAIL() << "no error for a missing file";
  } catch (const SceneError& e) {
    EXPECT_EQ(e.field(), "");
    EXPECT_NE(std::string(e.what()).find(path), std::string::npos) << e.what();
  }
}

std::filesystem::path source_dir() {
  if (const char* dir = std::getenv("GRANFLOW_SOURCE_DIR")) return dir;
  return std::filesystem::path(__FILE__).parent_path().parent_path();
}

TEST(SceneFile, SettleExample) {
  const Scene s = load_scene_file((source_dir() / "engine/scenes/settle.json").string());
  EXPECT_EQ(s.name, "settle");
  EXPECT_EQ(s.box.periodic, (std::array<bool, 3>{false, false, true}));
  EXPECT_EQ(s.box.hi.x() - s.box.lo.x(), 20);
  EXPECT_EQ(s.box.hi.z() - s.box.lo.z(), 5);
  EXPECT_EQ(s.gravity, Vec3(0, -1, 0));
  ASSERT_EQ(s.species.size(), 2u);
  EXPECT_EQ(s.species[0].diameter, 1.0);
  EXPECT_EQ(s.species[1].diameter, 0.5);
  EXPECT_EQ(s.species[0].density, s.species[1].density);
  ASSERT_EQ(s.walls.size(), 3u);
  ASSERT_EQ(s.fills.size(), 1u);
  std::uint64_t n[2] = {0, 0};
  for (const auto& [name, count] : s.fills[0].counts) n[species_index(s, name)] += count;
  EXPECT_EQ(n[0], 1000u);
  EXPECT_EQ(n[1], 1000u);
  const auto& law = std::get<LinearSpringDashpot>(s.contacts.default_law);
  EXPECT_EQ(law.k_n, 2e5);
  ASSERT_TRUE(law.k_t);
  EXPECT_DOUBLE_EQ(*law.k_t, 2.0 / 7.0 * 2e5);
  EXPECT_EQ(law.gamma_n, 50);
  EXPECT_EQ(law.gamma_t, 0);
  EXPECT_EQ(law.mu, 0.5);
  EXPECT_EQ(s.run.time_step, 1e-4);
  EXPECT_EQ(s.run.duration, 20);
  EXPECT_EQ(s.run.output_interval, 1);
}

}  // namespace
}  // namespace granflow
