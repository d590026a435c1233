// The rolling-and-bouncing stair model of the paper, sec. 3.1.1 ("Rolling and
// bouncing motion of a particle over stairs with rounded edges", eqs.
// eq:preacc1 .. eq:dec_len and the regime list after them).
//
// One sphere of diameter d rolls (pure rolling, no sliding) with horizontal
// speed u0 over the rounded edge (radius d/2) of a stair of height Delta_y and
// breadth Delta_x = Delta_y / tan(theta), theta the free-surface angle. It
// leaves the edge at alpha_c (N = 0), flies to the next tread, bounces there
// until its vertical speed is gone (restitution e_p), and then rolls against
// the rolling-friction torque M = mu_r u m g up to the next edge. The model
// compares the speed gained over the edge, (Delta u)^a (eq:acc_incre), with the
// speed lost rolling on the tread, (Delta u)^d (eq:dec_decre).
//
// Units are the caller's; the paper's are reduced (d_p = 1 of the large
// grains, g = 1, so speeds are in sqrt(g d_p) and mu_r is a time in
// sqrt(d_p / g)). Speeds are magnitudes: the model is mirror symmetric, so a
// grain leaving the left edge of the feed stream with u_x = -0.3 has u0 = 0.3.
//
// Reading of the paper, where it leaves room:
// - omega^0 = u0 / (d/2): eq:acc1 follows from eq:preacc1 only if the grain
//   already rolls purely when it reaches the edge ("We assume pure rolling"),
//   and likewise omega'_c = u'_c / (d/2) in eq:eb_land1.
// - D_r, the rolling-friction loss on the edge, is dropped as the paper does
//   after eq:preacc1_4; mu_r acts only on the tread.
// - The bounce distance ell_b (eq:dis_n_bounce1) uses the vertical speed at
//   take-off, [u'_{y,p}]_c, not the larger one at landing, and sums from n = 0;
//   both exactly as written in the paper.
// - For u0 >= critical_speed the paper's formulas do not apply (cos alpha_c
//   would exceed 1). The functions below then continue them by a horizontal
//   launch from the top of the edge: alpha_c = 0, u'_c = u0, ell_b = 0, which
//   is continuous at the critical speed (eq:acc21 gives 1 there, eq:acc22 gives
//   u0^2). regime() calls these speeds Projectile whatever the numbers say.
#pragma once

#include <optional>
#include <string_view>
#include <vector>

