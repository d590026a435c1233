// Linear spring-dashpot with Coulomb friction and tangential history, in the
// convention of LAMMPS pair gran/hooke/history: f_n = k_n delta - m_eff gamma_n v_n,
// f_t = -k_t xi - m_eff gamma_t v_t, capped at mu |f_n|. The dampers may also
// (or instead) be damping constants xi_n, xi_t not scaled by the pair's mass, as
// in Cundall and Strack (1979) and Debnath's papers: the coefficients are then
// c_n = xi_n + m_eff gamma_n and c_t = xi_t + m_eff gamma_t (gamma_n defaults
// to 0 when xi_n is given). One xi_n for every pair makes the restitution
// depend on the pair: with beta = c_n / (2 m_eff) and omega0^2 = k_n / m_eff,
// e = exp(-pi beta / sqrt(omega0^2 - beta^2)), so light pairs (small grains)
// are damped more than heavy ones, the opposite of a mass-scaled gamma_n. By default the normal
// force may go tensile at the end of a damped contact, as in LAMMPS; the
// contact ends when the overlap does. With limit_force (LIGGGHTS's limitForce)
// it is clamped at zero instead, f_n = max(0, ...), and the friction cap is mu
// times the clamped force: the grains stop pushing when the force vanishes and
// fly apart force-free (Schwager and Poeschel, Granular Matter 9, 465, 2007).
//
// Either the springs are given, or a restitution coefficient e and duration
// t_c, for which each contact's stiffness follows from its own effective mass
// so that e and t_c hold for every pair. With omega0^2 = k_n / m_eff and
// beta = gamma_n / 2 (delta'' + 2 beta delta' + omega0^2 delta = 0):
//   without limit_force: t_c = pi / omega, omega^2 = omega0^2 - beta^2,
//     e = exp(-beta t_c);
//   with it, the contact lasts until omega0^2 delta + 2 beta delta' = 0:
//     t_c = (pi - 2 atan(beta / omega)) / omega = 2 atan(omega / beta) / omega  (beta < omega0),
//     t_c = 2 / beta                                      (beta = omega0),
//     t_c = 2 atanh(kappa / beta) / kappa, kappa^2 = beta^2 - omega0^2 (beta > omega0),
//     and again e = exp(-beta t_c), which holds for any damping.
// Inverted: beta = -ln(e) / t_c in both cases; omega = pi / t_c without
// limit_force, and with it omega t_c = x solves x = b tan(x / 2) for b =
// beta t_c < 2 (kappa t_c = y solves y = b tanh(y / 2) for b > 2), then
// k_n / m_eff = omega^2 + beta^2 (beta^2 - kappa^2) and gamma_n = 2 beta.
#pragma once

#include <algorithm>
#include <array>
#include <cmath>
#include <limits>
#include <numbers>
#include <optional>
#include <string>

#include "granflow/contact/law.hpp"
#include "granflow/contact/law_fields.hpp"
#include "granflow/field_checks.hpp"

namespace granflow {

struct LinearSpringDashpot {
  static constexpr const char* name = "linear";
  static constexpr bool kClampNormal = false;  // LimitedLinearSpringDashpot clamps
  static constexpr bool kVectorised = true;

  double k_n = 2e5;
  std::optional<double> k_t;  // default 2/7 k_n (Silbert et al. 2001)
  std::optional<double> gamma_n;  // default 50, or 0 when xi_n is given
  double gamma_t = 0.0;
  std::optional<double> xi_n;  // normal damping constant, not per mass; default 0
  double xi_t = 0.0;           // tangential damping constant, not per mass
  double mu = 0.5;
  std::optional<double> restitution;  // with contact_time, replaces k_n and gamma_n
  std::optional<double> contact_time;
  double tangential_stiffness_ratio = 2.0 / 7.0;  // k_t / k_n when e, t_c given
  bool limit_force = false;  // clamp f_n at 0 (LIGGGHTS limitForce); off: LAMMPS's tensile end

  // The parameters as scene.proto's LinearSpringDashpot names them.
  static constexpr auto fields() {
    using S = LinearSpringDashpot;
    return std::array<LawField<S>, 11>{
        {{"k_n", &S::k_n},
         {"k_t", &S::k_t},
         {"gamma_n", &S::gamma_n},
         {"gamma_t", &S::gamma_t},
         {"xi_n", &S::xi_n},
         {"xi_t", &S::xi_t},
         {"mu", &S::mu},
         {"restitution", &S::restitution},
         {"contact_time", &S::contact_time},
         {"tangential_stiffness_ratio", &S::tangential_stiffness_ratio},
         {"limit_force", &S::limit_force}}};
  }

