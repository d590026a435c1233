// The stair model of the paper, sec. 3.1.1; see stair_model.hpp for the
// reading of the paper and the contracts.
#include "granflow/measure/stair_model.hpp"

#include <cmath>
#include <limits>
#include <numbers>
#include <sstream>
#include <stdexcept>
#include <string>

namespace granflow::stair {

namespace {

[[noreturn]] void reject(const char* name, double value, const std::string& bound) {
  std::ostringstream os;
  os.precision(6);
  os << "stair model: " << name << " = " << value << " must be " << bound;
  throw std::invalid_argument(os.str());
}

void require_speed(double u0) {
  if (!std::isfinite(u0) || u0 < 0.0) reject("u0", u0, "finite and >= 0 (a speed magnitude)");
}

// Brent's root finder (Brent 1973, "Algorithms for Minimization without
// Derivatives", ch. 4, the zeroin algorithm) on a bracket with f(a) f(b) < 0.
template <class F>
double brent(F f, double a, double b, double fa, double fb) {
  constexpr double eps = std::numeric_limits<double>::epsilon();
  double c = a, fc = fa, d = b - a, e = d;
  for (int it = 0; it < 200; ++it) {
    if ((fb > 0.0) == (fc > 0.0)) {
      c = a;
      fc = fa;
      d = e = b - a;
    }
    if (std::abs(fc) < std::abs(fb)) {
      a = b;
      b = c;
      c = a;
      fa = fb;
      fb = fc;
      fc = fa;
    }
    const double tol = 2.0 * eps * std::abs(b) + 1e-300;
    const double m = 0.5 * (c - b);
    if (std::abs(m) <= tol || fb == 0.0) return b;
    if (std::abs(e) >= tol && std::abs(fa) > std::abs(fb)) {
      // Inverse quadratic interpolation, or the secant step when a == c.
      double p, q;
      const double s = fb / fa;
      if (a == c) {
        p = 2.0 * m * s;
        q = 1.0 - s;
      } else {
        const double qa = fa / fc, r = fb / fc;
        p = s * (2.0 * m * qa * (qa - r) - (b - a) * (r - 1.0));
        q = (qa - 1.0) * (r - 1.0) * (s - 1.0);
      }
      if (p > 0.0) q = -q;
      p = std::abs(p);
      if (2.0 * p < std::min(3.0 * m * q - std::abs(tol * q), std::abs(e * q))) {
        e = d;
        d = p / q;
      } else {
        d = e = m;  // interpolation would leave the bracket: bisect
      }
    } else {
      d = e = m;
    }
    a = b;
    fa = fb;
    b += std::abs(d) > tol ? d : (m > 0.0 ? tol : -tol);
    fb = f(b);
  }
  return b;
}

}  // namespace

double critical_speed(double d, double g) {
  if (!(d > 0.0) || !std::isfinite(d)) reject("d", d, "finite and > 0");
  if (!(g > 0.0) || !std::isfinite(g)) reject("g", g, "finite and > 0");
  return std::sqrt(g * d / 2.0);
}

std::string_view to_string(Regime r) {
  switch (r) {
    case Regime::EdgeRolling1: return "edge-rolling-1";
    case Regime::EdgeRolling2: return "edge-rolling-2";
    case Regime::Projectile: return "projectile";
    case Regime::ContinuousBounce: return "continuous-bounce";
  }
  return "unknown";
}

Model::Model(const Params& p)
    : d_(p.d), g_(p.g), theta_(p.theta), mu_r_(p.mu_r), e_p_(p.e_p), delta_y_(0.0) {
  // The negated comparisons also reject NaN.
  if (!(d_ > 0.0) || !std::isfinite(d_)) reject("d", d_, "finite and > 0");
  if (!(g_ > 0.0) || !std::isfinite(g_)) reject("g", g_, "finite and > 0");
  if (!(theta_ > 0.0 && theta_ < std::numbers::pi / 2.0))
    reject("theta", theta_, "in (0, pi/2) rad");
  if (!(mu_r_ >= 0.0) || !std::isfinite(mu_r_)) reject("mu_r", mu_r_, "finite and >= 0");
  if (!(e_p_ >= 0.0 && e_p_ < 1.0)) reject("e_p", e_p_, "in [0, 1)");
  r_ = d_ / 2.0;
  delta_y_ = p.delta_y.value_or(std::sqrt(3.0) * d_ / 2.0);
  if (!(delta_y_ > 0.0) || !std::isfinite(delta_y_)) reject("delta_y", delta_y_, "finite and > 0");
  // ell_y > 0 for every u0 >= 0 needs Delta_y > max (d/2)(1 - cos alpha_c) = (7/17) d/2.
  const double edge_drop = 7.0 / 17.0 * r_;
  if (!(delta_y_ > edge_drop)) {
    std::ostringstream bound;
    bound.precision(6);
    bound << "> (7/17) d/2 = " << edge_drop
          << " (else the grain touches the lower tread before leaving the edge)";
    reject("delta_y", delta_y_, bound.str());
  }
  delta_x_ = delta_y_ / std::tan(theta_);
  u_crit_ = std::sqrt(g_ * r_);
  decay_rate_ = 5.0 / 7.0 * mu_r_ * g_ / r_;
}

EdgeState Model::evaluate(double u0) const {
  require_speed(u0);
  EdgeState s;
  s.u0 = u0;
  double u_c2;  // [u'_p]_c^2
  if (u0 < u_crit_) {
    // N = 0 in eq:preacc1_1 with [u'_p]^2 from eq:acc1 (D_r dropped):
    // g cos(alpha_c) = [u'_p]_c^2 / (d/2), which gives eq:acc21 and eq:acc22.
    s.cos_alpha_c = std::min(1.0, 7.0 * u0 * u0 / (17.0 * r_ * g_) + 10.0 / 17.0);
    u_c2 = (7.0 * u0 * u0 + 10.0 * r_ * g_) / 17.0;
  } else {
    s.cos_alpha_c = 1.0;  // horizontal launch from the top of the edge (see header)
    u_c2 = u0 * u0;
  }
  const double c = s.cos_alpha_c;
  const double sn = std::sqrt((1.0 - c) * (1.0 + c));  // sin(alpha_c), accurate near c = 1
  s.alpha_c = std::atan2(sn, c);
  s.u_c = std::sqrt(u_c2);
  s.u_xc = s.u_c * c;
  s.u_yc = s.u_c * sn;

  // eq:dis_n_bounce2, the geometric sum of eq:dis_n_bounce1:
  // sum_n u_xc 2 e_p^n u_yc / g = u_c^2 sin(2 alpha_c) / (g (1 - e_p)).
  s.ell_b = 2.0 * u_c2 * sn * c / (g_ * (1.0 - e_p_));

  // Flight from take-off to the tread, a fall of ell_y with initial downward
  // speed u_yc: time (sqrt(u_yc^2 + 2 g ell_y) - u_yc) / g, written without
  // the cancellation as 2 ell_y / (sqrt(u_yc^2 + 2 g ell_y) + u_yc).
  s.ell_y = delta_y_ - r_ * (1.0 - c);
  const double t_fall = 2.0 * s.ell_y / (std::sqrt(s.u_yc * s.u_yc + 2.0 * g_ * s.ell_y) + s.u_yc);
  s.flight = s.u_xc * t_fall;

  // eq:dec_len: the tread left after the arc on the edge ((d/2) sin alpha_c),
  // the flight and the bounces.
  s.ell_x = delta_x_ - (r_ * sn + s.flight) - s.ell_b;

  // eq:acc3 from eq:eb_land1 with omega = u / (d/2) before and after:
  // u*^2 = (5/7) u_xc^2 + (2/7) u_c^2, so u* = u_c ((5 cos^2 + 2) / 7)^{1/2}.
  s.u_star = s.u_c * std::sqrt((5.0 * c * c + 2.0) / 7.0);
  s.du_accel = s.u_star - u0;  // eq:acc_incre

  // eq:dec_decre. Integrating eq:dec1, u(t) = u* exp(-k t), over the tread
  // gives x(t) = (u* - u(t)) / k, so u* - u = k ell_x holds exactly, not only
  // for small k t. Negative when ell_x < 0, which the paper reads as
  // continuous bouncing.
  s.du_decel = decay_rate_ * s.ell_x;

  if (u0 >= u_crit_) {
    s.regime = Regime::Projectile;
  } else if (s.ell_x <= 0.0) {
    s.regime = Regime::ContinuousBounce;
  } else if (s.du_decel <= s.du_accel) {
    s.regime = Regime::EdgeRolling1;
  } else {
    s.regime = Regime::EdgeRolling2;
  }
  return s;
}

double Model::cos_alpha_c(double u0) const { return evaluate(u0).cos_alpha_c; }
double Model::speed_after_edge(double u0) const { return evaluate(u0).u_c; }
double Model::delta_u_accel(double u0) const { return evaluate(u0).du_accel; }
double Model::ell_b(double u0) const { return evaluate(u0).ell_b; }
double Model::ell_y(double u0) const { return evaluate(u0).ell_y; }
double Model::ell_x(double u0) const { return evaluate(u0).ell_x; }
double Model::delta_u_decel(double u0) const { return evaluate(u0).du_decel; }
Regime Model::regime(double u0) const { return evaluate(u0).regime; }

namespace {

// The u in (0, u_max) where f changes sign, ascending: a scan of `cells` equal
// cells, each sign change refined by Brent's method. A zero exactly on a grid
// point counts once; zeros at 0 and at u_max are outside the open range.
template <class F>
std::vector<double> sign_changes(F f, double u_max, int cells) {
  if (cells < 1) reject("cells", cells, ">= 1");
  std::vector<double> roots;
  double u_lo = 0.0, f_lo = f(0.0);
  for (int i = 1; i <= cells; ++i) {
    const double u_hi = u_max * i / cells;
    const double f_hi = f(u_hi);
    if (f_hi == 0.0) {
      if (i < cells) roots.push_back(u_hi);
    } else if (f_lo != 0.0 && (f_lo > 0.0) != (f_hi > 0.0)) {
      roots.push_back(brent(f, u_lo, u_hi, f_lo, f_hi));
    }
    u_lo = u_hi;
    f_lo = f_hi;
  }
  return roots;
}

}  // namespace

std::vector<double> Model::regime_crossings(int cells) const {
  return sign_changes(
      [this](double u) {
        const EdgeState s = evaluate(u);
        return s.du_decel - s.du_accel;
      },
      u_crit_, cells);
}

std::vector<double> Model::ell_x_zeros(int cells) const {
  return sign_changes([this](double u) { return evaluate(u).ell_x; }, u_crit_, cells);
}

std::optional<double> Model::regime_boundary() const {
  const std::vector<double> roots = regime_crossings();
  if (roots.empty()) return std::nullopt;
  return roots.front();
}

}  // namespace granflow::stair
