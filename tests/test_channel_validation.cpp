// validate() on a channel scene (scene.hpp ChannelSpec): every channel field,
// every way an insert can leave the channel (through a wall, the bottom plate,
// its exit slot, the top of the periodic height) or meet another insert, the
// fill and packing bounds and the periodic lengths, each refused with the
// field's schema path and the bound; and the proto converter refusing box,
// walls, fills and grains beside a channel.
#include <gtest/gtest.h>

#include <cmath>
#include <limits>
#include <string>
#include <vector>

#include "granflow/scene.hpp"
#include "granflow/scenefile.hpp"

#include "scene_errors.hpp"

namespace granflow {
namespace {

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();
constexpr double kInf = std::numeric_limits<double>::infinity();

// The paper's channel with two inserts at L = 30: 2W x H x B = 50 x 60 x 20,
// d_E = 10, D = 15 at x = W/2 and 3W/2, 1e5 grains 1:1 by number.
Scene paper_scene() {
  Scene s;
  s.name = "paper";
  s.species = {{"large", 1.0, 1.0}, {"small", 0.5, 1.0}};
  ChannelSpec c;
  c.inserts = {{12.5, 30.0, 15.0}, {37.5, 30.0, 15.0}};
  c.counts = {{"large", 50000}, {"small", 50000}};
  s.channel = c;
  return s;
}

ChannelSpec& channel(Scene& s) { return *s.channel; }

// validate(s) throws a SceneError whose field() is `field` and whose message
// contains every one of `parts` and none of `absent`.
::testing::AssertionResult refuses(Scene s, const std::string& field,
                                   const std::vector<std::string>& parts,
                                   const std::vector<std::string>& absent = {}) {
  return testing::throws_scene_error([&] { validate(s); }, field, parts, absent);
}

// scene_from_json(json) throws a SceneError at `field` whose message contains `part`.
::testing::AssertionResult json_refuses(const std::string& json, const std::string& field,
                                        const std::string& part) {
  return testing::throws_scene_error([&] { scene_from_json(json); }, field, {part});
}

TEST(ChannelValidation, PaperScenePasses) {
  Scene s = paper_scene();
  ASSERT_NO_THROW(validate(s));
  channel(s).inserts = {{25.0, 15.0, 15.0}};
  EXPECT_NO_THROW(validate(s));
  channel(s).inserts = {{25.0, 45.0, 15.0}};
  EXPECT_NO_THROW(validate(s));
  channel(s).inserts.clear();
  EXPECT_NO_THROW(validate(s));
}

// validate() accepts box, walls and fill beside a channel (the proto
// converter refuses them; the layout of a channel scene is the channel's own).
TEST(ChannelValidation, ExpandedScenePasses) {
  Scene s = paper_scene();
  const ChannelSpec& c = channel(s);
  s.box.lo = {0, 0, 0};
  s.box.hi = {c.width, c.height, c.depth};
  s.box.periodic = {false, true, true};
  s.walls = {{"left", {0, 0, 0}, {1, 0, 0}},
             {"right", {c.width, 0, 0}, {-1, 0, 0}},
             {"plate", {0, 0, 0}, {0, 1, 0}}};
  RandomFill f;
  f.lo = {0, 0, 0};
  f.hi = {c.width, c.height, c.depth};
  f.counts = c.counts;
  s.fills = {f};
  EXPECT_NO_THROW(validate(s));
}

// The channel's bodies are named as contact pairs name them: a species named
// as one would make its pairs ambiguous.
TEST(ChannelValidation, NoSpeciesIsNamedAsABody) {
  for (const char* body : {"left", "right", "plate", "inserts"}) {
    Scene s = paper_scene();
    s.species[1].name = body;
    channel(s).counts = {{"large", 50000}, {body, 50000}};
    EXPECT_TRUE(refuses(s, "species[1].name", {body, "static bodies"})) << body;
  }
  Scene s = paper_scene();
  s.species[1].name = "leftover";  // only the names themselves
  channel(s).counts = {{"large", 50000}, {"leftover", 50000}};
  EXPECT_NO_THROW(validate(s));
}

TEST(ChannelValidation, ChannelFields) {
  struct Case {
    void (*set)(ChannelSpec&);
    const char* field;
    const char* bound;
  };
  const Case cases[] = {
      {[](ChannelSpec& c) { c.width = 0; }, "channel.width", "0 must be > 0"},
      {[](ChannelSpec& c) { c.width = kNaN; }, "channel.width", "finite"},
      {[](ChannelSpec& c) { c.height = -60; }, "channel.height", "-60 must be > 0"},
      {[](ChannelSpec& c) { c.height = kInf; }, "channel.height", "finite"},
      {[](ChannelSpec& c) { c.depth = 0; }, "channel.depth", "0 must be > 0"},
      {[](ChannelSpec& c) { c.slot_width = 0; }, "channel.slot_width", "0 must be > 0"},
      {[](ChannelSpec& c) { c.slot_width = 50; }, "channel.slot_width",
       "50 must be < channel.width = 50"},
      {[](ChannelSpec& c) { c.coating_diameter = 0; }, "channel.coating_diameter", "0 must be > 0"},
      {[](ChannelSpec& c) { c.removal_margin = -0.5; }, "channel.removal_margin",
       "-0.5 must be >= 0"},
      {[](ChannelSpec& c) { c.fill_height = -1; }, "channel.fill_height", "-1 must be >= 0"},
      {[](ChannelSpec& c) { c.settle_kinetic_energy = 0; }, "channel.settle_kinetic_energy",
       "0 must be > 0"},
      {[](ChannelSpec& c) { c.settle_max_time = -1; }, "channel.settle_max_time", "-1 must be > 0"},
      {[](ChannelSpec& c) { c.settle_check_interval = 0; }, "channel.settle_check_interval",
       "0 must be > 0"},
  };
  for (const Case& c : cases) {
    Scene s = paper_scene();
    c.set(channel(s));
    EXPECT_TRUE(refuses(s, c.field, {c.bound}));
  }
  // Zero margin and a slot just narrower than the channel are sound.
  Scene s = paper_scene();
  channel(s).removal_margin = 0;
  channel(s).inserts.clear();
  channel(s).slot_width = 49.9;
  EXPECT_NO_THROW(validate(s));
}

TEST(ChannelValidation, Counts) {
  Scene s = paper_scene();
  channel(s).counts.push_back({"medium", 3});
  EXPECT_TRUE(refuses(s, "channel.counts[2].species",
                      {"\"medium\" names no species", "\"large\"", "\"small\""}));
  s = paper_scene();
  channel(s).counts[1].first = "";
  EXPECT_TRUE(refuses(s, "channel.counts[1].species", {"must name a species"}));
  s = paper_scene();
  channel(s).counts.clear();
  EXPECT_TRUE(refuses(s, "channel.counts", {"holds no grains", "at least one count > 0"}));
  s = paper_scene();
  channel(s).counts = {{"large", 0}, {"small", 0}};
  EXPECT_TRUE(refuses(s, "channel.counts", {"holds no grains"}));
  // Only counted species set the width bound.
  s = paper_scene();
  channel(s).counts = {{"small", 10}};
  channel(s).width = 0.8;
  channel(s).slot_width = 0.4;
  channel(s).inserts.clear();
  channel(s).depth = 5;
  EXPECT_NO_THROW(validate(s));
  channel(s).counts = {{"large", 10}};
  EXPECT_TRUE(refuses(s, "channel.width",
                      {"0.8 is less than the largest grain diameter 1", "between the walls"}));
}

TEST(ChannelValidation, InsertNotFinite) {
  Scene s = paper_scene();
  channel(s).inserts[1].x = kNaN;
  EXPECT_TRUE(refuses(s, "channel.inserts[1].x", {"finite"}));
  s = paper_scene();
  channel(s).inserts[0].height = kInf;
  EXPECT_TRUE(refuses(s, "channel.inserts[0].height", {"finite"}));
  s = paper_scene();
  channel(s).inserts[0].diameter = kNaN;
  EXPECT_TRUE(refuses(s, "channel.inserts[0].diameter", {"finite"}));
}

TEST(ChannelValidation, InsertDiameterMustExceedCoating) {
  Scene s = paper_scene();
  channel(s).inserts[1].diameter = 1;
  EXPECT_TRUE(refuses(s, "channel.inserts[1].diameter",
                      {"1 must exceed channel.coating_diameter = 1", "coating spheres"}));
  channel(s).inserts[1].diameter = -3;
  EXPECT_TRUE(refuses(s, "channel.inserts[1].diameter", {"-3 must exceed"}));
  channel(s).inserts[1].diameter = 1.5;
  EXPECT_NO_THROW(validate(s));
}

TEST(ChannelValidation, InsertIntoTheWalls) {
  Scene s = paper_scene();
  channel(s).inserts[0].x = 5;
  EXPECT_TRUE(refuses(s, "channel.inserts[0].x",
                      {"channel.inserts[0].x: 5 puts the left side of insert 0 (x - D/2 = -2.5) "
                       "into the wall at x = 0; x - D/2 must be > 0"}));
  channel(s).inserts[0].x = 7.5;  // touching the wall is not inside
  EXPECT_TRUE(refuses(s, "channel.inserts[0].x", {"(x - D/2 = 0)"}));
  s = paper_scene();
  channel(s).inserts[1].x = 45;
  EXPECT_TRUE(refuses(s, "channel.inserts[1].x",
                      {"45 puts the right side of insert 1 (x + D/2 = 52.5) into the wall at "
                       "x = 2W = 50; x + D/2 must be < 50"}));
  channel(s).inserts[1].x = 42.4;
  EXPECT_NO_THROW(validate(s));
}

TEST(ChannelValidation, InsertThroughTheBottomPlate) {
  Scene s = paper_scene();
  channel(s).inserts = {{10.0, 7.0, 15.0}};  // x extent [2.5, 17.5], clear of the slot
  EXPECT_TRUE(refuses(s, "channel.inserts[0].height",
                      {"7 puts the bottom of insert 0 (L - D/2 = -0.5) through the bottom plate at "
                       "y = 0; L - D/2 must be > 0"},
                      {"slot"}));
  // Reaching the slot's edge [20, 30] but not into it: the plate, not the slot.
  channel(s).inserts = {{12.5, 7.5, 15.0}};
  EXPECT_TRUE(refuses(s, "channel.inserts[0].height", {"(L - D/2 = 0)"}, {"slot"}));
  channel(s).inserts[0].height = 7.6;
  EXPECT_NO_THROW(validate(s));
}

TEST(ChannelValidation, InsertBlocksTheExitSlot) {
  Scene s = paper_scene();
  channel(s).inserts = {{25.0, 5.0, 15.0}};
  EXPECT_TRUE(refuses(s, "channel.inserts[0].height",
                      {"5 puts the bottom of insert 0 (L - D/2 = -2.5) through the bottom plate at "
                       "y = 0, where it blocks the exit slot x in [20, 30]"}));
  // Overlapping the slot by a little on one side.
  channel(s).inserts = {{13.0, 7.0, 15.0}};
  EXPECT_TRUE(refuses(s, "channel.inserts[0].height", {"blocks the exit slot x in [20, 30]"}));
  channel(s).slot_width = 4;
  EXPECT_TRUE(refuses(s, "channel.inserts[0].height", {"through the bottom plate"}, {"slot"}));
}

TEST(ChannelValidation, InsertAboveTheChannelHeight) {
  Scene s = paper_scene();
  channel(s).inserts[1].height = 70;
  EXPECT_TRUE(refuses(s, "channel.inserts[1].height",
                      {"channel.inserts[1].height: 70 puts the top of insert 1 (L + D/2 = 77.5) "
                       "above the channel height H = 60"}));
  channel(s).inserts[1].height = 52.5;  // touching the top
  EXPECT_TRUE(refuses(s, "channel.inserts[1].height", {"(L + D/2 = 60)", "H = 60"}));
  channel(s).inserts[1].height = 52.4;
  EXPECT_NO_THROW(validate(s));
}

TEST(ChannelValidation, InsertsOverlap) {
  Scene s = paper_scene();
  channel(s).inserts = {{20.0, 30.0, 15.0}, {30.0, 30.0, 15.0}};
  EXPECT_TRUE(refuses(s, "channel.inserts[1]",
                      {"insert 1 at (x, L) = (30, 30) overlaps insert 0 at (20, 30): centre "
                       "distance 10 < D_0/2 + D_1/2 = 15"}));
  // Diagonal, unequal diameters: distance 5 < 10/2 + 15/2 = 12.5.
  channel(s).inserts = {{25.0, 30.0, 15.0}, {12.5, 45.0, 10.0}, {28.0, 34.0, 10.0}};
  EXPECT_TRUE(
      refuses(s, "channel.inserts[2]",
              {"insert 2", "overlaps insert 0", "centre distance 5 < D_0/2 + D_2/2 = 12.5"}));
  // Touching inserts do not overlap.
  channel(s).inserts = {{17.5, 30.0, 15.0}, {32.5, 30.0, 15.0}};
  EXPECT_NO_THROW(validate(s));
}

TEST(ChannelValidation, FillHeight) {
  // 1e5 grains: 5e4 x pi/6 x (1 + 1/8) = 29452.4 of grain volume.
  Scene s = paper_scene();
  channel(s).fill_height = 60;  // 0.58 x 50 x 60 x 20 = 34800
  EXPECT_NO_THROW(validate(s));
  channel(s).fill_height = 50;  // 0.58 x 50000 = 29000
  EXPECT_TRUE(refuses(s, "channel.fill_height",
                      {"total grain volume 29452.4", "0.58 x fill region volume",
                       "50 x 50 x 20 = 50000) = 29000", "random loose packing", "fewer grains"}));
  channel(s).fill_height = 0.5;
  EXPECT_TRUE(refuses(s, "channel.fill_height", {"0.5 is less than the largest grain diameter 1"}));
  channel(s).fill_height = 0;  // chosen by the engine
  EXPECT_NO_THROW(validate(s));
}

TEST(ChannelValidation, GrainsMustFitBelowTheChannelHeight) {
  // 0.64 x 50 x 60 x 20 = 38400 holds 73338 unit spheres, not 73339.
  Scene s = paper_scene();
  channel(s).counts = {{"large", 73338}};
  EXPECT_NO_THROW(validate(s));
  channel(s).counts = {{"large", 73339}};
  EXPECT_TRUE(refuses(s, "channel.counts",
                      {"total grain volume 38400.2", "0.64 x channel volume (2W x H x B",
                       "50 x 60 x 20 = 60000) = 38400", "random close packing", "channel.height"}));
}

TEST(ChannelValidation, PeriodicDepthMustExceedTwiceTheCutoff) {
  Scene s = paper_scene();
  channel(s).counts = {{"large", 1000}, {"small", 1000}};
  channel(s).depth = 2.2;  // 2 x (1 x (1 + 0.1)) = 2.2: not greater
  EXPECT_TRUE(refuses(s, "channel.depth",
                      {"periodic depth B = 2.2", "largest diameter 1", "run.skin 0.1", "= 2.2",
                       "periodic images"}));
  channel(s).depth = 3;
  EXPECT_NO_THROW(validate(s));
  s.run.skin = 0.5;  // 2 x 1 x 1.5 = 3
  EXPECT_TRUE(refuses(s, "channel.depth", {"run.skin 0.5", "= 3"}));
  // Coating spheres larger than every grain set the cutoff when there are inserts.
  s.run.skin = 0.1;
  channel(s).coating_diameter = 1.5;
  EXPECT_TRUE(refuses(s, "channel.depth", {"largest diameter 1.5", "= 3.3"}));
  channel(s).inserts.clear();
  EXPECT_NO_THROW(validate(s));
}

TEST(ChannelValidation, PeriodicHeightMustExceedTwiceTheCutoff) {
  Scene s = paper_scene();
  channel(s).inserts.clear();
  channel(s).counts = {{"large", 10}};
  channel(s).height = 2;
  EXPECT_TRUE(refuses(s, "channel.height", {"periodic height H = 2", "= 2.2"}));
  channel(s).height = 2.5;
  EXPECT_NO_THROW(validate(s));
}

TEST(ChannelValidation, ConverterRefusesWhatTheChannelDerives) {
  const std::string channel_json =
      R"("species": [{"name": "large"}], )"
      R"("channel": {"counts": [{"species": "large", "count": 100}]})";
  EXPECT_NO_THROW(scene_from_json("{" + channel_json + "}"));
  EXPECT_TRUE(json_refuses(R"({"box": {}, )" + channel_json + "}", "box",
                           "box: a channel scene derives its box from channel; remove box"));
  EXPECT_TRUE(json_refuses(R"({"walls": [{"name": "floor"}], )" + channel_json + "}", "walls",
                           "walls: a channel scene derives its walls from channel; remove walls"));
  EXPECT_TRUE(json_refuses(
      R"({"fills": [{"counts": [{"species": "large", "count": 1}]}], )" + channel_json + "}",
      "fills", "fills: a channel scene derives its fill from channel; remove fills"));
  EXPECT_TRUE(
      json_refuses(R"({"grains": [{"position": {"x": 1}}], )" + channel_json + "}", "grains",
                   "grains: a channel scene derives its grains from channel; remove grains"));
  // An empty channel message is a channel all the same.
  EXPECT_TRUE(json_refuses(R"({"box": {}, "channel": {}})", "box", "remove box"));
}

TEST(ChannelValidation, ConverterReportsChannelPaths) {
  EXPECT_TRUE(json_refuses(R"({"species": [{"name": "large"}],
                              "channel": {"inserts": [{}, {"height": 70}],
                                          "counts": [{"species": "large", "count": 100}]}})",
                           "channel.inserts[1].height",
                           "70 puts the top of insert 1 (L + D/2 = 77.5) above the channel "
                           "height H = 60"));
  EXPECT_TRUE(
      json_refuses(R"({"channel": {"slotWidth": 0}})", "channel.slot_width", "0 must be > 0"));
  EXPECT_TRUE(json_refuses(R"({"channel": {"inserts": [{"hieght": 5}]}})",
                           "channel.inserts[0].hieght", "Cannot find field"));
}

}  // namespace
}  // namespace granflow
