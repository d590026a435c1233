// The window averages of the binned fields (FieldAverager,
// granflow/measure/fields.hpp) and the exit region's composition against known
// answers: confidence intervals that cover the truth at their rate, a known
// sequence with empty bins, the shear rate and the fractions of the mean
// fields, and hand-placed grains in a region.
#include <gtest/gtest.h>

#include <cmath>
#include <random>
#include <vector>

#include "field_fixtures.hpp"
#include "granflow/measure/fields.hpp"
#include "granflow/world.hpp"

namespace granflow::measure {
namespace {

using testing::gaussian_grains;
using testing::grid;
using testing::kTwo;
using testing::put;

TEST(Averager, ConfidenceIntervalsCoverTheTruth) {
  // 10 x 10 bins of N = 200 grains, M = 40 independent samples. The truth for
  // the mean of T_x is (N-1)/N sigma^2 / 3 (the estimator's expectation). Of
  // the 300 intervals (3 components x 100 bins) about 95% should cover it:
  // binomial sd sqrt(300 * 0.05 * 0.95) = 3.8 intervals, so 270..297
  // covering (90%..99%) is a 4-sigma band on the low side.
  const int N = 200, M = 40;
  const double sigma = 0.5;
  const BinGrid g = grid(0, 20, 0, 20, 10, 10);
  FieldSampler s(g, kTwo, 2.0);
  FieldAverager avg(g);
  std::mt19937_64 rng(2024);
  for (int m = 0; m < M; ++m) avg.add(s.sample(gaussian_grains(g, N, 0.0, sigma, rng), m * 0.5));
  const FieldAverage a = avg.average(0.95);
  EXPECT_EQ(a.samples, static_cast<std::size_t>(M));
  EXPECT_DOUBLE_EQ(a.t_first, 0.0);
  EXPECT_DOUBLE_EQ(a.t_last, (M - 1) * 0.5);
  const double truth = (N - 1.0) / N * sigma * sigma / 3.0;
  int covered = 0;
  for (Field f : {Field::Tx, Field::Ty, Field::Tz}) {
    const std::size_t fi = static_cast<std::size_t>(f);
    for (std::size_t b = 0; b < g.size(); ++b) {
      EXPECT_EQ(a.count[fi][b], M);
      if (std::abs(a.mean[fi][b] - truth) <= a.half_width[fi][b]) ++covered;
    }
  }
  EXPECT_GE(covered, 270);
  EXPECT_LE(covered, 297);
}

TEST(Averager, KnownSequenceAndEmptyBins) {
  const BinGrid g = grid(0, 4, 0, 2, 2, 1);
  FieldAverager avg(g);
  FieldSample s;
  s.grid = g;
  for (auto& v : s.values) v.assign(g.size(), 0.0);
  const std::size_t phi = static_cast<std::size_t>(Field::solids_fraction);
  for (int k = 1; k <= 5; ++k) {
    s.values[phi][0] = k;
    // Bin 1 has a value only in samples 2 and 4: the others are empty.
    s.values[phi][1] = (k % 2 == 0) ? 10.0 * k : std::numeric_limits<double>::quiet_NaN();
    avg.add(s);
  }
  const FieldAverage a = avg.average();
  // 1..5: mean 3, s^2 = 2.5, SEM = sqrt(2.5 / 5); t_{0.975, 4} = 2.7764451052.
  EXPECT_EQ(a.count[phi][0], 5);
  EXPECT_DOUBLE_EQ(a.mean[phi][0], 3.0);
  EXPECT_NEAR(a.sem[phi][0], std::sqrt(0.5), 1e-15);
  EXPECT_NEAR(a.half_width[phi][0], 2.7764451052 * std::sqrt(0.5), 1e-9);
  // 20, 40: mean 30, s = sqrt(200), SEM 10, t_{0.975, 1} = 12.7062047362.
  EXPECT_EQ(a.count[phi][1], 2);
  EXPECT_DOUBLE_EQ(a.mean[phi][1], 30.0);
  EXPECT_NEAR(a.sem[phi][1], 10.0, 1e-13);
  EXPECT_NEAR(a.half_width[phi][1], 127.062047362, 1e-7);
  // Counts are samples in every bin (0 when empty): bin 0 had N_l = 0 always.
  EXPECT_TRUE(std::isnan(a.fraction_large_of_counts[0]));
  // A field with no finite sample has mean NaN.
  const std::size_t ux = static_cast<std::size_t>(Field::ux);
  EXPECT_EQ(a.count[ux][0], 5);  // zeros are samples
  avg.reset();
  EXPECT_EQ(avg.samples(), 0u);
  EXPECT_TRUE(std::isnan(avg.average()[Field::solids_fraction][0]));

  BinGrid other = g;
  other.nx = 3;
  s.grid = other;
  EXPECT_THROW(avg.add(s), std::invalid_argument);
}

TEST(Averager, ShearRateOfMeanFlow) {
  // Averaging the shear flow of SimpleShearOnLattice gives G again, both as
  // the mean of instantaneous shear rates and as the shear rate of the mean.
  const double G = 0.5;
  const BinGrid g = grid(0, 8, 0, 8, 4, 4);
  FieldSampler s(g, kTwo, 1.0);
  FieldAverager avg(g);
  Grains grains;
  for (int i = 0; i < 8; ++i)
    for (int j = 0; j < 4; ++j)
      put(grains, i + 0.5, 2.0 * j + 1.0, 0.5, 1.0, 0, {G * (2.0 * j + 1.0), 0, 0});
  for (int m = 0; m < 3; ++m) avg.add(s.sample(grains));
  const FieldAverage a = avg.average();
  for (std::size_t b = 0; b < g.size(); ++b) {
    EXPECT_NEAR(a.shear_rate_of_mean[b], G, 1e-10 * G);
    EXPECT_NEAR(a[Field::shear_rate][b], G, 1e-10 * G);
    EXPECT_NEAR(a.sem[static_cast<std::size_t>(Field::shear_rate)][b], 0.0, 1e-12);
  }
}

TEST(Averager, FractionOfMeanCountsAndOfSamples) {
  // Sample 1: one large grain (n_l = 1); sample 2: one large, three small
  // (n_l = 1/4). The mean of the samples' fractions is 5/8; over the window's
  // grains, 2 large of 5: 2/5.
  const BinGrid g = grid(0, 2, 0, 2, 1, 1);
  FieldSampler s(g, kTwo, 2.0);
  FieldAverager avg(g);
  Grains one;
  put(one, 0.5, 0.5, 0.5, 1.0, 0);
  avg.add(s.sample(one));
  Grains four = one;
  put(four, 1.5, 0.5, 0.5, 0.5, 1);
  put(four, 0.5, 1.5, 0.5, 0.5, 1);
  put(four, 1.5, 1.5, 0.5, 0.5, 1);
  avg.add(s.sample(four));
  const FieldAverage a = avg.average();
  EXPECT_DOUBLE_EQ(a[Field::fraction_large][0], 0.625);
  EXPECT_DOUBLE_EQ(a.fraction_large_of_counts[0], 0.4);
  EXPECT_DOUBLE_EQ(a.fraction_small_of_counts[0], 0.6);
}

// --- Exit region -----------------------------------------------------------

TEST(Region, Composition) {
  const SpeciesClasses classes = SpeciesClasses::large_and_small(3, 0, 1);
  Grains g;
  // Region [20, 30) x [0, 5): 3 large, 1 small, 1 other inside.
  put(g, 20.0, 0.0, 1, 1.0, 0);  // on the lower faces: inside
  put(g, 25.0, 2.0, 1, 1.0, 0);
  put(g, 29.9, 4.9, 1, 1.0, 0);
  put(g, 22.0, 1.0, 1, 0.5, 1);
  put(g, 24.0, 1.0, 1, 0.5, 2);
  // Outside: on the upper faces, and beyond.
  put(g, 30.0, 1.0, 1, 0.5, 1);
  put(g, 25.0, 5.0, 1, 0.5, 1);
  put(g, 10.0, 1.0, 1, 1.0, 0);
  const RegionComposition c = region_composition(g, classes, Region{20, 30, 0, 5});
  EXPECT_EQ(c.n_large, 3);
  EXPECT_EQ(c.n_small, 1);
  EXPECT_DOUBLE_EQ(c.fraction_large, 0.75);
  EXPECT_DOUBLE_EQ(c.fraction_small, 0.25);
  EXPECT_DOUBLE_EQ(c.difference, 0.5);
  const RegionComposition empty = region_composition(g, classes, Region{40, 45, 0, 5});
  EXPECT_EQ(empty.n_large + empty.n_small, 0);
  EXPECT_TRUE(std::isnan(empty.difference));
}

}  // namespace
}  // namespace granflow::measure
