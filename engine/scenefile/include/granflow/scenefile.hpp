// Scene files: the protobuf schema (proto/granflow/v1/scene.proto) converted into
// the engine's plain Scene in one place. Every error is a SceneError whose
// field() is the path in the schema ("walls[1].normal", "contacts.pairs[0].a").
#pragma once

#include <string>

#include "granflow/scene.hpp"

namespace granflow {

namespace v1 {
class Scene;  // granflow/v1/scene.pb.h
}  // namespace v1

// Converts a proto scene, absent fields taking the engine defaults, and then
// validate()s the result.
Scene scene_from_proto(const v1::Scene& proto);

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

}  // namespace granflow
