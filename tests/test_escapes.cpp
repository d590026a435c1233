// The escapes from the feed stream (granflow/measure/free_surface.hpp,
// EscapeTracker): exactly the grains that leave the stream above the free
// surface, each once, whatever order the grains are in; the empirical CDF of
// their speeds and the share above the paper's critical speeds.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <limits>
#include <numeric>
#include <random>
#include <stdexcept>
#include <vector>

#include "granflow/measure/free_surface.hpp"
#include "granflow/measure/stair_model.hpp"
#include "granflow/world.hpp"

namespace granflow::measure {
namespace {

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

// Adds a grain of density 1 (species 0 large d = 1, species 1 small d = 1/2).
std::size_t put(Grains& g, double x, double y, int species, double vx = 0.0) {
  return g.add({x, y, 10.0}, {vx, 0.0, 0.0}, {0, 0, 0}, species == 0 ? 1.0 : 0.5, 1.0, species);
}

// Moves grain `id` to x with velocity vx (by id: the index may have changed).
void move(Grains& g, std::int64_t id, double x, double vx) {
  const auto i = static_cast<std::size_t>(g.index_of_id[static_cast<std::size_t>(id)]);
  g.x[i] = x;
  g.vx[i] = vx;
}

// Reverses the grains' order (as a locality sort would shuffle them).
void reverse(Grains& g) {
  std::vector<std::int32_t> order(g.size());
  std::iota(order.rbegin(), order.rend(), 0);
  g.permute(order);
}

TEST(EscapeTracker, RecordsExactlyTheGrainsLeavingAboveTheSurface) {
  // Stream 20 < x < 30 (W = 25, w = 10); surface at y = 20 on both sides.
  EscapeOptions o;
  o.surface_left = o.surface_right = 20.0;
  EscapeTracker tr(o);
  EXPECT_EQ(tr.left_edge(), 20.0);
  EXPECT_EQ(tr.right_edge(), 30.0);
  Grains g;
  put(g, 20.5, 30, 0);                // 0: leaves left, large
  put(g, 20.2, 35, 1);                // 1: leaves left, small
  put(g, 29.5, 25, 1);                // 2: leaves right, small
  put(g, 20.5, 10, 0);                // 3: crosses left below the surface: ignored
  put(g, 19.5, 30, 0);                // 4: enters the stream from the left: ignored
  put(g, 30.5, 30, 1);                // 5: enters from the right: ignored
  put(g, 22.0, 30, 0);                // 6: stays inside
  put(g, 10.0, 30, 1);                // 7: outside, moves away
  put(g, 29.9, 30, 0);                // 8: leaves right, large
  EXPECT_EQ(tr.observe(g, 1.0), 0u);  // primes only
  reverse(g);
  move(g, 0, 19.5, -0.8);
  move(g, 1, 19.9, -0.3);
  move(g, 2, 30.5, 0.6);
  move(g, 3, 19.5, -0.9);
  move(g, 4, 20.5, 0.4);
  move(g, 5, 29.5, -0.4);
  move(g, 6, 23.0, 0.5);
  move(g, 7, 5.0, -1.0);
  move(g, 8, 30.1, 0.2);
  EXPECT_EQ(tr.observe(g, 1.5), 4u);
  ASSERT_EQ(tr.escapes().size(), 4u);
  std::vector<std::int64_t> ids;
  for (const Escape& e : tr.escapes()) {
    ids.push_back(e.id);
    EXPECT_EQ(e.time, 1.5);
    const auto i = static_cast<std::size_t>(g.index_of_id[static_cast<std::size_t>(e.id)]);
    EXPECT_EQ(e.vx, g.vx[i]);
    EXPECT_EQ(e.x, g.x[i]);
    EXPECT_EQ(e.y, g.y[i]);
    EXPECT_EQ(e.species, g.species[i]);
    EXPECT_EQ(e.edge, e.vx < 0 ? Edge::left : Edge::right);
  }
  std::sort(ids.begin(), ids.end());
  EXPECT_EQ(ids, (std::vector<std::int64_t>{0, 1, 2, 8}));
  EXPECT_EQ(tr.count(Edge::left, 0), 1u);
  EXPECT_EQ(tr.count(Edge::left, 1), 1u);
  EXPECT_EQ(tr.count(Edge::right, 0), 1u);
  EXPECT_EQ(tr.count(Edge::right, 1), 1u);
  EXPECT_EQ(tr.cdf(Edge::left, 0).values, std::vector<double>{-0.8});
  EXPECT_EQ(tr.cdf(Edge::right, 1).values, std::vector<double>{0.6});

  // No motion: nothing new. Back in and out again: a second escape.
  EXPECT_EQ(tr.observe(g, 2.0), 0u);
  move(g, 0, 20.1, 0.3);
  EXPECT_EQ(tr.observe(g, 2.5), 0u);
  move(g, 0, 19.0, -1.2);
  EXPECT_EQ(tr.observe(g, 3.0), 1u);
  EXPECT_EQ(tr.cdf(Edge::left, 0).values, (std::vector<double>{-1.2, -0.8}));
}

TEST(EscapeTracker, SurfacePerSideAndSetSurface) {
  EscapeOptions o;
  o.surface_left = 40.0;
  o.surface_right = 20.0;
  EscapeTracker tr(o);
  Grains g;
  put(g, 21.0, 30, 0);
  put(g, 29.0, 30, 0);
  tr.observe(g, 0.0);
  move(g, 0, 19.0, -0.5);
  move(g, 1, 31.0, 0.5);
  EXPECT_EQ(tr.observe(g, 0.1), 1u);  // y = 30 is below 40 on the left
  EXPECT_EQ(tr.escapes()[0].edge, Edge::right);
  EXPECT_EQ(tr.escapes()[0].surface, 20.0);  // the right side's height, not the left's
  tr.set_surface(25.0, 35.0);
  move(g, 0, 21.0, 0.5);
  move(g, 1, 29.0, -0.5);
  tr.observe(g, 0.2);
  move(g, 0, 19.0, -0.5);
  move(g, 1, 31.0, 0.5);
  EXPECT_EQ(tr.observe(g, 0.3), 1u);
  EXPECT_EQ(tr.escapes()[1].edge, Edge::left);
  EXPECT_EQ(tr.escapes()[1].surface, 25.0);  // the height set since
  EXPECT_THROW(tr.set_surface(kNaN, 0.0), std::invalid_argument);
}

TEST(EscapeTracker, ResetAndChangedGrainCount) {
  EscapeTracker tr;  // every height counts
  Grains g;
  put(g, 21.0, 30, 0);
  tr.observe(g, 0.0);
  move(g, 0, 19.0, -0.5);
  EXPECT_EQ(tr.observe(g, 0.1), 1u);
  tr.clear_escapes();  // keeps the positions
  EXPECT_TRUE(tr.escapes().empty());
  move(g, 0, 21.0, 0.5);
  tr.observe(g, 0.2);
  move(g, 0, 19.0, -0.5);
  EXPECT_EQ(tr.observe(g, 0.3), 1u);
  tr.reset();  // forgets the positions too
  EXPECT_TRUE(tr.escapes().empty());
  move(g, 0, 21.0, 0.5);
  EXPECT_EQ(tr.observe(g, 0.4), 0u);
  move(g, 0, 19.0, -0.5);
  put(g, 40.0, 30, 1);  // a new grain: the call only primes
  EXPECT_EQ(tr.observe(g, 0.5), 0u);
  move(g, 0, 21.0, 0.5);
  tr.observe(g, 0.6);
  move(g, 0, 19.0, -0.5);
  EXPECT_EQ(tr.observe(g, 0.7), 1u);

  EscapeOptions bad;
  bad.stream_width = 0.0;
  EXPECT_THROW(EscapeTracker{bad}, std::invalid_argument);
  bad.stream_width = 10.0;
  bad.surface_left = kNaN;
  EXPECT_THROW(EscapeTracker{bad}, std::invalid_argument);
}

// Many grains moving ballistically at constant vx from random places in the
// stream, observed every call: exactly those whose path crosses an edge
// between calls are recorded, each once, with its own vx.
TEST(EscapeTracker, BallisticGrainsAreEachRecordedOnce) {
  std::mt19937_64 rng(3);
  std::uniform_real_distribution<double> ux(20.0, 30.0), uv(-1.5, 1.5);
  Grains g;
  const int n = 2000;
  for (int k = 0; k < n; ++k) put(g, ux(rng), 40.0, k % 2, uv(rng));
  const std::vector<double> x0 = g.x, v0 = g.vx;
  EscapeOptions o;
  o.surface_left = o.surface_right = 30.0;
  EscapeTracker tr(o);
  const double dt = 0.01;
  const int calls = 300;
  for (int c = 0; c <= calls; ++c) {
    for (int k = 0; k < n; ++k) g.x[static_cast<std::size_t>(k)] = x0[k] + v0[k] * c * dt;
    tr.observe(g, c * dt);
  }
  for (int species : {0, 1}) {
    std::vector<double> left, right;
    for (int k = species; k < n; k += 2) {
      const double x_end = x0[k] + v0[k] * calls * dt;
      if (x_end < 20.0) left.push_back(v0[k]);
      if (x_end > 30.0) right.push_back(v0[k]);
    }
    std::sort(left.begin(), left.end());
    std::sort(right.begin(), right.end());
    EXPECT_EQ(tr.cdf(Edge::left, species).values, left);
    EXPECT_EQ(tr.cdf(Edge::right, species).values, right);
    EXPECT_GT(left.size(), 50u);  // not vacuous
  }
}

TEST(EmpiricalCdf, KnownSet) {
  const EmpiricalCdf c({0.1, -0.5, -1.0, -0.2, -0.6});
  EXPECT_EQ(c.values, (std::vector<double>{-1.0, -0.6, -0.5, -0.2, 0.1}));
  EXPECT_DOUBLE_EQ(c.cdf(-0.5), 0.6);
  EXPECT_DOUBLE_EQ(c.fraction_below(-0.5), 0.4);
  EXPECT_DOUBLE_EQ(c.fraction_above(-0.5), 0.4);
  EXPECT_DOUBLE_EQ(c.cdf(-2.0), 0.0);
  EXPECT_DOUBLE_EQ(c.cdf(1.0), 1.0);
  EXPECT_DOUBLE_EQ(c.fraction_above(0.0), 0.2);
  const EmpiricalCdf e;
  EXPECT_TRUE(std::isnan(e.cdf(0.0)));
  EXPECT_TRUE(std::isnan(e.fraction_above(0.0)));
}

// The paper's test (sec. 3.1.2, figure 2g): the fraction of escapes faster
// outwards than the critical speed sqrt(g d / 2), 0.5 for small grains and
// 0.71 for large ones.
TEST(EscapeTracker, FractionAboveTheCriticalSpeed) {
  const double u_small = stair::critical_speed(0.5, 1.0), u_large = stair::critical_speed(1.0, 1.0);
  EXPECT_NEAR(u_small, 0.5, 1e-15);
  EXPECT_NEAR(u_large, std::sqrt(0.5), 1e-15);
  const std::vector<double> small_v{-0.9, -0.7, -0.51, -0.5, -0.3, -0.1};
  const std::vector<double> large_v{-0.8, -0.4, -0.3, -0.2, -0.1};
  EscapeTracker tr;
  Grains g;
  for (std::size_t k = 0; k < small_v.size(); ++k) put(g, 20.5, 30, 1);
  for (std::size_t k = 0; k < large_v.size(); ++k) put(g, 20.5, 30, 0);
  put(g, 29.5, 30, 1);  // and two to the right
  put(g, 29.5, 30, 1);
  tr.observe(g, 3.0);
  std::size_t k = 0;
  for (double v : small_v) move(g, static_cast<std::int64_t>(k++), 19.5, v);
  for (double v : large_v) move(g, static_cast<std::int64_t>(k++), 19.5, v);
  move(g, static_cast<std::int64_t>(k++), 30.5, 0.7);
  move(g, static_cast<std::int64_t>(k++), 30.5, 0.3);
  tr.observe(g, 3.01);
  EXPECT_DOUBLE_EQ(tr.fraction_outward_faster(Edge::left, 1, u_small), 0.5);  // 3 of 6
  EXPECT_DOUBLE_EQ(tr.fraction_outward_faster(Edge::left, 0, u_large), 0.2);  // 1 of 5
  EXPECT_DOUBLE_EQ(tr.fraction_outward_faster(Edge::right, 1, u_small), 0.5);
  EXPECT_TRUE(std::isnan(tr.fraction_outward_faster(Edge::right, 0, u_large)));
}

TEST(EscapeTracker, OptionsForTheChannel) {
  ChannelSpec ch;  // 2W = 50, d_E = 10
  const EscapeOptions o = EscapeOptions::for_channel(ch, 44.0, 45.0);
  EXPECT_EQ(o.stream_centre, 25.0);
  EXPECT_EQ(o.stream_width, 10.0);
  EXPECT_EQ(o.surface_left, 44.0);
  EXPECT_EQ(o.surface_right, 45.0);
}

}  // namespace
}  // namespace granflow::measure
