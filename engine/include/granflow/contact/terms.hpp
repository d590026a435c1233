// Contact terms: the families of contacts a world is assembled from (grain
// pairs, grains against planar walls, ...). Each term owns its contact list and
// the tangential history beside it, and evaluates every contact through one
// law. The term is chosen once, at assembly, for the scene's law and for
// whether it has friction at all: the step loop makes one virtual call per
// term, never one per contact, and a frictionless scene keeps no history.
#pragma once

#include <omp.h>
#if defined(__AVX512F__) && defined(__AVX512BW__) && defined(__AVX512VL__)
#include <immintrin.h>  // PairTerm::compact()
#endif

#include <algorithm>
#include <cstdint>
#include <functional>
#include <string>
#include <vector>

#include "granflow/contact/law.hpp"
#include "granflow/history.hpp"
#include "granflow/neighbor.hpp"
#include "granflow/parallel.hpp"
#include "granflow/world.hpp"

namespace granflow {

struct ContactStats {
  std::size_t contacts = 0;        // touching pairs
  double elastic_energy = 0.0;     // normal and tangential springs
  double max_overlap_ratio = 0.0;  // largest overlap / smaller diameter of the pair
  // The contact with that overlap: grain ids (b = -1 for a static body) and
  // the name of its term ("grain-grain", "grain-wall", ...); -1 and null when
  // nothing touches.
  std::int64_t worst_a = -1, worst_b = -1;
  const char* worst_term = nullptr;
};

// What boundaries can change during a run.
struct BoundaryState {
  bool slot_open = false;
};

class ContactTerm {
 public:
  virtual ~ContactTerm() = default;
  virtual const char* name() const = 0;
  // Before the neighbour search rebuilds (and may reorder grains): keep the
  // tangential history of touching contacts by grain id.
  virtual void stash(const Grains& g) = 0;
  // Checkpoints: the tangential history of the current list by grain id, the
  // entries stash() would keep, into `out` (emptied first; nothing for a
  // frictionless term) ...
  virtual void export_history(const Grains& g, HistoryStash& out) const = 0;
  // ... and back: the next rebuild() restores the history from `in` instead
  // of from its own list.
  virtual void import_history(HistoryStash in) = 0;
  // Grains were removed after stash(): rename the stashed ids.
  virtual void remap_stash(const std::vector<std::int64_t>& new_of_old, std::size_t count) = 0;
  // After it: rebuild the contact list and restore the stashed history.
  virtual void rebuild(const Grains& g, const NeighborSearch& search) = 0;
  // Adds this term's forces and torques to the grains.
  virtual void compute(Grains& g, double dt) = 0;
  // Terms whose every list entry acts on one grain only, listed in grain
  // order (the static bodies), can add their forces range by range of
  // grains: compute_grains() adds those on the grains [begin, end) and writes
  // nothing else shared, so threads may run it on disjoint ranges at once. A
  // grain's forces are summed in list order whatever the ranges.
  virtual bool by_grain() const { return false; }
  virtual void compute_grains(Grains& /*g*/, double /*dt*/, std::size_t /*begin*/, std::size_t /*end*/) {}
  // Like compute(), and a term with a parallel region over the grains (the
  // pair term) also calls beside(begin, end) in it, on each thread t of T for
  // the grains [n t / T, n (t + 1) / T) (those the first half kick gives
  // it), before it adds any force of its own, and says so (Hosted::beside):
  // other terms' by-grain work rides in its region (Simulation::add_forces).
  // Otherwise it says neither, without calling beside. Given `after` as
  // well, such a term may also call after(begin, end) on each thread for
  // grains whose forces it has completed (ranges that cover every grain
  // once), which is right only when no term adds forces after it
  // (Simulation::add_forces passes the second half kick so, the pair term
  // being the only term not by grain); it says whether it did
  // (Hosted::after).
  using GrainWork = std::function<void(std::size_t begin, std::size_t end)>;
  struct Hosted {
    bool beside = false, after = false;
  };
  virtual Hosted compute_hosting(Grains& g, double dt, const GrainWork& /*beside*/, const GrainWork& /*after*/) {
    compute(g, dt);
    return {};
  }
  virtual ContactStats stats(const Grains& g) const = 0;
  // Candidate contacts in the list (touching or within the skin).
  virtual std::size_t list_size() const = 0;
  // Tangential history entries held (0 when the scene is frictionless).
  virtual std::size_t history_size() const = 0;
  // The box or the boundaries changed (a channel's slot opened, its height
  // made periodic); the next rebuild follows.
  virtual void reconfigure(const Box& /*box*/, const BoundaryState& /*state*/) {}
  // The listed grain pairs as (id, id), for checks against brute force; terms
  // that are not grain pairs list nothing.
  virtual void list_pairs(const Grains&, std::vector<std::pair<std::int64_t, std::int64_t>>&) const {}
};

// Derived law parameters for every species pair, and for each species against
// a wall.
template <ContactLaw L>
struct LawTable {
  int species = 1;
  std::vector<typename L::Params> grain;  // species x species, symmetric
  std::vector<typename L::Params> wall;   // per species
  const typename L::Params& between(int a, int b) const { return grain[a * species + b]; }
  bool frictional() const {
    for (const auto& p : grain)
      if (L::friction(p) > 0.0) return true;
    for (const auto& p : wall)
      if (L::friction(p) > 0.0) return true;
    return false;
  }
};

// Grain-grain contacts over the neighbour search's half list. The search's
// cells are at least its range (the largest diameter) plus the skin wide, so
// the 27 cells around a grain hold every partner within r_i + r_j + skin.
template <ContactLaw L, bool kFriction>
class PairTerm final : public ContactTerm {
 public:
  explicit PairTerm(LawTable<L> table) : table_(std::move(table)) {}

