// The fit of y = b (1 - exp(-a t)) (paper sec. 3.2.4, eq. expon_fit) and the
// Student-t quantile behind its confidence limits.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <numbers>
#include <random>
#include <stdexcept>
#include <string>
#include <vector>

#include "granflow/measure/exponential_fit.hpp"

namespace granflow::fit {
namespace {

// Gaussian noise from mt19937_64 (whose output the standard fixes) by
// Box-Muller, so the data sets are the same with every standard library;
// std::normal_distribution is implementation-defined.
class Noise {
 public:
  explicit Noise(std::uint64_t seed) : rng_(seed) {}
  double operator()() {
    const double u1 = 1.0 - uniform(), u2 = uniform();  // u1 in (0, 1]
    return std::sqrt(-2.0 * std::log(u1)) * std::cos(2.0 * std::numbers::pi * u2);
  }

 private:
  double uniform() { return static_cast<double>(rng_() >> 11) * 0x1.0p-53; }
  std::mt19937_64 rng_;
};

struct Data {
  std::vector<double> t, y, sigma;
};

// Samples t = dt, 2 dt, ..., n dt of b (1 - e^{-a t}) plus noise of standard
// deviation sigma(t).
template <class Sigma>
Data synthetic(double a, double b, int n, double dt, Sigma sigma, Noise& noise) {
  Data d;
  for (int k = 1; k <= n; ++k) {
    const double t = k * dt;
    d.t.push_back(t);
    d.sigma.push_back(sigma(t));
    d.y.push_back(saturating_exponential(t, a, b) + sigma(t) * noise());
  }
  return d;
}

// --- Student's t --------------------------------------------------------------

TEST(StudentT, TabulatedQuantiles) {
  // Two-sided 95% values as printed in the usual tables (three decimals).
  EXPECT_NEAR(student_t_quantile(0.975, 1), 12.706, 5e-4);
  EXPECT_NEAR(student_t_quantile(0.975, 5), 2.571, 5e-4);
  EXPECT_NEAR(student_t_quantile(0.975, 30), 2.042, 5e-4);
  EXPECT_NEAR(student_t_quantile(0.975, INFINITY), 1.960, 5e-4);
  EXPECT_NEAR(student_t_quantile(0.975, 1e9), 1.960, 5e-4);
}

TEST(StudentT, QuantilesToFullPrecision) {
  // Reference values: mpmath at 40 digits (findroot on 1 - I_x(nu/2, 1/2) / 2
  // for the double nearest p). scipy 1.10's t.ppf is off by up to 4e-10
  // relative here (2.5705818366 for nu = 5), so it is not the reference.
  struct Case {
    double p, nu, t;
  };
  for (const Case& c : {Case{0.975, 1, 12.706204736174693314},
                        Case{0.975, 2, 4.3026527297494617894},
                        Case{0.975, 2.5, 3.5746548420036817607},
                        Case{0.975, 5, 2.5705818356363147828},
                        Case{0.975, 10, 2.2281388519862742245},
                        Case{0.975, 30, 2.0422724563012378878},
                        Case{0.975, 100, 1.9839715185235518946},
                        Case{0.975, 1e6, 1.9599663568141066553},
                        Case{0.995, 1, 63.656741162871524447},
                        Case{0.995, 5, 4.0321429835552271793},
                        Case{0.995, 30, 2.7499956535672249664},
                        Case{0.975, INFINITY, 1.9599639845400538556}})
    EXPECT_NEAR(student_t_quantile(c.p, c.nu), c.t, 1e-13 * c.t) << c.p << " " << c.nu;
}

TEST(StudentT, ClosedFormsTailsAndSymmetry) {
  // nu = 1 is the Cauchy distribution, t = -1 / tan(pi p) below the median;
  // nu = 2 has t = (2p - 1) / sqrt(2 p (1 - p)). The far tails check that a
  // small tail probability keeps its digits.
  for (double q : {1e-12, 1e-9, 1e-4, 0.01, 0.2, 0.45}) {
    const double cauchy = 1.0 / std::tan(std::numbers::pi * q);
    EXPECT_NEAR(student_t_quantile(q, 1), -cauchy, 1e-12 * cauchy) << q;
    const double two = (1.0 - 2.0 * q) / std::sqrt(2.0 * q * (1.0 - q));
    EXPECT_NEAR(student_t_quantile(q, 2), -two, 1e-12 * two) << q;
    // Upper tail: 1 - p is exact for p >= 1/2, so compare with the q it implies.
    const double p = 1.0 - q, q_exact = 1.0 - p;
    const double cauchy_up = 1.0 / std::tan(std::numbers::pi * q_exact);
    EXPECT_NEAR(student_t_quantile(p, 1), cauchy_up, 1e-12 * cauchy_up) << p;
    for (double nu : {0.5, 3.0, 17.0, 250.0, 1e7}) {
      EXPECT_NEAR(student_t_cdf(student_t_quantile(q, nu), nu), q, 1e-11 * q) << nu;
    }
  }
  // Exact symmetry where 1 - q is exact too.
  for (double q : {0.25, 0.125, 0.0625})
    for (double nu : {1.0, 4.0, 1e7})
      EXPECT_EQ(student_t_quantile(q, nu), -student_t_quantile(1 - q, nu));
  EXPECT_EQ(student_t_quantile(0.5, 4), 0.0);
}

TEST(StudentT, Cdf) {
  // Reference values: mpmath at 40 digits. The first three take the
  // incomplete-beta path, which loses about nu eps (allowed 20 nu eps); the
  // rest the large-nu expansion (nu > 3e4), good to rounding at these t.
  struct Case {
    double t, nu, upper_tail, rel_tol;
  };
  for (const Case& c : {Case{1.3, 3, 1.0 - 0.85776624563605130012, 1e-14},
                        Case{3.0, 1e3, 0.0013833545221190962321, 1e-14},
                        Case{3.0, 2e4, 0.0013515605190602457848, 20 * 2e4 * 2.2e-16},
                        Case{3.0, 9e4, 0.0013502673792093118348, 1e-14},
                        Case{2.0, 1e7, 0.02275014544592147664, 1e-14},
                        Case{5.0, 2e5, 2.8689324583921393157e-7, 1e-14},
                        Case{10.0, 1e6, 7.6393053840891247767e-24, 1e-13}}) {
    EXPECT_NEAR(student_t_cdf(-c.t, c.nu), c.upper_tail, c.rel_tol * c.upper_tail) << c.nu;
    EXPECT_NEAR(student_t_cdf(c.t, c.nu), 1.0 - c.upper_tail, c.rel_tol * c.upper_tail + 4e-16)
        << c.nu;
  }
  EXPECT_NEAR(student_t_cdf(-0.4, 7), 0.3505408335852025461, 1e-15);
  EXPECT_EQ(student_t_cdf(0.0, 12), 0.5);
  EXPECT_THROW(student_t_quantile(1.0, 3), std::invalid_argument);
  EXPECT_THROW(student_t_quantile(0.9, 0.0), std::invalid_argument);
}

TEST(StudentT, IncompleteBeta) {
  // Reference values: scipy.special.betainc.
  EXPECT_NEAR(regularized_incomplete_beta(2.5, 0.5, 0.3), 0.01892712407194565, 1e-15);
  EXPECT_NEAR(regularized_incomplete_beta(10, 3, 0.8), 0.55834574848, 1e-11);
  EXPECT_NEAR(regularized_incomplete_beta(0.5, 0.5, 0.01), 0.06376856085851987, 1e-15);
  // I_x(1, 1) = x; I_x(p, 1) = x^p.
  EXPECT_NEAR(regularized_incomplete_beta(1, 1, 0.37), 0.37, 1e-15);
  EXPECT_NEAR(regularized_incomplete_beta(3.5, 1, 0.6), std::pow(0.6, 3.5), 1e-15);
}

// --- The fit ------------------------------------------------------------------

TEST(ExponentialFit, NoiselessDataRecoversParameters) {
  const auto exact = [](double a, double b, int n, double dt) {
    Data d;
    for (int k = 0; k < n; ++k) {
      d.t.push_back(k * dt);
      d.y.push_back(saturating_exponential(k * dt, a, b));
    }
    return d;
  };
  struct Case {
    double a, b;
    int n;
    double dt;
  };
  // Saturated (a t_max = 8), half-saturated (a t_max = 0.5), negative b, and
  // the paper's scale: n_l - n_s ~ 0.3 over t ~ 2000.
  for (const Case& c : {Case{0.004, 0.35, 81, 25.0}, Case{0.0005, 0.2, 41, 25.0},
                        Case{0.01, -0.25, 60, 10.0}, Case{2.0, 1.0, 12, 0.5}}) {
    const Data d = exact(c.a, c.b, c.n, c.dt);
    const ExponentialFit f = fit_saturating_exponential(d.t, d.y);
    ASSERT_TRUE(f.converged) << f.reason;
    EXPECT_NEAR(f.a, c.a, 1e-8 * std::abs(c.a)) << c.a;
    EXPECT_NEAR(f.b, c.b, 1e-8 * std::abs(c.b)) << c.b;
    EXPECT_LT(f.rss, 1e-20);
    EXPECT_TRUE(f.reason.empty());
  }
}

TEST(ExponentialFit, UnsortedSamplesGiveTheSameFit) {
  Noise noise(11);
  Data d = synthetic(0.01, 0.3, 50, 10.0, [](double) { return 0.02; }, noise);
  const ExponentialFit sorted = fit_saturating_exponential(d.t, d.y);
  std::vector<std::size_t> perm(d.t.size());
  // i -> 17 i mod 50 is a permutation since 17 is coprime to 50.
  for (std::size_t i = 0; i < perm.size(); ++i) perm[i] = (i * 17) % perm.size();
  Data shuffled;
  for (std::size_t i : perm) {
    shuffled.t.push_back(d.t[i]);
    shuffled.y.push_back(d.y[i]);
  }
  const ExponentialFit f = fit_saturating_exponential(shuffled.t, shuffled.y);
  ASSERT_TRUE(f.converged);
  EXPECT_NEAR(f.a, sorted.a, 1e-9 * sorted.a);
  EXPECT_NEAR(f.b, sorted.b, 1e-9 * std::abs(sorted.b));
}

TEST(ExponentialFit, EstimatesLieWithinTheirConfidenceLimits) {
  struct Case {
    double a, b;
    std::uint64_t seed;
  };
  for (const Case& c : {Case{0.01, 0.3, 1}, Case{0.005, 0.45, 2}, Case{0.02, -0.15, 3}}) {
    Noise noise(c.seed);
    const Data d = synthetic(c.a, c.b, 60, 10.0, [](double) { return 0.02; }, noise);
    const ExponentialFit f = fit_saturating_exponential(d.t, d.y);
    ASSERT_TRUE(f.converged) << f.reason;
    EXPECT_EQ(f.dof, 58);
    EXPECT_NEAR(f.t_quantile, student_t_quantile(0.975, 58), 1e-15);
    EXPECT_LE(f.a_lo, c.a);
    EXPECT_GE(f.a_hi, c.a);
    EXPECT_LE(f.b_lo, c.b);
    EXPECT_GE(f.b_hi, c.b);
    EXPECT_NEAR(f.a_hi - f.a, f.t_quantile * f.se_a, 1e-15);
    // The residual variance estimates the noise: rss / dof ~ 0.02^2.
    EXPECT_NEAR(std::sqrt(f.rss / f.dof), 0.02, 0.005);
    EXPECT_LT(f.iterations, 50);
  }
}

// Over many data sets a 95% interval must contain the truth 95% of the time.
// The count of 400 is Binomial(400, 0.95) if the intervals are exact: mean 380,
// standard deviation sqrt(400 x 0.95 x 0.05) = 4.36. The band [360, 396]
// (90-99%) is 4.6 sd below and 3.7 sd above the mean, so a correct fit leaves
// it with probability ~1e-4, while intervals of the wrong width (a t of the
// wrong dof, an unscaled covariance, sigma counted twice) fall far outside.
// The data sets are fixed by the seeds, so the test is deterministic.
template <class Sigma>
void expect_coverage(bool weighted, Sigma sigma) {
  constexpr double a = 0.01, b = 0.3;
  constexpr int sets = 400;
  int hit_a = 0, hit_b = 0;
  Noise noise(20240601);
  for (int s = 0; s < sets; ++s) {
    // Few samples (12), so that the t quantile (2.228) and not 1.96 is right.
    const Data d = synthetic(a, b, 12, 40.0, sigma, noise);
    const ExponentialFit f = weighted ? fit_saturating_exponential(d.t, d.y, d.sigma)
                                      : fit_saturating_exponential(d.t, d.y);
    ASSERT_TRUE(f.converged) << f.reason;
    hit_a += f.a_lo <= a && a <= f.a_hi;
    hit_b += f.b_lo <= b && b <= f.b_hi;
  }
  EXPECT_GE(hit_a, 360);
  EXPECT_LE(hit_a, 396);
  EXPECT_GE(hit_b, 360);
  EXPECT_LE(hit_b, 396);
  std::printf("coverage (%s): a %d / %d, b %d / %d\n", weighted ? "weighted" : "unweighted",
              hit_a, sets, hit_b, sets);
}

TEST(ExponentialFit, ConfidenceIntervalCoverage) {
  expect_coverage(false, [](double) { return 0.015; });
}

TEST(ExponentialFit, WeightedConfidenceIntervalCoverage) {
  // Noise that grows with t, given to the fit as sigma_k.
  expect_coverage(true, [](double t) { return 0.005 + 0.03 * t / 480.0; });
}

TEST(ExponentialFit, WeightsAreAbsolute) {
  Noise noise(5);
  Data d = synthetic(0.01, 0.3, 30, 15.0, [](double t) { return 0.01 + t / 20000.0; }, noise);
  const ExponentialFit f1 = fit_saturating_exponential(d.t, d.y, d.sigma);
  std::vector<double> doubled = d.sigma;
  for (double& s : doubled) s *= 2.0;
  const ExponentialFit f2 = fit_saturating_exponential(d.t, d.y, doubled);
  ASSERT_TRUE(f1.converged && f2.converged);
  EXPECT_TRUE(f1.weighted);
  // Scaling every sigma leaves the estimates and scales the errors with it.
  EXPECT_NEAR(f2.a, f1.a, 1e-10 * f1.a);
  EXPECT_NEAR(f2.se_a, 2.0 * f1.se_a, 1e-8 * f1.se_a);
  EXPECT_NEAR(f2.se_b, 2.0 * f1.se_b, 1e-8 * f1.se_b);
  // Unweighted = weighted with the constant sigma sqrt(rss / dof) it infers.
  const ExponentialFit u = fit_saturating_exponential(d.t, d.y);
  const std::vector<double> flat(d.t.size(), std::sqrt(u.rss / u.dof));
  const ExponentialFit w = fit_saturating_exponential(d.t, d.y, flat);
  EXPECT_FALSE(u.weighted);
  EXPECT_NEAR(w.a, u.a, 1e-10 * u.a);
  EXPECT_NEAR(w.se_a, u.se_a, 1e-8 * u.se_a);
  EXPECT_NEAR(w.se_b, u.se_b, 1e-8 * u.se_b);
}

TEST(ExponentialFit, ThreeSamplesUseOneDegreeOfFreedom) {
  const std::vector<double> t = {10, 50, 200}, y = {0.03, 0.13, 0.27};
  const ExponentialFit f = fit_saturating_exponential(t, y);
  ASSERT_TRUE(f.converged) << f.reason;
  EXPECT_EQ(f.dof, 1);
  EXPECT_NEAR(f.t_quantile, 12.706, 5e-4);
  EXPECT_GT(f.a, 0.0);
  EXPECT_GT(f.b, 0.0);
}

// Expects std::invalid_argument whose message contains `what`.
template <class F>
void expect_rejects(F call, const std::string& what) {
  try {
    call();
    ADD_FAILURE() << "no exception; wanted one mentioning " << what;
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find(what), std::string::npos) << e.what();
  }
}

TEST(ExponentialFit, BadInputThrows) {
  const std::vector<double> t = {1, 2, 3, 4}, y = {0.1, 0.2, 0.25, 0.27};
  const std::vector<double> two = {1, 2};
  expect_rejects([&] { fit_saturating_exponential(two, two); }, "at least 3 samples");
  expect_rejects([&] { fit_saturating_exponential(t, two); }, "y has 2");
  expect_rejects([&] { fit_saturating_exponential(t, y, two); }, "sigma has 2");
  std::vector<double> bad = y;
  bad[2] = NAN;
  expect_rejects([&] { fit_saturating_exponential(t, bad); }, "y[2] is not finite");
  bad = t;
  bad[1] = INFINITY;
  expect_rejects([&] { fit_saturating_exponential(bad, y); }, "t[1] is not finite");
  const std::vector<double> sig = {0.1, 0.0, 0.1, 0.1};
  expect_rejects([&] { fit_saturating_exponential(t, y, sig); }, "sigma[1]");
  ExponentialFitOptions o;
  o.confidence = 1.0;
  expect_rejects([&] { fit_saturating_exponential(t, y, {}, o); }, "confidence");
}

TEST(ExponentialFit, UndeterminedDataReportNotConverged) {
  const std::vector<double> same_t = {5, 5, 5, 5}, y = {0.1, 0.2, 0.25, 0.27};
  ExponentialFit f = fit_saturating_exponential(same_t, y);
  EXPECT_FALSE(f.converged);
  EXPECT_NE(f.reason.find("all t are equal"), std::string::npos) << f.reason;
  EXPECT_TRUE(std::isnan(f.se_a));

  const std::vector<double> t = {1, 2, 3, 4}, zero = {0, 0, 0, 0};
  f = fit_saturating_exponential(t, zero);
  EXPECT_FALSE(f.converged);
  EXPECT_NE(f.reason.find("singular"), std::string::npos) << f.reason;
  EXPECT_TRUE(std::isnan(f.a_lo));
}

TEST(ExponentialFit, IterationLimitReportsNotConverged) {
  Noise noise(9);
  const Data d = synthetic(0.01, 0.3, 40, 10.0, [](double) { return 0.02; }, noise);
  ExponentialFitOptions o;
  o.max_iterations = 1;
  const ExponentialFit f = fit_saturating_exponential(d.t, d.y, {}, o);
  EXPECT_FALSE(f.converged);
  EXPECT_EQ(f.iterations, 1);
  EXPECT_NE(f.reason.find("no convergence in 1 iterations"), std::string::npos) << f.reason;
}

}  // namespace
}  // namespace granflow::fit
