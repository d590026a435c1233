// The messages of a run split over MPI ranks (granflow/domain/exchange.hpp),
// run by ctest under mpiexec at 1, 2 and 3 ranks: grains dealt to the wrong
// ranks migrate to their owners with every array bit for bit; each rank's
// ghosts are those the serial plan (domain/halo.hpp) gives for it, where
// their owners have them, and a refresh brings their new state; the
// reductions. Every rank builds the same run-wide grains from one seed and
// checks its own part against them.
#include <gtest/gtest.h>
#include <mpi.h>

#include <algorithm>
#include <bit>
#include <cstdint>
#include <random>
#include <stdexcept>
#include <vector>

#include "granflow/domain/exchange.hpp"

namespace granflow::domain {
namespace {

// The channel's box: walls in x, periodic y and z.
Box channel_box() {
  Box b;
  b.lo = Vec3(0, 0, 0), b.hi = Vec3(50, 60, 5), b.periodic = {false, true, true};
  return b;
}

// 3000 grains of two species over the box, denser at the bottom, with every
// array set (forces too, so that a migrant's are seen to travel).
Grains run_wide() {
  std::mt19937_64 rng(2026);
  std::uniform_real_distribution<double> u(0.0, 1.0);
  Grains g;
  for (int i = 0; i < 3000; ++i) {
    const bool large = i % 2 == 0;
    g.add(Vec3(50 * u(rng), 60 * u(rng) * u(rng), 5 * u(rng)),
          Vec3(u(rng) - 0.5, u(rng) - 0.5, u(rng) - 0.5),
          Vec3(u(rng) - 0.5, u(rng) - 0.5, u(rng) - 0.5), large ? 1.0 : 0.5, 1.0, large ? 0 : 1);
  }
  g.clear_forces();
  for (std::size_t i = 0; i < g.size(); ++i) {
    g.fx[i] = u(rng), g.fy[i] = u(rng), g.fz[i] = u(rng);
    g.tx[i] = u(rng), g.ty[i] = u(rng), g.tz[i] = u(rng);
  }
  return g;
}

// The grains of `all` for which keep(id) holds, ids kept, every array copied.
template <class Keep>
Grains subset(const Grains& all, Keep keep) {
  Grains g;
  g.index_of_id.assign(all.size(), -1);
  for (std::size_t i = 0; i < all.size(); ++i) {
    if (!keep(all.id[i])) continue;
    for (auto m :
         {&Grains::x, &Grains::y, &Grains::z, &Grains::vx, &Grains::vy, &Grains::vz, &Grains::wx,
          &Grains::wy, &Grains::wz, &Grains::fx, &Grains::fy, &Grains::fz, &Grains::tx, &Grains::ty,
          &Grains::tz, &Grains::radius, &Grains::mass, &Grains::inv_mass, &Grains::inv_inertia})
      (g.*m).push_back((all.*m)[i]);
    g.species.push_back(all.species[i]);
    g.id.push_back(all.id[i]);
    g.index_of_id[static_cast<std::size_t>(all.id[i])] = static_cast<std::int32_t>(g.size() - 1);
  }
  return g;
}

bool same(double a, double b) {
  return std::bit_cast<std::uint64_t>(a) == std::bit_cast<std::uint64_t>(b);
}

struct Fixture : ::testing::Test {
  Exchange ex{MPI_COMM_WORLD};
  Box box = channel_box();
  Grains all = run_wide();
  Decomposition d = bisect(box, all.x, all.y, all.z, ex.size(), 1.1);