  const char* name() const override { return "grain-grain"; }
  std::size_t list_size() const override { return partner_.size(); }
  std::size_t history_size() const override { return hx_.size(); }

  void list_pairs(const Grains& g,
                  std::vector<std::pair<std::int64_t, std::int64_t>>& out) const override {
    for (std::size_t i = 0; i + 1 < offsets_.size(); ++i)
      for (std::int32_t k = offsets_[i]; k < offsets_[i + 1]; ++k)
        out.emplace_back(g.id[i], g.id[partner_[k]]);
  }

  void stash(const Grains& g) override {
    if constexpr (kFriction) export_history(g, stash_);
  }

  // The entries in list order, each thread a range of rows: it counts its
  // entries, then writes them after the ranges before it.
  void export_history(const Grains& g, HistoryStash& out) const override {
    out.begin(g.size());
    if constexpr (kFriction) {
      const std::size_t n = offsets_.size() - 1;
      const int threads = threads_for(n);
      std::vector<std::size_t> first(threads + 1, 0);
#pragma omp parallel num_threads(threads)
      {
        const int t = omp_get_thread_num();
        const std::size_t begin = n * t / threads, end = n * (t + 1) / threads;
        std::size_t count = 0;
        for (std::int32_t k = offsets_[begin]; k < offsets_[end]; ++k) count += carries_history(hx_[k], hy_[k], hz_[k]);
        first[t + 1] = count;
#pragma omp barrier
#pragma omp single
        {
          for (int s = 0; s < threads; ++s) first[s + 1] += first[s];
          out.resize(first[threads]);
        }  // (its closing barrier)
        std::size_t e = first[t];
        for (std::size_t i = begin; i < end; ++i)
          for (std::int32_t k = offsets_[i]; k < offsets_[i + 1]; ++k)
            if (carries_history(hx_[k], hy_[k], hz_[k]))
              out.set(e++, g.id[i], g.id[partner_[k]], Vec3(hx_[k], hy_[k], hz_[k]));
      }
    }
    out.seal();
  }

  void import_history(HistoryStash in) override {
    if constexpr (kFriction) stash_ = std::move(in);
  }

  void remap_stash(const std::vector<std::int64_t>& new_of_old, std::size_t count) override {
    if constexpr (kFriction) stash_.remap(new_of_old, count);
  }

