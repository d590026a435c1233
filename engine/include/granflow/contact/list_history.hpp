// The tangential history of a contact term's list, written once for every
// term (the grain pairs, the static bodies): a stored displacement per list
// entry, and the stash that carries it across a neighbour-list rebuild by
// grain id (grain indices change when grains are sorted; ids never do).
//
// A rebuild goes: stash() (export_to() the entries that carry history, keyed by grain
// id and partner key: the partner's id, or a static body's negative feature
// code), remap() if grains were removed, the new list, then restore() for
// each new entry. Checkpoints write export_to()'s entries and give them back
// through import(), which the next rebuild restores from instead.
#pragma once

#include <omp.h>

#include <cstdint>
#include <vector>

#include "granflow/history.hpp"
#include "granflow/vec.hpp"

namespace granflow {

template <bool kFriction>
class ListHistory {
 public:
  // The displacement of list entry k; empty when frictionless. Hot loops
  // read and write them through their data().
  std::vector<double> hx, hy, hz;

  std::size_t size() const { return hx.size(); }
  void resize(std::size_t m) {
    if constexpr (kFriction) hx.resize(m), hy.resize(m), hz.resize(m);
  }
  void assign_zero(std::size_t m) {
    if constexpr (kFriction) hx.assign(m, 0.0), hy.assign(m, 0.0), hz.assign(m, 0.0);
  }
  Vec3 at(std::size_t k) const { return Vec3(hx[k], hy[k], hz[k]); }
  void set(std::size_t k, const Vec3& xi) { hx[k] = xi.x(), hy[k] = xi.y(), hz[k] = xi.z(); }
  bool carries(std::size_t k) const { return carries_history(hx[k], hy[k], hz[k]); }

  // The entries that carry history into `out` (for grain ids [0, id_count)),
  // in list order, on `threads` threads: thread t takes the entries
  // part(t) = {first, end} (the parts, in thread order, cover the list) and
  // visit(t, emit) calls emit(k, a, b) for each of them in order, with its
  // grain's id a and its partner key b. Each thread counts its entries, then
  // writes them after the parts before it. Frictionless: an empty stash.
  template <class Part, class Visit>
  void export_to(HistoryStash& out, std::size_t id_count, int threads, Part part,
                 Visit visit) const {
    out.begin(id_count);
    if constexpr (kFriction) {
      std::vector<std::size_t> first(threads + 1, 0);
#pragma omp parallel num_threads(threads)
      {
        const int t = omp_get_thread_num();
        const auto [begin, end] = part(t);
        std::size_t count = 0;
        for (std::size_t k = begin; k < end; ++k) count += carries(k);
        first[t + 1] = count;
#pragma omp barrier
#pragma omp single
        {
          for (int s = 0; s < threads; ++s) first[s + 1] += first[s];
          out.resize(first[threads]);
        }  // (its closing barrier)
        std::size_t e = first[t];
        visit(t, [&](std::size_t k, std::int64_t a, std::int64_t b) {
          if (carries(k)) out.set(e++, a, b, at(k));
        });
      }
    }
    out.seal();
  }
  // Before a rebuild: export(stash) fills the term's own stash (with
  // export_to(), as for a checkpoint). Frictionless: nothing to keep.
  template <class Export>
  void stash(Export&& export_into) {
    if constexpr (kFriction) export_into(stash_);
  }
  // A checkpoint's entries: the next rebuild restores from them.
  void import(HistoryStash in) {
    if constexpr (kFriction) stash_ = std::move(in);
  }
  // Grains were removed after stash(): rename the stashed ids.
  void remap(const std::vector<std::int64_t>& new_of_old, std::size_t count) {
    if constexpr (kFriction) stash_.remap(new_of_old, count);
  }

  bool has_stash() const { return stash_.size() > 0; }
  // The stashed displacement of (a, b), zero if none.
  Vec3 restore(std::int64_t a, std::int64_t b) const { return stash_.find(a, b); }
  // Of a grain pair, which may have been listed from either side: (a, b)'s,
  // else minus (b, a)'s. (A pair with no history gets +0, never -0, whichever
  // stash it is restored from: a checkpoint's restores bit for bit.)
  Vec3 restore_pair(std::int64_t a, std::int64_t b) const {
    Vec3 xi = stash_.find(a, b);
    if (xi.isZero(0.0)) {
      const Vec3 back = stash_.find(b, a);
      if (!back.isZero(0.0)) xi = -back;
    }
    return xi;
  }

 private:
  HistoryStash stash_;
};

}  // namespace granflow
