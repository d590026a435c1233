// The stair model of paper sec. 3.1.1 against the paper's own statements and
// the closed forms its equations imply (reduced units, d_p = 1, g = 1).
//
// Where the equations and the text disagree the test asserts what the
// equations give and says so:
// - The 12 deg boundary between edge-rolling regimes 1 and 2 comes out at
//   u0 = 0.1693, which the paper quotes as "~0.16" (read off its fig:noinsert e).
// - At 30 deg, (Delta u)^d < 0 ("continuous bounce") holds for u0 < 0.6924
//   only: in the last 2% below the critical speed 0.7071 the take-off angle
//   alpha_c -> 0, the bounce distance ell_b ~ sin(2 alpha_c) vanishes and
//   ell_x turns positive again.
#include <gtest/gtest.h>

#include <cmath>
#include <numbers>
#include <stdexcept>
#include <string>
#include <vector>

#include "granflow/measure/stair_model.hpp"

namespace granflow::stair {
namespace {

constexpr double kDeg = std::numbers::pi / 180.0;

Params paper(double theta_deg) {
  Params p;  // d = 1, g = 1, mu_r = 0.07, e_p = 0.7, Delta_y = sqrt(3)/2
  p.theta = theta_deg * kDeg;
  return p;
}

TEST(StairModel, CriticalSpeedsOfLargeAndSmallGrains) {
  // Paper: (g d_p / 2)^{1/2} ~ 0.71 for d_p = 1 (sec. 3.1.1) and
  // (g d_p / 4)^{1/2} = 0.5 for the small grains d_p / 2 (sec. 3.1.2).
  EXPECT_NEAR(critical_speed(1.0, 1.0), 0.71, 0.005);
  EXPECT_DOUBLE_EQ(critical_speed(1.0, 1.0), std::sqrt(0.5));
  EXPECT_DOUBLE_EQ(critical_speed(0.5, 1.0), 0.5);
  EXPECT_DOUBLE_EQ(Model(paper(12)).critical_speed(), std::sqrt(0.5));
  EXPECT_THROW(critical_speed(0.0, 1.0), std::invalid_argument);
  EXPECT_THROW(critical_speed(1.0, -1.0), std::invalid_argument);
}

TEST(StairModel, ClosedFormsAtRest) {
  // u0 = 0 in eq:acc21 and eq:acc22: cos alpha_c = 10/17, u'_c^2 = 10 g (d/2) / 17.
  for (double d : {1.0, 0.5}) {
    Params p = paper(12);
    p.d = d;
    p.g = 1.3;  // any g: the forms scale with it
    const Model m(p);
    EXPECT_NEAR(m.cos_alpha_c(0.0), 10.0 / 17.0, 1e-15);
    EXPECT_NEAR(std::pow(m.speed_after_edge(0.0), 2), 10.0 * p.g * d / 2.0 / 17.0, 1e-15);
    // eq:acc_incre at u0 = 0: u* = u'_c ((5 (10/17)^2 + 2) / 7)^{1/2}.
    const double u_star = std::sqrt(10.0 * p.g * d / 34.0) *
                          std::sqrt((5.0 * 100.0 / 289.0 + 2.0) / 7.0);
    EXPECT_NEAR(m.delta_u_accel(0.0), u_star, 1e-15);
  }
}

TEST(StairModel, EdgeLeavingMatchesNormalForceZero) {
  // At alpha_c the normal force of eq:preacc1_1 vanishes: g cos alpha_c =
  // u'_c^2 / (d/2), and energy (pure rolling, eq:acc1) is conserved.
  const Model m(paper(12));
  for (double u0 : {0.0, 0.1, 0.3, 0.5, 0.7}) {
    const EdgeState s = m.evaluate(u0);
    EXPECT_NEAR(s.u_c * s.u_c / 0.5, s.cos_alpha_c, 1e-14) << u0;
    EXPECT_NEAR(s.u_c * s.u_c, u0 * u0 + 10.0 / 7.0 * 0.5 * (1.0 - s.cos_alpha_c), 1e-14) << u0;
    EXPECT_NEAR(std::hypot(s.u_xc, s.u_yc), s.u_c, 1e-15);
    // eq:acc3 from eq:eb_land1 with omega = u / (d/2).
    EXPECT_NEAR(s.u_star * s.u_star, 5.0 / 7.0 * s.u_xc * s.u_xc + 2.0 / 7.0 * s.u_c * s.u_c,
                1e-15);
  }
}

TEST(StairModel, BounceDistanceIsTheGeometricSum) {
  // eq:dis_n_bounce1 summed term by term equals eq:dis_n_bounce2.
  const Model m(paper(12));
  for (double u0 : {0.0, 0.2, 0.6}) {
    const EdgeState s = m.evaluate(u0);
    double sum = 0.0;
    for (int n = 0; n < 400; ++n) sum += s.u_xc * 2.0 * std::pow(0.7, n) * s.u_yc / 1.0;
    EXPECT_NEAR(s.ell_b, sum, 1e-13);
    EXPECT_NEAR(s.ell_b, s.u_c * s.u_c * std::sin(2.0 * s.alpha_c) / (1.0 - 0.7), 1e-13);
  }
}

TEST(StairModel, BounceDistanceVanishesAsTakeOffAngleVanishes) {
  // Paper: ell_b -> 0 for alpha_c -> 0, irrespective of e_p. alpha_c -> 0 as
  // u0 -> critical speed; ell_b ~ 2 u_c^2 alpha_c / (g (1 - e_p)) there.
  for (double e : {0.0, 0.7, 0.99}) {
    Params p = paper(12);
    p.e_p = e;
    const Model m(p);
    double previous = INFINITY;
    for (double gap : {1e-2, 1e-4, 1e-6, 1e-8, 1e-10}) {
      const EdgeState s = m.evaluate(m.critical_speed() * (1.0 - gap));
      EXPECT_LT(s.ell_b, previous);
      previous = s.ell_b;
      EXPECT_NEAR(s.ell_b, 2.0 * s.u_c * s.u_c * s.alpha_c / (1.0 - e), 1e-6 + s.alpha_c * s.ell_b);
    }
    EXPECT_LT(previous, 1e-3 / (1.0 - e));
    EXPECT_EQ(m.ell_b(m.critical_speed()), 0.0);
  }
}

TEST(StairModel, DeltaXOfThePapersFlow) {
  // Paper: Delta_x ~ 4 d_p for Delta_y = sqrt(3) d_p / 2 and theta = 12 deg;
  // sqrt(3)/2 / tan(12 deg) = 4.0743.
  const Model m(paper(12));
  EXPECT_NEAR(m.delta_y(), std::sqrt(3.0) / 2.0, 1e-15);
  EXPECT_NEAR(m.delta_x(), 4.0743, 5e-5);
  EXPECT_NEAR(m.delta_x(), 4.0, 0.1);
}

TEST(StairModel, TwelveDegreesCurvesCrossNearPaperValue) {
  const Model m(paper(12));
  // Paper: for theta = 12 deg, (Delta u)^d > 0 and it intersects (Delta u)^a.
  for (int i = 0; i <= 100; ++i) {
    const double u0 = m.critical_speed() * i / 100.0;
    EXPECT_GT(m.delta_u_decel(u0), 0.0) << u0;
    EXPECT_GT(m.ell_x(u0), 0.0) << u0;
  }
  // (Delta u)^a falls from 0.396 at rest to 0 at the critical speed, while
  // (Delta u)^d stays between 0.20 and 0.32: they cross once.
  EXPECT_GT(m.delta_u_accel(0.0), m.delta_u_decel(0.0));
  EXPECT_LT(m.delta_u_accel(0.7), m.delta_u_decel(0.7));
  EXPECT_EQ(m.regime_crossings().size(), 1u);

  const std::optional<double> boundary = m.regime_boundary();
  ASSERT_TRUE(boundary.has_value());
  // Paper: "the boundary between edge-rolling regimes 1 and 2 is marked at
  // u0 ~ 0.16". The value has two digits and was read off a plot, so its last
  // digit carries +-1: |u0 - 0.16| <= 0.01. The equations give 0.16929, which
  // passes only because of that; rounded to two digits it is 0.17. (The value
  // is sensitive to the input "theta ~ 12 deg": 0.047 per degree.)
  EXPECT_NEAR(*boundary, 0.16, 0.01);
  // Regression: 0.169285828 from an independent scipy brentq on the same
  // equations.
  EXPECT_NEAR(*boundary, 0.1692858278, 1e-8);
  EXPECT_NEAR(m.delta_u_decel(*boundary), m.delta_u_accel(*boundary), 1e-12);
}

TEST(StairModel, RegimesOnEitherSideOfTheBoundaryAndAboveCritical) {
  const Model m(paper(12));
  const double ub = *m.regime_boundary();
  EXPECT_EQ(m.regime(0.0), Regime::EdgeRolling1);
  EXPECT_EQ(m.regime(ub - 1e-3), Regime::EdgeRolling1);
  EXPECT_EQ(m.regime(ub + 1e-3), Regime::EdgeRolling2);
  EXPECT_EQ(m.regime(0.5), Regime::EdgeRolling2);
  EXPECT_EQ(m.regime(std::nextafter(m.critical_speed(), 0.0)), Regime::EdgeRolling2);
  EXPECT_EQ(m.regime(m.critical_speed()), Regime::Projectile);
  EXPECT_EQ(m.regime(1.2 * m.critical_speed()), Regime::Projectile);
  // The small grains (d = 1/2) are projectiles above 0.5 (sec. 3.1.2).
  Params small = paper(12);
  small.d = 0.5;
  EXPECT_EQ(Model(small).regime(0.49), Regime::EdgeRolling2);
  EXPECT_EQ(Model(small).regime(0.5), Regime::Projectile);
  EXPECT_EQ(to_string(Regime::ContinuousBounce), "continuous-bounce");
}

TEST(StairModel, ThirtyDegreesBouncesContinuously) {
  const Model m(paper(30));
  EXPECT_NEAR(m.delta_x(), 1.5, 1e-14);  // sqrt(3)/2 / tan 30 deg
  // Paper: for theta = 30 deg, (Delta u)^d < 0, so the grain bounces
  // continuously. The equations agree for u0 < 0.6924 (98% of the range).
  for (int i = 0; i <= 690; ++i) {
    const double u0 = i / 1000.0;
    EXPECT_LT(m.delta_u_decel(u0), 0.0) << u0;
    EXPECT_LE(m.ell_x(u0), 0.0) << u0;
    EXPECT_EQ(m.regime(u0), Regime::ContinuousBounce) << u0;
  }
  // Not reproduced: just below the critical speed ell_b -> 0 and ell_x > 0
  // (ell_x = 0.569 at the critical speed, where only the flight 0.931 is
  // left to subtract from Delta_x = 1.5). The window is (0.69244, 0.70711).
  const std::vector<double> zeros = m.ell_x_zeros();
  ASSERT_EQ(zeros.size(), 1u);
  EXPECT_NEAR(zeros[0], 0.6924351160, 1e-9);  // scipy brentq on the same equations
  EXPECT_GT(m.ell_x(0.6950), 0.0);
  EXPECT_NEAR(m.ell_x(m.critical_speed()), 0.5694, 1e-4);
  EXPECT_EQ(m.regime(0.6950), Regime::EdgeRolling2);
  const std::optional<double> boundary = m.regime_boundary();
  ASSERT_TRUE(boundary.has_value());
  EXPECT_GT(*boundary, 0.6924);
  EXPECT_LT(*boundary, 0.6930);  // a sliver of regime 1 between ell_x = 0 and here
}

TEST(StairModel, NoCrossingGivesEmptyBoundary) {
  Params frictionless = paper(12);
  frictionless.mu_r = 0.0;  // (Delta u)^d = 0 < (Delta u)^a everywhere below critical
  EXPECT_FALSE(Model(frictionless).regime_boundary().has_value());
  EXPECT_EQ(Model(frictionless).regime(0.6), Regime::EdgeRolling1);
  Params sticky = paper(12);
  sticky.mu_r = 1.0;  // (Delta u)^d ~ 3.5 > (Delta u)^a everywhere
  EXPECT_FALSE(Model(sticky).regime_boundary().has_value());
  EXPECT_EQ(Model(sticky).regime(0.0), Regime::EdgeRolling2);
}

TEST(StairModel, DecelerationIsLinearInRollingFriction) {
  // eq:dec_decre: (Delta u)^d = (5/7)(mu_r g / (d/2)) ell_x, and ell_x does
  // not depend on mu_r.
  const Model m(paper(12));
  EXPECT_NEAR(m.decay_rate(), 0.1, 1e-15);  // 5/7 x 0.07 / 0.5
  EXPECT_NEAR(m.delta_u_decel(0.3), 0.1 * m.ell_x(0.3), 1e-15);
}

// Expects `make` to throw std::invalid_argument whose message names `name`.
template <class F>
void expect_rejects(F make, const std::string& name) {
  try {
    make();
    ADD_FAILURE() << "no exception for " << name;
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find(name), std::string::npos) << e.what();
  }
}

TEST(StairModel, InvalidParametersThrowNamingTheParameter) {
  const auto with = [](auto edit) {
    return [edit] {
      Params p = paper(12);
      edit(p);
      return Model(p);
    };
  };
  expect_rejects(with([](Params& p) { p.d = 0.0; }), "d = 0");
  expect_rejects(with([](Params& p) { p.g = -1.0; }), "g = -1");
  expect_rejects(with([](Params& p) { p.theta = 0.0; }), "theta");
  expect_rejects(with([](Params& p) { p.theta = std::numbers::pi / 2; }), "(0, pi/2)");
  expect_rejects(with([](Params& p) { p.theta = NAN; }), "theta");
  expect_rejects(with([](Params& p) { p.mu_r = -0.1; }), "mu_r");
  expect_rejects(with([](Params& p) { p.e_p = 1.0; }), "e_p");
  expect_rejects(with([](Params& p) { p.e_p = -0.1; }), "[0, 1)");
  expect_rejects(with([](Params& p) { p.delta_y = 0.0; }), "delta_y");
  // Positive but below the edge drop (7/17)(d/2) = 0.2059: model inapplicable.
  expect_rejects(with([](Params& p) { p.delta_y = 0.2; }), "(7/17) d/2");
  EXPECT_NO_THROW(with([](Params& p) { p.delta_y = 0.21; })());
  const Model m(paper(12));
  expect_rejects([&] { return m.evaluate(-0.1); }, "u0");
  expect_rejects([&] { return m.evaluate(INFINITY); }, "u0");
}

}  // namespace
}  // namespace granflow::stair
