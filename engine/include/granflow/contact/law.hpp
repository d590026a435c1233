// What a contact law is: a parameter struct (what the user gives), derived
// constants computed once per species pair (Params), and pure functions of the
// pair state: the contact's coefficients, its stored energy and its time
// scales. The force is composed from the coefficients once, here
// (contact_force: normal elastic, normal damping, the clamp if the law has
// one, tangential spring-dashpot, Coulomb cap), on plain doubles so that the
// vectorised pair loop can hold it in vector registers; the pair loop
// (pair_term.hpp) is written once over any law.
#pragma once

#include <algorithm>
#include <cmath>
#include <concepts>
#include <numbers>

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

// Contact duration and the stability time scale, for the time-step guard.
struct ContactTiming {
  double t_c;      // duration of a binary impact at the guard's impact speed
  double t_limit;  // stability_time_scale() of the contact's stiffest mode
};

// The time scale against which the guard measures a step, for a contact mode
// that is the damped oscillator x'' + 2 zeta omega0 x' + omega0^2 x = 0.
//
// The step loop (velocity Verlet, forces from the drifted positions and the
// half-kicked velocities) makes of it the recurrence
//   (x_{n+1} - 2 x_n + x_{n-1}) / dt^2 = -omega0^2 x_n - 2 zeta omega0 (x_n - x_{n-1}) / dt,
// whose characteristic polynomial z^2 + (W + G - 2) z + (1 - G), with
// W = (omega0 dt)^2 and G = 2 zeta omega0 dt, has both roots inside the unit
// circle (Jury's test: p(1) = W > 0, p(-1) = 4 - W - 2G > 0, |1 - G| < 1)
// exactly when W + 2G < 4, that is
//   omega0 dt < 2 (sqrt(1 + zeta^2) - zeta).
// Undamped this is the familiar omega0 dt < 2; damping shrinks the stable
// step (by a factor 0.41 at critical damping, ~1/(2 zeta) beyond: dt < 2 /
// (2 zeta omega0), the damping rate's own explicit limit). The time scale is
//   t_s = (pi / omega0) (sqrt(1 + zeta^2) - zeta),
// the undamped contact duration when zeta = 0, so that for every damping the
// integrator is stable for dt < (2 / pi) t_s, and a time_step_fraction of
// t_s keeps the same margin from that limit (bench/bench_stability_map.cpp
// measures it; tests/test_health.cpp checks it).
inline double stability_time_scale(double omega0, double zeta) {
  return std::numbers::pi / omega0 / (std::sqrt(1.0 + zeta * zeta) + zeta);
}

// A tangential force f_t at the contact point accelerates the contact points
// apart by f_t (1/m_i + r_i^2/I_i + 1/m_j + r_j^2/I_j) = 3.5 f_t / m_eff for
// solid spheres (I = 2/5 m r^2; a static body adds nothing): a tangential
// spring k_t oscillates at omega_t^2 = 3.5 k_t / m_eff while it sticks.
inline constexpr double kTangentialMassFactor = 3.5;

// What a law gives for one contact at overlap delta, from which
// contact_force() composes the force: f_n = f_elastic - c_n v_n (clamped at 0
// if the law says so), f_t = -k_t xi - c_t v_t capped at mu |f_n|.
struct ContactCoefficients {
  double f_elastic;  // the normal elastic force
  double c_n;        // the normal damping coefficient
  double k_t;        // the tangential spring's stiffness
  double c_t;        // the tangential damping coefficient
};

// A law provides its derived parameters, its coefficients, its stored energy
// (`history` is the tangential spring displacement, carried by the loop when
// friction is on), its time scales and its friction coefficient, and says
// whether its normal force is clamped at zero (kClampNormal) and whether the
// pair loop runs it vectorised (kVectorised; else the row loop, docs/architecture.md
// "Add a contact law" gives the cost).
template <class L>
concept ContactLaw = requires(const L& spec, const typename L::Params& p, const ContactState& s,
                              Vec3& history, double delta, double m_eff, double r_eff,
                              double speed) {
  typename L::Params;
  { L::name } -> std::convertible_to<const char*>;
  { L::kClampNormal } -> std::convertible_to<bool>;
  { L::kVectorised } -> std::convertible_to<bool>;
  { L::params(spec) } -> std::same_as<typename L::Params>;
  { L::coefficients(p, delta, m_eff, r_eff) } -> std::same_as<ContactCoefficients>;
  { L::elastic_energy(p, s, history) } -> std::same_as<double>;
  { L::timing(p, m_eff, r_eff, speed) } -> std::same_as<ContactTiming>;
  { L::friction(p) } -> std::same_as<double>;
};

// The tangential helpers below are written on plain doubles, one component
// each, so that a vectorised loop (PairTerm's lanes) can hold them in vector
// registers; the Vec3 forms call them.

