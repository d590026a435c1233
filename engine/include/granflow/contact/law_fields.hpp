// A contact law's field table: each user parameter's name in the law's
// proto message (scene.proto) and the spec member it fills. The scene
// converter (granflow_scenefile) reads a law message through it, so a law's
// parameters are listed once, in its own file; a test checks each table
// against its message, field for field.
#pragma once

#include <optional>
#include <variant>

namespace granflow {

template <class Spec>
struct LawField {
  const char* name;  // the proto field's name
  // An absent proto field keeps the member's default (an optional stays empty).
  std::variant<double Spec::*, std::optional<double> Spec::*, bool Spec::*> member;
};

}  // namespace granflow
