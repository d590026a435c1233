// The `unit` attributes of the output file: the engine's reduced units (d_p =
// 1, rho_p = 1, g = 1) spelt out, for the writer and the measurements alike.
#pragma once

namespace granflow::units {

inline constexpr const char* kLength = "d_p";
inline constexpr const char* kTime = "sqrt(d_p/g)";
inline constexpr const char* kVelocity = "sqrt(g d_p)";
inline constexpr const char* kAngularVelocity = "sqrt(g/d_p)";
inline constexpr const char* kRate = "sqrt(g/d_p)";  // a shear rate
inline constexpr const char* kMass = "rho_p d_p^3";
inline constexpr const char* kEnergy = "g d_p";      // per unit mass: a granular temperature
inline constexpr const char* kOne = "1";             // counts, fractions
inline constexpr const char* kDegree = "deg";

}  // namespace granflow::units