// Rotates the stored tangential displacement into the plane normal to n,
// keeping its length (the contact plane turns as the grains roll past).
[[gnu::always_inline]] inline void rotate_into_plane(double& hx, double& hy, double& hz, double nx,
                                                     double ny, double nz) {
  const double before2 = hx * hx + hy * hy + hz * hz;
  const double hn = hx * nx + hy * ny + hz * nz;
  hx -= hn * nx, hy -= hn * ny, hz -= hn * nz;
  const double after2 = hx * hx + hy * hy + hz * hz;
  const double keep = after2 > 0.0 ? std::sqrt(before2 / after2) : 1.0;
  hx *= keep, hy *= keep, hz *= keep;
}

[[gnu::always_inline]] inline void rotate_into_plane(Vec3& xi, const Vec3& n) {
  rotate_into_plane(xi.x(), xi.y(), xi.z(), n.x(), n.y(), n.z());
}

// Tangential spring-dashpot with a Coulomb cap (Cundall and Strack 1979):
// xi accumulates the tangential sliding, f_t = -k_t xi - c_t v_t; when
// |f_t| > mu |f_n| the force is scaled to the cap and xi reset to the spring
// length that gives it, so that the grain slides with history consistent.
// (h: xi; v: v_t; f: f_t.)
[[gnu::always_inline]] inline void tangential_force(double& hx, double& hy, double& hz, double vx,
                                                    double vy, double vz, double k_t, double c_t,
                                                    double cap, double nx, double ny, double nz,
                                                    double dt, double& fx, double& fy, double& fz) {
  rotate_into_plane(hx, hy, hz, nx, ny, nz);
  hx += vx * dt, hy += vy * dt, hz += vz * dt;
  fx = -k_t * hx - c_t * vx, fy = -k_t * hy - c_t * vy, fz = -k_t * hz - c_t * vz;
  const double mag2 = fx * fx + fy * fy + fz * fz;
  if (mag2 > cap * cap) {
    const double scale = cap / std::sqrt(mag2);
    fx *= scale, fy *= scale, fz *= scale;
    if (k_t > 0.0)
      hx = -(fx + c_t * vx) / k_t, hy = -(fy + c_t * vy) / k_t, hz = -(fz + c_t * vz) / k_t;
  }
}

[[gnu::always_inline]] inline Vec3 tangential_force(Vec3& xi, const Vec3& v_t, double k_t,
                                                    double c_t, double cap, const Vec3& n,
                                                    double dt) {
  Vec3 f_t;
  tangential_force(xi.x(), xi.y(), xi.z(), v_t.x(), v_t.y(), v_t.z(), k_t, c_t, cap, n.x(), n.y(),
                   n.z(), dt, f_t.x(), f_t.y(), f_t.z());
  return f_t;
}

// The force of a contact under law L, in the one order: normal elastic,
// normal damping, the clamp (L::kClampNormal), tangential spring-dashpot,
// Coulomb cap. In: the normal n (from j towards i), the overlap, the relative
// surface velocity v, m_eff, r_eff, dt, the history h (updated when
// kFriction). Out: the force f on i and its tangential part ft. The clamp is
// a compile-time choice: a runtime max(f_n, -inf) gives the same numbers in
// isolation but changes how the compiler forms the pair loop's fused
// multiply-adds, and with them the unclamped results in their last bits.
template <class L, bool kFriction>
[[gnu::always_inline]] inline void contact_force(const typename L::Params& p, double nx, double ny,
                                                 double nz, double delta, double vx, double vy,
                                                 double vz, double m_eff, double r_eff, double dt,
                                                 double& hx, double& hy, double& hz, double& fx,
                                                 double& fy, double& fz, double& ftx, double& fty,
                                                 double& ftz) {
  const double v_n = vx * nx + vy * ny + vz * nz;
  const ContactCoefficients c = L::coefficients(p, delta, m_eff, r_eff);
  double f_n = c.f_elastic - c.c_n * v_n;
  if constexpr (L::kClampNormal) f_n = std::max(f_n, 0.0);
  fx = f_n * nx, fy = f_n * ny, fz = f_n * nz;
  ftx = fty = ftz = 0.0;
  if constexpr (kFriction) {
    const double vtx = vx - v_n * nx, vty = vy - v_n * ny, vtz = vz - v_n * nz;
    tangential_force(hx, hy, hz, vtx, vty, vtz, c.k_t, c.c_t, L::friction(p) * std::abs(f_n), nx,
                     ny, nz, dt, ftx, fty, ftz);
    fx += ftx, fy += fty, fz += ftz;
  }
}

// The same on a ContactState, for the row loops and the static bodies.
template <class L, bool kFriction>
[[gnu::always_inline]] inline ContactForce contact_force(const typename L::Params& p,
                                                         const ContactState& s, Vec3& xi) {
  ContactForce out;
  contact_force<L, kFriction>(p, s.n.x(), s.n.y(), s.n.z(), s.delta, s.v_rel.x(), s.v_rel.y(),
                              s.v_rel.z(), s.m_eff, s.r_eff, s.dt, xi.x(), xi.y(), xi.z(),
                              out.f.x(), out.f.y(), out.f.z(), out.f_t.x(), out.f_t.y(),
                              out.f_t.z());
  return out;
}

}  // namespace granflow
