// The paper's scenes as presets (scenefile.hpp preset_scene): every preset
// converts and validates; the channel, inserts, grains, contact law and run are
// the paper's (Debnath, sec. 2); the depth scales the grain count; unknown
// names and bad depths are refused; a preset survives a JSON round trip.
#include <google/protobuf/util/message_differencer.h>
#include <gtest/gtest.h>

#include <cmath>
#include <limits>
#include <string>
#include <vector>

#include "granflow/scenefile.hpp"
#include "granflow/v1/scene.pb.h"

#include "scene_errors.hpp"

namespace granflow {
namespace {

const std::vector<std::string> kNames = {"no-insert",      "one-insert-L15",  "one-insert-L30",
                                         "one-insert-L45", "two-inserts-L15", "two-inserts-L30",
                                         "two-inserts-L45"};

// The grains of each species in a channel scene, by species name.
std::uint64_t count_of(const Scene& s, const std::string& species) {
  std::uint64_t n = 0;
  for (const auto& [name, count] : s.channel->counts)
    if (name == species) n += count;
  return n;
}

// preset_scene(name, options) throws a SceneError at `field` whose message
// contains every one of `parts`.
::testing::AssertionResult refuses(const std::string& name, const PresetOptions& options,
                                   const std::string& field,
                                   const std::vector<std::string>& parts) {
  return testing::throws_scene_error([&] { preset_scene(name, options); }, field, parts);
}

TEST(Presets, Names) { EXPECT_EQ(preset_names(), kNames); }

TEST(Presets, EveryPresetConvertsAndValidates) {
  for (const std::string& name : preset_names()) {
    SCOPED_TRACE(name);
    const v1::Scene p = preset_scene(name);
    Scene s;
    ASSERT_NO_THROW(s = scene_from_proto(p));
    EXPECT_EQ(s.name, name + "-B20");
    ASSERT_TRUE(s.channel);
    // Nothing the channel derives is given.
    EXPECT_TRUE(s.walls.empty());
    EXPECT_TRUE(s.fills.empty());
    EXPECT_TRUE(s.grains.empty());
    EXPECT_FALSE(p.has_box());
  }
}

TEST(Presets, ThePapersChannelGrainsLawAndRun) {
  for (const std::string& name : preset_names()) {
    SCOPED_TRACE(name);
    const Scene s = scene_from_proto(preset_scene(name));
    const ChannelSpec& c = *s.channel;
    EXPECT_EQ(c.width, 50);
    EXPECT_EQ(c.height, 60);
    EXPECT_EQ(c.depth, 20);
    EXPECT_EQ(c.slot_width, 10);
    EXPECT_EQ(c.coating_diameter, 1);
    EXPECT_EQ(c.removal_margin, 0.5);
    EXPECT_EQ(c.seed, 1u);

    EXPECT_EQ(s.gravity, Vec3(0, -1, 0));
    ASSERT_EQ(s.species.size(), 2u);
    EXPECT_EQ(s.species[0].name, "large");
    EXPECT_EQ(s.species[0].diameter, 1.0);
    EXPECT_EQ(s.species[1].name, "small");
    EXPECT_EQ(s.species[1].diameter, 0.5);
    EXPECT_EQ(s.species[0].density, 1.0);
    EXPECT_EQ(s.species[1].density, 1.0);
    // 1e5 grains, 1:1 by number.
    EXPECT_EQ(count_of(s, "large"), 50000u);
    EXPECT_EQ(count_of(s, "small"), 50000u);

    // Silbert et al. (2001).
    const auto& law = std::get<LinearSpringDashpot>(s.contacts.default_law);
    EXPECT_EQ(law.k_n, 2e5);
    ASSERT_TRUE(law.k_t);
    EXPECT_DOUBLE_EQ(*law.k_t, 2.0 / 7.0 * 2e5);
    EXPECT_EQ(law.gamma_n, 50);
    EXPECT_EQ(law.gamma_t, 0);
    EXPECT_EQ(law.mu, 0.5);
    EXPECT_FALSE(law.restitution);
    EXPECT_TRUE(s.contacts.pairs.empty());

    EXPECT_EQ(s.run.time_step, 1e-4);
    EXPECT_EQ(s.run.duration, 600);
    EXPECT_EQ(s.run.output_interval, 5);
  }
}

TEST(Presets, InsertPositions) {
  // W = 25: one insert at x = W, two at W/2 and 3W/2 (centre distance W); D = 15.
  EXPECT_TRUE(scene_from_proto(preset_scene("no-insert")).channel->inserts.empty());
  for (const double L : {15.0, 30.0, 45.0}) {
    const std::string suffix = "-L" + std::to_string(static_cast<int>(L));
    SCOPED_TRACE(suffix);
    const Scene one = scene_from_proto(preset_scene("one-insert" + suffix));
    ASSERT_EQ(one.channel->inserts.size(), 1u);
    EXPECT_EQ(one.channel->inserts[0].x, 25);
    EXPECT_EQ(one.channel->inserts[0].height, L);
    EXPECT_EQ(one.channel->inserts[0].diameter, 15);

    const Scene two = scene_from_proto(preset_scene("two-inserts" + suffix));
    ASSERT_EQ(two.channel->inserts.size(), 2u);
    EXPECT_EQ(two.channel->inserts[0].x, 12.5);
    EXPECT_EQ(two.channel->inserts[1].x, 37.5);
    EXPECT_EQ(two.channel->inserts[1].x - two.channel->inserts[0].x, 25);
    for (const Insert& insert : two.channel->inserts) {
      EXPECT_EQ(insert.height, L);
      EXPECT_EQ(insert.diameter, 15);
    }
  }
}

TEST(Presets, DepthScalesTheGrainCount) {
  for (const double depth : {3.0, 2.5, 10.0, 20.0, 40.0, 7.3, 19.99999}) {
    SCOPED_TRACE(depth);
    PresetOptions options;
    options.depth = depth;
    const Scene s = scene_from_proto(preset_scene("two-inserts-L30", options));
    EXPECT_EQ(s.channel->depth, depth);
    const std::uint64_t large = count_of(s, "large");
    EXPECT_EQ(large, count_of(s, "small"));  // 1:1, so an even total
    EXPECT_LE(std::abs(static_cast<double>(2 * large) - 1e5 * depth / 20.0), 1.0);
  }
  PresetOptions options;
  options.depth = 3;
  const Scene thin = scene_from_proto(preset_scene("no-insert", options));
  EXPECT_EQ(thin.name, "no-insert-B3");
  EXPECT_EQ(count_of(thin, "large"), 7500u);
  EXPECT_EQ(count_of(thin, "small"), 7500u);
  options.depth = 2.5;
  EXPECT_EQ(scene_from_proto(preset_scene("one-insert-L15", options)).name, "one-insert-L15-B2.5");
  // Below twice the neighbour cutoff (2 x 1 x 1.1) the scene does not validate.
  options.depth = 2;
  const v1::Scene too_thin = preset_scene("no-insert", options);
  EXPECT_THROW(scene_from_proto(too_thin), SceneError);
}

TEST(Presets, Options) {
  PresetOptions options;
  options.duration = 50;
  options.output_interval = 0.5;
  options.seed = 7;
  const Scene s = scene_from_proto(preset_scene("one-insert-L45", options));
  EXPECT_EQ(s.run.duration, 50);
  EXPECT_EQ(s.run.output_interval, 0.5);
  EXPECT_EQ(s.channel->seed, 7u);
  EXPECT_EQ(s.channel->depth, 20);
}

TEST(Presets, UnknownNameListsTheKnownOnes) {
  std::vector<std::string> parts = {"\"one-insert-L20\" is not a preset"};
  parts.insert(parts.end(), kNames.begin(), kNames.end());
  EXPECT_TRUE(refuses("one-insert-L20", {}, "preset", parts));
  EXPECT_TRUE(refuses("", {}, "preset", {"\"\" is not a preset", "no-insert"}));
}

TEST(Presets, BadDepthRefused) {
  for (const double depth : {0.0, -20.0, std::numeric_limits<double>::quiet_NaN(),
                             std::numeric_limits<double>::infinity()}) {
    PresetOptions options;
    options.depth = depth;
    EXPECT_TRUE(refuses("no-insert", options, "depth", {"must be a finite number > 0"}));
  }
}

TEST(Presets, JsonRoundTrip) {
  for (const std::string& name : preset_names()) {
    SCOPED_TRACE(name);
    const v1::Scene p = preset_scene(name);
    const std::string json = scene_to_json(p);
    EXPECT_NE(json.find("\"channel\""), std::string::npos) << json;
    EXPECT_NE(json.find("\"slot_width\""), std::string::npos) << json;
    const v1::Scene back = parse_scene_json(json);
    EXPECT_TRUE(google::protobuf::util::MessageDifferencer::Equals(p, back))
        << p.DebugString() << "\nvs\n"
        << back.DebugString();
    const Scene a = scene_from_proto(p);
    const Scene b = scene_from_json(json);
    EXPECT_EQ(b.name, a.name);
    EXPECT_EQ(b.channel->counts, a.channel->counts);
    ASSERT_EQ(b.channel->inserts.size(), a.channel->inserts.size());
    for (std::size_t i = 0; i < a.channel->inserts.size(); ++i) {
      EXPECT_EQ(b.channel->inserts[i].x, a.channel->inserts[i].x);
      EXPECT_EQ(b.channel->inserts[i].height, a.channel->inserts[i].height);
      EXPECT_EQ(b.channel->inserts[i].diameter, a.channel->inserts[i].diameter);
    }
  }
}

}  // namespace
}  // namespace granflow
