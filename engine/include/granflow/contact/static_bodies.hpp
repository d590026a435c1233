// Grains against bodies that do not move: flat walls, the channel's bottom
// plate with its slot, and the fixed spheres that coat an insert. One term,
// StaticBodyTerm<Law, kFriction, Geometry>, holds the contact list and history
// and evaluates every contact through the law; the Geometry says which grains
// may touch which of its features and where (normal, overlap). A static body
// has infinite mass: m_eff = m_i.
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

// What a geometry provides (see the three below).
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
        out, g.size(), 1,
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

  ContactStats stats(const Grains& g) const override {
    ContactStats out;
    for (std::size_t k = 0; k < grain_.size(); ++k) {
      const std::int32_t i = grain_[k];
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

// Flat walls: the planes n . x = c, the domain on the side n points to.
class PlaneWalls {
 public:
  static constexpr const char* name = "grain-wall";
  struct Plane {
    Vec3 n;
    double c;
    std::string name;  // the wall's (empty: unnamed)
  };
  explicit PlaneWalls(std::vector<Plane> planes) : planes_(std::move(planes)) {}

  void candidates(const Grains& g, std::size_t begin, std::size_t end, double skin,
                  std::vector<std::int32_t>& grain, std::vector<std::int32_t>& feature) const {
    for (std::size_t i = begin; i < end; ++i)
      for (std::size_t w = 0; w < planes_.size(); ++w)
        if (planes_[w].n.dot(g.position(i)) - planes_[w].c < g.radius[i] + skin) {
          grain.push_back(static_cast<std::int32_t>(i));
          feature.push_back(static_cast<std::int32_t>(w));
        }
  }
  bool touch(const Grains& g, std::size_t i, std::int32_t w, Touch& t) const {
    const Plane& p = planes_[w];
    const double delta = g.radius[i] - (p.n.dot(g.position(i)) - p.c);
    if (delta <= 0.0) return false;
    t = {p.n, delta, g.radius[i], 2.0 * g.radius[i]};
    return true;
  }
  std::int64_t key(std::int32_t w) const { return w; }
  std::vector<std::string> bodies() const {
    std::vector<std::string> out;
    for (const Plane& p : planes_) out.push_back(p.name);
    return out;
  }
  std::int32_t body(std::int32_t w) const { return w; }
  void reconfigure(const Box&, const BoundaryState&) {}

 private:
  std::vector<Plane> planes_;
};

// The channel's bottom plate: a sheet of zero thickness in the plane y = y0,
// spanning x in [x_lo, x_hi] and all z, with the exit slot (x_c - w/2,
// x_c + w/2) cut out when open. A grain meets the closest point of the plate:
// on a face (normal +-y) or, beside the slot, on the rim, a straight edge along
// z (normal from the edge towards the grain centre). When y is periodic the
// plate is also the roof of the channel below (the grain's y distance is taken
// by the minimum image), as in a series of channels.
class SlotPlate {
 public:
  static constexpr const char* name = "grain-plate";
  SlotPlate(double y0, double x_lo, double x_hi, double slot_centre, double slot_width)
      : y0_(y0), x_lo_(x_lo), x_hi_(x_hi), centre_(slot_centre), half_(0.5 * slot_width) {
    set_open(false);
  }

  void reconfigure(const Box& box, const BoundaryState& state) {
    periodic_y_ = box.periodic[1];
    height_ = box.length().y();
    set_open(state.slot_open);
  }
  bool open() const { return segments_ == 2; }

  void candidates(const Grains& g, std::size_t begin, std::size_t end, double skin,
                  std::vector<std::int32_t>& grain, std::vector<std::int32_t>& feature) const {
    for (std::size_t i = begin; i < end; ++i)
      if (std::abs(dy(g.y[i])) < g.radius[i] + skin) {
        grain.push_back(static_cast<std::int32_t>(i));
        feature.push_back(0);
      }
  }

  bool touch(const Grains& g, std::size_t i, std::int32_t, Touch& t) const {
    const double r = g.radius[i];
    const double ey = dy(g.y[i]);
    if (std::abs(ey) >= r) return false;
    // Closest point of the plate: the nearest of its one or two segments.
    double best = std::numeric_limits<double>::infinity(), ex_best = 0.0;
    for (int s = 0; s < segments_; ++s) {
      const double ex = g.x[i] - std::clamp(g.x[i], lo_[s], hi_[s]);
      if (ex * ex < best) best = ex * ex, ex_best = ex;
    }
    const double d2 = best + ey * ey;
    if (d2 >= r * r) return false;
    const double d = std::sqrt(d2);
    // A centre exactly on the sheet is pushed up, back into the channel.
    t.n = d > 0.0 ? Vec3(ex_best / d, ey / d, 0.0) : Vec3(0.0, 1.0, 0.0);
    t.delta = r - d;
    t.r_eff = r;
    t.size = 2.0 * r;
    return true;
  }
  std::int64_t key(std::int32_t) const { return 0; }
  std::vector<std::string> bodies() const { return {"plate"}; }
  std::int32_t body(std::int32_t) const { return 0; }

 private:
  double dy(double y) const {
    double e = y - y0_;
    if (periodic_y_) e -= height_ * std::round(e / height_);
    return e;
  }
  void set_open(bool open) {
    if (open) {
      segments_ = 2;
      lo_ = {x_lo_, centre_ + half_};
      hi_ = {centre_ - half_, x_hi_};
    } else {
      segments_ = 1;
      lo_ = {x_lo_, x_lo_};
      hi_ = {x_hi_, x_hi_};
    }
  }

  double y0_, x_lo_, x_hi_, centre_, half_;
  bool periodic_y_ = false;
  double height_ = 0.0;
  int segments_ = 1;
  std::array<double, 2> lo_{}, hi_{};
};

// Fixed spheres (insert coatings) in a static cell grid, with their periodic
// images, so that a grain finds the few it can touch at each rebuild.
class FixedSpheres {
 public:
  static constexpr const char* name = "grain-insert";
  // Positions and radius of the spheres; the box gives the periodic images.
  FixedSpheres(std::vector<Vec3> centres, double radius, const Box& box, double max_grain_radius);

  void reconfigure(const Box& box, const BoundaryState&);
  void candidates(const Grains& g, std::size_t begin, std::size_t end, double skin,
                  std::vector<std::int32_t>& grain, std::vector<std::int32_t>& feature) const;
  bool touch(const Grains& g, std::size_t i, std::int32_t f, Touch& t) const {
    const Vec3 d = g.position(i) - image_[f];
    const double rs = g.radius[i] + radius_;
    const double d2 = d.squaredNorm();
    if (d2 >= rs * rs) return false;
    const double r = std::sqrt(d2);
    t.n = d / r;
    t.delta = rs - r;
    t.r_eff = g.radius[i] * radius_ / rs;
    t.size = 2.0 * std::min(g.radius[i], radius_);
    return true;
  }
  // Images of one sphere share its history key.
  std::int64_t key(std::int32_t f) const { return owner_[f]; }
  std::vector<std::string> bodies() const { return {"inserts"}; }
  std::int32_t body(std::int32_t) const { return 0; }

  const std::vector<Vec3>& centres() const { return centres_; }
  double radius() const { return radius_; }

 private:
  void build_grid();

  std::vector<Vec3> centres_;
  double radius_;
  Box box_;
  double max_grain_radius_;
  // Spheres and their images within reach of the box, binned.
  std::vector<Vec3> image_;
  std::vector<std::int32_t> owner_;
  double cell_ = 1.0;
  Vec3 origin_{0, 0, 0};
  std::array<int, 3> n_{1, 1, 1};
  // The spheres within a cell's 27 of each cell of the grid padded by one on
  // every side (cell (cx, cy, cz) at (cx + 1) + (n_x + 2) ((cy + 1) + ...)):
  // near_items_[near_start_[c], near_start_[c + 1]), in the order the 27
  // cells are scanned (z slowest, then y, then x).
  std::vector<std::int32_t> near_start_, near_items_;
};

}  // namespace granflow