  void rebuild(const Grains& g, const NeighborSearch& search) override {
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
        if constexpr (kFriction) hx_.resize(total), hy_.resize(total), hz_.resize(total);
      }  // (its closing barrier)
      const Vec3* shift = search.shifts().data();
      std::copy(c.partner.begin(), c.partner.end(), partner_.begin() + static_cast<std::ptrdiff_t>(c.base));
      std::copy(c.image.begin(), c.image.end(), image_.begin() + static_cast<std::ptrdiff_t>(c.base));
      std::size_t k = c.base;
      for (std::size_t i = begin; i < end; ++i) {
        offsets_[i] = static_cast<std::int32_t>(k);
        const std::size_t stop = k + static_cast<std::size_t>(c.count[i - begin]);
        if constexpr (kLanes)
          std::fill(row_.begin() + static_cast<std::ptrdiff_t>(k), row_.begin() + static_cast<std::ptrdiff_t>(stop),
                    static_cast<std::int32_t>(i));
        if constexpr (kFriction) {
          for (; k < stop; ++k) {
            Vec3 xi = Vec3::Zero();
            if (stash_.size() > 0 && may_touch(g, i, partner_[k], shift[image_[k]])) {
              const std::int64_t ia = g.id[i], ib = g.id[partner_[k]];
              xi = stash_.find(ia, ib);
              if (xi.isZero(0.0)) {  // listed the other way round before?
                const Vec3 back = stash_.find(ib, ia);
                // (A pair with no history gets +0, never -0, whichever stash
                // it is restored from: a checkpoint's restores bit for bit.)
                if (!back.isZero(0.0)) xi = -back;
              }
            }
            hx_[k] = xi.x(), hy_[k] = xi.y(), hz_[k] = xi.z();
          }
        }
        k = stop;
      }
    }
    shifts_ = search.shifts();
    balance(threads);
  }

  // The pair loop: compute_lanes() for a law with a force_lane(), else
  // compute_rows(). Either adds the forces and torques onto g's.
  void compute(Grains& g, double dt) override { compute_hosting(g, dt, nullptr, nullptr); }

  Hosted compute_hosting(Grains& g, double dt, const GrainWork& beside, const GrainWork& after) override {
    if constexpr (kLanes) {
      compute_lanes(g, dt, beside, after);
      return {true, static_cast<bool>(after)};
    } else {
      compute_rows(g, dt, beside);
      return {true, false};
    }
  }

 private:
  // The hot loop (for a law with a force_lane(), compute_lanes() below does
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
  // pairs across its faces queue. The by-grain work beside (compute_hosting)
  // goes first, each thread its grains, and a barrier after it: this loop's
  // ranges are not the kick's.
  void compute_rows(Grains& g, double dt, const GrainWork& beside) {
    const std::size_t n = g.size();
    const int threads = threads_for(n);
    if (queues_.size() < static_cast<std::size_t>(threads)) queues_.resize(threads);
    const double* __restrict x = g.x.data();
    const double* __restrict y = g.y.data();
    const double* __restrict z = g.z.data();
    const double* __restrict vx = g.vx.data();
    const double* __restrict vy = g.vy.data();
    const double* __restrict vz = g.vz.data();
    const double* __restrict wx = g.wx.data();
    const double* __restrict wy = g.wy.data();
    const double* __restrict wz = g.wz.data();
    const double* __restrict rad = g.radius.data();
    const double* __restrict mass = g.mass.data();
    const std::int32_t* __restrict spec = g.species.data();
    const std::int32_t* __restrict off = offsets_.data();
    const std::int32_t* __restrict partner = partner_.data();
    const std::uint8_t* __restrict image = image_.data();
    double* __restrict hx = hx_.data();
    double* __restrict hy = hy_.data();
    double* __restrict hz = hz_.data();
    double* __restrict fx = g.fx.data();
    double* __restrict fy = g.fy.data();
    double* __restrict fz = g.fz.data();
    double* __restrict tx = g.tx.data();
    double* __restrict ty = g.ty.data();
    double* __restrict tz = g.tz.data();
    const Vec3* __restrict shift = shifts_.data();
    const typename L::Params* __restrict params = table_.grain.data();
    const int ns = table_.species;
    if (split_.size() != static_cast<std::size_t>(threads) + 1 || split_.back() != n) balance(threads);
    const std::size_t* __restrict split = split_.data();
#pragma omp parallel num_threads(threads)
    {
      const int t = omp_get_thread_num();
      if (beside) {
        beside(n * t / threads, n * (t + 1) / threads);
#pragma omp barrier
      }
      const std::size_t begin = split[t], end = split[t + 1];
      std::vector<Reaction>& queue = queues_[t].items;
      queue.clear();
      for (std::size_t i = begin; i < end; ++i) {
        const Vec3 xi(x[i], y[i], z[i]);
        const Vec3 vi(vx[i], vy[i], vz[i]);
        const Vec3 wi(wx[i], wy[i], wz[i]);
        const double ri = rad[i], mi = mass[i];
        const typename L::Params* __restrict row = params + spec[i] * ns;
        Vec3 fi = Vec3::Zero(), ti = Vec3::Zero();
        for (std::int32_t k = off[i]; k < off[i + 1]; ++k) {
          const std::int32_t j = partner[k];
          const Vec3 d = xi - Vec3(x[j], y[j], z[j]) - shift[image[k]];
          const double rs = ri + rad[j];
          const double r2 = d.squaredNorm();
          if (r2 >= rs * rs) {
            if constexpr (kFriction) hx[k] = hy[k] = hz[k] = 0.0;  // contact ended
            continue;
          }
          const double r = std::sqrt(r2);
          const double rj = rad[j], mj = mass[j];
          ContactState s;
          s.n = d * (1.0 / r);
          s.delta = rs - r;
          // Surface velocities at the contact point: v_i - r_i w_i x n and v_j + r_j w_j x n.
          s.v_rel = vi - Vec3(vx[j], vy[j], vz[j]) - (ri * wi + rj * Vec3(wx[j], wy[j], wz[j])).cross(s.n);
          s.m_eff = mi * mj / (mi + mj);
          s.r_eff = ri * rj / rs;
          s.dt = dt;
          Vec3 h;
          if constexpr (kFriction) h = Vec3(hx[k], hy[k], hz[k]);
          const ContactForce c = L::template force<kFriction>(row[spec[j]], s, h);
          fi += c.f;
          Vec3 tj = Vec3::Zero();
          if constexpr (kFriction) {
            hx[k] = h.x(), hy[k] = h.y(), hz[k] = h.z();
            const Vec3 nxf = s.n.cross(c.f_t);
            ti -= ri * nxf;
            tj = rj * nxf;
          }
          if (static_cast<std::size_t>(j) < end) {
            fx[j] -= c.f.x(), fy[j] -= c.f.y(), fz[j] -= c.f.z();
            if constexpr (kFriction) tx[j] -= tj.x(), ty[j] -= tj.y(), tz[j] -= tj.z();
          } else {
            queue.push_back({j, c.f, tj});
          }
        }
        fx[i] += fi.x(), fy[i] += fi.y(), fz[i] += fi.z();
        tx[i] += ti.x(), ty[i] += ti.y(), tz[i] += ti.z();
      }
    }
    add_queued(g, threads);
  }

  // After the loop: the queued reactions, queue by queue in thread order.
  void add_queued(Grains& g, int threads) const {
    for (int t = 0; t < threads; ++t)
      for (const Reaction& q : queues_[t].items) {
        g.fx[q.j] -= q.f.x(), g.fy[q.j] -= q.f.y(), g.fz[q.j] -= q.f.z();
        if constexpr (kFriction) g.tx[q.j] -= q.t.x(), g.ty[q.j] -= q.t.y(), g.tz[q.j] -= q.t.z();
      }
  }

  // The loop for a law with a force_lane(): the same contacts and forces as
  // compute_rows() above, in three passes. (1) Which listed pairs touch, for
  // all at once (vectorised), the others' history cleared, and the touching
  // ones compacted. (2) Their forces, one contact per vector lane. These two
  // are the bulk of the work and write nothing shared (a pair's history and
  // outputs are its own), so they go in blocks of the list, dealt to the
  // threads as they come free (BlockDealer): a thread on a slower or busier
  // core takes fewer. (3) The forces onto the grains, contact by contact in
  // list order (both grains' entries at once: a row's own sum would cost a
  // pass over every grain, and a hard-to-predict branch per row), each thread
  // for the grains of a run of whole blocks (p3_): first the reactions onto
  // them from earlier threads' rows (add_reactions_from_before), then its
  // blocks, a reaction on a later thread's grain left to that thread. Every
  // grain's pair forces are thus summed in list order whatever the threads
  // and wherever the runs end, so the runs follow the threads' speeds from
  // step to step (rebalance_pass3) and a run is the same bit for bit on any
  // number of threads. A thread's grains are then complete: it calls
  // after(), the kick, on them at once. The by-grain work beside
  // (compute_hosting) goes first, each thread its own grains (passes 1-2
  // write no grain's force): a thread busy with the plate's or an insert's
  // contacts takes fewer blocks.
  void compute_lanes(Grains& g, double dt, const GrainWork& beside, const GrainWork& after) {
    const std::size_t n = g.size();
    const int threads = threads_for(n);
    if (split_.size() != static_cast<std::size_t>(threads) + 1 || split_.back() != n) balance(threads);
    const std::size_t total = static_cast<std::size_t>(offsets_[n]);
    hit_.resize(total), touch_.resize(total), code_.resize(total), out_.resize(6 * total);
    block_touch_.resize(block_.size() - 1);
    dealer_.reset(first_block_);
    const double* __restrict x = g.x.data();
    const double* __restrict y = g.y.data();
    const double* __restrict z = g.z.data();
    const double* __restrict vx = g.vx.data();
    const double* __restrict vy = g.vy.data();
    const double* __restrict vz = g.vz.data();
    const double* __restrict wx = g.wx.data();
    const double* __restrict wy = g.wy.data();
    const double* __restrict wz = g.wz.data();
    const double* __restrict rad = g.radius.data();
    const double* __restrict mass = g.mass.data();
    const std::int32_t* __restrict spec = g.species.data();
    const std::int32_t* __restrict row = row_.data();
    const std::int32_t* __restrict partner = partner_.data();
    const std::uint8_t* __restrict image = image_.data();
    double* __restrict hx = hx_.data();
    double* __restrict hy = hy_.data();
    double* __restrict hz = hz_.data();
    double* __restrict fx = g.fx.data();
    double* __restrict fy = g.fy.data();
    double* __restrict fz = g.fz.data();
    double* __restrict tx = g.tx.data();
    double* __restrict ty = g.ty.data();
    double* __restrict tz = g.tz.data();
    std::uint8_t* __restrict hit = hit_.data();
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
    for (int c = 0; c < 27; ++c) sx[c] = shifts_[c].x(), sy[c] = shifts_[c].y(), sz[c] = shifts_[c].z();
    const typename L::Params* __restrict params = table_.grain.data();
    const int ns = table_.species;
#pragma omp parallel num_threads(threads)
    {
      const int t = omp_get_thread_num();
      if (beside) beside(n * t / threads, n * (t + 1) / threads);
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
          const double ax = ri * wx[i] + rj * wx[j], ay = ri * wy[i] + rj * wy[j], az = ri * wz[i] + rj * wz[j];
          const double ux = vx[i] - vx[j] - (ay * nz - az * ny);
          const double uy = vy[i] - vy[j] - (az * nx - ax * nz);
          const double uz = vz[i] - vz[j] - (ax * ny - ay * nx);
          double h0 = 0.0, h1 = 0.0, h2 = 0.0;
          if constexpr (kFriction) h0 = hx[k], h1 = hy[k], h2 = hz[k];
          double f0, f1, f2, t0, t1, t2;
          L::template force_lane<kFriction>(params[spec[i] * ns + spec[j]], nx, ny, nz, rs - r, ux, uy, uz,
                                            mi * mj / (mi + mj), dt, h0, h1, h2, f0, f1, f2, t0, t1, t2);
          if constexpr (kFriction) hx[k] = h0, hy[k] = h1, hz[k] = h2;
          ofx[q] = f0, ofy[q] = f1, ofz[q] = f2;
          onx[q] = ny * t2 - nz * t1, ony[q] = nz * t0 - nx * t2, onz[q] = nx * t1 - ny * t0;  // n x f_t
        }
      }
