// Linear spring-dashpot with Coulomb friction and tangential history, in the
// convention of LAMMPS pair gran/hooke/history: f_n = k_n delta - m_eff gamma_n v_n,
// f_t = -k_t xi - m_eff gamma_t v_t, capped at mu |f_n|. The normal force may go
// tensile at the end of a damped contact, as in LAMMPS; the contact ends when
// the overlap does. Either the springs are given, or a restitution coefficient
// e and duration t_c, for which each contact's stiffness follows from its own
// effective mass so that e and t_c hold for every pair:
//   omega = pi / t_c, beta = -ln(e) / t_c, k_n = m_eff (omega^2 + beta^2),
//   gamma_n = 2 beta.
#pragma once

#include <algorithm>
#include <cmath>
#include <limits>
#include <numbers>
#include <optional>

#include "granflow/contact/law.hpp"

namespace granflow {

struct LinearSpringDashpot {
  static constexpr const char* name = "linear";

  double k_n = 2e5;
  std::optional<double> k_t;  // default 2/7 k_n (Silbert et al. 2001)
  double gamma_n = 50.0;
  double gamma_t = 0.0;
  double mu = 0.5;
  std::optional<double> restitution;  // with contact_time, replaces k_n and gamma_n
  std::optional<double> contact_time;
  double tangential_stiffness_ratio = 2.0 / 7.0;  // k_t / k_n when e, t_c given

  // k = k_fixed + m_eff k_per_mass: one of the two is zero, so the force is the
  // same expression for both parameterisations.
  struct Params {
    double k_n, k_n_per_mass;
    double k_t, k_t_per_mass;
    double gamma_n, gamma_t;
    double mu;
  };

  static Params params(const LinearSpringDashpot& s) {
    Params p{};
    p.mu = s.mu;
    p.gamma_t = s.gamma_t;
    if (s.restitution && s.contact_time) {
      const double omega = std::numbers::pi / *s.contact_time;
      const double beta = -std::log(*s.restitution) / *s.contact_time;
      p.k_n_per_mass = omega * omega + beta * beta;
      p.k_t_per_mass = s.tangential_stiffness_ratio * p.k_n_per_mass;
      p.gamma_n = 2.0 * beta;
    } else {
      p.k_n = s.k_n;
      p.k_t = s.k_t.value_or(2.0 / 7.0 * s.k_n);
      p.gamma_n = s.gamma_n;
    }
    return p;
  }

  template <bool kFriction>
  [[gnu::always_inline]] static ContactForce force(const Params& p, const ContactState& s,
                                                   Vec3& xi) {
    ContactForce out;
    force_lane<kFriction>(p, s.n.x(), s.n.y(), s.n.z(), s.delta, s.v_rel.x(), s.v_rel.y(),
                          s.v_rel.z(), s.m_eff, s.dt, xi.x(), xi.y(), xi.z(), out.f.x(), out.f.y(),
                          out.f.z(), out.f_t.x(), out.f_t.y(), out.f_t.z());
    return out;
  }

  // force<kFriction>() on plain doubles, one component each: the form a
  // vectorised loop (PairTerm's lanes) can hold in vector registers, where it
  // cannot Eigen's types. In: the normal n (from j towards i), the overlap,
  // the relative surface velocity v, m_eff, dt, the history h (updated).
  // Out: the force f on i and its tangential part ft.
  template <bool kFriction>
  [[gnu::always_inline]] static void force_lane(const Params& p, double nx, double ny, double nz,
                                                double delta, double vx, double vy, double vz,
                                                double m_eff, double dt, double& hx, double& hy,
                                                double& hz, double& fx, double& fy, double& fz,
                                                double& ftx, double& fty, double& ftz) {
    const double v_n = vx * nx + vy * ny + vz * nz;
    const double k_n = p.k_n + p.k_n_per_mass * m_eff;
    const double f_n = k_n * delta - m_eff * p.gamma_n * v_n;
    fx = f_n * nx, fy = f_n * ny, fz = f_n * nz;
    ftx = fty = ftz = 0.0;
    if constexpr (kFriction) {
      const double k_t = p.k_t + p.k_t_per_mass * m_eff;
      const double vtx = vx - v_n * nx, vty = vy - v_n * ny, vtz = vz - v_n * nz;
      tangential_force(hx, hy, hz, vtx, vty, vtz, k_t, m_eff * p.gamma_t, p.mu * std::abs(f_n), nx,
                       ny, nz, dt, ftx, fty, ftz);
      fx += ftx, fy += fty, fz += ftz;
    }
  }

  static double elastic_energy(const Params& p, const ContactState& s, const Vec3& xi) {
    const double k_n = p.k_n + p.k_n_per_mass * s.m_eff;
    const double k_t = p.k_t + p.k_t_per_mass * s.m_eff;
    return 0.5 * k_n * s.delta * s.delta + 0.5 * k_t * xi.squaredNorm();
  }

  // Damped oscillator m_eff delta'' + m_eff gamma_n delta' + k_n delta = 0:
  // t_c = pi / sqrt(omega0^2 - beta^2), omega0^2 = k_n / m_eff, beta = gamma_n / 2
  // (infinite past critical damping, beta >= omega0: the grains never part
  // by themselves, the overlap decays to zero). The guard's time scale is the
  // stability_time_scale() of the normal mode (zeta = beta / omega0) and,
  // with friction, of the sticking tangential mode (omega_t^2 = 3.5 k_t /
  // m_eff, zeta_t = 3.5 gamma_t / (2 omega_t)), whichever is shorter. With
  // the default k_t = 2/7 k_n and gamma_t = 0 the tangential mode has
  // omega_t = omega0 and no damping, so the normal mode decides.
  static ContactTiming timing(const Params& p, double m_eff, double /*r_eff*/, double /*speed*/) {
    const double omega0 = std::sqrt((p.k_n + p.k_n_per_mass * m_eff) / m_eff);
    const double beta = 0.5 * p.gamma_n;
    const double omega_sq = omega0 * omega0 - beta * beta;
    const double t_c = omega_sq > 0.0 ? std::numbers::pi / std::sqrt(omega_sq)
                                      : std::numeric_limits<double>::infinity();
    double t_limit = stability_time_scale(omega0, beta / omega0);
    const double k_t = p.k_t + p.k_t_per_mass * m_eff;
    if (p.mu > 0.0 && k_t > 0.0) {
      const double omega_t = std::sqrt(kTangentialMassFactor * k_t / m_eff);
      const double zeta_t = kTangentialMassFactor * p.gamma_t / (2.0 * omega_t);
      t_limit = std::min(t_limit, stability_time_scale(omega_t, zeta_t));
    }
    return {t_c, t_limit};
  }

  static double friction(const Params& p) { return p.mu; }
};

}  // namespace granflow
