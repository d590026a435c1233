// PairTerm (pair_term.hpp): the vectorised three-pass loop for a law with kVectorised. Included by
// pair_term.hpp, after the class.
#pragma once

#include "granflow/contact/pair_term.hpp"

namespace granflow {

template <ContactLaw L, bool kFriction>
void PairTerm<L, kFriction>::compute_lanes(Grains& g, double dt, const GrainWork& by_grain,
                                           const GrainWork& on_complete) {
  const std::size_t n = g.size();
  const int threads = threads_for(n);
  if (split_.size() != static_cast<std::size_t>(threads) + 1 || split_.back() != n)
    balance(threads);
  const std::size_t total = static_cast<std::size_t>(offsets_[n]);
  touching_.resize(total), touch_.resize(total), code_.resize(total), out_.resize(6 * total);
  block_touch_.resize(block_.size() - 1);
  dealer_.reset(first_block_);
  GRANFLOW_PAIR_TERM_GRAINS(g);
  const std::int32_t* __restrict row = row_.data();
  GRANFLOW_PAIR_TERM_OUTPUTS(g);
  std::uint8_t* __restrict hit = touching_.data();
  std::int32_t* __restrict touch = touch_.data();
  std::int32_t* __restrict code = code_.data();
  // The per-contact outputs in six planes indexed like the list (a block's
  // touching contacts at its start): the force on i and n x f_t. (A
  // contact's six values stored together would be a group of six, which the
  // vectoriser cannot store.)
  double* __restrict ofx = out_.data();
  double* __restrict ofy = ofx + total;
  double* __restrict ofz = ofy + total;
  double* __restrict onx = ofz + total;
  double* __restrict ony = onx + total;
  double* __restrict onz = ony + total;
  std::int32_t* __restrict block_touch = block_touch_.data();
  const std::int32_t* __restrict block = block_.data();
  double sx[27], sy[27], sz[27];
  for (int c = 0; c < 27; ++c)
    sx[c] = shifts_[c].x(), sy[c] = shifts_[c].y(), sz[c] = shifts_[c].z();
  const typename L::Params* __restrict params = table_.grain.data();
  const int ns = table_.species;
#pragma omp parallel num_threads(threads)
  {
    const int t = omp_get_thread_num();
    ThreadTimes& spent = pass3_[t].times;
    const double began = omp_get_wtime();
    if (by_grain) by_grain(n * t / threads, n * (t + 1) / threads);
    const double paired = omp_get_wtime();
    spent.by_grain += paired - began;
    for (std::int32_t b; (b = dealer_.next(t)) >= 0;) {
      const std::int32_t kb = block[b], ke = block[b + 1];
      // 1. Which listed pairs touch; the others' history is cleared.
#pragma omp simd
      for (std::int32_t k = kb; k < ke; ++k) {
        const std::int32_t i = row[k], j = partner[k], c = image[k];
        const double dx = x[i] - x[j] - sx[c], dy = y[i] - y[j] - sy[c], dz = z[i] - z[j] - sz[c];
        const double rs = rad[i] + rad[j];
        const bool on = dx * dx + dy * dy + dz * dz < rs * rs;
        hit[k] = on;
        if constexpr (kFriction) {
          if (!on) hx[k] = hy[k] = hz[k] = 0.0;  // contact ended
        }
      }
      const std::int32_t nt = compact(hit + kb, image + kb, ke - kb, kb, touch + kb, code + kb);
      block_touch[b] = nt;
      // 2. Their forces, one contact per lane.
#pragma omp simd
      for (std::int32_t q = kb; q < kb + nt; ++q) {
        const std::int32_t k = touch[q], i = row[k], j = partner[k], c = code[q];
        const double dx = x[i] - x[j] - sx[c], dy = y[i] - y[j] - sy[c], dz = z[i] - z[j] - sz[c];
        const double ri = rad[i], rj = rad[j], rs = ri + rj;
        const double r = std::sqrt(dx * dx + dy * dy + dz * dz);
        const double inv = 1.0 / r;
        const double nx = dx * inv, ny = dy * inv, nz = dz * inv;
        const double mi = mass[i], mj = mass[j];
        const double ax = ri * wx[i] + rj * wx[j], ay = ri * wy[i] + rj * wy[j],
                     az = ri * wz[i] + rj * wz[j];
        const double ux = vx[i] - vx[j] - (ay * nz - az * ny);
        const double uy = vy[i] - vy[j] - (az * nx - ax * nz);
        const double uz = vz[i] - vz[j] - (ax * ny - ay * nx);
        double h0 = 0.0, h1 = 0.0, h2 = 0.0;
        if constexpr (kFriction) h0 = hx[k], h1 = hy[k], h2 = hz[k];
        double f0, f1, f2, t0, t1, t2;
        contact_force<L, kFriction>(params[spec[i] * ns + spec[j]], nx, ny, nz, rs - r, ux, uy, uz,
                                    mi * mj / (mi + mj), ri * rj / rs, dt, h0, h1, h2, f0, f1, f2,
                                    t0, t1, t2);
        if constexpr (kFriction) hx[k] = h0, hy[k] = h1, hz[k] = h2;
        ofx[q] = f0, ofy[q] = f1, ofz[q] = f2;
        onx[q] = ny * t2 - nz * t1, ony[q] = nz * t0 - nx * t2,
        onz[q] = nx * t1 - ny * t0;  // n x f_t
      }
    }
    const double arrived = omp_get_wtime();
    spent.pairs += arrived - paired;
#pragma omp barrier
    // 3. Onto the grains [lo, hi), contact by contact in list order.
    const double start = omp_get_wtime();
    spent.wait += start - arrived;
    const std::int32_t b0 = pass3_blocks_[t], b1 = pass3_blocks_[t + 1];
    const std::int32_t lo = block_row_[b0], hi = block_row_[b1];
    if (t > 0) add_reactions_from_before(g, t, lo, hi);
    const double reacted = omp_get_wtime();
    spent.reactions += reacted - start;
    for (std::int32_t b = b0; b < b1; ++b)
      for (std::int32_t q = block[b]; q < block[b] + block_touch[b]; ++q) {
        const std::int32_t k = touch[q], i = row[k], j = partner[k];
        const double f0 = ofx[q], f1 = ofy[q], f2 = ofz[q];
        fx[i] += f0, fy[i] += f1, fz[i] += f2;
        double t0 = 0.0, t1 = 0.0, t2 = 0.0;
        if constexpr (kFriction) {
          const double n0 = onx[q], n1 = ony[q], n2 = onz[q];
          const double ri = rad[i], rj = rad[j];
          tx[i] -= ri * n0, ty[i] -= ri * n1, tz[i] -= ri * n2;
          t0 = rj * n0, t1 = rj * n1, t2 = rj * n2;
        }
        if (j < hi) {  // (else a later thread's, j > i >= lo)
          fx[j] -= f0, fy[j] -= f1, fz[j] -= f2;
          if constexpr (kFriction) tx[j] -= t0, ty[j] -= t1, tz[j] -= t2;
        }
      }
    const double added = omp_get_wtime();
    spent.onto += added - reacted;
    if (on_complete) on_complete(static_cast<std::size_t>(lo), static_cast<std::size_t>(hi));
    const double done = omp_get_wtime();
    spent.kick += done - added;
    pass3_[t].seconds = done - start;
  }
  rebalance_pass3(threads);
  timed_threads_ = threads;
}

template <ContactLaw L, bool kFriction>
void PairTerm<L, kFriction>::add_reactions_from_before(Grains& g, int t, std::int32_t lo,
                                                       std::int32_t hi) {
  const std::int32_t* __restrict row = row_.data();
  const std::int32_t* __restrict partner = partner_.data();
  const std::int32_t* __restrict touch = touch_.data();
  const std::int32_t total = offsets_.back();
  const double* __restrict ofx = out_.data();
  const double* __restrict ofy = ofx + total;
  const double* __restrict ofz = ofy + total;
  const double* __restrict onx = ofz + total;
  const double* __restrict ony = onx + total;
  const double* __restrict onz = ony + total;
  auto react = [&](std::int32_t q, std::int32_t j) {
    g.fx[j] -= ofx[q], g.fy[j] -= ofy[q], g.fz[j] -= ofz[q];
    if constexpr (kFriction) {
      const double rj = g.radius[j];
      g.tx[j] -= rj * onx[q], g.ty[j] -= rj * ony[q], g.tz[j] -= rj * onz[q];
    }
  };
  // The long-range ones that touch, with their outputs' places q (found in
  // their block's touching entries, which are in list order).
  std::vector<std::pair<std::int32_t, std::int32_t>>& far = pass3_[t].far;
  far.clear();
  const std::int32_t first_k = offsets_[lo];
  for (std::size_t e = 0; e < long_.size() && long_[e] < first_k; ++e) {
    const std::int32_t k = long_[e], j = partner[k];
    if (j < lo || j >= hi) continue;
    const std::int32_t b = long_block_[e];
    const std::int32_t* from = touch + block_[b];
    const std::int32_t* to = from + block_touch_[b];
    const std::int32_t* at = std::lower_bound(from, to, k);
    if (at != to && *at == k) far.emplace_back(k, static_cast<std::int32_t>(at - touch));
  }
  std::size_t next_far = 0;
  const std::int32_t from_row = std::max<std::int32_t>(0, lo - short_reach_);
  const std::int32_t b_first =
      static_cast<std::int32_t>(std::upper_bound(block_row_.begin(), block_row_.end(), from_row) -
                                block_row_.begin()) -
      1;
  for (std::int32_t b = std::max<std::int32_t>(0, b_first); b < pass3_blocks_[t]; ++b)
    for (std::int32_t q = block_[b]; q < block_[b] + block_touch_[b]; ++q) {
      const std::int32_t k = touch[q], i = row[k], j = partner[k];
      if (j < lo || j >= hi || j - i > long_span_) continue;
      for (; next_far < far.size() && far[next_far].first < k; ++next_far)
        react(far[next_far].second, partner[far[next_far].first]);
      react(q, j);
    }
  for (; next_far < far.size(); ++next_far)
    react(far[next_far].second, partner[far[next_far].first]);
}

template <ContactLaw L, bool kFriction>
void PairTerm<L, kFriction>::rebalance_pass3(int threads) {
  const std::int32_t blocks = static_cast<std::int32_t>(block_.size()) - 1;
  double sum = 0.0;
  for (int t = 0; t < threads; ++t) sum += pass3_[t].seconds;
  const double per_block = sum / std::max<std::int32_t>(1, blocks);
  for (int t = 1; t < threads; ++t) {
    const double below = pass3_[t - 1].seconds, above = pass3_[t].seconds;
    if (below > above + per_block && pass3_blocks_[t] - 1 > pass3_blocks_[t - 1])
      --pass3_blocks_[t];
    else if (above > below + per_block && pass3_blocks_[t] + 1 < pass3_blocks_[t + 1])
      ++pass3_blocks_[t];
    pass3_moved_[t] = pass3_blocks_[t] - first_block_[t];
  }
}

template <ContactLaw L, bool kFriction>
std::int32_t PairTerm<L, kFriction>::compact(const std::uint8_t* __restrict hit,
                                             const std::uint8_t* __restrict image, std::int32_t m,
                                             std::int32_t base, std::int32_t* __restrict touch,
                                             std::int32_t* __restrict code) {
  std::int32_t nt = 0, q = 0;
#if defined(__AVX512F__) && defined(__AVX512BW__) && defined(__AVX512VL__)
  // Sixteen at a time: compressed in a register, then stored whole (the
  // stores end at or before q + 16 <= m; compressing straight to memory is
  // slow on some cores).
  const __m512i iota = _mm512_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15);
  for (; q + 16 <= m; q += 16) {
    const __m128i h = _mm_loadu_si128(reinterpret_cast<const __m128i*>(hit + q));
    const __mmask16 on = _mm_test_epi8_mask(h, h);
    const __m512i index = _mm512_add_epi32(_mm512_set1_epi32(base + q), iota);
    const __m512i image16 = _mm512_maskz_cvtepu8_epi32(
        0xffff, _mm_loadu_si128(reinterpret_cast<const __m128i*>(image + q)));
    _mm512_storeu_si512(touch + nt, _mm512_maskz_compress_epi32(on, index));
    _mm512_storeu_si512(code + nt, _mm512_maskz_compress_epi32(on, image16));
    nt += __builtin_popcount(on);
  }
#endif
  for (; q < m; ++q) {
    touch[nt] = base + q;
    code[nt] = image[q];
    nt += hit[q];
  }
  return nt;
}

}  // namespace granflow
