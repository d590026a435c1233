// The checks a scene's numbers get (scene.cpp, and each contact law's
// validate()): each throws SceneError naming the field and the bound, and
// tests before it formats (validation runs over every grain of a scene, and
// formatting a message that is not thrown costs more than the test).
#pragma once

#include <charconv>
#include <cmath>
#include <string>

#include "granflow/scene_error.hpp"

namespace granflow::field_checks {

// Shortest text that reads back as the same double: 2e5 -> "200000", 0.1 -> "0.1".
inline std::string num(double v) {
  char buf[64];
  const auto res = std::to_chars(buf, buf + sizeof buf, v);
  return std::string(buf, res.ptr);
}

inline void check(bool ok, const std::string& field, const std::string& message) {
  if (!ok) throw SceneError(field, message);
}

inline void finite(double v, const std::string& field) {
  if (!std::isfinite(v)) throw SceneError(field, num(v) + " must be a finite number");
}

inline void positive(double v, const std::string& field) {
  finite(v, field);
  if (!(v > 0.0)) throw SceneError(field, num(v) + " must be > 0");
}

inline void non_negative(double v, const std::string& field) {
  finite(v, field);
  if (!(v >= 0.0)) throw SceneError(field, num(v) + " must be >= 0");
}

// A coefficient of restitution: in (0, 1].
inline void restitution_range(double e, const std::string& field) {
  finite(e, field);
  check(e > 0.0 && e <= 1.0, field, num(e) + " must be in (0, 1]");
}

}  // namespace granflow::field_checks
