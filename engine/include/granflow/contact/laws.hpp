// The registry of contact laws: one row per law. Adding a law is one file (its
// spec, Params and pure functions, satisfying ContactLaw) plus one entry here;
// the engine dispatches on this list once, when the world is assembled.
#pragma once

#include <tuple>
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

// Every law type the engine runs: each spec's own, and the variants of
// another's force. The typed tests take their list from here.
using LawTypes = std::tuple<LinearSpringDashpot, LimitedLinearSpringDashpot, HertzMindlin>;

namespace law_registry {
template <class T, class Tuple>
struct in_tuple;
template <class T, class... U>
struct in_tuple<T, std::tuple<U...>> : std::bool_constant<(std::is_same_v<T, U> || ...)> {};
template <class T, class Variant>
struct in_variant;
template <class T, class... U>
struct in_variant<T, std::variant<U...>> : std::bool_constant<(std::is_same_v<T, U> || ...)> {};
template <class... Spec>
constexpr bool every_spec_runs(std::variant<Spec...>*) {
  return (in_tuple<Spec, LawTypes>::value && ...);
}
template <class... L>
constexpr bool every_type_reads_a_spec(std::tuple<L...>*) {
  return (in_variant<typename LawSpecOf<L>::type, ContactLawSpec>::value && ...);
}
}  // namespace law_registry
static_assert(law_registry::every_spec_runs(static_cast<ContactLawSpec*>(nullptr)),
              "every spec of ContactLawSpec is a law type of LawTypes");
static_assert(law_registry::every_type_reads_a_spec(static_cast<LawTypes*>(nullptr)),
              "every law type of LawTypes reads a spec of ContactLawSpec (LawSpecOf)");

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
