// Hertz-Mindlin: Hertz normal force f_n = 4/3 E* sqrt(R* delta) delta, Mindlin's
// tangential stiffness k_t = 8 G* sqrt(R* delta), and damping from the
// restitution coefficient e as in Tsuji et al. (1992), the form EDEM and
// LIGGGHTS (model hertz) use:
//   beta = ln(e) / sqrt(ln(e)^2 + pi^2),
//   c_n = -2 sqrt(5/6) beta sqrt(S_n m_eff), S_n = 2 E* sqrt(R* delta),
//   c_t = -2 sqrt(5/6) beta sqrt(S_t m_eff), S_t = 8 G* sqrt(R* delta).
// For equal materials 1/E* = 2 (1 - nu^2) / E and 1/G* = 2 (2 - nu) / G with
// G = E / (2 (1 + nu)); a wall is made of the same material.
#pragma once

#include <algorithm>
#include <array>
#include <cmath>
#include <numbers>
#include <string>

#include "granflow/contact/law.hpp"
#include "granflow/contact/law_fields.hpp"
#include "granflow/field_checks.hpp"

namespace granflow {

struct HertzMindlin {
  static constexpr const char* name = "hertz_mindlin";
  static constexpr bool kClampNormal = false;
  // Runs in the vectorised loop (pair_term_lanes.hpp), as the linear law does.
  static constexpr bool kVectorised = true;

  double youngs_modulus = 1e7;
  double poisson_ratio = 0.3;
  double restitution = 0.9;
  double mu = 0.5;

  // The parameters as scene.proto's HertzMindlin names them.
  static constexpr auto fields() {
    using S = HertzMindlin;
    return std::array<LawField<S>, 4>{{{"youngs_modulus", &S::youngs_modulus},
                                       {"poisson_ratio", &S::poisson_ratio},
                                       {"restitution", &S::restitution},
                                       {"mu", &S::mu}}};
  }

  // Throws SceneError naming the field (`path`: the law's).
  static void validate(const HertzMindlin& law, const std::string& path) {
    using namespace field_checks;
    positive(law.youngs_modulus, path + ".youngs_modulus");
    const std::string nu = path + ".poisson_ratio";
    finite(law.poisson_ratio, nu);
    check(law.poisson_ratio > -1.0 && law.poisson_ratio < 0.5, nu,
          num(law.poisson_ratio) + " must be in (-1, 0.5)");
    restitution_range(law.restitution, path + ".restitution");
    non_negative(law.mu, path + ".mu");
  }

  struct Params {
    double e_star, g_star;
    double damping;  // -2 sqrt(5/6) beta >= 0
    double mu;
  };

  // Both bodies (grain-grain, or grain and wall) are of the spec's material.
  static Params params(const HertzMindlin& m) {
    const double nu = m.poisson_ratio;
    const double shear_modulus = m.youngs_modulus / (2.0 * (1.0 + nu));
    Params p{};
    p.e_star = m.youngs_modulus / (2.0 * (1.0 - nu * nu));
    p.g_star = shear_modulus / (2.0 * (2.0 - nu));
    const double ln_e = std::log(m.restitution);
    const double beta = ln_e / std::sqrt(ln_e * ln_e + std::numbers::pi * std::numbers::pi);
    p.damping = -2.0 * std::sqrt(5.0 / 6.0) * beta;
    p.mu = m.mu;
    return p;
  }

  // S_n = 2 E* sqrt(R* delta), f = 2/3 S_n delta, c_n = damping sqrt(S_n m_eff);
  // S_t = 8 G* sqrt(R* delta), c_t = damping sqrt(S_t m_eff) (law.hpp composes
  // the force).
  [[gnu::always_inline]] static ContactCoefficients coefficients(const Params& p, double delta,
                                                                 double m_eff, double r_eff) {
    const double root = std::sqrt(r_eff * delta);
    const double s_n = 2.0 * p.e_star * root;
    const double s_t = 8.0 * p.g_star * root;
    return {(2.0 / 3.0) * s_n * delta, p.damping * std::sqrt(s_n * m_eff), s_t,
            p.damping * std::sqrt(s_t * m_eff)};
  }

  // Normal: integral of 4/3 E* sqrt(R*) delta^(3/2) = 8/15 E* sqrt(R*) delta^(5/2).
  static double elastic_energy(const Params& p, const ContactState& s, const Vec3& xi) {
    const double root = std::sqrt(s.r_eff * s.delta);
    return (8.0 / 15.0) * p.e_star * root * s.delta * s.delta +
           0.5 * 8.0 * p.g_star * root * xi.squaredNorm();
  }

  // Elastic impact at speed v: delta_max = (15 m v^2 / (16 E* sqrt(R*)))^(2/5),
  // t_c = 2.9432 delta_max / v (Timoshenko and Goodier; Johnson, Contact
  // Mechanics, sec. 11.4). The stiffest moment is at delta_max, where the
  // normal mode has omega^2 = (dF/ddelta) / m_eff = S_n / m_eff with S_n =
  // 2 E* sqrt(R* delta_max), and the damping c_n / m_eff = damping x omega:
  // zeta = damping / 2 whatever the overlap. With friction the sticking
  // tangential mode has omega_t^2 = 3.5 S_t / m_eff (law.hpp), S_t = 8 G*
  // sqrt(R* delta_max), and zeta_t = sqrt(3.5) damping / 2; for nu = 0.3 it
  // is 1.7 times as fast as the normal mode. The guard's time scale is the
  // shorter stability_time_scale() of the two.
  static ContactTiming timing(const Params& p, double m_eff, double r_eff, double speed) {
    const double delta_max =
        std::pow(15.0 * m_eff * speed * speed / (16.0 * p.e_star * std::sqrt(r_eff)), 0.4);
    const double t_c = 2.9432 * delta_max / speed;
    const double root = std::sqrt(r_eff * delta_max);
    const double omega_max = std::sqrt(2.0 * p.e_star * root / m_eff);
    double t_limit = stability_time_scale(omega_max, 0.5 * p.damping);
    if (p.mu > 0.0) {
      const double omega_t = std::sqrt(kTangentialMassFactor * 8.0 * p.g_star * root / m_eff);
      t_limit = std::min(t_limit, stability_time_scale(
                                      omega_t, std::sqrt(kTangentialMassFactor) * 0.5 * p.damping));
    }
    return {t_c, t_limit};
  }

  static double friction(const Params& p) { return p.mu; }
};

}  // namespace granflow
