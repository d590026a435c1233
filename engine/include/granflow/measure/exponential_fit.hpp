// The saturating exponential of the paper, sec. 3.2.4 (sec:res_2_3, eq.
// expon_fit): (n_l - n_s)(t) = (m_2 / m_1)(1 - exp(-m_1 t)), fitted here as
//
//   y(t) = b (1 - exp(-a t)),   a = m_1 [1/time],  b = m_2 / m_1,
//
// by weighted non-linear least squares (Levenberg-Marquardt), with standard
// errors and Student-t confidence limits. b may be negative (n_l < n_s); a is
// not constrained either, though a < 0 (growth without bound) is not the
// paper's model and only fits data that grow.
#pragma once

#include <cstddef>
#include <span>
#include <string>

namespace granflow::fit {

struct ExponentialFitOptions {
  double confidence = 0.95;  // two-sided level of the confidence limits, in (0, 1)
  int max_iterations = 200;  // Levenberg-Marquardt trial steps, accepted or not
  // Converged when the full Gauss-Newton step delta is negligible against the
  // data's own scales, |delta a| <= x_tol (|a| + 1 / (t_max - t_min)) and
  // |delta b| <= x_tol (|b| + max |y|), or when the drop in rss it predicts is
  // below rss_tol x rss. The latter puts the estimates within about
  // sqrt(rss_tol dof) = 1e-6 sqrt(dof) standard errors of the minimum, as
  // closely as rss resolves them; the former ends zero-residual fits.
  double x_tol = 1e-10;
  double rss_tol = 1e-12;
};

struct ExponentialFit {
  double a = 0.0, b = 0.0;          // estimates
  double se_a = 0.0, se_b = 0.0;    // standard errors, sqrt of the covariance diagonal
  double cov_ab = 0.0;              // their covariance
  double a_lo = 0.0, a_hi = 0.0;    // confidence limits: a -/+ t_quantile se_a
  double b_lo = 0.0, b_hi = 0.0;
  double t_quantile = 0.0;          // t_{(1 + confidence)/2, n - 2}
  double rss = 0.0;                 // sum of squared (weighted, if sigma given) residuals
  std::size_t n = 0;                // samples
  int dof = 0;                      // n - 2
  bool weighted = false;            // sigma given: covariance (J^T W J)^{-1}, unscaled
  int iterations = 0;               // trial steps taken
  bool converged = false;
  std::string reason;               // why not converged; empty when converged
};

// Fits y = b (1 - exp(-a t)) to (t_k, y_k). With sigma (one standard error
// per sample, all > 0) the residuals are weighted by 1 / sigma_k and the
// covariance is (J^T W J)^{-1}, W = diag(1 / sigma_k^2): the sigmas are taken
// as absolute. Without sigma the covariance is (J^T J)^{-1} rss / (n - 2).
//
// Throws std::invalid_argument for fewer than 3 samples, sizes that differ,
// a non-finite t, y or sigma, a sigma <= 0, or bad options. Data the model
// cannot determine (all t equal, or y identically 0 so that a is free) and a
// failed iteration come back with converged = false and a reason; the
// estimates are then the last iterate and the errors NaN.
ExponentialFit fit_saturating_exponential(std::span<const double> t, std::span<const double> y,
                                          std::span<const double> sigma = {},
                                          const ExponentialFitOptions& options = {});

// The model itself.
double saturating_exponential(double t, double a, double b);

// Regularized incomplete beta function I_x(p, q) for p, q > 0, 0 <= x <= 1
// (continued fraction, Lentz's method; Numerical Recipes 3rd ed., sec. 6.4).
double regularized_incomplete_beta(double p, double q, double x);

// Student's t distribution with nu > 0 degrees of freedom (nu = +infinity is
// the standard normal): the CDF, and its inverse for 0 < p < 1.
double student_t_cdf(double t, double nu);
double student_t_quantile(double p, double nu);

}  // namespace granflow::fit
