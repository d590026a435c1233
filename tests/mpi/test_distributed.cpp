// One simulation over MPI ranks (granflow/domain/distributed.hpp), run by
// ctest under mpiexec at 1, 2 and 3 ranks, against the same scene in one
// process (a plain Simulation, built on every rank):
//   - two grains pressed together and onto a wall by gravity, sliding and
//     spinning along the periodic height across the cut between two ranks,
//     one migrating with its contacts' history, then across the periodic
//     face: bit for bit one process's, every 2,500 steps;
//   - a gas of 400 grains in a box periodic on every axis: the grains and the
//     momentum conserved to round-off over the ranks, and the state after
//     2,000 steps one process's to round-off (on one rank bit for bit);
//   - the health check over the ranks: one process's energy bookkeeping, and
//     a run gone bad failing the same check on every rank.
#include <gtest/gtest.h>
#include <mpi.h>

#include <bit>
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <cstdio>
#include <random>
#include <string>
#include <vector>

#include "granflow/domain/distributed.hpp"
#include "scene_builders.hpp"

namespace granflow::domain {
namespace {

using testing::grain;

bool same(double a, double b) {
  return std::bit_cast<std::uint64_t>(a) == std::bit_cast<std::uint64_t>(b);
}

// Grain by grain (ids), every coordinate: bit for bit when tol == 0, else
// within tol of the largest magnitude of each array.
void expect_state(const Grains& got, const Simulation& ref, double tol, const std::string& when) {
  const Grains& r = ref.grains();
  ASSERT_EQ(got.size(), r.size()) << when;
  double scale_x = 0.0, scale_v = 0.0, scale_w = 0.0;
  for (std::size_t i = 0; i < r.size(); ++i) {
    scale_x = std::max(scale_x, r.position(i).cwiseAbs().maxCoeff());
    scale_v = std::max(scale_v, r.velocity(i).cwiseAbs().maxCoeff());
    scale_w = std::max(scale_w, r.angular_velocity(i).cwiseAbs().maxCoeff());
  }
  int reported = 0;
  for (std::size_t k = 0; k < got.size() && reported < 5; ++k) {
    const auto i = static_cast<std::size_t>(r.index_of_id[static_cast<std::size_t>(got.id[k])]);
    const Vec3 a[3] = {got.position(k), got.velocity(k), got.angular_velocity(k)};
    const Vec3 b[3] = {r.position(i), r.velocity(i), r.angular_velocity(i)};
    const double scale[3] = {scale_x, scale_v, scale_w};
    for (int q = 0; q < 3; ++q)
      for (int c = 0; c < 3; ++c) {
        const bool ok =
            tol == 0.0 ? same(a[q][c], b[q][c]) : std::abs(a[q][c] - b[q][c]) <= tol * scale[q];
        if (!ok && reported++ < 5)
          ADD_FAILURE() << when << ": grain " << got.id[k] << " "
                        << "xvw"[q] << "xyz"[c] << " " << a[q][c] << " against one process's "
                        << b[q][c];
      }
  }
}

// A wall at x = 0 with gravity towards it; the box periodic in y (12, the
// longest: the cut goes across it) and z. Grain 0 rests on the wall, grain 1
// presses on grain 0 from beside it, 0.2 higher; both slide along +y at 3
// and spin. The cut falls between their heights (6.0), so their contact is
// across the rank boundary until grain 0 crosses it, bringing its contacts'
// history; both then pass the periodic face y = 12.
Scene sliding_pair() {
  Scene s = testing::empty_scene();
  s.box.lo = Vec3(0, 0, 0), s.box.hi = Vec3(6, 12, 4);
  s.box.periodic = {false, true, true};
  s.gravity = Vec3(-1, 0, 0);
  s.walls = {{"wall", Vec3(0, 0, 0), Vec3(1, 0, 0)}};
  // A slippery wall (its friction still keeps history), so that the pair's
  // own friction holds them together as they slide.
  LinearSpringDashpot slippery;
  slippery.mu = 0.05;
  s.contacts.pairs = {{"grain", "wall", slippery}};
  s.run.time_step = 1e-4;
  // Overlaps near their weights' (m g / k_n ~ 3e-6): pressed, not launched.
  const Vec3 a(0.5 - 5e-6, 5.9, 2.0);
  const double dy = 0.05, dz = 0.03, gap = 1.0 - 3e-6;
  const Vec3 b = a + Vec3(std::sqrt(gap * gap - dy * dy - dz * dz), dy, dz);
  s.grains.push_back(grain(a, Vec3(0, 3.0, 0.0), 1.0, 1.0, Vec3(0, 0, 1)));
  s.grains.push_back(grain(b, Vec3(0.0, 3.0, -0.1), 1.0, 1.0, Vec3(1, 0, -1)));
  return s;
}

TEST(Distributed, TwoGrainsSlidingAcrossTheCutAndThePeriodicFaceAreOneProcesssBitForBit) {
  DistributedRun run(sliding_pair(), MPI_COMM_WORLD);
  Simulation ref(sliding_pair());
  long migrated = 0;
  int touching = 0;  // checks at which the two grains touch each other
  for (int k = 1; k <= 10; ++k) {
    run.advance(2500);
    ref.advance(2500);
    const Grains all = run.gather();
    expect_state(all, ref, 0.0, "after " + std::to_string(2500 * k) + " steps");
    Vec3 sep = all.position(1) - all.position(0);
    sep.y() -= 12.0 * std::round(sep.y() / 12.0);  // the nearest image
    touching += sep.norm() < 1.0;
  }
  // They did touch, cross the cut and wrap across the face.
  EXPECT_GE(touching, 8) << "of 10 checks";  // they part in the last 0.5
  const Grains all = run.gather();
  EXPECT_LT(all.y[0], 6.0);  // past y = 12, wrapped
  long sent = run.migrations();
  MPI_Allreduce(&sent, &migrated, 1, MPI_LONG, MPI_SUM, MPI_COMM_WORLD);
  if (run.ranks() > 1) {
    EXPECT_GE(migrated, 2) << "no grain changed rank";
  }
}

// 400 grains of two sizes at random in a box periodic on every axis, with
// random velocities and spins, elastic and frictional.
Scene gas() {
  Scene s = testing::empty_scene();
  s.box.lo = Vec3(0, 0, 0), s.box.hi = Vec3(14, 10, 8);
  s.box.periodic = {true, true, true};
  s.species = {{"large", 1.0, 1.0}, {"small", 0.6, 1.0}};
  s.run.time_step = 5e-5;
  std::mt19937_64 rng(36);
  std::uniform_real_distribution<double> u(0.0, 1.0);
  std::vector<Vec3> placed;
  while (s.grains.size() < 400) {
    const Vec3 p(14 * u(rng), 10 * u(rng), 8 * u(rng));
    bool free = true;
    for (const Vec3& q : placed) {
      Vec3 d = p - q;
      for (int a = 0; a < 3; ++a) d[a] -= s.box.hi[a] * std::round(d[a] / s.box.hi[a]);
      free = free && d.norm() > 1.0;
    }
    if (!free) continue;
    placed.push_back(p);
    const bool large = s.grains.size() % 2 == 0;
    ExplicitGrain g = grain(p, Vec3(u(rng) - 0.5, u(rng) - 0.5, u(rng) - 0.5) * 4.0,
                            large ? 1.0 : 0.6, 1.0, Vec3(u(rng), u(rng), u(rng)));
    g.species = large ? "large" : "small";
    s.grains.push_back(g);
  }
  return s;
}

TEST(Distributed, AGasKeepsItsGrainsAndMomentumAndIsOneProcesssToRoundOff) {
  DistributedRun run(gas(), MPI_COMM_WORLD);
  Simulation ref(gas());
  const Vec3 p0 = run.momentum();
  double scale = 0.0;
  for (std::size_t i = 0; i < ref.grains().size(); ++i)
    scale += ref.grains().mass[i] * ref.grains().velocity(i).norm();
  const Grains start = ref.grains();
  long owned = static_cast<long>(run.owned()), total = 0;
  for (int k = 0; k < 8; ++k) {
    run.advance(250);
    ref.advance(250);
    owned = static_cast<long>(run.owned());
    MPI_Allreduce(&owned, &total, 1, MPI_LONG, MPI_SUM, MPI_COMM_WORLD);
    EXPECT_EQ(total, 400);
    EXPECT_LT((run.momentum() - p0).norm(), 1e-13 * scale) << "after " << 250 * (k + 1);
  }
  // The gas does collide: grains whose velocity changed.
  int collided = 0;
  for (std::size_t i = 0; i < start.size(); ++i) {
    const std::size_t j = testing::at(ref, start.id[i]);
    collided += (ref.grains().velocity(j) - start.velocity(i)).norm() > 1e-6;
  }
  EXPECT_GT(collided, 20);
  // Sums in another order on ranks: the trajectories part in the last bits.
  // One rank is one process, bit for bit.
  expect_state(run.gather(), ref, run.ranks() == 1 ? 0.0 : 1e-9, "after 2000 steps");
  long ghosts = static_cast<long>(run.ghost_count()), all_ghosts = 0;
  MPI_Allreduce(&ghosts, &all_ghosts, 1, MPI_LONG, MPI_SUM, MPI_COMM_WORLD);
  if (run.ranks() > 1) {
    EXPECT_GT(all_ghosts, 20);
  }
}

// The gas's grains in a box 20 high, floor and roof walls, periodic in y and
// z, under a strong gravity: they start spread over the height (the cut goes
// across it, each rank half the grains) and fall onto the floor, so that the
// upper sub-domain empties.
Scene falling_gas() {
  Scene s = gas();
  s.box.hi = Vec3(20, 10, 8);
  s.box.periodic = {false, true, true};
  s.gravity = Vec3(-50, 0, 0);
  s.walls = {{"floor", Vec3(0, 0, 0), Vec3(1, 0, 0)}, {"roof", Vec3(20, 0, 0), Vec3(-1, 0, 0)}};
  for (ExplicitGrain& g : s.grains) g.position.x() = 0.6 + g.position.x() * 18.8 / 14.0;
  return s;
}

TEST(Distributed, AFallingGasIsCutAgainAsItSettlesAndStaysOneProcesss) {
  DistributedRun run(falling_gas(), MPI_COMM_WORLD);
  DistributedRun fixed(falling_gas(), MPI_COMM_WORLD, nullptr, 0.0);  // never cut again
  Simulation ref(falling_gas());
  const double start = run.imbalance();
  EXPECT_LT(start, DistributedRun::kRecutAbove);
  for (int k = 0; k < 6; ++k) {
    run.advance(2000);
    fixed.advance(2000);
    ref.advance(2000);
  }
  // Without a new cut the upper ranks empty; with it the counts stay even.
  const double drifted = fixed.imbalance(), kept = run.imbalance();
  long recut = run.recuts();
  if (run.rank() == 0)
    std::printf("falling gas on %d ranks: imbalance %.3f at the start, %.3f after 12,000 steps "
                "without a new cut, %.3f with %ld new cuts\n",
                run.ranks(), start, drifted, kept, recut);
  if (run.ranks() > 1) {
    EXPECT_GT(drifted, 1.3) << "the gas did not fall away from its cut";
    EXPECT_GE(recut, 1);
    EXPECT_LT(kept, DistributedRun::kRecutAbove + 0.05) << "recut " << recut << " times";
    EXPECT_EQ(fixed.recuts(), 0);
  } else {
    EXPECT_EQ(recut, 0);
  }
  long total = static_cast<long>(run.owned()), all = 0;
  MPI_Allreduce(&total, &all, 1, MPI_LONG, MPI_SUM, MPI_COMM_WORLD);
  EXPECT_EQ(all, 400);
  // The grains that moved rank by a new cut kept everything (their history
  // included): the pile is one process's to round-off, grown over 12,000
  // steps of a falling, colliding pile.
  expect_state(run.gather(), ref, run.ranks() == 1 ? 0.0 : 1e-6, "after 12,000 steps");
}

// The falling gas part way down (colliding, its contacts carrying history),
// split two ways: by every rank from the whole set it built (the
// constructor from the scene), and by rank 0 alone, which cuts every rank's
// share (Shares) and sends it, the others holding no grain of the whole set
// (a released Simulation of the scene). The two runs are the same, bit for
// bit, 2,000 steps on.
TEST(Distributed, SharesSentFromRankZeroStepAsTheRunEveryRankCutFromTheWholeSet) {
  auto settle_part_way = [](Simulation& s) {
    s.advance(16000);
    s.rebuild_neighbors();  // the lists at the positions, as a split wants them
  };
  DistributedRun cut_here(falling_gas(), MPI_COMM_WORLD, settle_part_way);
  Simulation whole(falling_gas());
  int rank = 0, ranks = 1;
  MPI_Comm_rank(MPI_COMM_WORLD, &rank);
  MPI_Comm_size(MPI_COMM_WORLD, &ranks);
  std::vector<std::byte> mine;
  std::size_t history = 0;
  if (rank == 0) {
    settle_part_way(whole);
    for (const auto& t : whole.terms()) {
      HistoryStash h;
      t->export_history(whole.grains(), h);
      history += h.size();
    }
    const Shares shares(whole, ranks);
    for (int r = 1; r < ranks; ++r) {
      const std::vector<std::byte> share = shares.share(r);
      const auto size = static_cast<long>(share.size());
      MPI_Send(&size, 1, MPI_LONG, r, 0, MPI_COMM_WORLD);
      MPI_Send(share.data(), static_cast<int>(size), MPI_BYTE, r, 0, MPI_COMM_WORLD);
    }
    mine = shares.share(0);
  } else {
    whole.release();
    long size = 0;
    MPI_Recv(&size, 1, MPI_LONG, 0, 0, MPI_COMM_WORLD, MPI_STATUS_IGNORE);
    mine.resize(static_cast<std::size_t>(size));
    MPI_Recv(mine.data(), static_cast<int>(size), MPI_BYTE, 0, 0, MPI_COMM_WORLD,
             MPI_STATUS_IGNORE);
    EXPECT_EQ(whole.grains().size(), 0U);
  }
  DistributedRun sent(whole, MPI_COMM_WORLD, mine);
  if (rank == 0) {
    EXPECT_GT(history, 50U) << "few contacts carry history: the test would hardly see it travel";
  }
  EXPECT_EQ(sent.owned(), cut_here.owned());
  EXPECT_EQ(sent.ghost_count(), cut_here.ghost_count());
  EXPECT_EQ(sent.simulation().step_index(), 16000);
  for (int k = 0; k < 4; ++k) {
    sent.advance(500);
    cut_here.advance(500);
  }
  const Grains a = sent.gather(), b = cut_here.gather();
  ASSERT_EQ(a.size(), 400U);
  ASSERT_EQ(b.size(), 400U);
  int differ = 0;
  for (std::size_t i = 0; i < a.size(); ++i)
    for (auto member : kGrainDoubles)
      differ += !same((a.*member)[i], (b.*member)[i]) || a.id[i] != b.id[i];
  EXPECT_EQ(differ, 0) << "values differ between the run cut on every rank and the shares sent";
}

// A share that does not fit the ranks it is given to is refused alike on
// every rank, before any collective: one cut for another number of ranks, and
// one cut short.
TEST(Distributed, AShareOfAnotherCutOrCutShortIsRefusedOnEveryRank) {
  const Simulation whole(falling_gas());
  int ranks = 1;
  MPI_Comm_size(MPI_COMM_WORLD, &ranks);
  const Shares other(whole, ranks + 1);
  EXPECT_THROW(
      {
        try {
          DistributedRun run(whole, MPI_COMM_WORLD, other.share(0));
        } catch (const std::runtime_error& e) {
          EXPECT_NE(std::string(e.what()).find("ranks"), std::string::npos) << e.what();
          throw;
        }
      },
      std::runtime_error);
  std::vector<std::byte> short_share = Shares(whole, ranks).share(0);
  short_share.resize(short_share.size() / 2);
  EXPECT_THROW(DistributedRun(whole, MPI_COMM_WORLD, short_share), std::runtime_error);
}

// The gas falling through its periodic height under gravity: the wraps feed
// it energy the health check must count, and grains change rank all the
// while. The check over the ranks is the whole run's: the same energy
// bookkeeping as one process's (to the round-off the trajectories part by),
// with no new reference at each migration.
TEST(Distributed, TheHealthCheckOverTheRanksIsTheWholeRunsEnergyBookkeeping) {
  Scene s = gas();
  s.gravity = Vec3(0, -20, 0);
  s.run.health.check_interval = 50;
  DistributedRun run(s, MPI_COMM_WORLD);
  Simulation ref(std::move(s));
  run.advance(4000);
  ref.advance(4000);
  const HealthMonitor &got = run.simulation().health(), &want = ref.health();
  long sent = run.migrations(), migrated = 0;
  MPI_Allreduce(&sent, &migrated, 1, MPI_LONG, MPI_SUM, MPI_COMM_WORLD);
  if (run.ranks() > 1) {
    EXPECT_GE(migrated, 5) << "too few grains changed rank to test the reference";
  }
  EXPECT_EQ(got.checks(), want.checks());
  if (run.rank() == 0)
    std::printf("wrap work %.6g, energy %.9g against one process's %.6g, %.9g\n", got.wrap_work(),
                got.adjusted_energy(), want.wrap_work(), want.adjusted_energy());
  EXPECT_GT(std::abs(want.wrap_work()), 300.0) << "the gas did not wrap";
  const double scale = std::abs(want.adjusted_energy()) + std::abs(want.wrap_work());
  const double tol = run.ranks() == 1 ? 0.0 : 1e-8 * scale;
  EXPECT_NEAR(got.wrap_work(), want.wrap_work(), tol);
  EXPECT_NEAR(got.adjusted_energy(), want.adjusted_energy(), tol);
  // A reference taken again at each migration counts the wraps from there
  // only: its minimum differs by the wrap work before (599.8 here).
  EXPECT_NEAR(got.lowest_energy(), want.lowest_energy(), tol);
}

// The falling gas piled on its floor with a step 1.3 times the integrator's
// stability limit: the pile's contacts across the cut go unstable, and every
// rank fails the same check with the same HealthError (thrown on each, not
// an MPI_Abort), naming grains the whole run holds.
TEST(Distributed, ARunGoneBadFailsTheSameCheckOnEveryRank) {
  Scene s = falling_gas();
  s.run.health.check_interval = 50;
  const double limit = Simulation(falling_gas()).time_step_report().stable_dt_max();
  s.run.time_step = 1.3 * limit;
  s.run.time_step_fraction = 1.0;
  DistributedRun run(std::move(s), MPI_COMM_WORLD);
  long step = -1;
  int quantity = -1;
  try {
    for (int k = 0; k < 400; ++k) run.advance(500);
  } catch (const HealthError& e) {
    step = static_cast<long>(e.diagnostic().step);
    quantity = static_cast<int>(e.diagnostic().quantity);
    // EXPECT, not ASSERT, up to the reductions below: a rank that left the
    // test early would leave the others waiting in them.
    EXPECT_FALSE(e.diagnostic().grains.empty()) << e.what();
    for (std::int64_t id : e.diagnostic().grains) {
      EXPECT_GE(id, 0) << e.what();
      EXPECT_LT(id, 400) << e.what();
    }
    if (run.rank() == 0) std::printf("on %d ranks: %s\n", run.ranks(), e.what());
  }
  long lo = 0, hi = 0;
  MPI_Allreduce(&step, &lo, 1, MPI_LONG, MPI_MIN, MPI_COMM_WORLD);
  MPI_Allreduce(&step, &hi, 1, MPI_LONG, MPI_MAX, MPI_COMM_WORLD);
  EXPECT_GE(step, 0) << "the unstable run was not stopped";
  EXPECT_EQ(step % 50, 0);
  EXPECT_EQ(lo, hi) << "the ranks failed at different checks";
  int qlo = 0, qhi = 0;
  MPI_Allreduce(&quantity, &qlo, 1, MPI_INT, MPI_MIN, MPI_COMM_WORLD);
  MPI_Allreduce(&quantity, &qhi, 1, MPI_INT, MPI_MAX, MPI_COMM_WORLD);
  EXPECT_EQ(qlo, qhi) << "the ranks failed on different quantities";
}

}  // namespace
}  // namespace granflow::domain
