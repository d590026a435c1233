// The grain-pair contact term: the neighbour search's half list of grain
// pairs, their tangential history and the pair loop, for one law. Its parts:
//   pair_term_list.hpp   the list: rebuild, balance, the history across rebuilds
//   pair_term_rows.hpp   the row loop (any law) and the contact statistics
//   pair_term_lanes.hpp  the vectorised three-pass loop (a law with kVectorised)
#pragma once

#include <omp.h>
#if defined(__AVX512F__) && defined(__AVX512BW__) && defined(__AVX512VL__)
#include <immintrin.h>  // PairTerm::compact()
#endif

#include <algorithm>
#include <array>
#include <cstdint>
#include <utility>
#include <vector>

#include "granflow/contact/list_history.hpp"
#include "granflow/contact/term.hpp"
#include "granflow/parallel.hpp"

namespace granflow {

// Grain-grain contacts over the neighbour search's half list. The search's
// cells are at least its range (the largest diameter) plus the skin wide, so
// the 27 cells around a grain hold every partner within r_i + r_j + skin.
template <ContactLaw L, bool kFriction>
class PairTerm final : public ContactTerm {
 public:
  explicit PairTerm(LawTable<L> table) : table_(std::move(table)) {}

  const char* name() const override { return "grain-grain"; }
  // Kept by compute_lanes() (a law with kVectorised): omp_get_wtime at each
  // of its phases, six calls per thread per step.
  std::vector<ThreadTimes> thread_times() const override {
    std::vector<ThreadTimes> out;
    for (int t = 0; t < timed_threads_; ++t) out.push_back(pass3_[t].times);
    return out;
  }
  std::size_t list_size() const override { return partner_.size(); }
  std::size_t history_size() const override { return history_.size(); }

  void list_pairs(const Grains& g,
                  std::vector<std::pair<std::int64_t, std::int64_t>>& out) const override;

  void stash(const Grains& g) override;

  // The entries in list order, each thread a range of rows: it counts its
  // entries, then writes them after the ranges before it.
  void export_history(const Grains& g, HistoryStash& out) const override;

  void import_history(HistoryStash in) override;

  void remap_stash(const std::vector<std::int64_t>& new_of_old, std::size_t count) override;

  void rebuild(const Grains& g, const NeighborSearch& search) override;

  // The pair loop: compute_lanes() for a law with kVectorised, else
  // compute_rows(). Either adds the forces and torques onto g's.
  void compute(Grains& g, double dt) override { compute_with_grain_work(g, dt, nullptr, nullptr); }

  GrainWorkDone compute_with_grain_work(Grains& g, double dt, const GrainWork& by_grain,
                                        const GrainWork& on_complete) override;

 private:
  // The hot loop (for a law with kVectorised, compute_lanes() below does
  // the same in vectorised passes). Arrays are read through restrict-qualified
  // raw pointers hoisted out of the loop (the compiler cannot otherwise prove
  // that the force stores leave the vectors' own pointers alone, and reloads
  // them).
  //
  // Threads: thread t takes the grains [split_[t], split_[t + 1]) as i (ranges
  // of equal work, balance()) and owns their force entries. A pair's reaction
  // on j goes straight into j's entry when t owns j too; otherwise (j lies in
  // a later thread's range: the half list has j > i) it is queued and added
  // after the loop, queue by queue in thread order, so a run is the same bit
  // for bit at the same thread count. With the grains sorted by cell, longest
  // axis slowest (NeighborSearch), a range is a slab of the box and only the
  // pairs across its faces queue. The by-grain work (by_grain)
  // goes first, each thread its grains, and a barrier after it: this loop's
  // ranges are not the kick's.
  void compute_rows(Grains& g, double dt, const GrainWork& by_grain);

  // After the loop: the queued reactions, queue by queue in thread order.
  void add_queued(Grains& g, int threads) const;

