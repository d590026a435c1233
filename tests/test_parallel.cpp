// BlockDealer: every block of a loop dealt exactly once, a thread's own in
// order first, the others' from their back ends once its own are gone.
#include <gtest/gtest.h>
#include <omp.h>

#include <atomic>
#include <random>
#include <vector>

#include "granflow/parallel.hpp"

namespace granflow {
namespace {

std::vector<std::int32_t> drain(BlockDealer& dealer, int t) {
  std::vector<std::int32_t> got;
  for (std::int32_t b; (b = dealer.next(t)) >= 0;) got.push_back(b);
  return got;
}

TEST(BlockDealer, OneThreadTakesItsBlocksInOrder) {
  BlockDealer dealer;
  dealer.reset({0, 5});
  EXPECT_EQ(drain(dealer, 0), (std::vector<std::int32_t>{0, 1, 2, 3, 4}));
  EXPECT_EQ(dealer.next(0), -1) << "dealt out stays dealt out";
  dealer.reset({0, 2});
  EXPECT_EQ(drain(dealer, 0), (std::vector<std::int32_t>{0, 1})) << "reset() deals again";
  dealer.reset({3, 3});
  EXPECT_EQ(dealer.next(0), -1) << "no blocks";
}

// A thread whose own blocks are gone takes the others' from the back, so that
// what is left to their owner stays at the front, in order.
TEST(BlockDealer, AFreeThreadTakesTheOthersFromTheirEnds) {
  BlockDealer dealer;
  dealer.reset({0, 3, 7, 9});
  EXPECT_EQ(drain(dealer, 0), (std::vector<std::int32_t>{0, 1, 2, 6, 5, 4, 3, 8, 7}));
  EXPECT_EQ(dealer.next(1), -1);
  EXPECT_EQ(dealer.next(2), -1);

  dealer.reset({0, 3, 7, 9});
  EXPECT_EQ(dealer.next(1), 3);
  EXPECT_EQ(dealer.next(0), 0);
  EXPECT_EQ(drain(dealer, 2), (std::vector<std::int32_t>{7, 8, 2, 1, 6, 5, 4}))
      << "thread 2 goes on to thread 0's and then thread 1's, each from its end";
  EXPECT_EQ(dealer.next(1), -1);
  EXPECT_EQ(dealer.next(0), -1);
}

// Threads racing for the blocks: each block is dealt once, whoever wins it,
// and a thread's own blocks reach it in increasing order.
TEST(BlockDealer, RacingThreadsGetEachBlockOnce) {
  constexpr int kThreads = 4;
  std::mt19937 rng(7);
  BlockDealer dealer;
  int stolen = 0;
  for (int round = 0; round < 300; ++round) {
    std::vector<std::int32_t> first{0};
    for (int t = 0; t < kThreads; ++t)
      first.push_back(first.back() + static_cast<std::int32_t>(rng() % 40));
    dealer.reset(first);
    std::vector<std::vector<std::int32_t>> got(kThreads);
#pragma omp parallel num_threads(kThreads)
    {
      const int t = omp_get_thread_num();
      got[t] = drain(dealer, t);
    }
    std::vector<int> dealt(static_cast<std::size_t>(first.back()), 0);
    for (int t = 0; t < kThreads; ++t) {
      std::int32_t last_own = -1;
      for (std::int32_t b : got[t]) {
        ASSERT_GE(b, 0);
        ASSERT_LT(b, first.back());
        ++dealt[b];
        if (b >= first[t] && b < first[t + 1]) {
          EXPECT_GT(b, last_own) << "thread " << t << " took its own blocks out of order";
          last_own = b;
        } else {
          ++stolen;
        }
      }
    }
    for (std::size_t b = 0; b < dealt.size(); ++b)
      ASSERT_EQ(dealt[b], 1) << "block " << b << ", round " << round;
  }
  // (Whether any thread stole depends on the timing: recorded, not required.)
  RecordProperty("stolen", stolen);
}

}  // namespace
}  // namespace granflow