namespace granflow::stair {

// Above this horizontal speed a grain of diameter d leaves an edge as a
// projectile instead of rolling over it: sqrt(g d / 2), from eq:acc21 with
// cos alpha_c <= 1. 0.71 for d = 1, g = 1; 0.5 for the small grains d = 1/2.
double critical_speed(double d, double g);

struct Params {
  double d = 1.0;                  // particle diameter d_p
  double g = 1.0;                  // gravitational acceleration
  double theta = 0.20943951023931953;  // free-surface angle [rad]; 12 deg, the paper's flow
  double mu_r = 0.07;              // rolling friction coefficient [time]: M_r = mu_r u N
  double e_p = 0.7;                // normal coefficient of restitution on the tread
  // Stair height; empty means the paper's hexagonal packing, sqrt(3) d / 2.
  std::optional<double> delta_y;
};

enum class Regime {
  EdgeRolling1,      // u0 < critical, (Delta u)^d <= (Delta u)^a: rolls on for good
  EdgeRolling2,      // u0 < critical, (Delta u)^d >  (Delta u)^a: rolls, then stops
  Projectile,        // u0 >= critical: leaves the edge in flight
  ContinuousBounce,  // ell_x <= 0: lands beyond the next edge, never rolls
};

std::string_view to_string(Regime r);

// Every intermediate quantity of the model at one u0 (one pass over the
// edge, the flight, the bounces and the roll on the tread).
struct EdgeState {
  double u0 = 0.0;
  double cos_alpha_c = 1.0;  // eq:acc21 (1 for u0 >= critical speed)
  double alpha_c = 0.0;      // take-off angle from the vertical [rad]
  double u_c = 0.0;          // [u'_p]_c, speed at take-off, eq:acc22
  double u_xc = 0.0;         // [u'_{x,p}]_c = u_c cos alpha_c
  double u_yc = 0.0;         // [u'_{y,p}]_c = u_c sin alpha_c (downward)
  double ell_b = 0.0;        // horizontal distance while bouncing, eq:dis_n_bounce2
  double ell_y = 0.0;        // fall height from take-off to the tread
  double flight = 0.0;       // horizontal distance from take-off to first landing
  double ell_x = 0.0;        // rolling distance left on the tread, eq:dec_len
  double u_star = 0.0;       // u*_{x,p}, rolling speed after the bounces, eq:acc3
  double du_accel = 0.0;     // (Delta u)^a = u* - u0, eq:acc_incre
  double du_decel = 0.0;     // (Delta u)^d = (5/7)(mu_r g / (d/2)) ell_x, eq:dec_decre
  Regime regime = Regime::EdgeRolling1;
};

// The model for one parameter set; validated and with the derived constants
// fixed on construction. Cheap to copy; all members are const and pure.
class Model {
 public:
  // Throws std::invalid_argument naming the parameter and its bound:
  // d > 0, g > 0, 0 < theta < pi/2, mu_r >= 0, 0 <= e_p < 1, and
  // Delta_y > (7/17) d/2, the largest edge drop (d/2)(1 - cos alpha_c), which
  // is at u0 = 0. Below it the grain touches the lower tread before it leaves
  // the edge and, as the paper says, the model does not hold (any Delta_y > 0
  // is a valid stair, but not one this model describes).
  explicit Model(const Params& p);

  double d() const { return d_; }
  double g() const { return g_; }
  double theta() const { return theta_; }
  double mu_r() const { return mu_r_; }
  double e_p() const { return e_p_; }
  double delta_y() const { return delta_y_; }
  double delta_x() const { return delta_x_; }  // Delta_y / tan(theta)
  double critical_speed() const { return u_crit_; }
  // (5/7) mu_r g / (d/2): the decay rate of eq:dec1 [1/time].
  double decay_rate() const { return decay_rate_; }

  // All functions of u0 require a finite u0 >= 0 (std::invalid_argument).
  EdgeState evaluate(double u0) const;
  double cos_alpha_c(double u0) const;        // eq:acc21
  double speed_after_edge(double u0) const;   // [u'_p]_c, eq:acc22
  double delta_u_accel(double u0) const;      // (Delta u)^a, eq:acc_incre
  double ell_b(double u0) const;              // eq:dis_n_bounce2
  double ell_y(double u0) const;              // Delta_y - (d/2)(1 - cos alpha_c)
  double ell_x(double u0) const;              // eq:dec_len
  double delta_u_decel(double u0) const;      // (Delta u)^d, eq:dec_decre
  Regime regime(double u0) const;

  // Every u0 in (0, critical speed) where (Delta u)^d - (Delta u)^a changes
  // sign, ascending. Found by scanning `cells` equal cells for sign changes and
  // refining each by Brent's method to rounding; two crossings closer
  // than one cell (critical / cells) can be missed.
  std::vector<double> regime_crossings(int cells = 4096) const;
  // Every u0 in (0, critical speed) where ell_x changes sign, found the same
  // way: the edges of the continuous-bounce ranges (ell_x <= 0).
  std::vector<double> ell_x_zeros(int cells = 4096) const;
  // The lowest crossing: the boundary between edge-rolling regimes 1 and 2
  // (the intersection in the paper's fig:noinsert e); 0.1693 for the paper's
  // 12 deg. Empty when the curves do not cross below the critical speed. At
  // 30 deg it is 0.6926, the end of a sliver of regime 1 just above the
  // continuous-bounce range [0, 0.6924).
  std::optional<double> regime_boundary() const;

 private:
  double d_, g_, theta_, mu_r_, e_p_, delta_y_;
  double r_, delta_x_, u_crit_, decay_rate_;
};

}  // namespace granflow::stair