  // The loop for a law with kVectorised: the same contacts and forces as
  // compute_rows() above, in three passes. (1) Which listed pairs touch, for
  // all at once (vectorised), the others' history cleared, and the touching
  // ones compacted. (2) Their forces, one contact per vector lane. These two
  // are the bulk of the work and write nothing shared (a pair's history and
  // outputs are its own), so they go in blocks of the list, dealt to the
  // threads as they come free (BlockDealer): a thread on a slower or busier
  // core takes fewer. (3) The forces onto the grains, contact by contact in
  // list order (both grains' entries at once: a row's own sum would cost a
  // pass over every grain, and a hard-to-predict branch per row), each thread
  // for the grains of a run of whole blocks (pass3_blocks_): first the reactions onto
  // them from earlier threads' rows (add_reactions_from_before), then its
  // blocks, a reaction on a later thread's grain left to that thread. Every
  // grain's pair forces are thus summed in list order whatever the threads
  // and wherever the runs end, so the runs follow the threads' speeds from
  // step to step (rebalance_pass3) and a run is the same bit for bit on any
  // number of threads. A thread's grains are then complete: it calls
  // on_complete(), the kick, on them at once. The by-grain work (by_grain)
  // goes first, each thread its own grains (passes 1-2
  // write no grain's force): a thread busy with the plate's or an insert's
  // contacts takes fewer blocks.
  void compute_lanes(Grains& g, double dt, const GrainWork& by_grain, const GrainWork& on_complete);

  // Pass 3's reactions onto thread t's grains [lo, hi) from the rows before
  // lo, in list order: the short-range pairs (partner - row <= short_reach_) lie
  // in the blocks from row lo - short_reach_, the long-range ones (periodic
  // images across the sort's slowest axis: few) are in long_; the two
  // streams are merged by list index.
  void add_reactions_from_before(Grains& g, int t, std::int32_t lo, std::int32_t hi);

  // Moves each boundary between two threads' pass-3 runs one block towards
  // the thread that took less time on its last (whose core is the faster or
  // the less busy one now), when they differ by more than a block's time.
  // What a thread adds does not depend on where its run ends.
  void rebalance_pass3(int threads);

  // Writes the list indices base + q of the m entries q with hit[q] set, and
  // their image codes, in order to touch and code; returns their count.
  // Never writes past touch[m - 1], code[m - 1].
  static std::int32_t compact(const std::uint8_t* __restrict hit,
                              const std::uint8_t* __restrict image, std::int32_t m,
                              std::int32_t base, std::int32_t* __restrict touch,
                              std::int32_t* __restrict code);

 public:
  // Each thread sums a range of rows; the ranges' results are merged in order
  // (the largest overlap the first of its value in list order, as on one
  // thread; the energy's last bits depend on the thread count).
  ContactStats stats(const Grains& g, const std::vector<char>* own = nullptr) const override;
  bool between_grains() const override { return true; }

 private:
  ContactStats stats_rows(const Grains& g, const std::vector<char>* own, std::size_t begin,
                          std::size_t end) const;

  // Splits the grains into `threads` contiguous ranges of about equal work,
  // work being the listed pairs plus one per grain (a grain's own loads and
  // stores): the density and the contacts per grain vary across the box (the
  // free fall below the slot has almost none), so ranges of equal grain counts
  // leave one thread waiting at the barrier. The split depends only on the
  // list, so a compute_rows() run stays the same bit for bit at the same
  // thread count.
  void balance(int threads);

  // Whether pair (i, j) with that image shift may touch: a listed pair that
  // does not has its history cleared by the next compute() anyway, so
  // rebuild() looks up only these (a quarter of the list in the channel). The
  // margin covers any rounding by which compute()'s test could differ.
  static bool may_touch(const Grains& g, std::size_t i, std::int32_t j, const Vec3& shift);

  // Whether the law runs in compute_lanes() (law.hpp, kVectorised).
  static constexpr bool kLanes = L::kVectorised;
  static constexpr std::int32_t kBlockPairs = 2048;

  // One per thread, each on cache lines of its own: a thread's push_back
  // writes its vectors' ends, which must not share a line with another
  // thread's (docs/engine.md, "What the parts cost").
  struct alignas(64) Chunk {
    std::vector<std::int32_t> partner, count;
    std::vector<std::uint8_t> image;
    NeighborSearch::Near near;       // scratch: the points around the current cell
    std::vector<std::uint8_t> keep;  // scratch: which of them are listed
    std::size_t base = 0;            // where its entries go in the list
  };
  // A reaction on a grain of a later thread's range: force and torque to
  // subtract from j's entries.
  struct Reaction {
    std::int32_t j;
    Vec3 f, t;
  };
  struct alignas(64) Queue {  // one per thread, on lines of its own (as Chunk)
    std::vector<Reaction> items;
  };

