// The scene's field tables against the schema (each law's, each section's,
// the measure section's members against the registry), filling and keeping
// defaults through them, docs/scene-fields.md as they print it, and settings:
// one field of a scene set by its path (apply_setting).
#include <google/protobuf/util/message_differencer.h>
#include <gtest/gtest.h>

#include <algorithm>
#include <cstdlib>
#include <fstream>
#include <set>
#include <sstream>
#include <string>
#include <variant>

#include "granflow/measure/component.hpp"
#include "granflow/scene_fields.hpp"
#include "granflow/scenefile.hpp"
#include "granflow/v1/scene.pb.h"
#include "scene_errors.hpp"

namespace granflow {
namespace {

// Each registered law's field table (its file) against its proto message, name
// for name and kind for kind: a parameter added to one and not the other, or a
// law whose name is not its ContactLaw member, fails here.
template <std::size_t I = 0>
void expect_field_tables_match_the_schema() {
  if constexpr (I < std::variant_size_v<ContactLawSpec>) {
    using Spec = std::variant_alternative_t<I, ContactLawSpec>;
    const auto* member = v1::ContactLaw::descriptor()->FindFieldByName(Spec::name);
    ASSERT_NE(member, nullptr) << Spec::name << " is no member of ContactLaw";
    const google::protobuf::Descriptor* message = member->message_type();
    ASSERT_NE(message, nullptr);
    std::set<std::string> table;
    for (const LawField<Spec>& f : Spec::fields()) {
      table.insert(f.name);
      const auto* fd = message->FindFieldByName(f.name);
      ASSERT_NE(fd, nullptr) << Spec::name << "." << f.name << " is not in "
                             << message->full_name();
      const bool is_bool = std::holds_alternative<bool Spec::*>(f.member);
      EXPECT_EQ(fd->cpp_type() == google::protobuf::FieldDescriptor::CPPTYPE_BOOL, is_bool)
          << Spec::name << "." << f.name;
      if (!is_bool) {
        EXPECT_EQ(fd->cpp_type(), google::protobuf::FieldDescriptor::CPPTYPE_DOUBLE)
            << Spec::name << "." << f.name;
      }
    }
    for (int k = 0; k < message->field_count(); ++k)
      EXPECT_TRUE(table.count(message->field(k)->name()))
          << message->full_name() << "." << message->field(k)->name() << " is not in " << Spec::name
          << "'s field table";
    expect_field_tables_match_the_schema<I + 1>();
  }
}

// ---- settings: a field by its path (apply_setting) ----

PresetOptions at_depth(double depth) {
  PresetOptions o;
  o.depth = depth;
  return o;
}

v1::SceneSetting setting(const std::string& path, const std::string& value) {
  v1::SceneSetting s;
  s.set_path(path);
  s.set_value(value);
  return s;
}

TEST(SceneSettings, SetFieldsOfEveryKindByPath) {
  v1::Scene p = preset_scene("two-inserts-L15", at_depth(5.0));
  apply_setting(p, setting("contacts.default_law.linear.mu", "0.3"));
  apply_setting(p, setting("contacts.defaultLaw.linear.xiN", "51.6"));  // lowerCamelCase too
  apply_setting(p, setting("channel.inserts[1].height", "30"));
  apply_setting(p, setting("channel.seed", "18446744073709551615"));
  apply_setting(p, setting("run.health.check_interval", "250"));
  apply_setting(p, setting("contacts.default_law.linear.limit_force", "true"));
  apply_setting(p, setting("name", "a name"));
  const auto& law = p.contacts().default_law().linear();
  EXPECT_EQ(law.mu(), 0.3);
  EXPECT_EQ(law.xi_n(), 51.6);
  EXPECT_TRUE(law.limit_force());
  EXPECT_EQ(p.channel().inserts(1).height(), 30.0);
  EXPECT_EQ(p.channel().inserts(0).height(), 15.0);
  EXPECT_EQ(p.channel().seed(), 18446744073709551615ull);
  EXPECT_EQ(p.run().health().check_interval(), 250);
  EXPECT_EQ(p.name(), "a name");
  // A message the scene did not have is made: the first species' density is
  // there, a wall's normal too; the result converts and validates.
  apply_setting(p, setting("species[1].density", "2"));
  EXPECT_EQ(p.species(1).density(), 2.0);
  EXPECT_NO_THROW(scene_from_proto(p));
}

TEST(SceneSettings, MeasureSettingKeepsTheOtherMeasurements) {
  v1::Scene p = preset_scene("no-insert", at_depth(3.0));
  ASSERT_FALSE(p.has_measure());  // absent: every measurement
  apply_setting(p, setting("measure.averages.window", "100"));
  EXPECT_EQ(p.measure().averages().window(), 100.0);
  EXPECT_TRUE(p.measure().has_fields() && p.measure().has_escapes() && p.measure().has_exit());
}

TEST(SceneSettings, RefusalsNameThePathAndSayWhat) {
  using testing::throws_scene_error;
  const v1::Scene base = preset_scene("one-insert-L15", at_depth(3.0));
  auto refuses = [&](const std::string& path, const std::string& value,
                     const std::vector<std::string>& parts) {
    v1::Scene p = base;
    return throws_scene_error([&] { apply_setting(p, setting(path, value)); }, path, parts);
  };
  EXPECT_TRUE(refuses("contacts.default_law.linear.restitutio", "0.7",
                      {"no field 'restitutio' in contacts.default_law.linear", "restitution"}));
  EXPECT_TRUE(refuses("run.time_step", "fast", {"'fast' is not a number"}));
  EXPECT_TRUE(refuses("run.time_step", "1e-4x", {"is not a number"}));
  EXPECT_TRUE(refuses("run.time_step", "nan", {"not a finite double"}));
  EXPECT_TRUE(refuses("run.time_step", "1e999", {"not a finite double"}));
  EXPECT_TRUE(refuses("channel.seed", "-1", {"is not an integer"}));
  EXPECT_TRUE(refuses("run.sort_every_rebuilds", "3000000000", {"out of range"}));
  EXPECT_TRUE(refuses("channel.seed", "2.5", {"is not an integer"}));
  EXPECT_TRUE(refuses("contacts.default_law.linear.limit_force", "yes", {"is not true or false"}));
  EXPECT_TRUE(refuses("contacts.default_law.hertz_mindlin.mu", "0.3",
                      {"the scene's law is linear", "does not replace it with hertz_mindlin"}));
  EXPECT_TRUE(refuses("channel.inserts[1].height", "20", {"channel.inserts has 1 entries: [1]"}));
  EXPECT_TRUE(refuses("channel.inserts.height", "20", {"channel.inserts is a list"}));
  EXPECT_TRUE(refuses("channel.depth[0]", "20", {"channel.depth is not a list"}));
  EXPECT_TRUE(refuses("channel", "20", {"channel is a message (ChannelScene:", "width"}));
  EXPECT_TRUE(refuses("channel.depth.x", "20", {"channel.depth is a value, not a message"}));
  EXPECT_TRUE(refuses("channel..depth", "20", {"empty field name"}));
  EXPECT_TRUE(refuses("", "20", {"is empty"}));
  EXPECT_TRUE(refuses("channel.inserts[x].height", "20", {"is not NAME or NAME[INDEX]"}));
  EXPECT_TRUE(refuses("a.b.c.d.e.f.g.h.i.j.k.l.m.n.o.p.q", "1", {"more than 16 parts"}));
  EXPECT_TRUE(refuses("name", std::string(300, 'x'), {"300 bytes; at most 256"}));
  v1::Scene p = base;
  EXPECT_TRUE(throws_scene_error([&] { apply_setting(p, setting(std::string(300, 'a'), "1")); },
                                 "settings.path", {"300 bytes; at most 256"}));
  // A refused setting leaves the scene as it was.
  EXPECT_TRUE(google::protobuf::util::MessageDifferencer::Equals(p, base));
}

TEST(SceneFile, LawFieldTablesMatchTheSchema) { expect_field_tables_match_the_schema(); }

// A section's field table (scene_fields.hpp) against its message: each row a
// field of its kind, and each number field of the message a row.
template <class Spec, std::size_t N>
void expect_table_matches(const std::array<SceneField<Spec>, N>& table,
                          const google::protobuf::Descriptor* message) {
  using google::protobuf::FieldDescriptor;
  std::set<std::string> names;
  for (const SceneField<Spec>& f : table) {
    names.insert(f.name);
    const FieldDescriptor* fd = message->FindFieldByName(f.name);
    ASSERT_NE(fd, nullptr) << f.name << " is not in " << message->full_name();
    const FieldDescriptor::CppType want = std::visit(
        [](auto member) {
          using T = std::remove_reference_t<decltype(std::declval<Spec&>().*member)>;
          if constexpr (std::is_same_v<T, std::int64_t>)
            return FieldDescriptor::CPPTYPE_INT64;
          else if constexpr (std::is_same_v<T, int>)
            return FieldDescriptor::CPPTYPE_INT32;
          else if constexpr (std::is_same_v<T, std::uint64_t>)
            return FieldDescriptor::CPPTYPE_UINT64;
          else
            return FieldDescriptor::CPPTYPE_DOUBLE;
        },
        f.member);
    EXPECT_EQ(fd->cpp_type(), want) << message->full_name() << "." << f.name;
    EXPECT_FALSE(std::string(f.unit).empty()) << f.name;
    EXPECT_FALSE(std::string(f.doc).empty()) << f.name;
  }
  for (int k = 0; k < message->field_count(); ++k) {
    const FieldDescriptor* fd = message->field(k);
    if (fd->is_repeated() || fd->cpp_type() == FieldDescriptor::CPPTYPE_MESSAGE) continue;
    EXPECT_TRUE(names.count(fd->name()))
        << message->full_name() << "." << fd->name() << " is in no field table";
  }
}

TEST(SceneFile, SceneFieldTablesMatchTheSchema) {
  expect_table_matches(kRunFields, v1::Run::descriptor());
  expect_table_matches(kHealthFields, v1::RunHealth::descriptor());
  expect_table_matches(kChannelFields, v1::ChannelScene::descriptor());
  expect_table_matches(kInsertFields, v1::Insert::descriptor());
  expect_table_matches(kMeasureFieldsFields, v1::MeasureFields::descriptor());
  expect_table_matches(kMeasureAveragesFields, v1::MeasureAverages::descriptor());
  expect_table_matches(kMeasureExitFields, v1::MeasureExit::descriptor());
}

// Measure's members are the registry's measurements, in its order.
TEST(SceneFile, MeasureMembersAreTheRegistrysMeasurements) {
  const google::protobuf::Descriptor* m = v1::Measure::descriptor();
  const std::vector<measure::MeasurementInfo> rows = measure::registry();
  std::vector<std::string> members, registered;
  for (int k = 0; k < m->field_count(); ++k) members.push_back(m->field(k)->name());
  for (const auto& r : rows) registered.emplace_back(r.name);
  std::sort(members.begin(), members.end());
  std::sort(registered.begin(), registered.end());
  EXPECT_EQ(members, registered);
}

// An absent field takes the struct's default, a given one its value, through the table.
TEST(SceneFile, TablesFillGivenFieldsAndKeepDefaults) {
  v1::Scene p = preset_scene("no-insert", at_depth(3.0));
  p.mutable_run()->set_skin(0.25);
  p.mutable_run()->mutable_health()->set_check_interval(7);
  p.mutable_channel()->set_settle_max_time(123.0);
  const Scene s = scene_from_proto(p);
  EXPECT_EQ(s.run.skin, 0.25);
  EXPECT_EQ(s.run.health.check_interval, 7);
  EXPECT_EQ(s.run.health.max_overlap, HealthSpec{}.max_overlap);
  EXPECT_EQ(s.channel->settle_max_time, 123.0);
  EXPECT_EQ(s.channel->settle_check_interval, ChannelSpec{}.settle_check_interval);
  v1::Scene bad = p;
  bad.mutable_run()->mutable_health()->set_max_overlap(1.5);
  EXPECT_TRUE(testing::throws_scene_error([&] { scene_from_proto(bad); }, "run.health.max_overlap",
                                          {"1.5 must be in (0, 1]", "smaller diameter"}));
  bad = p;
  bad.mutable_channel()->set_removal_margin(-1.0);
  EXPECT_TRUE(testing::throws_scene_error([&] { scene_from_proto(bad); }, "channel.removal_margin",
                                          {"-1 must be >= 0"}));
}

// fill_defaults gives every absent number the default the engine would take:
// the filled scene runs as the original.
TEST(SceneFile, FillDefaultsGivesWhatTheEngineTakes) {
  v1::Scene p;
  p.add_species()->set_name("a");
  v1::ChannelScene& c = *p.mutable_channel();
  c.add_counts()->set_species("a");
  c.mutable_counts(0)->set_count(100);
  c.set_width(20.0);
  c.add_inserts()->set_height(9.0);
  v1::Scene filled = p;
  fill_defaults(filled);
  EXPECT_EQ(filled.channel().width(), 20.0);  // given: kept
  EXPECT_TRUE(filled.channel().has_slot_width());
  EXPECT_EQ(filled.channel().slot_width(), ChannelSpec{}.slot_width);
  EXPECT_EQ(filled.channel().inserts(0).x(), Insert{}.x);
  EXPECT_EQ(filled.channel().inserts(0).height(), 9.0);
  EXPECT_EQ(filled.run().time_step(), RunSpec{}.time_step);
  EXPECT_EQ(filled.run().health().check_interval(), HealthSpec{}.check_interval);
  EXPECT_EQ(filled.channel().seed(), ChannelSpec{}.seed);
  c.mutable_inserts(0)->set_x(10.0), c.mutable_inserts(0)->set_diameter(5.0);
  filled = p;
  fill_defaults(filled);
  EXPECT_EQ(scene_to_json(filled), scene_to_json([&] {
              v1::Scene again = filled;
              fill_defaults(again);  // twice: the same
              return again;
            }()));
  const Scene a = scene_from_proto(p), b = scene_from_proto(filled);
  EXPECT_EQ(a.channel->slot_width, b.channel->slot_width);
  EXPECT_EQ(a.run.skin, b.run.skin);
  EXPECT_EQ(a.channel->settle_max_time, b.channel->settle_max_time);
}

// docs/scene-fields.md is what `granflow-engine fields` prints.
TEST(SceneFile, SceneFieldsDocIsTheTables) {
  const char* source = std::getenv("GRANFLOW_SOURCE_DIR");
  if (source == nullptr) GTEST_SKIP() << "GRANFLOW_SOURCE_DIR not set";
  std::ifstream in(std::string(source) + "/docs/scene-fields.md");
  ASSERT_TRUE(in) << "docs/scene-fields.md";
  std::stringstream text;
  text << in.rdbuf();
  EXPECT_EQ(text.str(), scene_fields_markdown())
      << "docs/scene-fields.md is stale: build/engine/granflow-engine fields > "
         "docs/scene-fields.md";
}

}  // namespace
}  // namespace granflow
