// Free-surface angle (granflow/measure/free_surface.hpp, paper sec. 3.1)
// against known answers: solids-fraction fields synthesised with the exact
// area fraction below a known surface (a heap at 12 and 30 deg, asymmetric,
// flat, with noise), least-squares lines of known coefficients and known
// scatter. The escapes (sec. 3.1.2) are tests/test_escapes.cpp's.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <functional>
#include <limits>
#include <numbers>
#include <numeric>
#include <random>
#include <stdexcept>
#include <vector>

#include "granflow/channel_geometry.hpp"
#include "granflow/measure/fields.hpp"
#include "granflow/measure/free_surface.hpp"
#include "granflow/measure/stair_model.hpp"
#include "granflow/world.hpp"

namespace granflow::measure {
namespace {

constexpr double kPi = std::numbers::pi;
constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();
double deg(double rad) { return rad * 180.0 / kPi; }
double rad(double deg) { return deg * kPi / 180.0; }

// The worst binning error of one column's height (header of free_surface()).
double height_bound(double dy) { return (1.5 - std::sqrt(2.0)) * dy; }

BinGrid grid(double x0, double x1, double y0, double y1, int nx, int ny) {
  BinGrid g;
  g.x0 = x0, g.x1 = x1, g.y0 = y0, g.y1 = y1, g.nx = nx, g.ny = ny;
  g.periodic_y = true;
  return g;
}

// The paper's channel: 2W x H = 50 x 60 in bins of 2 x 2.
BinGrid paper_grid() { return grid(0, 50, 0, 60, 25, 30); }

// A heap with its apex at x = W: h(x) = h0 - tan(theta_l) (W - x) left of W,
// h0 - tan(theta_r) (x - W) right of it.
struct Heap {
  double W = 25.0, h0 = 50.0, theta_left = 12.0, theta_right = 12.0;  // [deg]
  double operator()(double x) const {
    return x < W ? h0 - std::tan(rad(theta_left)) * (W - x)
                 : h0 - std::tan(rad(theta_right)) * (x - W);
  }
};

// Exact fraction of the rectangle [xa, xb] x [ya, yb] below y = h(x), for h
// linear between the breakpoints `kinks`: the integrand clamp(h - ya, 0, dy)
// is linear between the kinks and the points where h meets ya or yb, so the
// trapezoid rule on those pieces is exact.
double area_fraction_below(const std::function<double(double)>& h, std::vector<double> kinks,
                           double xa, double xb, double ya, double yb) {
  std::vector<double> pts{xa, xb};
  for (double k : kinks)
    if (k > xa && k < xb) pts.push_back(k);
  std::sort(pts.begin(), pts.end());
  std::vector<double> all = pts;
  for (std::size_t p = 0; p + 1 < pts.size(); ++p) {
    const double a = pts[p], b = pts[p + 1], ha = h(a), hb = h(b);
    for (double level : {ya, yb}) {
      if ((ha - level) * (hb - level) < 0.0) all.push_back(a + (level - ha) / (hb - ha) * (b - a));
    }
  }
  std::sort(all.begin(), all.end());
  auto f = [&](double x) { return std::clamp(h(x) - ya, 0.0, yb - ya); };
  double s = 0.0;
  for (std::size_t p = 0; p + 1 < all.size(); ++p)
    s += 0.5 * (all[p + 1] - all[p]) * (f(all[p]) + f(all[p + 1]));
  return s / ((xb - xa) * (yb - ya));
}

// Bed of fraction phi_b below the heap, empty above, except the feed-stream
// columns (|x - W| < 5, the stream of d_E = 10), which hold a dilute stream of
// fraction stream_phi above the heap.
std::vector<double> heap_field(const BinGrid& g, const Heap& heap, double phi_b,
                               double stream_phi = 0.1) {
  std::vector<double> phi(g.size());
  for (int j = 0; j < g.ny; ++j) {
    for (int i = 0; i < g.nx; ++i) {
      const double f = area_fraction_below(heap, {heap.W}, g.x_edge(i), g.x_edge(i + 1),
                                           g.y_edge(j), g.y_edge(j + 1));
      double v = phi_b * f;
      if (std::abs(g.x_centre(i) - heap.W) < 5.0) v += stream_phi * (1.0 - f);
      phi[g.index(i, j)] = v;
    }
  }
  return phi;
}

// The largest |theta - theta_true| [deg] that a height error of at most
// `bound` per column allows: the slope moves by at most
// bound sum |x - xbar| / sum (x - xbar)^2.
double theta_bound(const std::vector<double>& xs, double slope, double bound) {
  const double xbar = std::accumulate(xs.begin(), xs.end(), 0.0) / static_cast<double>(xs.size());
  double sabs = 0.0, sxx = 0.0;
  for (double x : xs) sabs += std::abs(x - xbar), sxx += (x - xbar) * (x - xbar);
  const double ds = bound * sabs / sxx;
  return deg(
      std::max(std::atan(slope + ds) - std::atan(slope), std::atan(slope) - std::atan(slope - ds)));
}

// The largest error of the fitted height at x_ref that a height error of at
// most `bound` per column allows: the intercept is sum_k w_k h_k with
// w_k = 1/n + (x_ref - xbar)(x_k - xbar) / Sxx.
double intercept_bound(const std::vector<double>& xs, double x_ref, double bound) {
  const double n = static_cast<double>(xs.size());
  const double xbar = std::accumulate(xs.begin(), xs.end(), 0.0) / n;
  double sxx = 0.0;
  for (double x : xs) sxx += (x - xbar) * (x - xbar);
  double s = 0.0;
  for (double x : xs) s += std::abs(1.0 / n + (x_ref - xbar) * (x - xbar) / sxx);
  return bound * s;
}

std::vector<double> xs_of(const FreeSurface& s, ColumnRole role) {
  std::vector<double> xs;
  for (const auto& c : s.columns)
    if (c.role == role && c.found == SurfaceFound::found) xs.push_back(c.x);
  return xs;
}

// Checks every fitted column's height against the heap and theta against
// the bound derived from the bin size.
void expect_recovers(const BinGrid& g, const Heap& heap, const FreeSurface& s) {
  const double eh = height_bound(g.dy()) * (1.0 + 1e-9);
  int fitted = 0;
  for (const auto& c : s.columns) {
    if (c.role != ColumnRole::left && c.role != ColumnRole::right) continue;
    ASSERT_EQ(c.found, SurfaceFound::found) << "x = " << c.x;
    EXPECT_LE(std::abs(c.height - heap(c.x)), eh) << "x = " << c.x;
    ++fitted;
  }
  EXPECT_EQ(static_cast<std::size_t>(fitted), s.left.n + s.right.n);
  const double tl = std::tan(rad(heap.theta_left)), tr = std::tan(rad(heap.theta_right));
  const double bl = theta_bound(xs_of(s, ColumnRole::left), tl, eh);
  const double br = theta_bound(xs_of(s, ColumnRole::right), tr, eh);
  EXPECT_NEAR(s.theta_left_deg, heap.theta_left, bl);
  EXPECT_NEAR(s.theta_right_deg, heap.theta_right, br);
  // The lines, extrapolated, meet at the apex.
  EXPECT_NEAR(s.left.intercept, heap.h0, intercept_bound(xs_of(s, ColumnRole::left), heap.W, eh));
  EXPECT_NEAR(s.right.intercept, heap.h0, intercept_bound(xs_of(s, ColumnRole::right), heap.W, eh));
}

// --- Least-squares line ----------------------------------------------------

TEST(FitLine, ExactLineAndHandComputedErrors) {
  const std::vector<double> x{1, 2, 3, 4, 5};
  std::vector<double> y;
  for (double v : x) y.push_back(3.0 - 0.5 * v);
  const LineFit f = fit_line(x, y, 2.0);
  EXPECT_EQ(f.n, 5u);
  EXPECT_NEAR(f.slope, -0.5, 1e-14);
  EXPECT_NEAR(f.intercept, 2.0, 1e-14);  // h(2)
  EXPECT_NEAR(f.at(10.0), -2.0, 1e-13);
  EXPECT_NEAR(f.rss, 0.0, 1e-26);
  EXPECT_NEAR(f.se_slope, 0.0, 1e-13);

  // y = 0, 1, 1, 3 at x = 0..3: xbar 1.5, ybar 1.25, Sxx 5, Sxy 4.5, slope
  // 0.9; residuals 0.1, 0.2, -0.7, 0.4, rss 0.7; s^2 = 0.35;
  // se_slope = sqrt(0.35 / 5); at x_ref = 0: intercept -0.1,
  // se = sqrt(0.35 (1/4 + 2.25 / 5)).
  const std::vector<double> x2{0, 1, 2, 3}, y2{0, 1, 1, 3};
  const LineFit g = fit_line(x2, y2);
  EXPECT_NEAR(g.slope, 0.9, 1e-14);
  EXPECT_NEAR(g.intercept, -0.1, 1e-14);
  EXPECT_NEAR(g.rss, 0.7, 1e-14);
  EXPECT_NEAR(g.se_slope, std::sqrt(0.35 / 5.0), 1e-14);
  EXPECT_NEAR(g.se_intercept, std::sqrt(0.35 * (0.25 + 2.25 / 5.0)), 1e-14);
}

TEST(FitLine, TooFewPoints) {
  const std::vector<double> one{1.0}, two_x{1.0, 2.0}, two_y{1.0, 3.0}, same{2.0, 2.0, 2.0},
      three{1.0, 2.0, 3.0};
  EXPECT_TRUE(std::isnan(fit_line({}, {}).slope));
  EXPECT_TRUE(std::isnan(fit_line(one, one).slope));
  const LineFit two = fit_line(two_x, two_y);
  EXPECT_NEAR(two.slope, 2.0, 1e-15);
  EXPECT_TRUE(std::isnan(two.se_slope));
  EXPECT_TRUE(std::isnan(fit_line(same, three).slope));  // all x equal
  EXPECT_THROW(fit_line(one, two_x), std::invalid_argument);
}

// Over many noisy copies of a line the slopes scatter by sigma / sqrt(Sxx)
// and the mean of se_slope^2 is sigma^2 / Sxx.
TEST(FitLine, StandardErrorMatchesScatter) {
  std::mt19937_64 rng(12);
  std::normal_distribution<double> noise(0.0, 0.3);
  const std::vector<double> x{3, 5, 7, 9, 11, 13, 15, 17, 19};
  const double sxx = 240.0;
  const int trials = 4000;
  double sum = 0.0, sum2 = 0.0, se2 = 0.0;
  std::vector<double> y(x.size());
  for (int t = 0; t < trials; ++t) {
    for (std::size_t k = 0; k < x.size(); ++k) y[k] = 40.0 + 0.2 * x[k] + noise(rng);
    const LineFit f = fit_line(x, y, 25.0);
    sum += f.slope, sum2 += f.slope * f.slope, se2 += f.se_slope * f.se_slope;
  }
  const double mean = sum / trials, var = sum2 / trials - mean * mean;
  const double expected = 0.09 / sxx;  // sigma^2 / Sxx
  EXPECT_NEAR(mean, 0.2, 5.0 * std::sqrt(expected / trials));
  EXPECT_NEAR(var / expected, 1.0, 0.12);  // relative sd of a variance: sqrt(2 / 4000) = 2.2%
  EXPECT_NEAR(se2 / trials / expected, 1.0, 0.06);
}

// --- Free surface ----------------------------------------------------------

TEST(FreeSurface, ColumnRolesOfThePaperChannel) {
  const BinGrid g = paper_grid();
  const FreeSurface s = free_surface(g, heap_field(g, Heap{}, 0.6));
  ASSERT_EQ(s.columns.size(), 25u);
  // Centres 1, 3, ..., 49: wall margin 2 drops x = 1 and 49; the stream
  // half-width 6 drops 21..29; left 3..19, right 31..47.
  for (const auto& c : s.columns) {
    ColumnRole want = ColumnRole::wall;
    if (c.x >= 3 && c.x <= 19) want = ColumnRole::left;
    if (c.x >= 31 && c.x <= 47) want = ColumnRole::right;
    if (c.x > 19 && c.x < 31) want = ColumnRole::stream;
    EXPECT_EQ(c.role, want) << "x = " << c.x;
  }
  EXPECT_EQ(s.left.n, 9u);
  EXPECT_EQ(s.right.n, 9u);
  EXPECT_DOUBLE_EQ(s.left.x_ref, 25.0);
  EXPECT_DOUBLE_EQ(s.threshold, 0.3);
}

TEST(FreeSurface, HeapAt12And30Degrees) {
  const BinGrid g = paper_grid();
  for (double theta : {12.0, 30.0}) {
    SCOPED_TRACE(theta);
    const Heap heap{25.0, 50.0, theta, theta};
    const FreeSurface s = free_surface(g, heap_field(g, heap, 0.6));
    expect_recovers(g, heap, s);
    EXPECT_TRUE(std::isfinite(s.se_theta_left_deg));
    EXPECT_TRUE(std::isfinite(s.se_theta_right_deg));
  }
}

// Various apex heights move the cut through every phase of the bins.
TEST(FreeSurface, HeapAtManyHeightsAndAFinerGrid) {
  for (const BinGrid& g : {paper_grid(), grid(0, 50, 0, 60, 50, 60)}) {
    for (double h0 = 44.0; h0 < 48.0; h0 += 0.37) {
      SCOPED_TRACE(h0);
      const Heap heap{25.0, h0, 12.0, 12.0};
      expect_recovers(g, heap, free_surface(g, heap_field(g, heap, 0.6)));
    }
  }
}

TEST(FreeSurface, AsymmetricSides) {
  const BinGrid g = paper_grid();
  const Heap heap{25.0, 52.0, 12.0, 30.0};
  const FreeSurface s = free_surface(g, heap_field(g, heap, 0.6));
  expect_recovers(g, heap, s);
  EXPECT_GT(s.theta_right_deg - s.theta_left_deg, 15.0);
  // A surface that falls towards the stream (a crater) gives negative angles.
  const Heap crater{25.0, 30.0, -12.0, -20.0};
  const FreeSurface c = free_surface(g, heap_field(g, crater, 0.6, 0.0));
  expect_recovers(g, crater, c);
  EXPECT_LT(c.theta_left_deg, 0.0);
}

TEST(FreeSurface, FlatSurfaceGivesZero) {
  const BinGrid g = paper_grid();
  for (double h : {40.0, 41.3, 43.0}) {
    const Heap flat{25.0, h, 0.0, 0.0};
    const FreeSurface s = free_surface(g, heap_field(g, flat, 0.6));
    EXPECT_NEAR(s.theta_left_deg, 0.0, 1e-12);
    EXPECT_NEAR(s.theta_right_deg, 0.0, 1e-12);
    EXPECT_NEAR(s.left.rss, 0.0, 1e-20);
    for (const auto& c : s.columns)
      if (c.role == ColumnRole::left || c.role == ColumnRole::right) {
        EXPECT_NEAR(c.height, h, height_bound(g.dy()));
      }
  }
}

// Gaussian noise on every bin: each estimate stays within the binning bound
// plus a few of its own standard errors, and the mean over many copies
// within the binning bound plus its own sampling error.
TEST(FreeSurface, NoisyField) {
  const BinGrid g = paper_grid();
  const Heap heap{25.0, 50.0, 12.0, 12.0};
  const std::vector<double> clean = heap_field(g, heap, 0.6);
  const FreeSurface s0 = free_surface(g, clean);
  const double bl =
      theta_bound(xs_of(s0, ColumnRole::left), std::tan(rad(12.0)), height_bound(g.dy()));
  std::mt19937_64 rng(7);
  std::normal_distribution<double> noise(0.0, 0.03);
  const int trials = 300;
  std::vector<double> thetas;
  for (int t = 0; t < trials; ++t) {
    std::vector<double> phi = clean;
    for (double& v : phi) v += noise(rng);
    const FreeSurface s = free_surface(g, phi);
    ASSERT_EQ(s.left.n, 9u);
    EXPECT_LE(std::abs(s.theta_left_deg - 12.0), bl + 5.0 * s.se_theta_left_deg);
    EXPECT_LE(std::abs(s.theta_right_deg - 12.0), bl + 5.0 * s.se_theta_right_deg);
    thetas.push_back(s.theta_left_deg);
  }
  const double mean = std::accumulate(thetas.begin(), thetas.end(), 0.0) / trials;
  double var = 0.0;
  for (double v : thetas) var += (v - mean) * (v - mean);
  var /= trials - 1;
  EXPECT_NEAR(mean, 12.0, bl + 4.0 * std::sqrt(var / trials));
}

// The scan starts above y_min and takes the first drop from below: a thin
// layer on the plate, a gap inside the stream column and dense material near
// the top of the grid (the feed stream's periodic image, a cluster in the
// ballistic layer) change nothing.
TEST(FreeSurface, ScansFromTheBulkUp) {
  const BinGrid g = paper_grid();
  const Heap heap{25.0, 50.0, 12.0, 12.0};
  std::vector<double> phi = heap_field(g, heap, 0.6);
  const FreeSurface ref = free_surface(g, phi);
  for (int i = 0; i < g.nx; ++i) {
    phi[g.index(i, 0)] = 0.1;         // the bins on the plate, below y_min = 2
    phi[g.index(i, g.ny - 1)] = 0.6;  // dense at the top
  }
  phi[g.index(3, g.ny - 3)] = 0.55;  // a cluster above the surface at x = 7
  const FreeSurface s = free_surface(g, phi);
  for (std::size_t i = 0; i < s.columns.size(); ++i)
    EXPECT_EQ(s.columns[i].height, ref.columns[i].height) << i;
  EXPECT_EQ(s.theta_left_deg, ref.theta_left_deg);

  // With y_min = 0 the layer on the plate is where the bed "ends".
  FreeSurfaceOptions low;
  low.y_min = 0.0;
  const FreeSurface s_low = free_surface(g, phi, low);
  for (const auto& c : s_low.columns) EXPECT_EQ(c.found, SurfaceFound::no_bed);
  EXPECT_TRUE(std::isnan(s_low.theta_left_deg));
}

TEST(FreeSurface, ColumnsWithoutASurface) {
  const BinGrid g = paper_grid();
  std::vector<double> phi = heap_field(g, Heap{}, 0.6);
  for (int j = 0; j < g.ny; ++j) {
    phi[g.index(2, j)] = 0.6;  // x = 5: full to the top
    phi[g.index(4, j)] = 0.0;  // x = 9: empty
  }
  phi[g.index(6, 5)] = kNaN;  // x = 13: a NaN inside the bed
  const FreeSurface s = free_surface(g, phi);
  EXPECT_EQ(s.columns[2].found, SurfaceFound::no_drop);
  EXPECT_EQ(s.columns[4].found, SurfaceFound::no_bed);
  EXPECT_EQ(s.columns[6].found, SurfaceFound::nonfinite);
  for (int i : {2, 4, 6}) EXPECT_TRUE(std::isnan(s.columns[static_cast<std::size_t>(i)].height));
  EXPECT_EQ(s.left.n, 6u);  // 9 minus the three
  EXPECT_EQ(s.right.n, 9u);
  EXPECT_NEAR(s.theta_left_deg, 12.0, 2.0);

  // Below 2 fitted columns on a side: no angle.
  std::vector<double> empty(g.size(), 0.0);
  const FreeSurface e = free_surface(g, empty);
  EXPECT_EQ(e.left.n, 0u);
  EXPECT_TRUE(std::isnan(e.theta_left_deg));
  EXPECT_TRUE(std::isnan(e.se_theta_right_deg));
}

TEST(FreeSurface, FromSampleAndAverage) {
  const BinGrid g = paper_grid();
  const Heap heap{25.0, 50.0, 12.0, 12.0};
  const std::vector<double> phi = heap_field(g, heap, 0.6);
  FieldSample sample;
  sample.grid = g;
  for (auto& v : sample.values) v.assign(g.size(), 0.0);
  sample.values[static_cast<std::size_t>(Field::solids_fraction)] = phi;
  FieldAverager avg(g);
  avg.add(sample);
  avg.add(sample);
  const FreeSurface a = free_surface(g, phi);
  const FreeSurface b = free_surface(sample);
  const FreeSurface c = free_surface(avg.average());
  EXPECT_EQ(a.theta_left_deg, b.theta_left_deg);
  EXPECT_NEAR(a.theta_left_deg, c.theta_left_deg, 1e-12);
  EXPECT_NEAR(a.theta_right_deg, c.theta_right_deg, 1e-12);
}

// --- Obstacles: the inserts' room counted as bed ---------------------------

// The disk's chord clipped to [y0, y1], integrated over [x0, x1] by the
// midpoint rule on n points: an independent, approximate reference.
double disk_area_midpoint(const Disk& d, double x0, double x1, double y0, double y1, int n) {
  double s = 0.0;
  const double dx = (x1 - x0) / n;
  for (int k = 0; k < n; ++k) {
    const double u = x0 + (k + 0.5) * dx - d.x;
    if (std::abs(u) >= d.radius) continue;
    const double c = std::sqrt(d.radius * d.radius - u * u);
    s += std::max(0.0, std::min(y1, d.y + c) - std::max(y0, d.y - c)) * dx;
  }
  return s;
}

TEST(DiskAreaInRect, KnownAreas) {
  const Disk d{12.3, 31.7, 7.5};
  const double full = kPi * 7.5 * 7.5;
  // Rectangles tiling a region around the disk, off its centre, sum to it.
  double sum = 0.0;
  for (double x = 2.0; x < 24.0; x += 2.0)
    for (double y = 20.0; y < 44.0; y += 2.0) sum += disk_area_in_rect(d, x, x + 2.0, y, y + 2.0);
  EXPECT_NEAR(sum, full, 1e-11 * full);
  // A quadrant, a half, a rectangle inside, one outside, empty ones.
  EXPECT_NEAR(disk_area_in_rect(d, d.x, d.x + 9, d.y, d.y + 9), full / 4, 1e-12 * full);
  EXPECT_NEAR(disk_area_in_rect(d, d.x - 8, d.x + 8, d.y - 3, d.y + 9) +
                  disk_area_in_rect(d, d.x - 8, d.x + 8, d.y - 9, d.y - 3),
              full, 1e-12 * full);
  EXPECT_NEAR(disk_area_in_rect(d, d.x - 1, d.x + 2, d.y - 3, d.y + 1), 12.0, 1e-12);
  EXPECT_EQ(disk_area_in_rect(d, d.x + 8, d.x + 10, d.y, d.y + 1), 0.0);
  EXPECT_EQ(disk_area_in_rect(d, d.x + 5.4, d.x + 8, d.y + 5.4, d.y + 8), 0.0);  // the corner
  EXPECT_EQ(disk_area_in_rect(d, 3, 3, 0, 50), 0.0);
  EXPECT_EQ(disk_area_in_rect(Disk{0, 0, 0}, -1, 1, -1, 1), 0.0);
  // A slab across the whole disk: the channel's own slab formula.
  for (double y0 : {20.0, 25.1, 31.7, 36.0}) {
    EXPECT_NEAR(disk_area_in_rect(d, 0, 50, y0, y0 + 3.3),
                disk_area_in_slab(7.5, d.y, y0, y0 + 3.3), 1e-12 * full)
        << y0;
  }
}

TEST(DiskAreaInRect, RandomRectanglesAgainstTheMidpointRule) {
  const Disk d{25.0, 45.0, 7.5};
  std::mt19937_64 rng(11);
  std::uniform_real_distribution<double> pos(15.0, 55.0), len(0.1, 12.0);
  for (int k = 0; k < 300; ++k) {
    const double x0 = pos(rng) - 20.0, y0 = pos(rng) + 0.0, x1 = x0 + len(rng), y1 = y0 + len(rng);
    // The midpoint rule's error on n points of width h: the integrand is
    // Lipschitz with a kink where the chord meets y0 or y1 (O(h^2) each), but
    // near the disk's ends the chord grows as 2 sqrt(2 r s), so the cell
    // holding an end can be off by up to its integral over the cell,
    // (4/3) sqrt(2 r) h^1.5, at each of the two ends.
    const int n = 20000;
    const double h = (x1 - x0) / n;
    const double bound = 2.0 * (4.0 / 3.0) * std::sqrt(2.0 * d.radius) * std::pow(h, 1.5) + 1e-6;
    EXPECT_NEAR(disk_area_in_rect(d, x0, x1, y0, y1), disk_area_midpoint(d, x0, x1, y0, y1, n),
                bound)
        << x0 << " " << x1 << " " << y0 << " " << y1;
  }
}

// A bed of fraction phi_b below the heap, with grains only outside the disks.
std::vector<double> heap_field_around(const BinGrid& g, const Heap& heap, double phi_b,
                                      const std::vector<Disk>& disks) {
  std::vector<double> phi = heap_field(g, heap, phi_b, 0.0);
  for (int j = 0; j < g.ny; ++j)
    for (int i = 0; i < g.nx; ++i)
      for (const Disk& d : disks) {
        // The disks lie wholly below the surface (asserted by the callers).
        const double a =
            disk_area_in_rect(d, g.x_edge(i), g.x_edge(i + 1), g.y_edge(j), g.y_edge(j + 1));
        phi[g.index(i, j)] -= phi_b * a / (g.dx() * g.dy());
      }
  return phi;
}

// Two inserts buried in the bed (the two-insert channel at L = 15 and 30):
// without them as obstacles the columns through them end at their bottom;
// with them, every column finds the heap within the binning bound.
TEST(FreeSurface, BuriedInsertsAreNotTheSurface) {
  const BinGrid g = paper_grid();
  const Heap heap{25.0, 50.0, 12.0, 12.0};
  for (double L : {15.0, 30.0}) {
    SCOPED_TRACE(L);
    const std::vector<Disk> disks{{12.5, L, 7.5}, {37.5, L, 7.5}};
    for (const Disk& d : disks) ASSERT_LT(d.y + d.radius, heap(d.x - d.radius));
    const std::vector<double> phi = heap_field_around(g, heap, 0.6, disks);

    const FreeSurface blind = free_surface(g, phi);
    int ended_at_insert = 0;
    for (const auto& c : blind.columns)
      if (c.found == SurfaceFound::found && c.height < L) ++ended_at_insert;
    EXPECT_GE(ended_at_insert, 6);  // x = 7 .. 17 and the mirror at least
    EXPECT_GT(std::abs(blind.theta_left_deg - 12.0), 10.0);

    FreeSurfaceOptions o;
    o.obstacles = disks;
    expect_recovers(g, heap, free_surface(g, phi, o));
  }
}

// An insert standing out of a flat bed (L = 45, its top at 52.5 above a bed
// at 44.3): the columns through it read its top, the others the bed.
TEST(FreeSurface, AnInsertOutOfTheBedIsReadAsItsTop) {
  const BinGrid g = paper_grid();
  const double bed = 44.3;
  const Disk d{12.5, 45.0, 7.5};
  const Heap flat{25.0, bed, 0.0, 0.0};
  std::vector<double> phi = heap_field(g, flat, 0.6, 0.0);
  for (int j = 0; j < g.ny; ++j)
    for (int i = 0; i < g.nx; ++i) {
      // Grains below the bed's surface, outside the disk.
      const double y1 = std::min(g.y_edge(j + 1), bed);
      if (y1 > g.y_edge(j))
        phi[g.index(i, j)] -= 0.6 *
                              disk_area_in_rect(d, g.x_edge(i), g.x_edge(i + 1), g.y_edge(j), y1) /
                              (g.dx() * g.dy());
    }
  FreeSurfaceOptions o;
  o.obstacles = {d};
  auto top = [&](double x) {
    return d.y + std::sqrt(std::max(d.radius * d.radius - (x - d.x) * (x - d.x), 0.0));
  };
  auto expect_tops = [&](const FreeSurface& s) {
    for (const auto& c : s.columns) {
      if (c.role == ColumnRole::wall) continue;
      SCOPED_TRACE(c.x);
      ASSERT_EQ(c.found, SurfaceFound::found);
      const double x0 = c.x - 1.0, x1 = c.x + 1.0;
      if (x1 <= d.x - d.radius || x0 >= d.x + d.radius) {
        EXPECT_NEAR(c.height, bed, height_bound(g.dy()));
      } else if (x0 >= d.x - 6.0 && x1 <= d.x + 6.0) {
        // Well inside the disk's span its top is above the bed; the arc over
        // the column departs from its value at the centre by at most `arc`.
        const double arc = std::max(top(c.x) - top(x0), top(c.x) - top(x1));
        EXPECT_NEAR(c.height, top(c.x), height_bound(g.dy()) + arc);
      }
    }
  };
  expect_tops(free_surface(g, phi, o));
  // Without the obstacle those columns end where the disk starts, in the bed.
  const FreeSurface blind = free_surface(g, phi);
  EXPECT_LT(blind.columns[6].height, d.y);  // x = 13

  // A cavity under the insert (the flowing bed parts from its underside):
  // the bins whose centres lie in the 3 d_p below the disk, across its
  // middle, hold no grains. The drop there has the insert above it, so the
  // columns still read the insert's top.
  for (int j = 0; j < g.ny; ++j)
    for (int i = 0; i < g.nx; ++i) {
      const double x = g.x_centre(i), y = g.y_centre(j);
      if (std::abs(x - d.x) < 4.0 && y < top(x) - 2.0 * (top(x) - d.y) && y > d.y - d.radius - 3.0)
        phi[g.index(i, j)] = 0.0;
    }
  EXPECT_EQ(phi[g.index(6, 18)], 0.0);  // x = 13, y = 37: in the cavity
  expect_tops(free_surface(g, phi, o));
}

TEST(FreeSurface, OptionsForTheChannelAndValidation) {
  ChannelSpec ch;
  ch.width = 40.0;
  ch.slot_width = 8.0;
  const FreeSurfaceOptions o = FreeSurfaceOptions::for_channel(ch);
  EXPECT_EQ(o.wall_left, 0.0);
  EXPECT_EQ(o.wall_right, 40.0);
  EXPECT_EQ(o.stream_centre, 20.0);
  EXPECT_EQ(o.stream_half_width, 5.0);
  EXPECT_TRUE(o.obstacles.empty());
  ch.inserts = {Insert{10.0, 15.0, 15.0}, Insert{30.0, 15.0, 12.0}};
  const FreeSurfaceOptions oi = FreeSurfaceOptions::for_channel(ch);
  ASSERT_EQ(oi.obstacles.size(), 2u);
  EXPECT_EQ(oi.obstacles[1].x, 30.0);
  EXPECT_EQ(oi.obstacles[1].y, 15.0);
  EXPECT_EQ(oi.obstacles[1].radius, 6.0);

  const BinGrid g = paper_grid();
  const std::vector<double> phi(g.size(), 0.6);
  EXPECT_THROW(free_surface(g, std::vector<double>(3, 0.0)), std::invalid_argument);
  auto bad = [&](auto change) {
    FreeSurfaceOptions b;
    change(b);
    EXPECT_THROW(free_surface(g, phi, b), std::invalid_argument);
  };
  bad([](FreeSurfaceOptions& b) { b.threshold = 0.0; });
  bad([](FreeSurfaceOptions& b) { b.stream_centre = 60.0; });
  bad([](FreeSurfaceOptions& b) { b.stream_half_width = -1.0; });
  bad([](FreeSurfaceOptions& b) { b.wall_margin = -1.0; });
  bad([](FreeSurfaceOptions& b) { b.y_min = kNaN; });
  bad([](FreeSurfaceOptions& b) { b.obstacles = {{25.0, 20.0, 0.0}}; });
  bad([](FreeSurfaceOptions& b) { b.obstacles = {{kNaN, 20.0, 5.0}}; });
  BinGrid broken = g;
  broken.nx = 0;
  EXPECT_THROW(free_surface(broken, phi), std::invalid_argument);
}

}  // namespace
}  // namespace granflow::measure