  LawTable<L> table_;
  std::array<Vec3, 27> shifts_{};
  std::vector<std::int32_t> offsets_{0};
  std::vector<std::int32_t> row_;  // each entry's grain i (kLanes only: compute_lanes reads it)
  std::vector<std::int32_t> partner_;
  std::vector<std::uint8_t> image_;
  ListHistory<kFriction> history_;  // indexed like the list
  std::vector<Chunk> chunks_;
  std::vector<Queue> queues_;  // kept warm
  // compute_lanes()'s scratch, indexed like the list: whether an entry
  // touches; a block's touching entries' indices and image codes and their
  // outputs (six planes) from the block's start; then per block how many touch.
  std::vector<std::uint8_t> touching_;
  std::vector<std::int32_t> touch_, code_, block_touch_;
  std::vector<double> out_;
  std::vector<std::int32_t> block_{0, 0},
      block_row_{0, 0};  // the blocks' list starts and first rows, then the list's end and n
  std::vector<std::int32_t> first_block_{
      0, 1};  // thread t's blocks in passes 1-2: [first_block_[t], first_block_[t + 1])
  std::vector<std::int32_t> pass3_blocks_{0, 1},
      pass3_moved_;           // its blocks in pass 3, and how far rebalance_pass3 moved them
  struct alignas(64) Pass3 {  // per thread: its last pass 3's time, and scratch
    double seconds = 0.0;
    std::vector<std::pair<std::int32_t, std::int32_t>> far;
    ThreadTimes times;  // summed over the steps (thread_times)
  };
  std::vector<Pass3> pass3_;
  int timed_threads_ = 0;  // the threads of the last compute_lanes() (thread_times)
  std::vector<std::int32_t> long_,
      long_block_;  // list entries with partner - row > long_span_, and their blocks
  std::int32_t long_span_ = 0, short_reach_ = 0;
  BlockDealer dealer_;
  std::vector<std::size_t> split_{0, 0};  // thread t's grains: [split_[t], split_[t + 1])
};

}  // namespace granflow

// The grains' state (GRANFLOW_PAIR_TERM_GRAINS) and the candidate list's
// partners and images, the tangential history and the force and torque
// accumulators (GRANFLOW_PAIR_TERM_OUTPUTS) of a PairTerm member, as
// restrict-qualified locals named as both loops use them; each loop declares
// its own row index between the two, where it always stood (the same code).
// Macros, not a struct: GCC honours restrict on local pointers, not on a
// struct's members, and the loops vectorise only with it.
#define GRANFLOW_PAIR_TERM_GRAINS(g)                \
  const double* __restrict x = (g).x.data();        \
  const double* __restrict y = (g).y.data();        \
  const double* __restrict z = (g).z.data();        \
  const double* __restrict vx = (g).vx.data();      \
  const double* __restrict vy = (g).vy.data();      \
  const double* __restrict vz = (g).vz.data();      \
  const double* __restrict wx = (g).wx.data();      \
  const double* __restrict wy = (g).wy.data();      \
  const double* __restrict wz = (g).wz.data();      \
  const double* __restrict rad = (g).radius.data(); \
  const double* __restrict mass = (g).mass.data();  \
  const std::int32_t* __restrict spec = (g).species.data()
#define GRANFLOW_PAIR_TERM_OUTPUTS(g)                       \
  const std::int32_t* __restrict partner = partner_.data(); \
  const std::uint8_t* __restrict image = image_.data();     \
  double* __restrict hx = history_.hx.data();               \
  double* __restrict hy = history_.hy.data();               \
  double* __restrict hz = history_.hz.data();               \
  double* __restrict fx = (g).fx.data();                    \
  double* __restrict fy = (g).fy.data();                    \
  double* __restrict fz = (g).fz.data();                    \
  double* __restrict tx = (g).tx.data();                    \
  double* __restrict ty = (g).ty.data();                    \
  double* __restrict tz = (g).tz.data()

#include "granflow/contact/pair_term_lanes.hpp"
#include "granflow/contact/pair_term_list.hpp"
#include "granflow/contact/pair_term_rows.hpp"
