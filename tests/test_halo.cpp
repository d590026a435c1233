// What a rank sends the others at a rebuild (granflow/domain/halo.hpp): the
// migrants to their owners, and ghosts such that every pair of grains within
// reach across ranks is seen by the owner of each, with the shift of the
// nearest image; a rank's own far side and a second image left to its own
// neighbour search.
#include <gtest/gtest.h>

#include <array>
#include <cmath>
#include <random>
#include <stdexcept>
#include <vector>

#include "granflow/domain/halo.hpp"

namespace granflow::domain {
namespace {

Box box_of(const Vec3& lo, const Vec3& hi, std::array<bool, 3> periodic) {
  Box b;
  b.lo = lo, b.hi = hi, b.periodic = periodic;
  return b;
}

Decomposition split_y(const Box& box, std::vector<double> cuts) {
  Decomposition d;
  d.box = box;
  double lo = box.lo.y();
  cuts.push_back(box.hi.y());
  for (double c : cuts) {
    SubDomain s;
    s.lo = box.lo, s.hi = box.hi;
    s.lo.y() = lo, s.hi.y() = c;
    d.domains.push_back(s);
    lo = c;
  }
  return d;
}

std::uint8_t code(int sx, int sy, int sz) {
  return static_cast<std::uint8_t>((sx + 1) + 3 * (sy + 1) + 9 * (sz + 1));
}

// The channel's box: x walled, y and z periodic.
const Box kChannel = box_of(Vec3(0, 0, 0), Vec3(50, 60, 5), {false, true, true});

TEST(Halo, GhostsNearACutAndAcrossTheCutPeriodicFace) {
  const Decomposition d = split_y(kChannel, {20.0});
  EXPECT_EQ(uncut_axes(d), (std::array<bool, 3>{true, false, true}));
  // Rank 0's grains: near the cut, near the periodic face y = 0, inside,
  // and near z = 0 (an uncut periodic axis: no shift there).
  const std::vector<double> x{10, 10, 10, 10}, y{19.5, 0.5, 10.0, 19.9}, z{2, 2, 2, 0.05};
  const auto g = ghosts(d, 0, x, y, z, 1.1);
  ASSERT_EQ(g.size(), 2u);
  EXPECT_TRUE(g[0].empty());  // no image of rank 0's own far side within reach
  EXPECT_EQ(g[1], (std::vector<Ghost>{{0, code(0, 0, 0)}, {1, code(0, 1, 0)}, {3, code(0, 0, 0)}}));
  // Rank 1's grain at the top is a ghost of rank 0 shifted down by the period.
  const auto top =
      ghosts(d, 1, std::vector<double>{10}, std::vector<double>{59.5}, std::vector<double>{2}, 1.1);
  EXPECT_EQ(top[0], (std::vector<Ghost>{{0, code(0, -1, 0)}}));
  EXPECT_TRUE(top[1].empty());
}

TEST(Halo, MigrantsGoToTheSubDomainHoldingThem) {
  const Decomposition d = split_y(kChannel, {20.0, 40.0});
  // Wrapped on the periodic axes first: y = -0.5 is y = 59.5, rank 2's.
  const std::vector<double> x{10, 10, 10, 10, 10}, y{5, 25, -0.5, 61, 39.99}, z{1, 1, 1, -1, 6};
  const auto m = migrants(d, 0, x, y, z);
  EXPECT_TRUE(m[0].empty());
  EXPECT_EQ(m[1], (std::vector<std::uint32_t>{1, 4}));
  EXPECT_EQ(m[2], (std::vector<std::uint32_t>{2}));
  // y = 61 is y = 1: rank 0's own, not a migrant. Past the wall at x = 0
  // (an open face) a grain is the sub-domain's at the face: rank 1's at
  // y = 25; a position that is not finite is refused.
  EXPECT_EQ(
      migrants(d, 0, std::vector<double>{-1}, std::vector<double>{25}, std::vector<double>{1})[1],
      (std::vector<std::uint32_t>{0}));
  EXPECT_THROW(migrants(d, 0, std::vector<double>{std::nan("")}, std::vector<double>{5},
                        std::vector<double>{1}),
               std::invalid_argument);
}

// Beyond an open face (the wall at x = 50) a sub-domain reaches on: a grain
// there near the cut is a ghost of the rank across it, as it is at the face.
TEST(Halo, BeyondAnOpenFaceTheSubDomainsReachOn) {
  const Decomposition d = split_y(kChannel, {20.0});
  const auto far =
      ghosts(d, 0, std::vector<double>{80}, std::vector<double>{19.5}, std::vector<double>{2}, 1.1);
  EXPECT_EQ(far[1], (std::vector<Ghost>{{0, code(0, 0, 0)}}));
  const auto inside =
      ghosts(d, 0, std::vector<double>{80}, std::vector<double>{18.5}, std::vector<double>{2}, 1.1);
  EXPECT_TRUE(inside[1].empty());
  EXPECT_THROW(ghosts(d, 0, std::vector<double>{INFINITY}, std::vector<double>{5},
                      std::vector<double>{2}, 1.1),
               std::invalid_argument);
}

TEST(Halo, ASubDomainWithinReachOfItsOwnFarSideImagesItsOwnGrains) {
  const Box box = box_of(Vec3(0, 0, 0), Vec3(10, 10, 10), {false, true, false});
  const Decomposition d = split_y(box, {9.5});
  const auto g =
      ghosts(d, 0, std::vector<double>{5}, std::vector<double>{0.2}, std::vector<double>{5}, 1.1);
  // y = 10.2 lies 0.7 from rank 0's [0, 9.5] (rank 0's own search images
  // it: no ghost to itself) and 0.2 from rank 1's [9.5, 10].
  EXPECT_TRUE(g[0].empty());
  EXPECT_EQ(g[1], (std::vector<Ghost>{{0, code(0, 1, 0)}}));
}

TEST(Halo, AGrainReachingASubDomainThroughTwoImagesIsSentOnce) {
  const Box box = box_of(Vec3(0, 0, 0), Vec3(10, 3, 10), {false, true, false});
  const Decomposition d = split_y(box, {1.0});
  // y = 0.5 is 0.5 below rank 1's [1, 3] and, shifted by 3, 0.5 above it:
  // one ghost, the first image in code order; rank 1 images it itself.
  const auto g =
      ghosts(d, 0, std::vector<double>{5}, std::vector<double>{0.5}, std::vector<double>{5}, 1.1);
  EXPECT_EQ(g[1], (std::vector<Ghost>{{0, code(0, 0, 0)}}));
  EXPECT_THROW(ghosts(d, 0, std::vector<double>{5}, std::vector<double>{0.5},
                      std::vector<double>{5}, std::nan("")),
               std::invalid_argument);
}

// The property the exchange rests on, over random grains in the channel's
// box split 2 to 6 ways: for every pair within reach (nearest image), the
// owner of i sees j at that image, as its own grain, as a ghost from j's
// owner with that shift on the cut axes, or through its own images on the
// uncut ones; and every ghost lies within reach of its receiver.
TEST(Halo, EveryPairWithinReachIsSeenByTheOwnerOfEachGrain) {
  std::mt19937_64 rng(7);
  std::uniform_real_distribution<double> u(0.0, 1.0);
  const double reach = 1.1;
  const Vec3 len = kChannel.length();
  for (int ranks = 2; ranks <= 6; ++ranks) {
    std::vector<double> x, y, z;
    for (int i = 0; i < 3000; ++i) {
      x.push_back(u(rng) * len.x());
      // Dense at the bottom, as the channel's bed: the cuts crowd there.
      y.push_back(len.y() * u(rng) * u(rng));
      z.push_back(u(rng) * len.z());
    }
    const Decomposition d = bisect(kChannel, x, y, z, ranks, reach);
    const std::array<bool, 3> uncut = uncut_axes(d);
    // Each rank's own grains, by global index.
    std::vector<std::vector<std::size_t>> owned(d.domains.size());
    std::vector<int> owner(x.size());
    for (std::size_t i = 0; i < x.size(); ++i) {
      owner[i] = d.owner(Vec3(x[i], y[i], z[i]));
      owned[static_cast<std::size_t>(owner[i])].push_back(i);
    }
    // received[r]: (global index, shift code) of each ghost rank r gets.
    std::vector<std::vector<std::pair<std::size_t, std::uint8_t>>> received(d.domains.size());
    for (std::size_t q = 0; q < d.domains.size(); ++q) {
      std::vector<double> ox, oy, oz;
      for (std::size_t i : owned[q]) ox.push_back(x[i]), oy.push_back(y[i]), oz.push_back(z[i]);
      const auto g = ghosts(d, static_cast<int>(q), ox, oy, oz, reach);
      for (std::size_t r = 0; r < g.size(); ++r)
        for (const Ghost& h : g[r]) {
          const std::size_t i = owned[q][h.index];
          received[r].push_back({i, h.shift});
          const std::array<int, 3> s = shift_of(h.shift);
          double dist2 = 0.0;
          for (int a = 0; a < 3; ++a) {
            const double c = Vec3(x[i], y[i], z[i])[a] + s[a] * len[a];
            const SubDomain& t = d.domains[r];
            const double gap = c < t.lo[a] ? t.lo[a] - c : c > t.hi[a] ? c - t.hi[a] : 0.0;
            dist2 += gap * gap;
          }
          EXPECT_LT(dist2, reach * reach) << "ghost " << i << " of rank " << r;
        }
    }
    std::size_t pairs = 0, across = 0;
    for (std::size_t i = 0; i < x.size(); ++i)
      for (std::size_t j = 0; j < x.size(); ++j) {
        if (i == j) continue;
        // Nearest image of j from i, per periodic axis.
        std::array<int, 3> s{};
        double dist2 = 0.0;
        const Vec3 pi(x[i], y[i], z[i]), pj(x[j], y[j], z[j]);
        for (int a = 0; a < 3; ++a) {
          double dd = pj[a] - pi[a];
          if (kChannel.periodic[a]) {
            if (dd > 0.5 * len[a]) dd -= len[a], s[a] = -1;
            if (dd < -0.5 * len[a]) dd += len[a], s[a] = 1;
          }
          dist2 += dd * dd;
        }
        if (dist2 >= reach * reach) continue;
        ++pairs;
        const auto r = static_cast<std::size_t>(owner[i]);
        std::array<int, 3> needed = s;  // the shift a ghost must carry
        for (int a = 0; a < 3; ++a)
          if (uncut[a]) needed[a] = 0;
        // The same rank's pair: its own search lists it, across a face too.
        if (owner[j] == owner[i]) continue;
        ++across;
        const std::uint8_t want = code(needed[0], needed[1], needed[2]);
        bool seen = false;
        for (const auto& [k, c] : received[r]) seen = seen || (k == j && c == want);
        EXPECT_TRUE(seen) << ranks << " ranks: grain " << j << " (rank " << owner[j]
                          << ") not a ghost of rank " << r << " with shift code " << int(want);
      }
    EXPECT_GT(pairs, 1000u) << ranks;
    EXPECT_GT(across, 20u) << ranks;  // the cuts do split pairs
  }
}

// The count the decomposition's own ghost_counts gives (the benchmark's and
// the scaling model's figure) is the number of ghosts the plan sends, less the
// sub-domains' images of themselves.
TEST(Halo, TheGhostsAreTheDecompositionsGhostCount) {
  std::mt19937_64 rng(11);
  std::uniform_real_distribution<double> u(0.0, 1.0);
  std::vector<double> x, y, z;
  for (int i = 0; i < 5000; ++i)
    x.push_back(50 * u(rng)), y.push_back(60 * u(rng)), z.push_back(5 * u(rng));
  for (int ranks = 1; ranks <= 5; ++ranks) {
    const Decomposition d = bisect(kChannel, x, y, z, ranks, 1.1);
    std::vector<std::size_t> sent(d.domains.size(), 0);
    for (std::size_t q = 0; q < d.domains.size(); ++q) {
      std::vector<double> ox, oy, oz;
      for (std::size_t i = 0; i < x.size(); ++i)
        if (d.owner(Vec3(x[i], y[i], z[i])) == static_cast<int>(q))
          ox.push_back(x[i]), oy.push_back(y[i]), oz.push_back(z[i]);
      const auto g = ghosts(d, static_cast<int>(q), ox, oy, oz, 1.1);
      for (std::size_t r = 0; r < g.size(); ++r)
        if (r != q) sent[r] += g[r].size();
    }
    EXPECT_EQ(sent, ghost_counts(d, x, y, z, 1.1)) << ranks << " ranks";
  }
}

}  // namespace
}  // namespace granflow::domain
