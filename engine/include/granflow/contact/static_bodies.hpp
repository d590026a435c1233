// Grains against bodies that do not move. One term,
// StaticBodyTerm<Law, kFriction, Geometry>, holds the contact list and history
// and evaluates every contact through the law; the Geometry (one file per kind
// of body under contact/bodies/, listed in granflow/bodies.hpp) says which
// grains may touch which of its features and where (normal, overlap). A
// static body has infinite mass: m_eff = m_i.
#pragma once

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdint>
#include <string>
#include <vector>

#include "granflow/contact/list_history.hpp"
#include "granflow/contact/term.hpp"
#include "granflow/parallel.hpp"

namespace granflow {

// Where a grain touches a feature of a static body.
struct Touch {
  Vec3 n;        // unit normal from the body towards the grain centre
  double delta;  // overlap > 0
  double r_eff;  // effective radius: r_i for a plane or an edge, r_i r_f / (r_i + r_f) for a sphere
  double size;   // the smaller diameter involved, for the overlap ratio
};

// What a geometry provides (the kinds under contact/bodies/).
template <class G>
concept StaticGeometry = requires(const G& geo, G& mut, const Grains& g, std::size_t i,
                                  std::int32_t f, double skin, std::vector<std::int32_t>& grain,
                                  std::vector<std::int32_t>& feature, Touch& t, const Box& box,
                                  const BoundaryState& state) {
  { G::name } -> std::convertible_to<const char*>;
  // Appends every (grain, feature) within the grain's radius plus skin, for
  // the grains [begin, end) in ascending order (here [i, i)).
  geo.candidates(g, i, i, skin, grain, feature);
  // Whether grain i touches feature f now, and where.
  { geo.touch(g, i, f, t) } -> std::same_as<bool>;
  // A key for the feature that survives rebuilds (history is stashed by it).
  { geo.key(f) } -> std::convertible_to<std::int64_t>;
  // The bodies the geometry holds, by name (static_body_names() in scene.hpp;
  // empty: an unnamed wall), and which one a feature belongs to: each takes
  // its material row from the law table (LawTable::row_of).
  { geo.bodies() } -> std::same_as<std::vector<std::string>>;
  { geo.body(f) } -> std::convertible_to<std::int32_t>;
  mut.reconfigure(box, state);
};

template <ContactLaw L, bool kFriction, StaticGeometry Geometry>
class StaticBodyTerm final : public ContactTerm {
 public:
  StaticBodyTerm(const LawTable<L>& table, Geometry geometry)
      : species_(table.species), geo_(std::move(geometry)) {
    for (const std::string& body : geo_.bodies()) {
      const auto& row = table.row_of(body);
      rows_.insert(rows_.end(), row.begin(), row.end());
    }
  }

  const char* name() const override { return Geometry::name; }
  std::size_t list_size() const override { return grain_.size(); }
  std::size_t history_size() const override { return history_.size(); }
  const Geometry& geometry() const { return geo_; }

  void reconfigure(const Box& box, const BoundaryState& state) override {
    geo_.reconfigure(box, state);
  }

  void stash(const Grains& g) override {
    history_.stash([&](HistoryStash& into) { export_history(g, into); });
  }

  void export_history(const Grains& g, HistoryStash& out) const override {
    history_.export_to(
        out, g.index_of_id.size(), 1,
        [&](int) { return std::pair<std::size_t, std::size_t>(0, grain_.size()); },
        [&](int, auto emit) {
          for (std::size_t k = 0; k < grain_.size(); ++k)
            emit(k, g.id[grain_[k]], -1 - geo_.key(feature_[k]));
        });
  }

  void import_history(HistoryStash in) override { history_.import(std::move(in)); }

  void remap_stash(const std::vector<std::int64_t>& new_of_old, std::size_t count) override {
    history_.remap(new_of_old, count);
  }

  // The list is in grain order (each thread lists a contiguous range of
  // grains; the ranges are concatenated in order), which compute() relies on.
  void rebuild(const Grains& g, const NeighborSearch& search) override {
    const std::size_t n = g.size();
    const int threads = threads_for(n);
    chunks_.resize(threads);
#pragma omp parallel num_threads(threads)
    {
      const int t = omp_get_thread_num();
      Chunk& c = chunks_[t];
      c.grain.clear(), c.feature.clear();
      geo_.candidates(g, n * t / threads, n * (t + 1) / threads, search.skin(), c.grain, c.feature);
    }
    grain_.clear(), feature_.clear();
    for (const Chunk& c : chunks_) {
      grain_.insert(grain_.end(), c.grain.begin(), c.grain.end());
      feature_.insert(feature_.end(), c.feature.begin(), c.feature.end());
    }
    const std::size_t m = grain_.size();
    if constexpr (kFriction) {
      history_.assign_zero(m);
      if (history_.has_stash()) {
#pragma omp parallel for schedule(static) num_threads(threads_for(std::max(n, m)))
        for (std::size_t k = 0; k < m; ++k) {
          history_.set(k, history_.restore(g.id[grain_[k]], -1 - geo_.key(feature_[k])));
        }
      }
    }
  }

