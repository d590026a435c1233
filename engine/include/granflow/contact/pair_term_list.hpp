// PairTerm (pair_term.hpp): the list, its balance and the tangential history across rebuilds.
// Included by pair_term.hpp, after the class.
#pragma once

#include "granflow/contact/pair_term.hpp"

namespace granflow {

template <ContactLaw L, bool kFriction>
void PairTerm<L, kFriction>::list_pairs(
    const Grains& g, std::vector<std::pair<std::int64_t, std::int64_t>>& out) const {
  for (std::size_t i = 0; i + 1 < offsets_.size(); ++i)
    for (std::int32_t k = offsets_[i]; k < offsets_[i + 1]; ++k)
      out.emplace_back(g.id[i], g.id[partner_[k]]);
}

template <ContactLaw L, bool kFriction>
void PairTerm<L, kFriction>::stash(const Grains& g) {
  history_.stash([&](HistoryStash& into) { export_history(g, into); });
}

// Each thread a range of rows, in list order.
template <ContactLaw L, bool kFriction>
void PairTerm<L, kFriction>::export_history(const Grains& g, HistoryStash& out) const {
  const std::size_t n = offsets_.size() - 1;
  const int threads = threads_for(n);
  auto rows = [&](int t) { return std::pair{n * t / threads, n * (t + 1) / threads}; };
  history_.export_to(
      out, g.index_of_id.size(), threads,
      [&](int t) {
        const auto [begin, end] = rows(t);
        return std::pair<std::size_t, std::size_t>(offsets_[begin], offsets_[end]);
      },
      [&](int t, auto emit) {
        const auto [begin, end] = rows(t);
        for (std::size_t i = begin; i < end; ++i)
          for (std::int32_t k = offsets_[i]; k < offsets_[i + 1]; ++k)
            emit(static_cast<std::size_t>(k), g.id[i], g.id[partner_[k]]);
      });
}

template <ContactLaw L, bool kFriction>
void PairTerm<L, kFriction>::import_history(HistoryStash in) {
  history_.import(std::move(in));
}

template <ContactLaw L, bool kFriction>
void PairTerm<L, kFriction>::remap_stash(const std::vector<std::int64_t>& new_of_old,
                                         std::size_t count) {
  history_.remap(new_of_old, count);
}

template <ContactLaw L, bool kFriction>
void PairTerm<L, kFriction>::rebuild(const Grains& g, const NeighborSearch& search) {
  const std::size_t n = g.size();
  const double skin = search.skin();
  const int threads = threads_for(n);
  chunks_.resize(threads);
  // Each thread lists a contiguous range of grains; the concatenation is the
  // same whatever the thread count, so runs differ only in summation order.
  // The ranges are the last list's balanced ones (the grains have moved less
  // than the skin since, and the work of listing goes with the pairs found),
  // or equal counts when the grains or threads changed.
  if (split_.size() != static_cast<std::size_t>(threads) + 1 || split_.back() != n) {
    split_.resize(threads + 1);
    for (int t = 0; t <= threads; ++t) split_[t] = n * t / threads;
  }
  // One region: each thread lists its range, then (once all have, and the
  // arrays are sized) copies its part into place and restores its history.
#pragma omp parallel num_threads(threads)
  {
    const int t = omp_get_thread_num();
    Chunk& c = chunks_[t];
    c.partner.clear(), c.image.clear(), c.count.clear();
    const std::size_t begin = split_[t], end = split_[t + 1];
    NeighborSearch::Near& near = c.near;
    near.cell = -1;  // the cells were binned anew
    for (std::size_t i = begin; i < end; ++i) {
      search.gather_near(g, i, near);
      // Pairs counted from i's side (NeighborSearch::owns_pair: j > i)
      // within the sum of the radii plus the skin; the test for every point
      // around in one vectorised pass, then the few kept in order.
      const std::size_t m = near.size();
      c.keep.resize(m);
      const double xi = g.x[i], yi = g.y[i], zi = g.z[i], ri = g.radius[i];
      const std::int32_t self = static_cast<std::int32_t>(i);
      const std::int32_t* __restrict owner = near.owner.data();
      const double* __restrict px = near.x.data();
      const double* __restrict py = near.y.data();
      const double* __restrict pz = near.z.data();
      const double* __restrict pr = near.radius.data();
      std::uint8_t* __restrict keep = c.keep.data();
#pragma omp simd
      for (std::size_t q = 0; q < m; ++q) {
        const double dx = xi - px[q], dy = yi - py[q], dz = zi - pz[q];
        const double d2 = dx * dx + dy * dy + dz * dz;
        const double cut = ri + pr[q] + skin;
        keep[q] = NeighborSearch::owns_pair(self, owner[q]) & (d2 < cut * cut);
      }
      // Without a branch or a push_back: every point is written at the
      // count so far, which only a kept one advances. (The push_backs'
      // stores and reloads of the vectors' ends made this loop's time
      // swing by 2x with where the heap happened to put its arrays.)
      const std::size_t at = c.partner.size();
      c.partner.resize(at + m), c.image.resize(at + m);
      std::int32_t* __restrict to_partner = c.partner.data() + at;
      std::uint8_t* __restrict to_image = c.image.data() + at;
      const std::uint8_t* __restrict code = near.code.data();
      std::size_t count = 0;
      for (std::size_t q = 0; q < m; ++q) {
        to_partner[count] = owner[q];
        to_image[count] = code[q];
        count += keep[q];
      }
      c.partner.resize(at + count), c.image.resize(at + count);
      c.count.push_back(static_cast<std::int32_t>(count));
    }
#pragma omp barrier
#pragma omp single
    {
      std::size_t total = 0;
      for (Chunk& each : chunks_) each.base = total, total += each.partner.size();
      offsets_.resize(n + 1);
      offsets_[n] = static_cast<std::int32_t>(total);
      partner_.resize(total), image_.resize(total);
      if constexpr (kLanes) row_.resize(total);
      history_.resize(total);
    }  // (its closing barrier)
    const Vec3* shift = search.shifts().data();
    std::copy(c.partner.begin(), c.partner.end(),
              partner_.begin() + static_cast<std::ptrdiff_t>(c.base));
    std::copy(c.image.begin(), c.image.end(), image_.begin() + static_cast<std::ptrdiff_t>(c.base));
    std::size_t k = c.base;
    for (std::size_t i = begin; i < end; ++i) {
      offsets_[i] = static_cast<std::int32_t>(k);
      const std::size_t stop = k + static_cast<std::size_t>(c.count[i - begin]);
      if constexpr (kLanes)
        std::fill(row_.begin() + static_cast<std::ptrdiff_t>(k),
                  row_.begin() + static_cast<std::ptrdiff_t>(stop), static_cast<std::int32_t>(i));
      if constexpr (kFriction) {
        for (; k < stop; ++k) {
          Vec3 xi = Vec3::Zero();
          if (history_.has_stash() && may_touch(g, i, partner_[k], shift[image_[k]]))
            xi = history_.restore_pair(g.id[i], g.id[partner_[k]]);
          history_.set(k, xi);
        }
      }
      k = stop;
    }
  }
  shifts_ = search.shifts();
  balance(threads);
}

template <ContactLaw L, bool kFriction>
void PairTerm<L, kFriction>::balance(int threads) {
  const std::size_t n = offsets_.size() - 1;
  split_.assign(threads + 1, n);
  split_[0] = 0;
  const double total = static_cast<double>(offsets_[n]) + static_cast<double>(n);
  std::size_t i = 0;
  for (int t = 1; t < threads; ++t) {
    const double target = total * t / threads;
    while (i < n && static_cast<double>(offsets_[i]) + static_cast<double>(i) < target) ++i;
    split_[t] = i;
  }
  if constexpr (kLanes) {
    // compute_lanes()'s blocks: the list cut at whole rows into blocks of
    // about kBlockPairs entries (block_row_: each one's first row, then n);
    // thread t owns those from the first at or after split_[t] in passes
    // 1-2 (first_block_) and starts pass 3 there too, shifted by what
    // rebalance_pass3 learnt before (pass3_blocks_).
    const std::int32_t entries = offsets_[n];
    const std::int32_t count = std::max<std::int32_t>(1, (entries + kBlockPairs - 1) / kBlockPairs);
    block_.assign(1, 0), block_row_.assign(1, 0);
    std::size_t r = 0;
    for (std::int32_t b = 1; b < count; ++b) {
      const std::int32_t target =
          static_cast<std::int32_t>(static_cast<std::int64_t>(entries) * b / count);
      while (r < n && offsets_[r] < target) ++r;
      if (r >= n || offsets_[r] <= block_.back()) continue;
      block_.push_back(offsets_[r]), block_row_.push_back(static_cast<std::int32_t>(r));
    }
    block_.push_back(entries), block_row_.push_back(static_cast<std::int32_t>(n));
    const std::int32_t blocks = static_cast<std::int32_t>(block_.size()) - 1;
    first_block_.assign(threads + 1, blocks);
    first_block_[0] = 0;
    for (int t = 1; t < threads; ++t)
      first_block_[t] =
          static_cast<std::int32_t>(std::lower_bound(block_row_.begin(), block_row_.end() - 1,
                                                     static_cast<std::int32_t>(split_[t])) -
                                    block_row_.begin());
    if (pass3_moved_.size() != static_cast<std::size_t>(threads) + 1)
      pass3_moved_.assign(threads + 1, 0);
    pass3_blocks_.assign(first_block_.begin(), first_block_.end());
    for (int t = 1; t < threads; ++t)
      pass3_blocks_[t] =
          std::clamp(first_block_[t] + pass3_moved_[t], pass3_blocks_[t - 1], blocks);
    if (pass3_.size() < static_cast<std::size_t>(threads)) pass3_.resize(threads);
    // Pairs far apart in the list (partner - row over a quarter of the
    // grains) go to long_, in list order; short_reach_ bounds the others.
    long_span_ = static_cast<std::int32_t>(n / 4);
    long_.clear(), long_block_.clear();
    short_reach_ = 0;
    for (std::int32_t b = 0; b < blocks; ++b)
      for (std::int32_t k = block_[b]; k < block_[b + 1]; ++k) {
        const std::int32_t span = partner_[k] - row_[k];
        if (span > long_span_)
          long_.push_back(k), long_block_.push_back(b);
        else
          short_reach_ = std::max(short_reach_, span);
      }
  }
}

template <ContactLaw L, bool kFriction>
bool PairTerm<L, kFriction>::may_touch(const Grains& g, std::size_t i, std::int32_t j,
                                       const Vec3& shift) {
  const double dx = g.x[i] - g.x[j] - shift.x(), dy = g.y[i] - g.y[j] - shift.y(),
               dz = g.z[i] - g.z[j] - shift.z();
  const double rs = g.radius[i] + g.radius[j];
  return dx * dx + dy * dy + dz * dz < rs * rs * (1.0 + 1e-9);
}

}  // namespace granflow
