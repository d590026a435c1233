// How many OpenMP threads a loop over n grains gets. Each parallel region
// costs a fork and a barrier; below a few thousand grains per thread that
// costs more than it saves, and on a machine whose cores are busy with other
// work a barrier may wait a whole scheduler time slice for a descheduled
// thread. Small worlds therefore run on one thread whatever --threads says.
#pragma once

#include <omp.h>

#include <algorithm>
#include <atomic>
#include <cstddef>
#include <cstdint>
#include <memory>
#include <vector>

namespace granflow {

inline constexpr std::size_t kGrainsPerThread = 2000;

inline int threads_for(std::size_t n) {
  const int wanted = static_cast<int>(std::max<std::size_t>(1, n / kGrainsPerThread));
  return std::clamp(wanted, 1, omp_get_max_threads());
}

// Deals the blocks of a loop out to the threads of a parallel region as they
// come free. Thread t owns the blocks [first[t], first[t + 1]) and takes them
// from the front, in order; with its own gone, it takes the other threads'
// from their back ends, so that a thread on a slower core does less and each
// still does mostly its own (the data it touched the step before). Every
// block is handed out exactly once per reset(); which thread gets it depends
// on timing, so what a block computes must not.
class BlockDealer {
 public:
  // Before the region (not thread-safe).
  void reset(const std::vector<std::int32_t>& first) {
    const std::size_t threads = first.size() - 1;
    if (threads > capacity_) ranges_ = std::make_unique<Range[]>(threads), capacity_ = threads;
    threads_ = static_cast<int>(threads);
    for (std::size_t t = 0; t < threads; ++t)
      ranges_[t].span.store(pack(first[t], first[t + 1]), std::memory_order_relaxed);
  }
  // The next block for thread t, or -1 when all are dealt.
  std::int32_t next(int t) {
    std::int32_t b = take(ranges_[t], true);
    for (int s = 1; b < 0 && s < threads_; ++s) b = take(ranges_[(t + s) % threads_], false);
    return b;
  }

 private:
  // A range's blocks not yet dealt, [front, back), in one word so that the
  // owner and a thief cannot both take its last.
  struct alignas(64) Range {
    std::atomic<std::uint64_t> span{0};
  };
  static std::uint64_t pack(std::int32_t front, std::int32_t back) {
    return static_cast<std::uint32_t>(front) |
           static_cast<std::uint64_t>(static_cast<std::uint32_t>(back)) << 32;
  }
  static std::int32_t take(Range& r, bool from_front) {
    std::uint64_t span = r.span.load(std::memory_order_relaxed);
    for (;;) {
      const auto front = static_cast<std::int32_t>(span & 0xffffffffu),
                 back = static_cast<std::int32_t>(span >> 32);
      if (front >= back) return -1;
      const std::uint64_t rest = from_front ? pack(front + 1, back) : pack(front, back - 1);
      if (r.span.compare_exchange_weak(span, rest, std::memory_order_relaxed))
        return from_front ? front : back - 1;
    }
  }
  std::unique_ptr<Range[]> ranges_;
  std::size_t capacity_ = 0;
  int threads_ = 0;
};

}  // namespace granflow