  // On its own, all on one thread; in a world, beside the pair term's work
  // in its region (Simulation::add_forces), each thread on the grains the
  // kick gives it, so that they stay in its core's cache.
  void compute(Grains& g, double dt) override { compute_grains(g, dt, 0, g.size()); }

  // The list is in grain order (rebuild()): the entries of the grains
  // [begin, end) are a contiguous range of it, whole grains each.
  bool by_grain() const override { return true; }
  void compute_grains(Grains& g, double dt, std::size_t begin, std::size_t end) override {
    const auto first =
        std::lower_bound(grain_.begin(), grain_.end(), static_cast<std::int32_t>(begin));
    const auto last = std::lower_bound(first, grain_.end(), static_cast<std::int32_t>(end));
    compute_range(g, dt, static_cast<std::size_t>(first - grain_.begin()),
                  static_cast<std::size_t>(last - grain_.begin()));
  }

  // The history is read and written element by element here, not through
  // ListHistory::at() / set(): with those the compiler forms other fused
  // multiply-adds in the inlined law and the results change in their last bits.
  void compute_range(Grains& g, double dt, std::size_t begin, std::size_t end) {
    for (std::size_t k = begin; k < end; ++k) {
      const std::int32_t i = grain_[k];
      Touch t;
      if (!geo_.touch(g, i, feature_[k], t)) {
        if constexpr (kFriction) history_.hx[k] = history_.hy[k] = history_.hz[k] = 0.0;
        continue;
      }
      const double ri = g.radius[i];
      ContactState s;
      s.n = t.n;
      s.delta = t.delta;
      s.v_rel = g.velocity(i) - ri * g.angular_velocity(i).cross(s.n);
      s.m_eff = g.mass[i];
      s.r_eff = t.r_eff;
      s.dt = dt;
      Vec3 h;
      if constexpr (kFriction) h = Vec3(history_.hx[k], history_.hy[k], history_.hz[k]);
      const ContactForce c = contact_force<L, kFriction>(row(feature_[k], g.species[i]), s, h);
      g.fx[i] += c.f.x(), g.fy[i] += c.f.y(), g.fz[i] += c.f.z();
      if constexpr (kFriction) {
        history_.hx[k] = h.x(), history_.hy[k] = h.y(), history_.hz[k] = h.z();
        const Vec3 torque = -ri * s.n.cross(c.f_t);
        g.tx[i] += torque.x(), g.ty[i] += torque.y(), g.tz[i] += torque.z();
      }
    }
  }

  ContactStats stats(const Grains& g, const std::vector<char>* own = nullptr) const override {
    ContactStats out;
    for (std::size_t k = 0; k < grain_.size(); ++k) {
      const std::int32_t i = grain_[k];
      if (own && !(*own)[static_cast<std::size_t>(i)]) continue;
      Touch t;
      if (!geo_.touch(g, i, feature_[k], t)) continue;
      ContactState s;
      s.n = t.n, s.delta = t.delta, s.v_rel = Vec3::Zero(), s.dt = 0.0;
      s.m_eff = g.mass[i], s.r_eff = t.r_eff;
      const Vec3 h = kFriction ? history_.at(k) : Vec3::Zero();
      ++out.contacts;
      out.elastic_energy += L::elastic_energy(row(feature_[k], g.species[i]), s, h);
      if (t.delta / t.size > out.max_overlap_ratio)
        out.max_overlap_ratio = t.delta / t.size, out.worst_a = g.id[i];
    }
    if (out.worst_a >= 0) out.worst_term = name();
    return out;
  }

 private:
  struct alignas(64) Chunk {  // one per thread, on lines of its own (PairTerm::Chunk)
    std::vector<std::int32_t> grain, feature;
  };

  // The law's parameters for a grain of `species` on the body of feature f.
  const typename L::Params& row(std::int32_t f, std::int32_t species) const {
    return rows_[static_cast<std::size_t>(geo_.body(f)) * species_ + species];
  }

  std::size_t species_;
  std::vector<typename L::Params> rows_;  // per body of the geometry, per species
  Geometry geo_;
  std::vector<std::int32_t> grain_, feature_;
  ListHistory<kFriction> history_;  // indexed like the list
  std::vector<Chunk> chunks_;
};

}  // namespace granflow
