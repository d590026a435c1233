// Levenberg-Marquardt fit of y = b (1 - exp(-a t)) and the Student-t
// quantile for its confidence limits; see exponential_fit.hpp.
#include "granflow/measure/exponential_fit.hpp"

#include <Eigen/Dense>
#include <algorithm>
#include <cmath>
#include <limits>
#include <numbers>
#include <numeric>
#include <sstream>
#include <stdexcept>
#include <utility>
#include <vector>

namespace granflow::fit {

namespace {

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();
constexpr double kEps = std::numeric_limits<double>::epsilon();

// ---------------------------------------------------------------------------
// Special functions

// ln Gamma(x + h) - ln Gamma(x) for x >= 40, h > 0, from Stirling's series
// ln Gamma(z) = (z - 1/2) ln z - z + ln(2 pi) / 2 + s(z) rearranged so that
// nothing of size x ln x cancels: (x - 1/2) log1p(h / x) + h ln(x + h) - h +
// s(x + h) - s(x). The first omitted term of s, 1 / (1188 z^9), is < 1e-17.
double lgamma_difference(double x, double h) {
  const auto s = [](double z) {
    const double w = 1.0 / (z * z);
    return (1.0 / 12.0 - w * (1.0 / 360.0 - w * (1.0 / 1260.0 - w / 1680.0))) / z;
  };
  return (x - 0.5) * std::log1p(h / x) + h * std::log(x + h) - h + s(x + h) - s(x);
}

// ln B(p, q). Plain lgamma loses eps x |ln Gamma| ~ eps p ln p when p or q is
// large (~1e-8 at nu = 1e7 in the t distribution); the difference above keeps
// full relative precision there.
double log_beta(double p, double q) {
  const double big = std::max(p, q), small = std::min(p, q);
  if (big >= 40.0) return std::lgamma(small) - lgamma_difference(big, small);
  return std::lgamma(p) + std::lgamma(q) - std::lgamma(p + q);
}

// Continued fraction of I_x(p, q) (NR 3rd ed. eq. 6.4.5), modified Lentz.
// Converges fast for x < (p + 1) / (p + q + 2); O(sqrt(max(p, q))) terms.
double beta_continued_fraction(double p, double q, double x) {
  constexpr double tiny = 1e-300;
  constexpr int max_terms = 1'000'000;
  const double qab = p + q, qap = p + 1.0, qam = p - 1.0;
  double c = 1.0, d = 1.0 - qab * x / qap;
  if (std::abs(d) < tiny) d = tiny;
  d = 1.0 / d;
  double h = d;
  for (int m = 1; m <= max_terms; ++m) {
    const double m2 = 2.0 * m;
    double aa = m * (q - m) * x / ((qam + m2) * (p + m2));  // even step
    d = 1.0 + aa * d;
    if (std::abs(d) < tiny) d = tiny;
    c = 1.0 + aa / c;
    if (std::abs(c) < tiny) c = tiny;
    d = 1.0 / d;
    h *= d * c;
    aa = -(p + m) * (qab + m) * x / ((p + m2) * (qap + m2));  // odd step
    d = 1.0 + aa * d;
    if (std::abs(d) < tiny) d = tiny;
    c = 1.0 + aa / c;
    if (std::abs(c) < tiny) c = tiny;
    d = 1.0 / d;
    const double del = d * c;
    h *= del;
    if (std::abs(del - 1.0) <= 2.0 * kEps) return h;
  }
  throw std::runtime_error("regularized_incomplete_beta: continued fraction did not converge");
}

// I_x(p, q) given x and y = 1 - x, each to full relative precision (the
// caller may know the small one better than 1 - the other).
double incomplete_beta(double p, double q, double x, double y) {
  if (x <= 0.0) return 0.0;
  if (y <= 0.0) return 1.0;
  // x^p y^q / B(p, q), the prefactor of the continued fraction; ln x and ln y
  // from whichever of x, y is the small one.
  const double log_x = x < 0.5 ? std::log(x) : std::log1p(-y);
  const double log_y = y < 0.5 ? std::log(y) : std::log1p(-x);
  const double front = std::exp(p * log_x + q * log_y - log_beta(p, q));
  if (x < (p + 1.0) / (p + q + 2.0)) return front * beta_continued_fraction(p, q, x) / p;
  return 1.0 - front * beta_continued_fraction(q, p, y) / q;  // I_x(p,q) = 1 - I_y(q,p)
}

// Standard normal quantile: Acklam's rational approximation (relative error
// 1.15e-9) polished by one Halley step on 0.5 erfc(-x / sqrt 2), which takes
// it to rounding level.
double normal_quantile(double p) {
  static constexpr double a[] = {-3.969683028665376e+01, 2.209460984245205e+02,
                                 -2.759285104469687e+02, 1.383577518672690e+02,
                                 -3.066479806614716e+01, 2.506628277459239e+00};
  static constexpr double b[] = {-5.447609879822406e+01, 1.615858368580409e+02,
                                 -1.556989798598866e+02, 6.680131188771972e+01,
                                 -1.328068155288572e+01};
  static constexpr double c[] = {-7.784894002430293e-03, -3.223964580411365e-01,
                                 -2.400758277161838e+00, -2.549732539343734e+00,
                                 4.374664141464968e+00,  2.938163982698783e+00};
  static constexpr double d[] = {7.784695709041462e-03, 3.224671290700398e-01,
                                 2.445134137142996e+00, 3.754408661907416e+00};
  constexpr double p_low = 0.02425;
  double x;
  if (p < p_low) {
    const double q = std::sqrt(-2.0 * std::log(p));
    x = (((((c[0] * q + c[1]) * q + c[2]) * q + c[3]) * q + c[4]) * q + c[5]) /
        ((((d[0] * q + d[1]) * q + d[2]) * q + d[3]) * q + 1.0);
  } else if (p <= 1.0 - p_low) {
    const double q = p - 0.5, r = q * q;
    x = (((((a[0] * r + a[1]) * r + a[2]) * r + a[3]) * r + a[4]) * r + a[5]) * q /
        (((((b[0] * r + b[1]) * r + b[2]) * r + b[3]) * r + b[4]) * r + 1.0);
  } else {
    const double q = std::sqrt(-2.0 * std::log1p(-p));
    x = -(((((c[0] * q + c[1]) * q + c[2]) * q + c[3]) * q + c[4]) * q + c[5]) /
        ((((d[0] * q + d[1]) * q + d[2]) * q + d[3]) * q + 1.0);
  }
  // Halley: e = Phi(x) - p, u = e / phi(x), x -= u / (1 + x u / 2). For the
  // upper tail the error is taken from the complement, which keeps its digits.
  const double e = p < 0.5 ? 0.5 * std::erfc(-x / std::numbers::sqrt2) - p
                           : (1.0 - p) - 0.5 * std::erfc(x / std::numbers::sqrt2);
  const double u = e * std::sqrt(2.0 * std::numbers::pi) * std::exp(0.5 * x * x);
  return x - u / (1.0 + 0.5 * x * u);
}

// P(T > t) for t >= 0 and finite nu: (1/2) I_{nu / (nu + t^2)}(nu / 2, 1/2).
double student_t_upper_tail(double t, double nu) {
  const double t2 = t * t;
  return 0.5 * incomplete_beta(0.5 * nu, 0.5, nu / (nu + t2), t2 / (nu + t2));
}

double student_t_density(double t, double nu) {
  // 1 / (sqrt(nu) B(nu/2, 1/2)) = Gamma((nu + 1)/2) / (sqrt(nu pi) Gamma(nu/2)).
  const double log_norm = -log_beta(0.5 * nu, 0.5) - 0.5 * std::log(nu);
  return std::exp(log_norm - 0.5 * (nu + 1.0) * std::log1p(t * t / nu));
}

// Above this many degrees of freedom the t distribution is handled by its
// Cornish-Fisher expansion about the normal. The continued fraction of the
// incomplete beta cancels digits at large nu (its first term is
// 1 - x (p + q) / (p + 1), ~1e-6 at nu = 1e7, which cost 5e-10 relative; the
// loss grows like nu eps, 2e-12 at nu = 9e4), while the expansion's error
// falls like nu^-5: at nu = 3e4 it is < 3e-16 relative for tails above 1e-15
// (|z| <= 8) and 3e-14 at 1e-33 (|z| = 12), checked against mpmath.
constexpr double kLargeNu = 3e4;

// t = z + g1(z)/nu + g2(z)/nu^2 + g3(z)/nu^3 + g4(z)/nu^4 (Abramowitz and
// Stegun 26.7.5) maps the normal quantile z to the t quantile of the same
// probability, up to O(nu^-5) (see kLargeNu). Returns t and dt/dz.
std::pair<double, double> cornish_fisher(double z, double nu) {
  const double z2 = z * z;
  const double g1 = z * (z2 + 1.0) / 4.0;
  const double g2 = z * ((5.0 * z2 + 16.0) * z2 + 3.0) / 96.0;
  const double g3 = z * (((3.0 * z2 + 19.0) * z2 + 17.0) * z2 - 15.0) / 384.0;
  const double g4 =
      z * ((((79.0 * z2 + 776.0) * z2 + 1482.0) * z2 - 1920.0) * z2 - 945.0) / 92160.0;
  const double d1 = (3.0 * z2 + 1.0) / 4.0;
  const double d2 = ((25.0 * z2 + 48.0) * z2 + 3.0) / 96.0;
  const double d3 = (((21.0 * z2 + 95.0) * z2 + 51.0) * z2 - 15.0) / 384.0;
  const double d4 = ((((711.0 * z2 + 5432.0) * z2 + 7410.0) * z2 - 5760.0) * z2 - 945.0) / 92160.0;
  return {z + (g1 + (g2 + (g3 + g4 / nu) / nu) / nu) / nu,
          1.0 + (d1 + (d2 + (d3 + d4 / nu) / nu) / nu) / nu};
}

// P(T > t) for t >= 0, any nu > 0 (finite).
double t_upper_tail(double t, double nu) {
  if (nu <= kLargeNu) return student_t_upper_tail(t, nu);
  // Invert the expansion by Newton's method from z = t (it is monotone and
  // within O(t^3 / nu) of the identity), then P(T > t) = P(Z > z).
  double z = t;
  for (int it = 0; it < 20; ++it) {
    const auto [tz, slope] = cornish_fisher(z, nu);
    const double step = (tz - t) / slope;
    z -= step;
    if (std::abs(step) <= kEps * std::abs(z)) break;
  }
  return 0.5 * std::erfc(z / std::numbers::sqrt2);
}

// ---------------------------------------------------------------------------
// The fit

struct Samples {
  std::span<const double> t, y;
  std::vector<double> w;  // 1 / sigma_k, or 1
};

// The weighted residuals r_k = w_k (y_k - model) and the model's weighted
// Jacobian J_k = w_k (d model / da, d model / db), accumulated into the normal
// matrix J^T J and the gradient J^T r (both optional); returns sum r_k^2, or
// +inf where the model overflows.
struct Normal {
  Eigen::Matrix2d jtj = Eigen::Matrix2d::Zero();
  Eigen::Vector2d jtr = Eigen::Vector2d::Zero();
};

double residuals(const Samples& s, double a, double b, Normal* normal) {
  const std::size_t n = s.t.size();
  double rss = 0.0;
  if (normal) *normal = Normal{};
  for (std::size_t k = 0; k < n; ++k) {
    const double e = std::exp(-a * s.t[k]);
    const double f = -std::expm1(-a * s.t[k]);  // 1 - e, accurate for small a t
    const double rk = s.w[k] * (s.y[k] - b * f);
    rss += rk * rk;
    if (normal) {
      const Eigen::Vector2d jk(s.w[k] * b * s.t[k] * e, s.w[k] * f);
      normal->jtj.noalias() += jk * jk.transpose();
      normal->jtr += jk * rk;
    }
  }
  return std::isfinite(rss) ? rss : std::numeric_limits<double>::infinity();
}

// For fixed a the model is linear in b: the weighted least-squares b(a).
double best_b(const Samples& s, double a) {
  double sfy = 0.0, sff = 0.0;
  for (std::size_t k = 0; k < s.t.size(); ++k) {
    const double f = -std::expm1(-a * s.t[k]);
    const double w2 = s.w[k] * s.w[k];
    sfy += w2 * f * s.y[k];
    sff += w2 * f * f;
  }
  return sff > 0.0 ? sfy / sff : 0.0;
}

// Starting point. b0: the mean of y over the latest quarter of the samples
// (the plateau if the data reach it). a0: the log-linear fit through the origin
// of ln(1 - y / b0) = -a t over the samples where 1 - y / b0 lies in
// (0.05, 0.95) (nearer 0 or 1 the logarithm amplifies the noise), weighted by
// (1 - y / b0)^2, the inverse variance of the logarithm. Then, because b0 is
// low when the data have not saturated, a scan of the profile rss(a, b(a)) over
// a0 x 10^[-2, 2] picks the best a on that grid and its b(a).
Eigen::Vector2d initial_guess(const Samples& s, double t_span) {
  const std::size_t n = s.t.size();
  std::vector<std::size_t> order(n);
  std::iota(order.begin(), order.end(), std::size_t{0});
  std::stable_sort(order.begin(), order.end(),
                   [&](std::size_t i, std::size_t j) { return s.t[i] < s.t[j]; });
  const std::size_t tail = std::max<std::size_t>(1, n / 4);
  double b0 = 0.0;
  for (std::size_t k = n - tail; k < n; ++k) b0 += s.y[order[k]];
  b0 /= static_cast<double>(tail);

  double a0 = kNaN;
  if (b0 != 0.0) {
    double num = 0.0, den = 0.0;
    for (std::size_t k = 0; k < n; ++k) {
      const double z = 1.0 - s.y[k] / b0;
      if (s.t[k] > 0.0 && z > 0.05 && z < 0.95) {
        num += z * z * s.t[k] * -std::log(z);
        den += z * z * s.t[k] * s.t[k];
      }
    }
    if (den > 0.0) a0 = num / den;
  }
  if (!(a0 > 0.0) || !std::isfinite(a0)) a0 = 3.0 / t_span;  // e-folds thrice over the data

  double best_a = a0, best_rss = residuals(s, a0, best_b(s, a0), nullptr);
  constexpr int steps = 80;
  for (int i = 0; i <= steps; ++i) {
    const double a = a0 * std::pow(10.0, -2.0 + 4.0 * i / steps);
    const double rss = residuals(s, a, best_b(s, a), nullptr);
    if (rss < best_rss) {
      best_rss = rss;
      best_a = a;
    }
  }
  return {best_a, best_b(s, best_a)};
}

std::string format(double v) {
  std::ostringstream os;
  os.precision(6);
  os << v;
  return os.str();
}

void require(bool ok, const std::string& what) {
  if (!ok) throw std::invalid_argument("fit_saturating_exponential: " + what);
}

}  // namespace

// ---------------------------------------------------------------------------

double regularized_incomplete_beta(double p, double q, double x) {
  if (!(p > 0.0) || !(q > 0.0) || !(x >= 0.0 && x <= 1.0))
    throw std::invalid_argument("regularized_incomplete_beta: needs p > 0, q > 0, 0 <= x <= 1");
  return incomplete_beta(p, q, x, 1.0 - x);
}

double student_t_cdf(double t, double nu) {
  if (!(nu > 0.0)) throw std::invalid_argument("student_t_cdf: nu must be > 0");
  if (std::isnan(t)) return kNaN;
  if (std::isinf(nu)) return 0.5 * std::erfc(-t / std::numbers::sqrt2);
  if (std::isinf(t)) return t > 0.0 ? 1.0 : 0.0;
  const double tail = t_upper_tail(std::abs(t), nu);
  return t > 0.0 ? 1.0 - tail : tail;
}

double student_t_quantile(double p, double nu) {
  if (!(p > 0.0 && p < 1.0)) throw std::invalid_argument("student_t_quantile: p must be in (0, 1)");
  if (!(nu > 0.0)) throw std::invalid_argument("student_t_quantile: nu must be > 0");
  if (p == 0.5) return 0.0;
  // Work with the smaller tail probability q and t(p) = -+ t(1 - q): 1 - p is
  // exact for p >= 1/2, whereas reflecting a small p as 1 - p would round away
  // its digits.
  const double q = p < 0.5 ? p : 1.0 - p;
  const double sign = p < 0.5 ? -1.0 : 1.0;
  const double z = -normal_quantile(q);  // upper normal quantile, > 0
  if (std::isinf(nu)) return sign * z;
  if (nu > kLargeNu) return sign * cornish_fisher(z, nu).first;
  // Solve P(T > t) = q for t > 0 by Newton's method on the upper tail,
  // safeguarded by a bracket [lo, hi] that bisection falls back on.
  double lo = 0.0, hi = std::max(1.0, 2.0 * z);
  while (student_t_upper_tail(hi, nu) > q) {
    lo = hi;
    hi *= 2.0;
    if (!std::isfinite(hi)) return sign * std::numeric_limits<double>::infinity();
  }
  double t = std::clamp(z, lo, hi);
  for (int it = 0; it < 200; ++it) {
    const double excess = student_t_upper_tail(t, nu) - q;  // decreasing in t
    (excess > 0.0 ? lo : hi) = t;
    double next = t + excess / student_t_density(t, nu);
    if (!(next > lo && next < hi)) next = 0.5 * (lo + hi);
    if (std::abs(next - t) <= 4.0 * kEps * next || hi - lo <= 4.0 * kEps * hi) return sign * next;
    t = next;
  }
  return sign * t;
}

double saturating_exponential(double t, double a, double b) { return -b * std::expm1(-a * t); }

ExponentialFit fit_saturating_exponential(std::span<const double> t, std::span<const double> y,
                                          std::span<const double> sigma,
                                          const ExponentialFitOptions& options) {
  const std::size_t n = t.size();
  require(y.size() == n, "t has " + std::to_string(n) + " samples but y has " +
                             std::to_string(y.size()));
  require(sigma.empty() || sigma.size() == n,
          "sigma has " + std::to_string(sigma.size()) + " entries for " + std::to_string(n) +
              " samples (give one per sample or none)");
  require(n >= 3, "needs at least 3 samples for 2 parameters and a residual variance, got " +
                      std::to_string(n));
  require(options.confidence > 0.0 && options.confidence < 1.0, "confidence must be in (0, 1)");
  require(options.max_iterations >= 1, "max_iterations must be >= 1");
  require(options.x_tol > 0.0, "x_tol must be > 0");
  require(options.rss_tol > 0.0 && options.rss_tol < 1.0, "rss_tol must be in (0, 1)");
  Samples s{t, y, std::vector<double>(n, 1.0)};
  double t_min = std::numeric_limits<double>::infinity(), t_max = -t_min, y_scale = 0.0;
  for (std::size_t k = 0; k < n; ++k) {
    require(std::isfinite(t[k]), "t[" + std::to_string(k) + "] is not finite");
    require(std::isfinite(y[k]), "y[" + std::to_string(k) + "] is not finite");
    if (!sigma.empty()) {
      require(std::isfinite(sigma[k]) && sigma[k] > 0.0,
              "sigma[" + std::to_string(k) + "] must be finite and > 0");
      s.w[k] = 1.0 / sigma[k];
    }
    t_min = std::min(t_min, t[k]);
    t_max = std::max(t_max, t[k]);
    y_scale = std::max(y_scale, std::abs(y[k]));
  }

  ExponentialFit out;
  out.n = n;
  out.dof = static_cast<int>(n) - 2;
  out.weighted = !sigma.empty();
  out.t_quantile = student_t_quantile(0.5 * (1.0 + options.confidence), out.dof);
  const auto fail = [&out](const std::string& why) {
    out.converged = false;
    out.reason = why;
    out.se_a = out.se_b = out.cov_ab = kNaN;
    out.a_lo = out.a_hi = out.b_lo = out.b_hi = kNaN;
    return out;
  };
  const double t_span = t_max - t_min;
  if (!(t_span > 0.0)) return fail("all t are equal: a and b cannot be told apart");

  // Convergence is judged against the natural scales of the data: a step is
  // negligible when |delta_a| <= x_tol (|a| + 1 / t_span) and
  // |delta_b| <= x_tol (|b| + max |y|).
  const Eigen::Vector2d scale(1.0 / t_span, y_scale > 0.0 ? y_scale : 1.0);
  const auto negligible = [&](const Eigen::Vector2d& step, const Eigen::Vector2d& p) {
    return (step.array().abs() <= options.x_tol * (p.array().abs() + scale.array())).all();
  };

  Eigen::Vector2d p = initial_guess(s, t_span);
  Normal normal, normal_try;
  double rss = residuals(s, p(0), p(1), &normal);
  if (!std::isfinite(rss)) return fail("the model overflows at the initial guess");

  // Levenberg-Marquardt with Marquardt's scaling: solve
  // (J^T J + lambda diag(J^T J)) delta = J^T r, accept when rss drops.
  double lambda = 1e-3;
  const auto singular = [](const Eigen::Matrix2d& m) {
    const double det = m(0, 0) * m(1, 1) - m(0, 1) * m(1, 0);
    return !(det > 1e-12 * m(0, 0) * m(1, 1)) || !std::isfinite(det);
  };
  for (;;) {
    out.a = p(0);
    out.b = p(1);
    out.rss = rss;
    if (singular(normal.jtj))
      return fail("J^T J is singular at a = " + format(p(0)) + ", b = " + format(p(1)) +
                  ": the data do not determine both (a is free when b = 0, b alone is "
                  "determined once exp(-a t) ~ 0 at every sample)");
    // Converged at a stationary point: the full Gauss-Newton step is
    // negligible, or so is the drop in rss it predicts, delta^T J^T r (for
    // noisy data rss cannot resolve steps much below sqrt(eps) relative).
    const Eigen::Vector2d gauss_newton = normal.jtj.ldlt().solve(normal.jtr);
    if (rss == 0.0 || negligible(gauss_newton, p) ||
        gauss_newton.dot(normal.jtr) <= options.rss_tol * rss)
      break;
    if (out.iterations == options.max_iterations) {
      return fail("no convergence in " + std::to_string(options.max_iterations) +
                  " iterations (a = " + format(p(0)) + ", b = " + format(p(1)) + ")");
    }
    ++out.iterations;
    Eigen::Matrix2d damped = normal.jtj;
    damped.diagonal() *= 1.0 + lambda;
    const Eigen::Vector2d trial = p + damped.ldlt().solve(normal.jtr);
    const double rss_try = residuals(s, trial(0), trial(1), &normal_try);
    if (rss_try < rss) {
      p = trial;
      rss = rss_try;
      normal = normal_try;
      lambda = std::max(lambda / 10.0, 1e-12);
    } else {
      lambda *= 10.0;
      if (lambda > 1e16)
        return fail("step control failed: no step lowers the residual at a = " + format(p(0)) +
                    ", b = " + format(p(1)));
    }
  }
  out.converged = true;

  // Covariance (J^T W J)^{-1}, times the residual variance rss / (n - 2) when
  // the sigmas were not given (then the data supply the noise level).
  Eigen::Matrix2d cov = normal.jtj.inverse();
  if (!out.weighted) cov *= rss / out.dof;
  out.se_a = std::sqrt(cov(0, 0));
  out.se_b = std::sqrt(cov(1, 1));
  out.cov_ab = cov(0, 1);
  out.a_lo = out.a - out.t_quantile * out.se_a;
  out.a_hi = out.a + out.t_quantile * out.se_a;
  out.b_lo = out.b - out.t_quantile * out.se_b;
  out.b_hi = out.b + out.t_quantile * out.se_b;
  return out;
}

}  // namespace granflow::fit