  // This rank's grains after dealing them round-robin and migrating.
  Grains migrated() {
    Grains g = subset(all, [&](std::int64_t id) { return id % ex.size() == ex.rank(); });
    ex.migrate(g, migrants(d, ex.rank(), g.x, g.y, g.z));
    return g;
  }
};

TEST_F(Fixture, MigrantsReachTheirOwnersWithEveryArray) {
  const Grains g = migrated();
  std::vector<std::int64_t> want;
  for (std::size_t i = 0; i < all.size(); ++i)
    if (d.owner(all.position(i)) == ex.rank()) want.push_back(all.id[i]);
  std::vector<std::int64_t> have = g.id;
  std::sort(have.begin(), have.end());
  EXPECT_EQ(have, want);
  EXPECT_EQ(ex.sum(static_cast<std::int64_t>(g.size())), static_cast<std::int64_t>(all.size()));
  for (std::size_t i = 0; i < g.size(); ++i) {
    const auto k = static_cast<std::size_t>(g.id[i]);
    ASSERT_EQ(g.index_of_id[k], static_cast<std::int32_t>(i));
    EXPECT_EQ(g.species[i], all.species[k]);
    for (auto m :
         {&Grains::x, &Grains::y, &Grains::z, &Grains::vx, &Grains::vy, &Grains::vz, &Grains::wx,
          &Grains::wy, &Grains::wz, &Grains::fx, &Grains::fy, &Grains::fz, &Grains::tx, &Grains::ty,
          &Grains::tz, &Grains::radius, &Grains::mass, &Grains::inv_mass, &Grains::inv_inertia})
      EXPECT_TRUE(same((g.*m)[i], (all.*m)[k])) << "grain " << k;
  }
  std::size_t absent = 0;
  for (std::int32_t at : g.index_of_id) absent += at < 0;
  EXPECT_EQ(absent, g.index_of_id.size() - g.size());
}

// The ids of the ghosts this rank gets, as the serial plan of every rank
// gives them.
struct Expected {
  std::vector<std::int64_t> id;
};
Expected expected_ghosts(const Decomposition& d, const Grains& all, int self) {
  Expected e;
  for (std::size_t q = 0; q < d.domains.size(); ++q) {
    std::vector<std::size_t> owned;
    std::vector<double> x, y, z;
    for (std::size_t i = 0; i < all.size(); ++i)
      if (d.owner(all.position(i)) == static_cast<int>(q))
        owned.push_back(i), x.push_back(all.x[i]), y.push_back(all.y[i]), z.push_back(all.z[i]);
    const std::vector<std::vector<Ghost>> plan = ghosts(d, static_cast<int>(q), x, y, z, 1.1);
    for (const Ghost& h : plan[static_cast<std::size_t>(self)])
      e.id.push_back(all.id[owned[h.index]]);
  }
  return e;
}

TEST_F(Fixture, GhostsAreTheSerialPlansAndARefreshBringsTheirNewState) {
  Grains g = migrated();
  Grains gh = ex.build_ghosts(g, ghosts(d, ex.rank(), g.x, g.y, g.z, 1.1), box);
  const Expected e = expected_ghosts(d, all, ex.rank());
  ASSERT_EQ(gh.size(), e.id.size());
  if (ex.size() > 1) {
    EXPECT_GT(gh.size(), 50u);  // the cuts do have ghosts
  }
  // Keyed by id (each comes once: halo.cpp refuses two images of one grain).
  // `step`: what each grain has moved since `all`; `factor`: its velocities'.
  auto check = [&](const std::vector<Vec3>& step, double factor) {
    for (std::size_t k = 0; k < e.id.size(); ++k) {
      const auto a = static_cast<std::size_t>(e.id[k]);
      const std::int32_t i = gh.index_of_id.at(a);
      ASSERT_GE(i, 0) << "ghost " << a << " missing";
      // Where the owner has it, not shifted (these all lie in the box).
      const Vec3 p(all.x[a] + step[a].x(), all.y[a] + step[a].y(), all.z[a] + step[a].z());
      EXPECT_TRUE(same(gh.x[i], p.x()) && same(gh.y[i], p.y()) && same(gh.z[i], p.z()))
          << "ghost " << a;
      EXPECT_TRUE(same(gh.radius[i], all.radius[a]) && same(gh.mass[i], all.mass[a]) &&
                  same(gh.inv_mass[i], all.inv_mass[a]) &&
                  same(gh.inv_inertia[i], all.inv_inertia[a]) && gh.species[i] == all.species[a])
          << "ghost " << a;
      EXPECT_TRUE(same(gh.vx[i], factor * all.vx[a]) && same(gh.vy[i], factor * all.vy[a]) &&
                  same(gh.vz[i], factor * all.vz[a]) && same(gh.wx[i], factor * all.wx[a]) &&
                  same(gh.wy[i], factor * all.wy[a]) && same(gh.wz[i], factor * all.wz[a]))
          << "ghost " << a;
      EXPECT_EQ(gh.fx[i], 0.0);
    }
  };
  check(std::vector<Vec3>(all.size(), Vec3::Zero()), 1.0);

  // A step later: every grain moved by an amount of its own and its
  // velocities doubled; the ghosts follow.
  std::vector<Vec3> step(all.size());
  for (std::size_t i = 0; i < all.size(); ++i) step[i] = 1e-3 * all.velocity(i);
  for (std::size_t i = 0; i < g.size(); ++i) {
    const auto a = static_cast<std::size_t>(g.id[i]);
    g.x[i] += step[a].x(), g.y[i] += step[a].y(), g.z[i] += step[a].z();
    for (auto m : {&Grains::vx, &Grains::vy, &Grains::vz, &Grains::wx, &Grains::wy, &Grains::wz})
      (g.*m)[i] *= 2.0;
  }
  ex.refresh_ghosts(g, gh);
  check(step, 2.0);
}

TEST_F(Fixture, ReductionsCoverEveryRank) {
  const int n = ex.size();
  EXPECT_EQ(ex.sum(static_cast<std::int64_t>(ex.rank() + 1)), std::int64_t{n} * (n + 1) / 2);
  EXPECT_EQ(ex.max(static_cast<double>(ex.rank())), n - 1.0);
  EXPECT_EQ(ex.sum(0.5), 0.5 * n);
}

TEST_F(Fixture, ABadListIsRefusedBeforeAnyMessage) {
  // Every rank refuses before the collective, so none waits on another.
  Grains g = subset(all, [&](std::int64_t id) { return id % ex.size() == ex.rank(); });
  std::vector<std::vector<std::uint32_t>> go(ex.size());
  go[(ex.rank() + 1) % ex.size()] = {0, 0};
  EXPECT_THROW(ex.migrate(g, go), std::invalid_argument);
  EXPECT_THROW(ex.migrate(g, std::vector<std::vector<std::uint32_t>>(ex.size() + 1)),
               std::invalid_argument);
}

}  // namespace
}  // namespace granflow::domain
