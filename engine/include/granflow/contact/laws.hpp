// The registry of contact laws: one row per law. Adding a law is one file (its
// spec, Params and pure functions, satisfying ContactLaw) plus one entry here;
// the engine dispatches on this list once, when the world is assembled.
#pragma once

#include <type_traits>
#include <variant>

#include "granflow/contact/hertz_mindlin.hpp"
#include "granflow/contact/linear_spring_dashpot.hpp"

namespace granflow {

using ContactLawSpec = std::variant<LinearSpringDashpot, HertzMindlin>;

// The spec a law type reads from the scene: its own, but for a law type that
// is a variant of another's force (LimitedLinearSpringDashpot).
template <class L>
struct LawSpecOf {
  using type = L;
};
template <>
struct LawSpecOf<LimitedLinearSpringDashpot> {
  using type = LinearSpringDashpot;
};

// Calls f(std::type_identity<L>{}) with the law type that runs the scene's
// law `law` (the default law; a scene's laws are of one kind, and of one
// limit_force, scene.cpp).
template <class F>
decltype(auto) with_law_type(const ContactLawSpec& law, F&& f) {
  return std::visit(
      [&](const auto& spec) -> decltype(auto) {
        using Spec = std::decay_t<decltype(spec)>;
        if constexpr (std::is_same_v<Spec, LinearSpringDashpot>) {
          if (spec.limit_force) return f(std::type_identity<LimitedLinearSpringDashpot>{});
        }
        return f(std::type_identity<Spec>{});
      },
      law);
}

}  // namespace granflow