#pragma omp barrier
      // 3. Onto the grains [lo, hi), contact by contact in list order.
      const double start = omp_get_wtime();
      const std::int32_t b0 = p3_[t], b1 = p3_[t + 1];
      const std::int32_t lo = block_row_[b0], hi = block_row_[b1];
      if (t > 0) add_reactions_from_before(g, t, lo, hi);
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
      if (after) after(static_cast<std::size_t>(lo), static_cast<std::size_t>(hi));
      pass3_[t].seconds = omp_get_wtime() - start;
    }
    rebalance_pass3(threads);
  }

  // Pass 3's reactions onto thread t's grains [lo, hi) from the rows before
  // lo, in list order: the short-range pairs (partner - row <= w_short_) lie
  // in the blocks from row lo - w_short_, the long-range ones (periodic
  // images across the sort's slowest axis: few) are in long_; the two
  // streams are merged by list index.
  void add_reactions_from_before(Grains& g, int t, std::int32_t lo, std::int32_t hi) {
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
    const std::int32_t from_row = std::max<std::int32_t>(0, lo - w_short_);
    const std::int32_t b_first =
        static_cast<std::int32_t>(std::upper_bound(block_row_.begin(), block_row_.end(), from_row) - block_row_.begin()) - 1;
    for (std::int32_t b = std::max<std::int32_t>(0, b_first); b < p3_[t]; ++b)
      for (std::int32_t q = block_[b]; q < block_[b] + block_touch_[b]; ++q) {
        const std::int32_t k = touch[q], i = row[k], j = partner[k];
        if (j < lo || j >= hi || j - i > long_span_) continue;
        for (; next_far < far.size() && far[next_far].first < k; ++next_far) react(far[next_far].second, partner[far[next_far].first]);
        react(q, j);
      }
    for (; next_far < far.size(); ++next_far) react(far[next_far].second, partner[far[next_far].first]);
  }

  // Moves each boundary between two threads' pass-3 runs one block towards
  // the thread that took less time on its last (whose core is the faster or
  // the less busy one now), when they differ by more than a block's time.
  // What a thread adds does not depend on where its run ends.
  void rebalance_pass3(int threads) {
    const std::int32_t blocks = static_cast<std::int32_t>(block_.size()) - 1;
    double sum = 0.0;
    for (int t = 0; t < threads; ++t) sum += pass3_[t].seconds;
    const double per_block = sum / std::max<std::int32_t>(1, blocks);
    for (int t = 1; t < threads; ++t) {
      const double below = pass3_[t - 1].seconds, above = pass3_[t].seconds;
      if (below > above + per_block && p3_[t] - 1 > p3_[t - 1]) --p3_[t];
      else if (above > below + per_block && p3_[t] + 1 < p3_[t + 1]) ++p3_[t];
      p3_shift_[t] = p3_[t] - first_block_[t];
    }
  }

  // Writes the list indices base + q of the m entries q with hit[q] set, and
  // their image codes, in order to touch and code; returns their count.
  // Never writes past touch[m - 1], code[m - 1].
  static std::int32_t compact(const std::uint8_t* __restrict hit, const std::uint8_t* __restrict image,
                              std::int32_t m, std::int32_t base, std::int32_t* __restrict touch,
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
      const __m512i image16 = _mm512_maskz_cvtepu8_epi32(0xffff, _mm_loadu_si128(reinterpret_cast<const __m128i*>(image + q)));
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

 public:
  // Each thread sums a range of rows; the ranges' results are merged in order
  // (the largest overlap the first of its value in list order, as on one
  // thread; the energy's last bits depend on the thread count).
  ContactStats stats(const Grains& g) const override {
    const std::size_t n = offsets_.size() - 1;
    const int threads = threads_for(n);
    std::vector<ContactStats> part(threads);
#pragma omp parallel num_threads(threads)
    {
      const int t = omp_get_thread_num();
      part[t] = stats_rows(g, n * t / threads, n * (t + 1) / threads);
    }
    ContactStats out;
    for (const ContactStats& p : part) {
      out.contacts += p.contacts;
      out.elastic_energy += p.elastic_energy;
      if (p.max_overlap_ratio > out.max_overlap_ratio)
        out.max_overlap_ratio = p.max_overlap_ratio, out.worst_a = p.worst_a, out.worst_b = p.worst_b;
    }
    if (out.worst_a >= 0) out.worst_term = name();
    return out;
  }

 private:
  ContactStats stats_rows(const Grains& g, std::size_t begin, std::size_t end) const {
    ContactStats out;
    for (std::size_t i = begin; i < end; ++i)
      for (std::int32_t k = offsets_[i]; k < offsets_[i + 1]; ++k) {
        const std::int32_t j = partner_[k];
        const Vec3 d = g.position(i) - g.position(j) - shifts_[image_[k]];
        const double rs = g.radius[i] + g.radius[j];
        const double r = d.norm();
        if (r >= rs) continue;
        ContactState s;
        s.n = d / r, s.delta = rs - r, s.v_rel = Vec3::Zero(), s.dt = 0.0;
        s.m_eff = g.mass[i] * g.mass[j] / (g.mass[i] + g.mass[j]);
        s.r_eff = g.radius[i] * g.radius[j] / rs;
        const Vec3 h = kFriction ? Vec3(hx_[k], hy_[k], hz_[k]) : Vec3::Zero();
        ++out.contacts;
        out.elastic_energy += L::elastic_energy(table_.between(g.species[i], g.species[j]), s, h);
        const double ratio = s.delta / (2.0 * std::min(g.radius[i], g.radius[j]));
        if (ratio > out.max_overlap_ratio)
          out.max_overlap_ratio = ratio, out.worst_a = g.id[i], out.worst_b = g.id[j];
      }
    return out;
  }

  // Splits the grains into `threads` contiguous ranges of about equal work,
  // work being the listed pairs plus one per grain (a grain's own loads and
  // stores): the density and the contacts per grain vary across the box (the
  // free fall below the slot has almost none), so ranges of equal grain counts
  // leave one thread waiting at the barrier. The split depends only on the
  // list, so a compute_rows() run stays the same bit for bit at the same
  // thread count.
  void balance(int threads) {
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
      // rebalance_pass3 learnt before (p3_).
      const std::int32_t entries = offsets_[n];
      const std::int32_t count = std::max<std::int32_t>(1, (entries + kBlockPairs - 1) / kBlockPairs);
      block_.assign(1, 0), block_row_.assign(1, 0);
      std::size_t r = 0;
      for (std::int32_t b = 1; b < count; ++b) {
        const std::int32_t target = static_cast<std::int32_t>(static_cast<std::int64_t>(entries) * b / count);
        while (r < n && offsets_[r] < target) ++r;
        if (r >= n || offsets_[r] <= block_.back()) continue;
        block_.push_back(offsets_[r]), block_row_.push_back(static_cast<std::int32_t>(r));
      }
      block_.push_back(entries), block_row_.push_back(static_cast<std::int32_t>(n));
      const std::int32_t blocks = static_cast<std::int32_t>(block_.size()) - 1;
      first_block_.assign(threads + 1, blocks);
      first_block_[0] = 0;
      for (int t = 1; t < threads; ++t)
        first_block_[t] = static_cast<std::int32_t>(
            std::lower_bound(block_row_.begin(), block_row_.end() - 1, static_cast<std::int32_t>(split_[t])) - block_row_.begin());
      if (p3_shift_.size() != static_cast<std::size_t>(threads) + 1) p3_shift_.assign(threads + 1, 0);
      p3_.assign(first_block_.begin(), first_block_.end());
      for (int t = 1; t < threads; ++t) p3_[t] = std::clamp(first_block_[t] + p3_shift_[t], p3_[t - 1], blocks);
      if (pass3_.size() < static_cast<std::size_t>(threads)) pass3_.resize(threads);
      // Pairs far apart in the list (partner - row over a quarter of the
      // grains) go to long_, in list order; w_short_ bounds the others.
      long_span_ = static_cast<std::int32_t>(n / 4);
      long_.clear(), long_block_.clear();
      w_short_ = 0;
      for (std::int32_t b = 0; b < blocks; ++b)
        for (std::int32_t k = block_[b]; k < block_[b + 1]; ++k) {
          const std::int32_t span = partner_[k] - row_[k];
          if (span > long_span_) long_.push_back(k), long_block_.push_back(b);
          else w_short_ = std::max(w_short_, span);
        }
    }
  }

  // Whether pair (i, j) with that image shift may touch: a listed pair that
  // does not has its history cleared by the next compute() anyway, so
  // rebuild() looks up only these (a quarter of the list in the channel). The
  // margin covers any rounding by which compute()'s test could differ.
  static bool may_touch(const Grains& g, std::size_t i, std::int32_t j, const Vec3& shift) {
    const double dx = g.x[i] - g.x[j] - shift.x(), dy = g.y[i] - g.y[j] - shift.y(), dz = g.z[i] - g.z[j] - shift.z();
    const double rs = g.radius[i] + g.radius[j];
    return dx * dx + dy * dy + dz * dz < rs * rs * (1.0 + 1e-9);
  }

  // Whether the law has a force_lane() (LinearSpringDashpot), for compute_lanes().
  static constexpr bool kLanes = requires(const typename L::Params& p, double a, double& b) {
    L::template force_lane<kFriction>(p, a, a, a, a, a, a, a, a, a, b, b, b, b, b, b, b, b, b);
  };
  static constexpr std::int32_t kBlockPairs = 2048;

  // One per thread, each on cache lines of its own: a thread's push_back
  // writes its vectors' ends, which must not share a line with another
  // thread's (bench_peer_state, two inserts, 2 threads: the listing 1.2x
  // faster than with the chunks packed).
  struct alignas(64) Chunk {
    std::vector<std::int32_t> partner, count;
    std::vector<std::uint8_t> image;
    NeighborSearch::Near near;       // scratch: the points around the current cell
    std::vector<std::uint8_t> keep;  // scratch: which of them are listed
    std::size_t base = 0;  // where its entries go in the list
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
  std::vector<double> hx_, hy_, hz_;  // empty when frictionless
  HistoryStash stash_;
  std::vector<Chunk> chunks_;
  std::vector<Queue> queues_;  // kept warm
  // compute_lanes()'s scratch, indexed like the list: whether an entry
  // touches; a block's touching entries' indices and image codes and their
  // outputs (six planes) from the block's start; then per block how many touch.
  std::vector<std::uint8_t> hit_;
  std::vector<std::int32_t> touch_, code_, block_touch_;
  std::vector<double> out_;
  std::vector<std::int32_t> block_{0, 0}, block_row_{0, 0};  // the blocks' list starts and first rows, then the list's end and n
  std::vector<std::int32_t> first_block_{0, 1};  // thread t's blocks in passes 1-2: [first_block_[t], first_block_[t + 1])
  std::vector<std::int32_t> p3_{0, 1}, p3_shift_;  // its blocks in pass 3, and how far rebalance_pass3 moved them
  struct alignas(64) Pass3 {  // per thread: its last pass 3's time, and scratch
    double seconds = 0.0;
    std::vector<std::pair<std::int32_t, std::int32_t>> far;
  };
  std::vector<Pass3> pass3_;
  std::vector<std::int32_t> long_, long_block_;  // list entries with partner - row > long_span_, and their blocks
  std::int32_t long_span_ = 0, w_short_ = 0;
  BlockDealer dealer_;
  std::vector<std::size_t> split_{0, 0};        // thread t's grains: [split_[t], split_[t + 1])
};

}  // namespace granflow
