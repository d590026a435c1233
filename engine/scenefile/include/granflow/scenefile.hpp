// Scene files: the protobuf schema (proto/granflow/v1/scene.proto) converted into
// the engine's plain Scene in one place. Every error is a SceneError whose
// field() is the path in the schema ("walls[1].normal", "contacts.pairs[0].a").
#pragma once

#include <cstdint>
#include <optional>
#include <string>
#include <vector>

#include "granflow/scene.hpp"

namespace granflow {

namespace v1 {
class Scene;         // granflow/v1/scene.pb.h
class Measure;       // granflow/v1/scene.pb.h
class SceneSetting;  // granflow/v1/scene.pb.h
}  // namespace v1

// Converts a proto scene, absent fields taking the engine defaults, and then
// validate()s the result.
Scene scene_from_proto(const v1::Scene& proto);

// The scene's measure section, made explicit where it is absent (the
// measurements an absent section means, those of the paper, each an empty
// message; coordination is not one), so that a
// setting can be put into it without leaving the other measurements out.
v1::Measure& explicit_measure(v1::Scene& proto);

// Gives every absent number field of the scene's run (and its health), its
// channel, each insert and the measure sections it has the engine's default
// (the field tables, scene_fields.hpp): the scene as the engine runs it, for
// readers that should not need the defaults (the browser view).
void fill_defaults(v1::Scene& proto);

// Sets one field of the proto scene by its path (scene.proto, SceneSetting:
// "contacts.default_law.linear.mu", "channel.inserts[1].height"), the value's
// text read as the field's type. A path that names no field, a message or a
// list entry that is not there, a value that is not of the field's type (or
// not finite, or out of an integer's range), or a member of a oneof that holds
// another member is a SceneError whose field() is the path as given. The
// value's bounds are the scene's to check: scene_from_proto names the field.
void apply_setting(v1::Scene& proto, const v1::SceneSetting& setting);

// Bounds of a setting's text, checked by apply_setting.
inline constexpr std::size_t kMaxSettingPathBytes = 256;
inline constexpr std::size_t kMaxSettingValueBytes = 256;

// Parses the protobuf JSON mapping of a v1.Scene; unknown (misspelt) fields and
// wrong types are errors, reported with the field path where protobuf gives one.
v1::Scene parse_scene_json(const std::string& json);

// parse_scene_json then scene_from_proto.
Scene scene_from_json(const std::string& json);

// Reads a JSON scene file; an unreadable file is a SceneError naming the path.
Scene load_scene_file(const std::string& path);

// The proto scene as pretty-printed JSON with the schema's snake_case names,
// readable back by parse_scene_json.
std::string scene_to_json(const v1::Scene& proto);

// A channel scene's JSON as far as its settling sees it: the scene less what
// acts only once it has settled (its name, run.duration, run.output_interval,
// the inserts and their removal margin, the measure section), in one form.
// Two scenes with the same text settle the same bed (the run driver's
// settled-bed cache keys on it).
std::string settling_scene_json(const std::string& scene_json);

// The paper's scenes (Debnath, sec. 2), shared by the server and the CLI: the
// channel 2W x H x B = 50 x 60 x 20 with an exit slot d_E = 10; inserts of
// D = 15 at height L in {15, 30, 45}, one at x = W = 25 or two at W/2 = 12.5
// and 3W/2 = 37.5; species "large" (d = 1) and "small" (d = 0.5), density 1,
// 1:1 by number, 1e5 grains at B = 20 (scaled with the depth); the linear law
// of Silbert et al. (2001) (k_n = 2e5, k_t = 2/7 k_n, gamma_n = 50,
// gamma_t = 0, mu = 0.5); dt = 1e-4.
struct PresetOptions {
  std::optional<double> depth;            // B [d_p] > 0; absent: 20
  std::optional<double> duration;         // run.duration; absent: 600
  std::optional<double> output_interval;  // run.output_interval; absent: 5
  std::optional<std::uint64_t> seed;      // channel.seed; absent: 1
};

// The preset names, in order: "no-insert", "one-insert-L15", "one-insert-L30",
// "one-insert-L45", "two-inserts-L15", "two-inserts-L30", "two-inserts-L45".
std::vector<std::string> preset_names();

// The named preset as a proto scene named "<preset>-B<depth>" (e.g.
// "one-insert-L30-B20"), with N = round(1e5 x B / 20) grains (an even number,
// half of each species). Not validated: scene_from_proto does that. An unknown
// name is a SceneError at "preset" listing the known ones; a depth that is not
// a finite number > 0 is a SceneError at "depth".
v1::Scene preset_scene(const std::string& name, const PresetOptions& options = {});

}  // namespace granflow