  // Throws SceneError naming the field (`path` is the law's, e.g.
  // "contacts.default_law.linear"). limit_force's one value per scene is the
  // scene's check (scene.cpp).
  static void validate(const LinearSpringDashpot& law, const std::string& path) {
    using namespace field_checks;
    positive(law.k_n, path + ".k_n");
    if (law.k_t) non_negative(*law.k_t, path + ".k_t");
    if (law.gamma_n) non_negative(*law.gamma_n, path + ".gamma_n");
    non_negative(law.gamma_t, path + ".gamma_t");
    if (law.xi_n) non_negative(*law.xi_n, path + ".xi_n");
    non_negative(law.xi_t, path + ".xi_t");
    non_negative(law.mu, path + ".mu");
    const std::string together =
        " is given, and restitution and contact_time replace k_n and gamma_n only together";
    check(law.contact_time || !law.restitution, path + ".contact_time",
          "missing: restitution = " + num(law.restitution.value_or(0.0)) + together);
    check(law.restitution || !law.contact_time, path + ".restitution",
          "missing: contact_time = " + num(law.contact_time.value_or(0.0)) + together);
    if (law.restitution) restitution_range(*law.restitution, path + ".restitution");
    check(!law.restitution || !law.xi_n, path + ".xi_n",
          "is given with restitution and contact_time, which set each pair's damping from its "
          "own mass; give one or the other");
    if (law.contact_time) positive(*law.contact_time, path + ".contact_time");
    non_negative(law.tangential_stiffness_ratio, path + ".tangential_stiffness_ratio");
  }

  // k = k_fixed + m_eff k_per_mass: one of the two is zero, so the force is the
  // same expression for both parameterisations; the dampers likewise, c = xi +
  // m_eff gamma (xi = 0 unless given).
  struct Params {
    double k_n, k_n_per_mass;
    double k_t, k_t_per_mass;
    double gamma_n, gamma_t;
    double xi_n, xi_t;
    double mu;
    bool limited;  // limit_force: for timing(); the clamp itself is the law
                   // type's (LimitedLinearSpringDashpot below)
  };

  // With limit_force, the contact's phase for b = beta t_c = -ln(e): x = omega
  // t_c (b < 2), or -y with y = kappa t_c (b > 2), 0 at b = 2, from the
  // closed forms above, by bisection on the interval where each has its one
  // root. (Without it, omega t_c = pi.)
  static double limited_phase(double b) {
    if (b == 2.0) return 0.0;
    double lo = 0.0, hi = b < 2.0 ? std::numbers::pi : b;
    for (int i = 0; i < 200 && lo < hi; ++i) {
      const double mid = 0.5 * (lo + hi);
      if (mid == lo || mid == hi) break;
      // Below the root: b tan(x/2) < x (b < 2); b tanh(y/2) > y (b > 2).
      const bool below = b < 2.0 ? b * std::tan(0.5 * mid) < mid : b * std::tanh(0.5 * mid) > mid;
      (below ? lo : hi) = mid;
    }
    const double root = 0.5 * (lo + hi);
    return b < 2.0 ? root : -root;
  }

  // The duration of a binary contact: until the force vanishes with
  // limit_force, else until the overlap does (infinite past critical damping).
  static double contact_duration(double omega0, double beta, bool limited) {
    const double omega_sq = omega0 * omega0 - beta * beta;
    if (!limited)
      return omega_sq > 0.0 ? std::numbers::pi / std::sqrt(omega_sq)
                            : std::numeric_limits<double>::infinity();
    if (omega_sq > 0.0) {  // pi - 2 atan(beta / omega), without its cancellation near beta = omega0
      const double omega = std::sqrt(omega_sq);
      return 2.0 * std::atan2(omega, beta) / omega;
    }
    if (omega_sq == 0.0) return 2.0 / beta;
    const double kappa = std::sqrt(-omega_sq);
    return 2.0 * std::atanh(kappa / beta) / kappa;
  }

