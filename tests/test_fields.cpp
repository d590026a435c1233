// Binned fields (granflow/measure/fields.hpp) against known answers: exact
// sphere-prism volumes, lattice packings of known solids fraction, linear and
// periodic velocity fields of known shear rate, Gaussian fluctuations of known
// variance, and hand-placed grains of known counts.
#include <gtest/gtest.h>

#include <cmath>
#include <functional>
#include <numbers>
#include <random>
#include <utility>
#include <vector>

#include "granflow/measure/fields.hpp"
#include "granflow/world.hpp"
#include "field_fixtures.hpp"

namespace granflow::measure {
namespace {

constexpr double kPi = std::numbers::pi;

double ball_volume(double r) { return 4.0 / 3.0 * kPi * r * r * r; }

using testing::gaussian_grains;
using testing::grid;
using testing::kTwo;
using testing::put;

// --- Reference quadrature, independent of the closed form ------------------

// Area of the disc of radius rho (in the y-z plane) with y > b.
double slice_area(double rho, double b) {
  if (b >= rho) return 0.0;
  if (b <= -rho) return kPi * rho * rho;
  return rho * rho * std::acos(b / rho) - b * std::sqrt(rho * rho - b * b);
}

double simpson(const std::function<double(double)>& f, double a, double b, double fa, double fm,
               double fb, double whole, double tol, int depth) {
  const double m = 0.5 * (a + b), lm = 0.5 * (a + m), rm = 0.5 * (m + b);
  const double flm = f(lm), frm = f(rm);
  const double left = (m - a) / 6.0 * (fa + 4.0 * flm + fm);
  const double right = (b - m) / 6.0 * (fm + 4.0 * frm + fb);
  if (depth <= 0 || std::abs(left + right - whole) <= 15.0 * tol)
    return left + right + (left + right - whole) / 15.0;
  return simpson(f, a, m, fa, flm, fm, left, 0.5 * tol, depth - 1) +
         simpson(f, m, b, fm, frm, fb, right, 0.5 * tol, depth - 1);
}

// Volume of the ball with x > a, y > b by adaptive Simpson over x of the
// exact slice area, split where the slice area has a kink (rho = |b|, that is
// x = -+sqrt(r^2 - b^2)) so that no kink hides between the first samples.
double corner_by_quadrature(double r, double a, double b) {
  const double lo = std::max(a, -r);
  if (lo >= r) return 0.0;
  const auto f = [&](double x) { return slice_area(std::sqrt(std::max(0.0, r * r - x * x)), b); };
  std::vector<double> cuts{lo};
  const double c = std::sqrt(std::max(0.0, r * r - b * b));
  for (double k : {-c, c})
    if (k > lo && k < r) cuts.push_back(k);
  cuts.push_back(r);
  double sum = 0.0;
  for (std::size_t i = 0; i + 1 < cuts.size(); ++i) {
    const double x0 = cuts[i], x1 = cuts[i + 1];
    const double fa = f(x0), fb = f(x1), fm = f(0.5 * (x0 + x1));
    const double whole = (x1 - x0) / 6.0 * (fa + 4.0 * fm + fb);
    sum += simpson(f, x0, x1, fa, fm, fb, whole, 1e-14 * r * r * r, 40);
  }
  return sum;
}

// --- Geometry ---------------------------------------------------------------

TEST(SphereVolume, CornerVolumeSpecialCases) {
  const double r = 0.5, v = ball_volume(r);
  // Closed-form cases; rounding only, so 1e-14 of the ball volume.
  EXPECT_NEAR(sphere_corner_volume(r, 0.0, 0.0), v / 4.0, 1e-14 * v);
  EXPECT_NEAR(sphere_corner_volume(r, -r, -r), v, 1e-14 * v);
  EXPECT_NEAR(sphere_corner_volume(r, -0.7, 0.0), v / 2.0, 1e-14 * v);
  EXPECT_EQ(sphere_corner_volume(r, r, 0.0), 0.0);
  EXPECT_EQ(sphere_corner_volume(r, 0.36, 0.36), 0.0);  // a^2 + b^2 > r^2: empty corner
  // b = 0: half the cap x > a, pi (r - a)^2 (2r + a) / 6.
  const double a = 0.2;
  EXPECT_NEAR(sphere_corner_volume(r, a, 0.0), kPi * (r - a) * (r - a) * (2 * r + a) / 6.0,
              1e-14 * v);
  // Symmetric in a, b.
  EXPECT_NEAR(sphere_corner_volume(r, 0.1, -0.3), sphere_corner_volume(r, -0.3, 0.1), 1e-14 * v);
}

TEST(SphereVolume, CornerVolumeMatchesQuadrature) {
  // Adaptive Simpson to 1e-14 r^3 per call; agreement to 1e-10 of the ball
  // volume leaves room for the quadrature's own error at the slice kinks and
  // is still 1e4 times tighter than the 1e-6 the brief asks.
  const double r = 0.5, v = ball_volume(r);
  for (double a : {-0.45, -0.3, -0.1, 0.0, 0.05, 0.2, 0.33, 0.49}) {
    for (double b : {-0.49, -0.2, 0.0, 0.1, 0.25, 0.4}) {
      EXPECT_NEAR(sphere_corner_volume(r, a, b), corner_by_quadrature(r, a, b), 1e-10 * v)
          << "a = " << a << ", b = " << b;
    }
  }
}

TEST(SphereVolume, RectangleVolumePartsSumToWhole) {
  const double r = 0.37, v = ball_volume(r);
  // Cuts at x = 0.11 and y = -0.23 (relative to the centre): four pieces.
  const double cx = 0.11, cy = -0.23;
  const double parts = sphere_rectangle_volume(r, -1, cx, -1, cy) +
                       sphere_rectangle_volume(r, cx, 1, -1, cy) +
                       sphere_rectangle_volume(r, -1, cx, cy, 1) +
                       sphere_rectangle_volume(r, cx, 1, cy, 1);
  EXPECT_NEAR(parts, v, 1e-14 * v);
  EXPECT_NEAR(sphere_rectangle_volume(r, -1, 1, -1, 1), v, 1e-14 * v);
  EXPECT_EQ(sphere_rectangle_volume(r, 0.2, 0.1, -1, 1), 0.0);  // empty interval
}

// --- Grid -------------------------------------------------------------------

TEST(BinGrid, FromBox) {
  Box box;
  box.lo = {0, 0, 0};
  box.hi = {50, 60, 20};
  box.periodic = {false, true, true};
  const BinGrid g = make_bin_grid(box);
  EXPECT_EQ(g.nx, 25);
  EXPECT_EQ(g.ny, 30);
  EXPECT_DOUBLE_EQ(g.dx(), 2.0);
  EXPECT_DOUBLE_EQ(g.x_edge(25), 50.0);
  EXPECT_DOUBLE_EQ(g.y_edge(3), 6.0);
  EXPECT_DOUBLE_EQ(g.x_centre(0), 1.0);
  EXPECT_FALSE(g.periodic_x);
  EXPECT_TRUE(g.periodic_y);

  box.hi = {51, 60, 20};
  EXPECT_THROW(make_bin_grid(box), std::invalid_argument);  // 51 / 2 not whole
  const BinGrid s = make_bin_grid(box, 2.0, BinFit::stretch);
  EXPECT_EQ(s.nx, 26);  // round(25.5) = 26 bins of 51 / 26
  EXPECT_DOUBLE_EQ(s.dx(), 51.0 / 26.0);
  EXPECT_THROW(make_bin_grid(box, 0.0), std::invalid_argument);
}

// --- Solids fraction -------------------------------------------------------

// Simple cubic lattice, diameter 1, spacing 1, offset `off` in x and y,
// filling [0, 8) x [0, 8) x [0, 4) (periodic) or with sites on x, y = 8 too.
Grains cubic_lattice(double off, bool include_far_face) {
  Grains g;
  const int n_xy = include_far_face ? 9 : 8;
  for (int i = 0; i < n_xy; ++i)
    for (int j = 0; j < n_xy; ++j)
      for (int k = 0; k < 4; ++k) put(g, i + off, j + off, k + 0.5, 1.0, 0);
  return g;
}

TEST(SolidsFraction, CubicLatticeAlignedWithBins) {
  // Centres at half-integers: every sphere lies wholly in one bin (touching
  // edges at most), 2 x 2 x 4 per bin: phi = 16 (pi / 6) / (2 * 2 * 4) = pi / 6.
  FieldSampler s(grid(0, 8, 0, 8, 4, 4), kTwo, 4.0);
  const FieldSample& f = s.sample(cubic_lattice(0.5, false));
  for (double phi : f[Field::solids_fraction]) EXPECT_NEAR(phi, kPi / 6.0, 1e-14);
  for (double n : f[Field::count_large]) EXPECT_EQ(n, 16.0);
}

TEST(SolidsFraction, CubicLatticeStraddlingBinEdgesPeriodic) {
  // Centres at integers: every sphere on an even x or y straddles a bin edge
  // (those at 0 straddle the periodic face); the parts add up to pi / 6 again.
  // Tolerance: the closed form has rounding error ~1e-16 per piece.
  FieldSampler s(grid(0, 8, 0, 8, 4, 4, true, true), kTwo, 4.0);
  const FieldSample& f = s.sample(cubic_lattice(0.0, false));
  for (double phi : f[Field::solids_fraction]) EXPECT_NEAR(phi, kPi / 6.0, 1e-13);
}

TEST(SolidsFraction, CubicLatticeStraddlingBinEdgesWalls) {
  // Non-periodic grid: the halves of the spheres on x or y = 0 and 8 that lie
  // outside are dropped, and the far-face sites put their inside halves in,
  // so every bin, the edge bins included, again has pi / 6.
  FieldSampler s(grid(0, 8, 0, 8, 4, 4), kTwo, 4.0);
  const FieldSample& f = s.sample(cubic_lattice(0.0, true));
  for (double phi : f[Field::solids_fraction]) EXPECT_NEAR(phi, kPi / 6.0, 1e-13);
  // Counts by centre: sites on x = 8 or y = 8 are outside [0, 8).
  EXPECT_EQ(f.at(Field::count_large, 0, 0), 16.0);  // x, y in {0, 1}
}

TEST(SolidsFraction, WholeGrainAndCornerSplit) {
  const BinGrid g = grid(0, 4, 0, 4, 2, 2);
  const double depth = 3.0, bin_volume = 2.0 * 2.0 * depth;
  FieldSampler s(g, kTwo, depth);
  const double r = 0.5, v = ball_volume(r);

  Grains inside;
  put(inside, 0.9, 1.2, 1.5, 2 * r, 0);
  const FieldSample& a = s.sample(inside);
  EXPECT_NEAR(a.at(Field::solids_fraction, 0, 0) * bin_volume, v, 1e-15 * bin_volume);
  EXPECT_EQ(a.at(Field::solids_fraction, 1, 0), 0.0);

  // Across the corner (2, 2), off-centre: four unequal parts that sum to v,
  // each equal to the closed-form piece.
  Grains corner;
  const double cx = 2.13, cy = 1.79;
  put(corner, cx, cy, 1.5, 2 * r, 0);
  const FieldSample& b = s.sample(corner);
  double sum = 0.0;
  for (double phi : b[Field::solids_fraction]) sum += phi * bin_volume;
  EXPECT_NEAR(sum, v, 1e-14 * v);
  EXPECT_NEAR(b.at(Field::solids_fraction, 0, 0) * bin_volume,
              sphere_rectangle_volume(r, -1, 2 - cx, -1, 2 - cy), 1e-14 * v);
  EXPECT_NEAR(b.at(Field::solids_fraction, 1, 1) * bin_volume,
              sphere_rectangle_volume(r, 2 - cx, 1, 2 - cy, 1), 1e-14 * v);
  for (double phi : b[Field::solids_fraction]) EXPECT_GT(phi, 0.0);
  EXPECT_EQ(b.at(Field::count_large, 1, 0), 1.0);  // centre (2.13, 1.79) is in bin (1, 0)

  // Exactly on the corner: four equal quarters.
  Grains centred;
  put(centred, 2.0, 2.0, 1.5, 2 * r, 0);
  const FieldSample& c = s.sample(centred);
  for (double phi : c[Field::solids_fraction]) EXPECT_NEAR(phi * bin_volume, v / 4.0, 1e-14 * v);
}

TEST(SolidsFraction, GrainSpanningManyBinsAndPeriodicCorner) {
  // Bins of 0.3 under a sphere of radius 0.5 at (1.37, 1.21): its extent
  // [0.87, 1.87] x [0.71, 1.71] spans bins 2..6 in x and 2..5 in y, and the
  // parts sum to its volume. At the origin of a grid periodic in x and y,
  // a sphere splits into four quarters in the four corner bins.
  const double r = 0.5, v = ball_volume(r), depth = 1.0;
  Grains g;
  put(g, 1.37, 1.21, 0.5, 2 * r, 0);
  FieldSampler fine(grid(0, 3, 0, 3, 10, 10), kTwo, depth);
  const FieldSample& f = fine.sample(g);
  double sum = 0.0;
  int touched = 0;
  for (double phi : f[Field::solids_fraction]) {
    sum += phi * 0.3 * 0.3 * depth;
    touched += phi > 0.0;
  }
  EXPECT_NEAR(sum, v, 1e-14 * v);
  // The 5 x 4 block less its four corner bins, whose nearest points lie 0.563,
  // 0.530, 0.552 and 0.519 from the centre: 16 bins get a part.
  EXPECT_EQ(touched, 16);

  Grains origin;
  put(origin, 0.0, 0.0, 0.5, 2 * r, 0);
  const BinGrid p = grid(0, 4, 0, 6, 2, 3, true, true);
  FieldSampler s(p, kTwo, depth);
  const FieldSample& o = s.sample(origin);
  const double bin_volume = 2.0 * 2.0 * depth;
  for (auto [i, j] : {std::pair{0, 0}, {1, 0}, {0, 2}, {1, 2}})
    EXPECT_NEAR(o.at(Field::solids_fraction, i, j) * bin_volume, v / 4.0, 1e-14 * v);
  EXPECT_EQ(o.at(Field::solids_fraction, 0, 1), 0.0);
}

TEST(SolidsFraction, PeriodicFaceInY) {
  // A sphere whose centre is 0.2 above y0 reaches 0.3 below it: that cap goes
  // to the top row when y is periodic, and is lost when it is not.
  const double r = 0.5, v = ball_volume(r), depth = 2.0, bin_volume = 2.0 * 2.0 * depth;
  const double cap = kPi * 0.3 * 0.3 * (3 * r - 0.3) / 3.0;  // cap of height 0.3
  Grains g;
  put(g, 1.0, 0.2, 1.0, 2 * r, 0);

  FieldSampler periodic(grid(0, 4, 0, 6, 2, 3, false, true), kTwo, depth);
  const FieldSample& p = periodic.sample(g);
  EXPECT_NEAR(p.at(Field::solids_fraction, 0, 2) * bin_volume, cap, 1e-14 * v);
  EXPECT_NEAR(p.at(Field::solids_fraction, 0, 0) * bin_volume, v - cap, 1e-14 * v);

  FieldSampler walled(grid(0, 4, 0, 6, 2, 3), kTwo, depth);
  const FieldSample& w = walled.sample(g);
  EXPECT_EQ(w.at(Field::solids_fraction, 0, 2), 0.0);
  EXPECT_NEAR(w.at(Field::solids_fraction, 0, 0) * bin_volume, v - cap, 1e-14 * v);

  // An unwrapped position one period up lands in the same bins.
  Grains up;
  put(up, 1.0, 6.2, 1.0, 2 * r, 0);
  const FieldSample& u = periodic.sample(up);
  EXPECT_NEAR(u.at(Field::solids_fraction, 0, 2) * bin_volume, cap, 1e-14 * v);
  EXPECT_EQ(u.at(Field::count_large, 0, 0), 1.0);
}

// --- Counts and fractions --------------------------------------------------

TEST(Counts, BidisperseArrangement) {
  // Species 0 large (d 1), 1 small (d 0.5), 2 other. Bins of 2 x 2, depth 2.
  const SpeciesClasses classes = SpeciesClasses::large_and_small(3, 0, 1);
  FieldSampler s(grid(0, 4, 0, 4, 2, 2), classes, 2.0);
  Grains g;
  // Bin (0, 0): 3 large, 1 small, all wholly inside.
  put(g, 0.5, 0.5, 0.5, 1.0, 0);
  put(g, 1.5, 0.5, 0.5, 1.0, 0);
  put(g, 0.5, 1.5, 1.5, 1.0, 0);
  put(g, 1.5, 1.5, 1.5, 0.5, 1);
  // Bin (1, 0): 2 small.
  put(g, 2.5, 0.5, 1.0, 0.5, 1);
  put(g, 3.5, 1.5, 1.0, 0.5, 1);
  // Bin (1, 1): one grain of class other. Bin (0, 1): empty.
  put(g, 3.0, 3.0, 1.0, 0.5, 2);
  const FieldSample& f = s.sample(g);
  EXPECT_EQ(f.at(Field::count_large, 0, 0), 3.0);
  EXPECT_EQ(f.at(Field::count_small, 0, 0), 1.0);
  EXPECT_DOUBLE_EQ(f.at(Field::fraction_large, 0, 0), 0.75);
  EXPECT_DOUBLE_EQ(f.at(Field::fraction_small, 0, 0), 0.25);
  EXPECT_DOUBLE_EQ(f.at(Field::fraction_large, 1, 0), 0.0);
  EXPECT_DOUBLE_EQ(f.at(Field::fraction_small, 1, 0), 1.0);
  EXPECT_TRUE(std::isnan(f.at(Field::fraction_large, 0, 1)));  // empty
  EXPECT_TRUE(std::isnan(f.at(Field::fraction_large, 1, 1)));  // only class other
  EXPECT_EQ(f.at(Field::count_all, 1, 1), 1.0);
  EXPECT_TRUE(std::isnan(f.at(Field::ux, 0, 1)));
  EXPECT_TRUE(std::isnan(f.at(Field::T, 0, 1)));
  EXPECT_EQ(f.at(Field::solids_fraction, 0, 1), 0.0);
  // phi of bin (0, 0): 3 (pi / 6) + pi / 48 over 2 * 2 * 2.
  EXPECT_NEAR(f.at(Field::solids_fraction, 0, 0), (3 * kPi / 6 + kPi / 48) / 8.0, 1e-15);
}

TEST(Counts, ByDiameterAndErrors) {
  std::vector<Species> sp(2);
  sp[0].diameter = 0.5;
  sp[1].diameter = 1.0;
  const SpeciesClasses c = SpeciesClasses::by_diameter(sp);
  EXPECT_EQ(c.of(0), SizeClass::small);
  EXPECT_EQ(c.of(1), SizeClass::large);
  EXPECT_THROW(c.of(2), std::out_of_range);
  sp[0].diameter = 1.0;
  EXPECT_THROW(SpeciesClasses::by_diameter(sp), std::invalid_argument);
  EXPECT_THROW(SpeciesClasses::large_and_small(2, 1, 1), std::invalid_argument);

  FieldSampler s(grid(0, 4, 0, 4, 2, 2), kTwo, 2.0);
  Grains g;
  put(g, 1, 1, 1, 1, 5);  // species 5 has no class
  EXPECT_THROW(s.sample(g), std::out_of_range);

  Grains bad;
  put(bad, 1, 1, 1, 1, 0);
  put(bad, 1, 1, 1, 1, 0);
  bad.x[1] = std::numeric_limits<double>::quiet_NaN();
  const FieldSample& f = s.sample(bad);
  EXPECT_EQ(f.nonfinite_grains, 1u);
  EXPECT_EQ(f.at(Field::count_all, 0, 0), 1.0);
}

TEST(Counts, BuffersAreReused) {
  FieldSampler s(grid(0, 4, 0, 4, 2, 2), kTwo, 2.0);
  const Grains g = cubic_lattice(0.25, false);
  const double* before = s.sample(g)[Field::T].data();
  const double* after = s.sample(g)[Field::T].data();
  EXPECT_EQ(before, after);
}

// --- Velocities, temperature, shear rate -----------------------------------

TEST(ShearRate, SimpleShearOnLattice) {
  // u_x = G y on a lattice whose rows sit at bin centres (one row per bin):
  // every grain in a bin has the same velocity, so u_x = G y_centre and T = 0
  // exactly; central (and, at the walls, one-sided) differences of a linear
  // field are exact up to rounding: 1e-10 relative leaves ample margin.
  const double G = 0.37;
  const BinGrid g = grid(0, 10, 0, 12, 5, 6);
  FieldSampler s(g, kTwo, 3.0);
  Grains grains;
  for (int i = 0; i < 10; ++i)
    for (int j = 0; j < 6; ++j)
      for (int k = 0; k < 3; ++k) {
        const double y = 2.0 * j + 1.0;
        put(grains, i + 0.5, y, k + 0.5, 1.0, (i + k) % 2, {G * y, 0, 0});
      }
  const FieldSample& f = s.sample(grains);
  for (int j = 0; j < g.ny; ++j)
    for (int i = 0; i < g.nx; ++i) {
      EXPECT_NEAR(f.at(Field::shear_rate, i, j), G, 1e-10 * G) << i << ", " << j;
      EXPECT_NEAR(f.at(Field::ux, i, j), G * g.y_centre(j), 1e-12);
      EXPECT_NEAR(f.at(Field::speed, i, j), G * g.y_centre(j), 1e-12);
      // Equal velocities but unequal masses (both species): the mass-weighted
      // mean is off by rounding, ~1e-16 u, so T ~ (1e-16 u)^2 < 1e-28.
      EXPECT_NEAR(f.at(Field::T, i, j), 0.0, 1e-28);
    }

  // Two rows per bin at y_centre -+ 0.5, equal masses per row: the bin mean
  // is G y_centre still, and every grain is off it by G / 2, so
  // T_x = (G / 2)^2 / 3 = G^2 / 12, T_y = T_z = 0.
  Grains two_rows;
  for (int i = 0; i < 10; ++i)
    for (int j = 0; j < 12; ++j) {
      const double y = j + 0.5;
      put(two_rows, i + 0.5, y, 1.5, 1.0, 0, {G * y, 0, 0});
    }
  const FieldSample& t = s.sample(two_rows);
  for (int j = 0; j < g.ny; ++j)
    for (int i = 0; i < g.nx; ++i) {
      EXPECT_NEAR(t.at(Field::Tx, i, j), G * G / 12.0, 1e-14);
      EXPECT_EQ(t.at(Field::Ty, i, j), 0.0);
      EXPECT_NEAR(t.at(Field::Ty_minus_Tx, i, j), -G * G / 12.0, 1e-14);
      EXPECT_NEAR(t.at(Field::shear_rate, i, j), G, 1e-10 * G);
    }
}

TEST(Spin, RigidRotationIsSpinWithoutShear) {
  // A body rotating rigidly at Omega about z through (5, 6): every grain moves
  // at v = Omega z x (r - c) and spins at Omega. The bins' mean spin is Omega
  // (to rounding), and the shear rate, a strain rate, is 0: the bins' u is
  // linear in x and y, whose central differences are exact, and a rigid
  // rotation has no strain. A shear flow's shear rate is tested above; the
  // spin tells the two apart.
  const double omega = -0.42;
  const BinGrid g = grid(0, 10, 0, 12, 5, 6);
  FieldSampler s(g, kTwo, 2.0);
  Grains grains;
  for (int i = 0; i < 10; ++i)
    for (int j = 0; j < 12; ++j)
      for (int k = 0; k < 2; ++k) {
        const double x = i + 0.5, y = j + 0.5;
        grains.add({x, y, k + 0.5}, {-omega * (y - 6.0), omega * (x - 5.0), 0}, {0, 0, omega},
                   1.0, 1.0, (i + j + k) % 2);
      }
  const FieldSample& f = s.sample(grains);
  for (int j = 0; j < g.ny; ++j)
    for (int i = 0; i < g.nx; ++i) {
      EXPECT_NEAR(f.at(Field::wz, i, j), omega, 1e-15) << i << ", " << j;
      EXPECT_NEAR(f.at(Field::shear_rate, i, j), 0.0, 1e-12) << i << ", " << j;
    }
  EXPECT_STREQ(field_unit(Field::wz), "sqrt(g/d_p)");
  EXPECT_EQ(field_name(Field::wz), "wz");
}

TEST(Spin, MassWeightedAndNaNWhenEmpty) {
  // One bin: a grain of diameter 2 (mass 8 m) spinning at +1 about z and one of
  // diameter 1 (m) at -1, with spins about x and y that w_z must ignore:
  // w_z = (8 - 1) / 9. The other bin is empty: NaN.
  const BinGrid g = grid(0, 4, 0, 2, 2, 1);
  FieldSampler s(g, kTwo, 2.0);
  Grains grains;
  grains.add({1.0, 1.0, 1.0}, {0, 0, 0}, {3.0, -2.0, 1.0}, 2.0, 1.0, 0);
  grains.add({1.5, 0.5, 0.5}, {0, 0, 0}, {-5.0, 7.0, -1.0}, 1.0, 1.0, 1);
  const FieldSample& f = s.sample(grains);
  EXPECT_DOUBLE_EQ(f.at(Field::wz, 0, 0), 7.0 / 9.0);
  EXPECT_TRUE(std::isnan(f.at(Field::wz, 1, 0)));
}

TEST(ShearRate, KnownFieldsOnArrays) {
  const BinGrid g = grid(0, 12, 0, 16, 6, 8);
  std::vector<double> ux(g.size()), uy(g.size()), out(g.size());
  const auto fill = [&](auto fx, auto fy) {
    for (int j = 0; j < g.ny; ++j)
      for (int i = 0; i < g.nx; ++i) {
        ux[g.index(i, j)] = fx(g.x_centre(i), g.y_centre(j));
        uy[g.index(i, j)] = fy(g.x_centre(i), g.y_centre(j));
      }
  };
  // Rigid rotation: no shear. Pure extension u = (E x, -E y): gamma = 2 E.
  fill([](double, double y) { return -0.3 * y; }, [](double x, double) { return 0.3 * x; });
  shear_rate(g, ux, uy, out);
  for (double v : out) EXPECT_NEAR(v, 0.0, 1e-14);
  fill([](double x, double) { return 0.2 * x; }, [](double, double y) { return -0.2 * y; });
  shear_rate(g, ux, uy, out);
  for (double v : out) EXPECT_NEAR(v, 0.4, 1e-13);

  // Periodic in y, u_x = sin(k y), k = 2 pi / L: the central difference across
  // the periodic face is the same as inside, cos(k y) sin(k dy) / dy exactly.
  BinGrid p = g;
  p.periodic_y = true;
  const double k = 2 * kPi / 16.0, dy = p.dy();
  fill([k](double, double y) { return std::sin(k * y); }, [](double, double) { return 0.0; });
  shear_rate(p, ux, uy, out);
  for (int j = 0; j < p.ny; ++j)
    for (int i = 0; i < p.nx; ++i)
      EXPECT_NEAR(out[p.index(i, j)], std::abs(std::cos(k * p.y_centre(j))) * std::sin(k * dy) / dy,
                  1e-14);

  // An empty neighbour (NaN) makes its neighbours' shear rate NaN, not others'.
  fill([](double, double y) { return y; }, [](double, double) { return 0.0; });
  ux[g.index(2, 3)] = std::numeric_limits<double>::quiet_NaN();
  shear_rate(g, ux, uy, out);
  EXPECT_TRUE(std::isnan(out[g.index(2, 3)]));
  EXPECT_TRUE(std::isnan(out[g.index(2, 4)]));
  EXPECT_TRUE(std::isnan(out[g.index(1, 3)]));
  EXPECT_NEAR(out[g.index(4, 4)], 1.0, 1e-14);
}

TEST(Temperature, GaussianFluctuations) {
  // With N equal masses per bin, 3 T_x = (1/N) sum (v - v_bar)^2 and
  // N (3 T_x) / sigma^2 ~ chi^2_{N-1}: mean (N-1)/N sigma^2 / 3, standard
  // deviation sqrt(2 (N-1)) / N sigma^2 / 3. Five standard deviations: a
  // false failure would need a 6e-7 event (and the seed is fixed).
  const int N = 4000;
  const double sigma = 0.3, U = 1.7;
  const BinGrid g = grid(0, 4, 0, 4, 2, 2);
  FieldSampler s(g, kTwo, 2.0);
  std::mt19937_64 rng(12345);
  const FieldSample& f = s.sample(gaussian_grains(g, N, U, sigma, rng));
  const double expect = (N - 1.0) / N * sigma * sigma / 3.0;
  const double sd = std::sqrt(2.0 * (N - 1.0)) / N * sigma * sigma / 3.0;
  for (std::size_t b = 0; b < g.size(); ++b) {
    EXPECT_NEAR(f[Field::Tx][b], expect, 5 * sd);
    EXPECT_NEAR(f[Field::Ty][b], expect, 5 * sd);
    EXPECT_NEAR(f[Field::Tz][b], expect, 5 * sd);
    // T = 3 sigma^2 / 3 within sqrt(3) sd (sum of three independent parts).
    EXPECT_NEAR(f[Field::T][b], 3 * expect, 5 * std::sqrt(3.0) * sd);
    // u_x = U within 5 sigma / sqrt(N).
    EXPECT_NEAR(f[Field::ux][b], U, 5 * sigma / std::sqrt(N));
  }
}

}  // namespace
}  // namespace granflow::measure
