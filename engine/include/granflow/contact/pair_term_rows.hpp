// PairTerm (pair_term.hpp): the row loop for any law, and the contact statistics. Included by
// pair_term.hpp, after the class.
#pragma once

#include "granflow/contact/pair_term.hpp"

namespace granflow {

template <ContactLaw L, bool kFriction>
ContactTerm::GrainWorkDone PairTerm<L, kFriction>::compute_with_grain_work(
    Grains& g, double dt, const GrainWork& by_grain, const GrainWork& on_complete) {
  if constexpr (kLanes) {
    compute_lanes(g, dt, by_grain, on_complete);
    return {true, static_cast<bool>(on_complete)};
  } else {
    compute_rows(g, dt, by_grain);
    return {true, false};
  }
}

template <ContactLaw L, bool kFriction>
void PairTerm<L, kFriction>::compute_rows(Grains& g, double dt, const GrainWork& by_grain) {
  const std::size_t n = g.size();
  const int threads = threads_for(n);
  if (queues_.size() < static_cast<std::size_t>(threads)) queues_.resize(threads);
  GRANFLOW_PAIR_TERM_GRAINS(g);
  const std::int32_t* __restrict off = offsets_.data();
  GRANFLOW_PAIR_TERM_OUTPUTS(g);
  const Vec3* __restrict shift = shifts_.data();
  const typename L::Params* __restrict params = table_.grain.data();
  const int ns = table_.species;
  if (split_.size() != static_cast<std::size_t>(threads) + 1 || split_.back() != n)
    balance(threads);
  const std::size_t* __restrict split = split_.data();
#pragma omp parallel num_threads(threads)
  {
    const int t = omp_get_thread_num();
    if (by_grain) {
      by_grain(n * t / threads, n * (t + 1) / threads);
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
        s.v_rel =
            vi - Vec3(vx[j], vy[j], vz[j]) - (ri * wi + rj * Vec3(wx[j], wy[j], wz[j])).cross(s.n);
        s.m_eff = mi * mj / (mi + mj);
        s.r_eff = ri * rj / rs;
        s.dt = dt;
        Vec3 h;
        if constexpr (kFriction) h = Vec3(hx[k], hy[k], hz[k]);
        const ContactForce c = contact_force<L, kFriction>(row[spec[j]], s, h);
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

template <ContactLaw L, bool kFriction>
void PairTerm<L, kFriction>::add_queued(Grains& g, int threads) const {
  for (int t = 0; t < threads; ++t)
    for (const Reaction& q : queues_[t].items) {
      g.fx[q.j] -= q.f.x(), g.fy[q.j] -= q.f.y(), g.fz[q.j] -= q.f.z();
      if constexpr (kFriction) g.tx[q.j] -= q.t.x(), g.ty[q.j] -= q.t.y(), g.tz[q.j] -= q.t.z();
    }
}

template <ContactLaw L, bool kFriction>
ContactStats PairTerm<L, kFriction>::stats(const Grains& g, const std::vector<char>* own) const {
  const std::size_t n = offsets_.size() - 1;
  const int threads = threads_for(n);
  std::vector<ContactStats> part(threads);
#pragma omp parallel num_threads(threads)
  {
    const int t = omp_get_thread_num();
    part[t] = stats_rows(g, own, n * t / threads, n * (t + 1) / threads);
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

template <ContactLaw L, bool kFriction>
ContactStats PairTerm<L, kFriction>::stats_rows(const Grains& g, const std::vector<char>* own,
                                                std::size_t begin, std::size_t end) const {
  ContactStats out;
  for (std::size_t i = begin; i < end; ++i)
    for (std::int32_t k = offsets_[i]; k < offsets_[i + 1]; ++k) {
      const std::int32_t j = partner_[k];
      const int owners = own ? (*own)[i] + (*own)[static_cast<std::size_t>(j)] : 2;
      if (owners == 0) continue;
      const Vec3 d = g.position(i) - g.position(j) - shifts_[image_[k]];
      const double rs = g.radius[i] + g.radius[j];
      const double r = d.norm();
      if (r >= rs) continue;
      ContactState s;
      s.n = d / r, s.delta = rs - r, s.v_rel = Vec3::Zero(), s.dt = 0.0;
      s.m_eff = g.mass[i] * g.mass[j] / (g.mass[i] + g.mass[j]);
      s.r_eff = g.radius[i] * g.radius[j] / rs;
      const Vec3 h = kFriction ? history_.at(k) : Vec3::Zero();
      ++out.contacts;
      out.elastic_energy += 0.5 * owners *
                            L::elastic_energy(table_.between(g.species[i], g.species[j]), s, h);
      const double ratio = s.delta / (2.0 * std::min(g.radius[i], g.radius[j]));
      if (ratio > out.max_overlap_ratio)
        out.max_overlap_ratio = ratio, out.worst_a = g.id[i], out.worst_b = g.id[j];
    }
  return out;
}

}  // namespace granflow