  static Params params(const LinearSpringDashpot& s) {
    Params p{};
    p.mu = s.mu;
    p.gamma_t = s.gamma_t;
    p.xi_n = s.xi_n.value_or(0.0);
    p.xi_t = s.xi_t;
    p.limited = s.limit_force;
    if (s.restitution && s.contact_time) {
      const double t_c = *s.contact_time;
      const double beta = -std::log(*s.restitution) / t_c;
      if (s.limit_force) {
        const double phase = limited_phase(beta * t_c) / t_c;  // omega, or -kappa
        p.k_n_per_mass = beta * beta + (phase >= 0.0 ? phase * phase : -phase * phase);
      } else {
        const double omega = std::numbers::pi / t_c;
        p.k_n_per_mass = omega * omega + beta * beta;
      }
      p.k_t_per_mass = s.tangential_stiffness_ratio * p.k_n_per_mass;
      p.gamma_n = 2.0 * beta;
    } else {
      p.k_n = s.k_n;
      p.k_t = s.k_t.value_or(2.0 / 7.0 * s.k_n);
      p.gamma_n = s.gamma_n.value_or(s.xi_n ? 0.0 : 50.0);
    }
    return p;
  }

  // k_n delta and xi_n + m_eff gamma_n; k_t and xi_t + m_eff gamma_t (law.hpp
  // composes the force). With xi = 0 the sum is the product exactly.
  [[gnu::always_inline]] static ContactCoefficients coefficients(const Params& p, double delta,
                                                                 double m_eff, double /*r_eff*/) {
    const double k_n = p.k_n + p.k_n_per_mass * m_eff;
    return {k_n * delta, p.xi_n + m_eff * p.gamma_n, p.k_t + p.k_t_per_mass * m_eff,
            p.xi_t + m_eff * p.gamma_t};
  }

  static double elastic_energy(const Params& p, const ContactState& s, const Vec3& xi) {
    const double k_n = p.k_n + p.k_n_per_mass * s.m_eff;
    const double k_t = p.k_t + p.k_t_per_mass * s.m_eff;
    return 0.5 * k_n * s.delta * s.delta + 0.5 * k_t * xi.squaredNorm();
  }

  // Damped oscillator m_eff delta'' + m_eff gamma_n delta' + k_n delta = 0:
  // t_c = contact_duration() (without limit_force infinite past critical
  // damping, beta >= omega0: the grains never part by themselves, the
  // overlap decays to zero). The guard's time scale is the
  // stability_time_scale() of the normal mode (zeta = beta / omega0) and,
  // with friction, of the sticking tangential mode (omega_t^2 = 3.5 k_t /
  // m_eff, zeta_t = 3.5 gamma_t / (2 omega_t)), whichever is shorter. With
  // the default k_t = 2/7 k_n and gamma_t = 0 the tangential mode has
  // omega_t = omega0 and no damping, so the normal mode decides.
  static ContactTiming timing(const Params& p, double m_eff, double /*r_eff*/, double /*speed*/) {
    const double omega0 = std::sqrt((p.k_n + p.k_n_per_mass * m_eff) / m_eff);
    // (xi_n / m_eff only where there is an xi_n: 0 / 0 for a mass that
    // underflows would make the time scale NaN, which no comparison refuses.)
    const double beta = 0.5 * (p.gamma_n + (p.xi_n > 0.0 ? p.xi_n / m_eff : 0.0));
    const double t_c = contact_duration(omega0, beta, p.limited);
    double t_limit = stability_time_scale(omega0, beta / omega0);
    const double k_t = p.k_t + p.k_t_per_mass * m_eff;
    if (p.mu > 0.0 && k_t > 0.0) {
      const double omega_t = std::sqrt(kTangentialMassFactor * k_t / m_eff);
      const double rate_t = p.gamma_t + (p.xi_t > 0.0 ? p.xi_t / m_eff : 0.0);
      const double zeta_t = kTangentialMassFactor * rate_t / (2.0 * omega_t);
      t_limit = std::min(t_limit, stability_time_scale(omega_t, zeta_t));
    }
    return {t_c, t_limit};
  }

  static double friction(const Params& p) { return p.mu; }
};

// The linear law with limit_force: the same spec, parameters and timing, the
// normal force clamped at zero (and the friction cap with it). Assembly picks
// it for a scene whose linear laws ask for the clamp (laws.hpp).
struct LimitedLinearSpringDashpot : LinearSpringDashpot {
  static constexpr bool kClampNormal = true;
};

}  // namespace granflow
