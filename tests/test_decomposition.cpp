// The split of a run's box over ranks (granflow/domain/decomposition.hpp):
// equal grain counts whatever the density, sub-domains that tile the box,
// the minimum width kept, the same split from any order of the grains, and
// the ghosts each sub-domain needs against a lattice's closed-form count.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <limits>
#include <numeric>
#include <random>
#include <stdexcept>
#include <vector>

#include "granflow/domain/decomposition.hpp"

namespace granflow::domain {
namespace {

struct Positions {
  std::vector<double> x, y, z;
  void add(double a, double b, double c) { x.push_back(a), y.push_back(b), z.push_back(c); }
  std::size_t size() const { return x.size(); }
};

Box box_of(const Vec3& lo, const Vec3& hi, std::array<bool, 3> periodic = {false, false, false}) {
  Box b;
  b.lo = lo, b.hi = hi, b.periodic = periodic;
  return b;
}

Positions uniform(const Box& b, std::size_t n, unsigned seed) {
  std::mt19937_64 rng(seed);
  Positions p;
  std::uniform_real_distribution<double> u(0.0, 1.0);
  const Vec3 len = b.length();
  for (std::size_t i = 0; i < n; ++i)
    p.add(b.lo.x() + u(rng) * len.x(), b.lo.y() + u(rng) * len.y(), b.lo.z() + u(rng) * len.z());
  return p;
}

double volume(const Vec3& lo, const Vec3& hi) {
  const Vec3 l = hi - lo;
  return l.x() * l.y() * l.z();
}

// Each count within 2 of n / R (a chain of floor divisions), the counts sum to
// n, each grain's owner counts it, and the sub-domains tile the box: volumes
// add up and every probe point lies in exactly one.
void expect_tiles_and_balances(const Decomposition& d, const Positions& p, int ranks) {
  ASSERT_EQ(d.domains.size(), static_cast<std::size_t>(ranks));
  std::vector<std::size_t> owned(d.domains.size(), 0);
  for (std::size_t i = 0; i < p.size(); ++i) ++owned[d.owner(Vec3(p.x[i], p.y[i], p.z[i]))];
  double vol = 0.0;
  std::size_t total = 0;
  for (std::size_t r = 0; r < d.domains.size(); ++r) {
    EXPECT_EQ(owned[r], d.domains[r].grains) << "rank " << r;
    EXPECT_NEAR(static_cast<double>(d.domains[r].grains), static_cast<double>(p.size()) / ranks,
                2.0)
        << "rank " << r << " of " << ranks;
    vol += volume(d.domains[r].lo, d.domains[r].hi);
    total += d.domains[r].grains;
  }
  EXPECT_EQ(total, p.size());
  EXPECT_NEAR(vol, volume(d.box.lo, d.box.hi), 1e-9 * volume(d.box.lo, d.box.hi));
  const Positions probes = uniform(d.box, 2000, 99);
  for (std::size_t i = 0; i < probes.size(); ++i) {
    const Vec3 q(probes.x[i], probes.y[i], probes.z[i]);
    int holders = 0;
    for (const SubDomain& s : d.domains)
      holders += (q.array() >= s.lo.array()).all() && (q.array() < s.hi.array()).all();
    EXPECT_EQ(holders, 1) << q.transpose();
  }
}

TEST(Decomposition, UniformGrainsSplitEvenlyAtEveryRankCount) {
  const Box b = box_of(Vec3(0, 0, 0), Vec3(40, 30, 5), {true, false, true});
  const Positions p = uniform(b, 5000, 1);
  for (int ranks : {1, 2, 3, 4, 5, 7, 8}) {
    const Decomposition d = bisect(b, p.x, p.y, p.z, ranks, 1.2);
    expect_tiles_and_balances(d, p, ranks);
    EXPECT_LE(d.imbalance(), 1.0 + 2.0 * ranks / 5000.0) << ranks;
  }
}

// A channel's bed: 90% of the grains in the lowest fifth of a tall box. Two
// ranks cut across the height (the longest side) inside the bed, not at half
// the height as a split by volume would: the load decides.
TEST(Decomposition, TheSplitFollowsTheGrainsNotTheVolume) {
  const Box b = box_of(Vec3(0, 0, 0), Vec3(30, 80, 5), {false, true, true});
  Positions p = uniform(box_of(Vec3(0, 0, 0), Vec3(30, 16, 5)), 9000, 2);
  const Positions top = uniform(box_of(Vec3(0, 16, 0), Vec3(30, 80, 5)), 1000, 3);
  for (std::size_t i = 0; i < top.size(); ++i) p.add(top.x[i], top.y[i], top.z[i]);
  const Decomposition d = bisect(b, p.x, p.y, p.z, 2, 1.2);
  expect_tiles_and_balances(d, p, 2);
  EXPECT_EQ(d.domains[0].hi.y(), d.domains[1].lo.y()) << "the cut is across y";
  EXPECT_LT(d.domains[0].hi.y(), 16.0) << "the cut lies in the bed";
  EXPECT_GT(d.domains[0].hi.y(), 16.0 * (5000.0 / 9000.0) - 1.0);
  for (int ranks : {3, 4, 6, 8})
    expect_tiles_and_balances(bisect(b, p.x, p.y, p.z, ranks, 1.2), p, ranks);
}

// Every grain near x = 0 of a box 10 wide: the even cut (x ~ 0.5) would leave
// the first sub-domain thinner than min_width; it is moved to min_width, and
// the imbalance (all grains on one rank: 2) says what that cost.
TEST(Decomposition, CutsKeepTheMinimumWidth) {
  const Box b = box_of(Vec3(0, 0, 0), Vec3(10, 3, 3));
  const Positions p = uniform(box_of(Vec3(0, 0, 0), Vec3(1, 3, 3)), 400, 4);
  const Decomposition d = bisect(b, p.x, p.y, p.z, 2, 4.0);
  ASSERT_EQ(d.domains.size(), 2u);
  EXPECT_EQ(d.domains[0].hi.x(), 4.0);
  EXPECT_EQ(d.domains[0].grains, 400u);
  EXPECT_DOUBLE_EQ(d.imbalance(), 2.0);
  // No room for min_width on each side: the cut by volume.
  const Decomposition tight = bisect(b, p.x, p.y, p.z, 2, 6.0);
  EXPECT_EQ(tight.domains[0].hi.x(), 5.0);
}

// The split is a function of the positions, not of their order: every rank
// computes it alike from gathered positions, whatever order they came in.
TEST(Decomposition, TheSameSplitFromAnyOrderOfTheGrains) {
  const Box b = box_of(Vec3(-5, 0, 0), Vec3(35, 25, 4), {true, false, true});
  const Positions p = uniform(b, 3000, 5);
  std::vector<std::size_t> order(p.size());
  std::iota(order.begin(), order.end(), std::size_t{0});
  std::shuffle(order.begin(), order.end(), std::mt19937_64(6));
  Positions q;
  for (std::size_t i : order) q.add(p.x[i], p.y[i], p.z[i]);
  for (int ranks : {2, 3, 6}) {
    const Decomposition a = bisect(b, p.x, p.y, p.z, ranks, 1.2);
    const Decomposition c = bisect(b, q.x, q.y, q.z, ranks, 1.2);
    for (std::size_t r = 0; r < a.domains.size(); ++r) {
      EXPECT_EQ(a.domains[r].lo, c.domains[r].lo) << ranks << " " << r;
      EXPECT_EQ(a.domains[r].hi, c.domains[r].hi) << ranks << " " << r;
      EXPECT_EQ(a.domains[r].grains, c.domains[r].grains) << ranks << " " << r;
    }
  }
}

// A simple cubic lattice of 10 x 10 x 10 grains, spacing 1, in [0, 10]^3 cut
// in two at x = 5: with range 1.2 each half's ghosts are the other's column
// of 100 next to the cut (the next is 1.5 away); periodic in x, the far
// column across the face (0.5 away) too: 200.
TEST(Decomposition, GhostsAreTheLatticeColumnsWithinRange) {
  Positions p;
  for (int i = 0; i < 10; ++i)
    for (int j = 0; j < 10; ++j)
      for (int k = 0; k < 10; ++k) p.add(0.5 + i, 0.5 + j, 0.5 + k);
  for (const bool periodic : {false, true}) {
    const Box b = box_of(Vec3(0, 0, 0), Vec3(10, 10, 10), {periodic, false, false});
    const Decomposition d = bisect(b, p.x, p.y, p.z, 2, 1.2);
    ASSERT_EQ(d.domains[0].hi.x(), 5.0) << "a cut across x, between the columns";
    const std::vector<std::size_t> g = ghost_counts(d, p.x, p.y, p.z, 1.2);
    const std::size_t expect = periodic ? 200u : 100u;
    EXPECT_EQ(g[0], expect) << "periodic " << periodic;
    EXPECT_EQ(g[1], expect) << "periodic " << periodic;
  }
  const Decomposition one = bisect(box_of(Vec3(0, 0, 0), Vec3(10, 10, 10)), p.x, p.y, p.z, 1, 1.2);
  EXPECT_EQ(ghost_counts(one, p.x, p.y, p.z, 1.2), std::vector<std::size_t>{0});
}

TEST(Decomposition, BadInputIsRefusedSayingWhat) {
  const Box b = box_of(Vec3(0, 0, 0), Vec3(10, 10, 10));
  Positions p = uniform(b, 10, 7);
  const auto message = [&](auto f) {
    try {
      f();
    } catch (const std::invalid_argument& e) {
      return std::string(e.what());
    }
    return std::string("no error");
  };
  EXPECT_NE(message([&] { bisect(b, p.x, p.y, p.z, 0, 1.0); }).find("ranks 0 must be >= 1"),
            std::string::npos);
  EXPECT_NE(message([&] {
              bisect(b, p.x, p.y, p.z, 2, std::numeric_limits<double>::quiet_NaN());
            }).find("min_width"),
            std::string::npos);
  std::vector<double> shorter(p.y.begin(), p.y.end() - 1);
  EXPECT_NE(message([&] { bisect(b, p.x, shorter, p.z, 2, 1.0); }).find("different lengths"),
            std::string::npos);
  p.x[3] = std::numeric_limits<double>::quiet_NaN();
  const std::string out = message([&] { bisect(b, p.x, p.y, p.z, 2, 1.0); });
  EXPECT_NE(out.find("grain 3"), std::string::npos) << out;
  EXPECT_NE(out.find("axis x"), std::string::npos) << out;
  EXPECT_NE(out.find("not a finite position"), std::string::npos) << out;
  EXPECT_TRUE(std::isnan(bisect(b, {}, {}, {}, 3, 1.0).imbalance()));
}

// The settling's fill can throw a grain above the box (its top is open, and
// one process's search takes such a grain as it comes): beyond an open face
// a grain is the sub-domain's at that face, for the split, the owner and the
// ghost count alike.
TEST(Decomposition, BeyondAnOpenFaceIsTheSubDomainAtTheFace) {
  const Box b = box_of(Vec3(0, 0, 0), Vec3(10, 10, 10), {false, false, true});
  Positions p = uniform(b, 400, 11);
  const Decomposition d = bisect(b, p.x, p.y, p.z, 4, 1.0);
  for (std::size_t r = 0; r < d.domains.size(); ++r) {
    const SubDomain& s = d.domains[r];
    const Vec3 mid = 0.5 * (s.lo + s.hi);
    for (int a = 0; a < 2; ++a) {
      Vec3 beyond = mid;
      if (s.hi[a] == b.hi[a]) {
        beyond[a] = b.hi[a] + 3.0;
        EXPECT_EQ(d.owner(beyond), static_cast<int>(r)) << "axis " << a;
      }
      if (s.lo[a] == b.lo[a]) {
        beyond[a] = b.lo[a] - 1e9;
        EXPECT_EQ(d.owner(beyond), static_cast<int>(r)) << "axis " << a;
      }
    }
  }
  // A grain far above the top counts as a ghost only of the sub-domains at
  // the top within range of it across, as one at the top would.
  p.y.push_back(25.0), p.x.push_back(5.0), p.z.push_back(5.0);
  Positions at_top = p;
  at_top.y.back() = 10.0;
  EXPECT_EQ(ghost_counts(d, p.x, p.y, p.z, 1.1),
            ghost_counts(d, at_top.x, at_top.y, at_top.z, 1.1));
  p.y.push_back(12.0);  // and one more above the box, near a corner of its x-z face
  p.x.push_back(0.2), p.z.push_back(9.9);
  EXPECT_NO_THROW(bisect(b, p.x, p.y, p.z, 3, 1.0));
  p.y.back() = std::numeric_limits<double>::infinity();
  EXPECT_THROW(bisect(b, p.x, p.y, p.z, 3, 1.0), std::invalid_argument);
}

}  // namespace
}  // namespace granflow::domain
