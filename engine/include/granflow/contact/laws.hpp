// The registry of contact laws: one row per law. Adding a law is one file (its
// spec, Params and pure functions, satisfying ContactLaw) plus one entry here;
// the engine dispatches on this list once, when the world is assembled.
#pragma once

#include <variant>

#include "granflow/contact/hertz_mindlin.hpp"
#include "granflow/contact/linear_spring_dashpot.hpp"

namespace granflow {

using ContactLawSpec = std::variant<LinearSpringDashpot, HertzMindlin>;

}  // namespace granflow
