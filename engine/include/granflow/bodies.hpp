// The kinds of static body, one row each. A kind is one file under
// contact/bodies/: its description (what a layout lists: the body's names,
// each with its own material row; the effective radius of a grain's contact
// for the time-step guard; its checkpoint form) and its geometry for
// StaticBodyTerm (contact/static_bodies.hpp). docs/architecture.md's "Add a static body
// kind" says what else a new kind touches.
#pragma once

#include <string>
#include <variant>
#include <vector>

#include "granflow/contact/bodies/plane_walls.hpp"
#include "granflow/contact/bodies/slot_plate.hpp"
#include "granflow/contact/bodies/sphere_set.hpp"
#include "granflow/state_io.hpp"

namespace granflow {

using StaticBody = std::variant<PlaneWallsBody, SlotPlateBody, SphereSetBody>;

// The names of the bodies it holds (material rows; "" an unnamed wall).
inline std::vector<std::string> body_names(const StaticBody& body) {
  return std::visit([](const auto& b) { return b.names(); }, body);
}

// Checkpoints: the kind's name, then the kind's own fields.
inline void save_body(StateWriter& out, const StaticBody& body) {
  std::visit([&](const auto& b) { out.str(b.kind), b.save(out); }, body);
}

namespace detail {
template <std::size_t K = 0>
StaticBody restore_kind(const std::string& kind, StateReader& in) {
  if constexpr (K == std::variant_size_v<StaticBody>) {
    in.fail("a static body of kind '" + kind + "', which this engine does not know");
  } else {
    using B = std::variant_alternative_t<K, StaticBody>;
    if (kind == B::kind) return B::restore(in);
    return restore_kind<K + 1>(kind, in);
  }
}
}  // namespace detail

inline StaticBody restore_body(StateReader& in) {
  const std::string kind = in.str();
  return detail::restore_kind(kind, in);
}

}  // namespace granflow
