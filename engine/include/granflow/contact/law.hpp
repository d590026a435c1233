// What a contact law is: a parameter struct (what the user gives), derived
// constants computed once per species pair (Params), and pure functions of the
// pair state. The neighbour loop (pair_loop.hpp) is written once over any law.
#pragma once

#include <cmath>
#include <concepts>

#include "granflow/vec.hpp"

namespace granflow {

// The state of one contact, as the loop hands it to a law. For a grain-wall
// contact j is the wall: m_eff = m_i (a wall has infinite mass), r_eff = r_i.
struct ContactState {
  double delta;  // overlap, > 0 in contact
  Vec3 n;        // unit normal, pointing from j (or the wall) towards i
  Vec3 v_rel;    // velocity of i's surface relative to j's at the contact point
  double m_eff;  // m_i m_j / (m_i + m_j)
  double r_eff;  // r_i r_j / (r_i + r_j)
  double dt;
};

// Force on i (j gets the opposite); f_t is the tangential part, from which the
// loop forms the torques -r_i n x f_t on i and -r_j n x f_t on j.
struct ContactForce {
  Vec3 f;
  Vec3 f_t;
};

// Contact duration and normal stiffness figures for the time-step guard.
struct ContactTiming {
  double t_c;      // duration of a binary impact at the guard's impact speed
  double t_limit;  // the shortest time scale of the contact the integrator must resolve
};

// A law provides its derived parameters and its force; `history` is the
// tangential spring displacement, carried by the loop when friction is on.
template <class L>
concept ContactLaw = requires(const L& spec, const typename L::Params& p, const ContactState& s,
                              Vec3& history, double m_eff, double r_eff, double speed) {
  typename L::Params;
  { L::name } -> std::convertible_to<const char*>;
  { L::params(spec) } -> std::same_as<typename L::Params>;
  { L::template force<true>(p, s, history) } -> std::same_as<ContactForce>;
  { L::template force<false>(p, s, history) } -> std::same_as<ContactForce>;
  { L::elastic_energy(p, s, history) } -> std::same_as<double>;
  { L::timing(p, m_eff, r_eff, speed) } -> std::same_as<ContactTiming>;
  { L::friction(p) } -> std::same_as<double>;
};

// Rotates the stored tangential displacement into the plane normal to n,
// keeping its length (the contact plane turns as the grains roll past).
inline void rotate_into_plane(Vec3& xi, const Vec3& n) {
  const double before2 = xi.squaredNorm();
  xi -= xi.dot(n) * n;
  const double after2 = xi.squaredNorm();
  if (after2 > 0.0) xi *= std::sqrt(before2 / after2);
}

// Tangential spring-dashpot with a Coulomb cap (Cundall and Strack 1979):
// xi accumulates the tangential sliding, f_t = -k_t xi - c_t v_t; when
// |f_t| > mu |f_n| the force is scaled to the cap and xi reset to the spring
// length that gives it, so that the grain slides with history consistent.
inline Vec3 tangential_force(Vec3& xi, const Vec3& v_t, double k_t, double c_t, double cap,
                             const Vec3& n, double dt) {
  rotate_into_plane(xi, n);
  xi += v_t * dt;
  Vec3 f_t = -k_t * xi - c_t * v_t;
  const double mag2 = f_t.squaredNorm();
  if (mag2 > cap * cap) {
    const double scale = cap / std::sqrt(mag2);
    f_t *= scale;
    if (k_t > 0.0) xi = -(f_t + c_t * v_t) / k_t;
  }
  return f_t;
}

}  // namespace granflow
