// The neighbour list against brute force, and thread-count independence.
#include <gtest/gtest.h>
#include <omp.h>

#include <algorithm>
#include <cmath>
#include <random>
#include <set>

#include "granflow/parallel.hpp"
#include "scene_builders.hpp"

namespace granflow {
namespace {

using Pairs = std::set<std::pair<std::int64_t, std::int64_t>>;

Pairs listed(const Simulation& sim) {
  std::vector<std::pair<std::int64_t, std::int64_t>> v;
  for (const auto& t : sim.terms()) t->list_pairs(sim.grains(), v);
  Pairs out;
  for (auto [a, b] : v) {
    const bool fresh = out.insert({std::min(a, b), std::max(a, b)}).second;
    EXPECT_TRUE(fresh) << "pair " << a << "-" << b << " listed twice";
  }
  return out;
}

// Every pair closer than r_i + r_j + extra, by the minimum image on periodic axes.
Pairs brute_force(const Simulation& sim, double extra) {
  const Grains& g = sim.grains();
  const Box& box = sim.box();
  const Vec3 len = box.length();
  Pairs out;
  for (std::size_t i = 0; i < g.size(); ++i)
    for (std::size_t j = i + 1; j < g.size(); ++j) {
      Vec3 d = g.position(i) - g.position(j);
      for (int a = 0; a < 3; ++a)
        if (box.periodic[a]) d[a] -= len[a] * std::round(d[a] / len[a]);
      const double cut = g.radius[i] + g.radius[j] + extra;
      if (d.squaredNorm() < cut * cut)
        out.insert({std::min(g.id[i], g.id[j]), std::max(g.id[i], g.id[j])});
    }
  return out;
}

// A dense bidisperse gas in a box periodic on all three axes, with random
// velocities: grains cross every face and move many skins.
Scene periodic_gas(std::array<bool, 3> periodic, double scale = 1.0) {
  Scene s;
  s.box.lo = Vec3(-3, 0, 1) * scale, s.box.hi = Vec3(4, 6.5, 6) * scale;
  s.box.periodic = periodic;
  s.gravity = Vec3::Zero();
  s.species = {{"large", 1.0, 1.0}, {"small", 0.5, 1.0}};
  for (int a = 0; a < 3; ++a)
    if (!periodic[a]) {
      Vec3 n = Vec3::Zero();
      n[a] = 1;
      s.walls.push_back({"lo" + std::to_string(a), s.box.lo, n});
      s.walls.push_back({"hi" + std::to_string(a), s.box.hi, -n});
    }
  LinearSpringDashpot l;
  l.k_n = 1e4, l.gamma_n = 0, l.mu = 0.3;
  s.contacts.default_law = l;
  RandomFill f;
  f.lo = s.box.lo, f.hi = s.box.hi;
  const auto volume = static_cast<std::uint64_t>(scale * scale * scale);
  f.counts = {{"large", 40 * volume}, {"small", 60 * volume}};
  f.seed = 11;
  s.fills = {f};
  s.run.time_step = 2e-4;
  s.run.skin = 0.2;
  return s;
}

void kick(Simulation& sim, unsigned seed) {
  std::mt19937_64 rng(seed);
  std::normal_distribution<double> v(0.0, 3.0);
  Grains& g = sim.grains();
  for (std::size_t i = 0; i < g.size(); ++i) g.set_velocity(i, Vec3(v(rng), v(rng), v(rng)));
}

class NeighborList : public ::testing::TestWithParam<std::array<bool, 3>> {};

TEST_P(NeighborList, EqualsBruteForceAcrossPeriodicFacesAndRebuilds) {
  Simulation sim(periodic_gas(GetParam()));
  kick(sim, 5);
  const double skin = sim.neighbor_search().skin();
  ASSERT_EQ(listed(sim), brute_force(sim, skin)) << "right after assembly";
  long checked_rebuilds = 0;
  long last = sim.neighbor_rebuilds();
  for (int k = 0; k < 3000; ++k) {
    sim.step();
    if (sim.neighbor_rebuilds() != last) {
      // Just rebuilt: the list is exactly the pairs within cutoff + skin.
      last = sim.neighbor_rebuilds();
      ASSERT_EQ(listed(sim), brute_force(sim, skin)) << "after rebuild " << last;
      ++checked_rebuilds;
    } else if (k % 7 == 0) {
      // Between rebuilds: every touching pair is in the list.
      const Pairs have = listed(sim);
      for (const auto& p : brute_force(sim, 0.0))
        ASSERT_TRUE(have.count(p))
            << "touching pair " << p.first << "-" << p.second << " missing at step " << k;
    }
  }
  // v ~ 3 sqrt(3), 0.6 time units: every grain travels ~3 box lengths' worth of skins.
  EXPECT_GT(checked_rebuilds, 50);
}

INSTANTIATE_TEST_SUITE_P(Periodicity, NeighborList,
                         ::testing::Values(std::array<bool, 3>{true, true, true},
                                           std::array<bool, 3>{false, true, true},
                                           std::array<bool, 3>{false, false, false}));

// A grain sitting exactly on a periodic face touches its neighbour across it.
TEST(NeighborList, GrainOnThePeriodicFaceMeetsItsImageNeighbour) {
  Scene s = testing::empty_scene(5.0);
  s.box.periodic = {true, false, false};
  s.grains = {testing::grain(Vec3(-5.0, 0, 0), Vec3::Zero()),
              testing::grain(Vec3(4.2, 0, 0), Vec3::Zero())};  // 0.8 apart through x = +-5
  Simulation sim(s);
  const Pairs have = listed(sim);
  EXPECT_EQ(have.size(), 1u);
  // The overlap 0.2 pushes them apart across the face: grain 0 towards +x.
  EXPECT_GT(sim.grains().fx[testing::at(sim, 0)], 0.0);
  EXPECT_LT(sim.grains().fx[testing::at(sim, 1)], 0.0);
}

// Every grain's position, velocity and angular velocity, in id order.
std::vector<double> state_by_id(const Simulation& sim) {
  std::vector<double> out;
  for (std::size_t id = 0; id < sim.grains().size(); ++id) {
    const std::size_t i = testing::at(sim, static_cast<std::int64_t>(id));
    for (const Vec3& v :
         {sim.grains().position(i), sim.grains().velocity(i), sim.grains().angular_velocity(i)})
      out.insert(out.end(), {v.x(), v.y(), v.z()});
  }
  return out;
}

// With a law the pair term runs in vectorised lanes (LinearSpringDashpot),
// every grain's pair forces are summed in list order on any number of
// threads (compute_lanes: each thread first adds the reactions from the
// rows before its own, then its rows), so 1 and 2 threads give the same
// bits, wherever the threads' runs of grains end. A crystal of 20 x 16 x 14
// grains squeezed 2% (each touches its six neighbours from the start),
// shaken by random velocities and spins for 300 steps: with the sort's
// slowest axis (x) walled, and periodic, where the pairs across its faces
// are far apart in the list.
TEST(Threads, PairContactsAreTheSameBitForBitOnOneAndTwoThreads) {
  auto run = [](int threads, bool x_periodic) {
    omp_set_num_threads(threads);
    Scene s = testing::empty_scene();
    const double a = 0.98;
    s.box.lo = Vec3(0, 0, 0), s.box.hi = Vec3(20 * a, 16 * a, 14 * a);
    s.box.periodic = {x_periodic, true, true};
    if (!x_periodic)
      s.walls = {{"left", Vec3(0, 0, 0), Vec3(1, 0, 0)}, {"right", s.box.hi, Vec3(-1, 0, 0)}};
    LinearSpringDashpot l;
    l.k_n = 1e4, l.gamma_n = 5, l.mu = 0.3;
    s.contacts.default_law = l;
    s.run.time_step = 2e-4;
    s.run.skin = 0.05;  // small, so that the caged grains still cross it: rebuilds
    std::mt19937_64 rng(7);
    std::uniform_real_distribution<double> u(-1.0, 1.0);
    for (int i = 0; i < 20; ++i)
      for (int j = 0; j < 16; ++j)
        for (int k = 0; k < 14; ++k)
          s.grains.push_back(testing::grain(Vec3(i + 0.5, j + 0.5, k + 0.5) * a,
                                            Vec3(3 * u(rng), 3 * u(rng), 3 * u(rng)), 1.0, 1.0,
                                            Vec3(3 * u(rng), 3 * u(rng), 3 * u(rng))));
    Simulation sim(s);
    EXPECT_EQ(threads_for(sim.grains().size()), threads) << "the loops must really split";
    // Every grain on its six neighbours (three pairs a grain, less the 16 x 14
    // across x when it is walled) and each end layer on its wall.
    const std::size_t squeezed = x_periodic ? 3 * 4480u : 3 * 4480u - 224u + 2 * 224u;
    EXPECT_EQ(sim.contact_stats().contacts, squeezed);
    const ContactTerm* pairs = nullptr;
    for (const auto& t : sim.terms())
      if (t->between_grains()) pairs = t.get();
    EXPECT_NE(pairs, nullptr);
    if (pairs == nullptr) return state_by_id(sim);
    const auto spent = [&] {
      std::vector<double> total;
      for (const ContactTerm::ThreadTimes& t : pairs->thread_times()) {
        for (const double v : {t.by_grain, t.pairs, t.wait, t.reactions, t.onto, t.kick})
          EXPECT_GE(v, 0.0);
        total.push_back(t.by_grain + t.pairs + t.wait + t.reactions + t.onto + t.kick);
      }
      return total;
    };
    const std::vector<double> spent0 = spent();
    const double force0 = sim.phase_times().force;
    sim.advance(300);
    // Each thread's account of the pair loop (bench_peer_state prints it):
    // one per thread, within the force phase's time.
    const std::vector<double> spent1 = spent();
    EXPECT_EQ(spent1.size(), static_cast<std::size_t>(threads));
    EXPECT_EQ(spent0.size(), spent1.size());
    for (std::size_t t = 0; t < std::min(spent0.size(), spent1.size()); ++t) {
      EXPECT_GT(spent1[t] - spent0[t], 0.0) << "thread " << t;
      EXPECT_LE(spent1[t] - spent0[t], sim.phase_times().force - force0) << "thread " << t;
    }
    EXPECT_GT(sim.neighbor_rebuilds(), 1);
    // The fixed box holds the squeeze: the grains rattle in their cages.
    EXPECT_GT(sim.contact_stats().contacts, squeezed / 2);
    return state_by_id(sim);
  };
  for (const bool x_periodic : {false, true}) {
    const auto one = run(1, x_periodic), two = run(2, x_periodic);
    omp_set_num_threads(1);
    ASSERT_EQ(one.size(), two.size());
    for (std::size_t k = 0; k < one.size(); ++k)
      ASSERT_EQ(one[k], two[k]) << "entry " << k << ", x periodic " << x_periodic;
  }
}

// With another law (Hertz-Mindlin: compute_rows, whose reactions on a later
// thread's grains are added after the loop) runs with 1 and 2 threads agree
// to round-off: the lists are identical and only the order in which forces
// are summed differs. A colliding gas of 4000 grains (so that the engine does
// split the loops: it keeps worlds under kGrainsPerThread per thread on one
// thread), 300 steps.
TEST(Threads, HertzMindlinOneAndTwoThreadsAgreeToRoundOff) {
  auto run = [](int threads) {
    omp_set_num_threads(threads);
    Scene s = periodic_gas({false, true, true}, 3.42);
    s.gravity = Vec3(0, -1, 0);
    HertzMindlin hm;
    hm.youngs_modulus = 1e5, hm.restitution = 0.8, hm.mu = 0.3;
    s.contacts.default_law = hm;
    Simulation sim(s);
    EXPECT_EQ(threads_for(sim.grains().size()), threads) << "the loops must really split";
    kick(sim, 9);
    std::size_t contacts = 0;  // summed over 30 samples
    for (int k = 0; k < 30; ++k) sim.advance(10), contacts += sim.contact_stats().contacts;
    EXPECT_GT(sim.neighbor_rebuilds(), 2);
    EXPECT_GT(contacts, 1000u) << "the grains collide";
    std::vector<Vec3> x(sim.grains().size());
    for (std::size_t id = 0; id < x.size(); ++id)
      x[id] = sim.grains().position(testing::at(sim, id));
    omp_set_num_threads(1);
    return x;
  };
  const auto one = run(1), two = run(2);
  double worst = 0.0;
  for (std::size_t i = 0; i < one.size(); ++i) worst = std::max(worst, (one[i] - two[i]).norm());
  // Round-off (1e-16 relative) amplified by ~300 steps of a colliding gas
  // stays many orders below a grain diameter; a real difference (a pair
  // missed or doubled by one thread) moves grains by ~1e-3 or more.
  EXPECT_LT(worst, 1e-9);
}


// advance(N) runs one step's second half kick and the next one's first half
// kick and drift as one pass; the grains come out the same bit for bit as N
// single steps (colliding, with rebuilds, walls and two health checks).
TEST(Steps, AdvanceIsStepByStepBitForBit) {
  Scene s = periodic_gas({false, true, false});
  s.gravity = Vec3(0, -1, 0);
  Simulation whole(s), single(s);
  kick(whole, 4), kick(single, 4);
  whole.advance(250);
  for (int k = 0; k < 250; ++k) single.step();
  EXPECT_GT(whole.neighbor_rebuilds(), 3);
  EXPECT_EQ(whole.step_index(), 250);
  EXPECT_EQ(single.step_index(), 250);
  EXPECT_EQ(state_by_id(whole), state_by_id(single));
}

// Contacts with static bodies are split between threads at whole grains (the
// kick's ranges, inside the pair term's region), and a grain's contacts are
// summed in list order on any number of threads: a world whose only contacts
// are with walls runs the same bit for bit on one thread and on two. A
// monolayer pressed between two walls 0.9 apart, each grain touching both,
// sliding and spinning against them (4 096 grains: the loops do split), its
// grains too far apart to touch each other. For a law with kVectorised the
// walls ride beside compute_lanes(), for another beside compute_rows().
template <class L>
void expect_wall_contacts_bit_for_bit(const L& law, double dt) {
  auto run = [&law, dt](int threads) {
    omp_set_num_threads(threads);
    Scene s = testing::empty_scene();
    s.box.lo = Vec3(0, 0, 0), s.box.hi = Vec3(96, 96, 0.9);
    s.box.periodic = {true, true, false};
    s.walls = {{"floor", Vec3(0, 0, 0), Vec3(0, 0, 1)}, {"lid", Vec3(0, 0, 0.9), Vec3(0, 0, -1)}};
    s.contacts.default_law = law;
    std::mt19937_64 rng(3);
    std::uniform_real_distribution<double> u(-1.0, 1.0);
    for (int a = 0; a < 64; ++a)
      for (int b = 0; b < 64; ++b)
        s.grains.push_back(
            testing::grain(Vec3(1.5 * a + 0.75, 1.5 * b + 0.75, 0.45 + 0.02 * u(rng)),
                           Vec3(0.2 * u(rng), 0.2 * u(rng), 0.0), 1.0, 1.0,
                           Vec3(5 * u(rng), 5 * u(rng), 5 * u(rng))));
    s.run.time_step = dt;
    Simulation sim(s);
    std::size_t wall_contacts = 0;
    for (const auto& t : sim.terms())
      if (std::string(t->name()) == "grain-wall") wall_contacts = t->stats(sim.grains()).contacts;
    EXPECT_EQ(wall_contacts, 8192u);
    EXPECT_EQ(threads_for(sim.grains().size()), threads) << "the wall contacts must really split";
    sim.advance(400);
    EXPECT_EQ(sim.contact_stats().contacts, 8192u) << "no grain-grain contact, none lost";
    return state_by_id(sim);
  };
  const auto one = run(1), two = run(2);
  omp_set_num_threads(1);
  ASSERT_EQ(one.size(), two.size());
  for (std::size_t k = 0; k < one.size(); ++k) ASSERT_EQ(one[k], two[k]) << "entry " << k;
}

TEST(Threads, WallContactsAreTheSameBitForBitOnOneAndTwoThreads) {
  LinearSpringDashpot l;
  l.k_n = 1e4, l.gamma_n = 5, l.mu = 0.5;
  expect_wall_contacts_bit_for_bit(l, 1e-3);
}

TEST(Threads, HertzMindlinWallContactsAreTheSameBitForBitOnOneAndTwoThreads) {
  HertzMindlin hm;
  hm.youngs_modulus = 1e5, hm.restitution = 0.8, hm.mu = 0.5;
  expect_wall_contacts_bit_for_bit(hm, 5e-4);  // within the guard's limit (7.2e-4)
}

// The pair loop against the law pair by pair over a brute-force search:
// tests/test_laws.cpp, for every law.

}  // namespace
}  // namespace granflow
