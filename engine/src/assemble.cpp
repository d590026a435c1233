// Assembly: the world is built from only the parts the scene declares.
#include <algorithm>
#include <limits>
#include <variant>
#if defined(__GLIBC__)
#include <malloc.h>
#endif

#include "granflow/bodies.hpp"
#include "granflow/simulation.hpp"

namespace granflow {
namespace {

template <ContactLaw L>
const typename LawSpecOf<L>::type& law_of(const ContactLawSpec& spec, const std::string& field) {
  if (const auto* l = std::get_if<typename LawSpecOf<L>::type>(&spec)) return *l;
  throw SceneError(field, std::string("contact law differs from the scene's law '") + L::name +
                              "'; one law per scene");
}

template <ContactLaw L>
LawTable<L> make_table(const Scene& scene) {
  const int ns = static_cast<int>(scene.species.size());
  const auto& fallback = law_of<L>(scene.contacts.default_law, "contacts.default_law");
  LawTable<L> t;
  t.species = ns;
  t.grain.assign(static_cast<std::size_t>(ns) * ns, L::params(fallback));
  t.wall.assign(ns, L::params(fallback));
  const std::vector<std::string> bodies = static_body_names(scene);
  auto is_body = [&](const std::string& name) {
    return std::find(bodies.begin(), bodies.end(), name) != bodies.end();
  };
  auto params_of = [&](std::size_t k) {
    return L::params(law_of<L>(scene.contacts.pairs[k].law,
                               "contacts.pairs[" + std::to_string(k) + "].law"));
  };
  // Species pairs and "wall" first; then each body's own pairs, over its copy
  // of the wall row (validate() has refused a pair of two static bodies).
  std::vector<std::size_t> own;
  for (std::size_t k = 0; k < scene.contacts.pairs.size(); ++k) {
    const ContactPairSpec& pair = scene.contacts.pairs[k];
    const bool a_static = pair.a == "wall" || is_body(pair.a);
    if (!a_static && pair.b != "wall" && !is_body(pair.b)) {
      const int a = species_index(scene, pair.a), b = species_index(scene, pair.b);
      t.grain[a * ns + b] = t.grain[b * ns + a] = params_of(k);
    } else if ((a_static ? pair.a : pair.b) == "wall") {
      t.wall[species_index(scene, a_static ? pair.b : pair.a)] = params_of(k);
    } else {
      own.push_back(k);
    }
  }
  for (const std::size_t k : own) {
    const ContactPairSpec& pair = scene.contacts.pairs[k];
    const bool a_static = is_body(pair.a);
    const std::string& body = a_static ? pair.a : pair.b;
    auto it = std::find(t.body_names.begin(), t.body_names.end(), body);
    if (it == t.body_names.end()) {
      t.body_names.push_back(body);
      t.body.push_back(t.wall);
      it = t.body_names.end() - 1;
    }
    t.body[static_cast<std::size_t>(it - t.body_names.begin())]
          [species_index(scene, a_static ? pair.b : pair.a)] = params_of(k);
  }
  return t;
}

// For each species the smallest mass and radius any of its grains has: the
// pair of these is the stiffest contact the species pair can form; against a
// static body, each body of the layout (the inserts' coating too, placed
// later) with its material row and its kind's effective radius.
template <ContactLaw L>
TimeStepReport time_scales(const Scene& scene, const Layout& layout, const Grains& g,
                           const LawTable<L>& t) {
  const std::size_t ns = scene.species.size();
  const double inf = std::numeric_limits<double>::infinity();
  std::vector<double> m(ns, inf), r(ns, inf);
  for (std::size_t i = 0; i < g.size(); ++i) {
    m[g.species[i]] = std::min(m[g.species[i]], g.mass[i]);
    r[g.species[i]] = std::min(r[g.species[i]], g.radius[i]);
  }
  TimeStepReport rep;
  rep.fraction = scene.run.time_step_fraction;
  rep.dt = scene.run.time_step;
  const double speed = scene.run.guard_impact_speed;
  auto add = [&](std::size_t a, const std::string& bname, double m_eff, double r_eff,
                 const typename L::Params& p) {
    const ContactTiming ct = L::timing(p, m_eff, r_eff, speed);
    rep.pairs.push_back({scene.species[a].name, bname, m_eff, r_eff, ct.t_c, ct.t_limit});
    if (ct.t_limit < rep.pairs[rep.shortest].t_limit) rep.shortest = rep.pairs.size() - 1;
  };
  std::vector<const StaticBody*> bodies;
  for (const StaticBody& b : layout.bodies) bodies.push_back(&b);
  const StaticBody inserts = layout.inserts.value_or(SphereSetBody{});
  if (layout.inserts) bodies.push_back(&inserts);
  for (std::size_t a = 0; a < ns; ++a) {
    if (m[a] == inf) continue;
    for (std::size_t b = a; b < ns; ++b) {
      if (m[b] == inf) continue;
      add(a, scene.species[b].name, m[a] * m[b] / (m[a] + m[b]), r[a] * r[b] / (r[a] + r[b]),
          t.between(static_cast<int>(a), static_cast<int>(b)));
    }
    bool unnamed_wall = false;  // the unnamed walls share "wall"'s row: one entry
    for (const StaticBody* body : bodies) {
      const double r_eff = std::visit([&](const auto& k) { return k.guard_radius(r[a]); }, *body);
      for (const std::string& name : body_names(*body)) {
        if (name.empty() && std::exchange(unnamed_wall, true)) continue;
        add(a, name.empty() ? "wall" : name, m[a], r_eff, t.row_of(name)[a]);
      }
    }
  }
  return rep;
}

// The term of one body: its kind's geometry under the law.
template <ContactLaw L, bool kFriction>
std::unique_ptr<ContactTerm> body_term(const LawTable<L>& table, const StaticBody& body,
                                       const Box& box, double max_grain_radius) {
  return std::visit(
      [&](const auto& b) -> std::unique_ptr<ContactTerm> {
        using Geometry = typename std::decay_t<decltype(b)>::Geometry;
        return std::make_unique<StaticBodyTerm<L, kFriction, Geometry>>(
            table, Geometry(b, box, max_grain_radius));
      },
      body);
}

template <ContactLaw L, bool kFriction>
void add_terms(const Layout& layout, const LawTable<L>& table, const Box& box,
               double max_grain_radius, std::vector<std::unique_ptr<ContactTerm>>& terms) {
  terms.push_back(std::make_unique<PairTerm<L, kFriction>>(table));
  for (const StaticBody& body : layout.bodies)
    terms.push_back(body_term<L, kFriction>(table, body, box, max_grain_radius));
}

}  // namespace

Simulation::Simulation(Scene scene) : scene_(std::move(scene)) {
  validate(scene_);
  layout_ = layout_of(scene_);
  box_ = layout_.box;
  place_grains(scene_, layout_, grains_);
  gravity_ = scene_.gravity;
  dt_ = scene_.run.time_step;

  double dmax = 0.0;
  for (double r : grains_.radius) dmax = std::max(dmax, 2.0 * r);
  if (dmax == 0.0) dmax = 1.0;  // no grains: any positive range will do
  max_diameter_ = dmax;
  placed_ = grains_.size();
  assemble_terms();
  with_law_type(scene_.contacts.default_law, [&](auto law_type) {
        using L = typename decltype(law_type)::type;
        timing_ = time_scales<L>(scene_, layout_, grains_, make_table<L>(scene_));
      });
  enforce_time_step(timing_);
  health_ = HealthMonitor(scene_.run.health);

  for (auto& t : terms_) t->reconfigure(box_, boundary_);
  rebuild_lists();
  compute_forces();
}

// The neighbour search and the contact terms of the layout on its box, empty
// (the constructor's; release() builds them again).
void Simulation::assemble_terms() {
  search_ = std::make_unique<NeighborSearch>(layout_.box, max_diameter_,
                                             scene_.run.skin * max_diameter_,
                                             scene_.run.sort_every_rebuilds);
  terms_.clear();
  by_grain_.clear();
  with_law_type(scene_.contacts.default_law, [&](auto law_type) {
        using L = typename decltype(law_type)::type;
        const LawTable<L> table = make_table<L>(scene_);
        frictional_ = table.frictional();
        const double r = 0.5 * max_diameter_;
        if (frictional_) add_terms<L, true>(layout_, table, layout_.box, r, terms_);
        else add_terms<L, false>(layout_, table, layout_.box, r, terms_);
      });
}

void Simulation::release() {
  grains_ = Grains();
  const NeighborSearch::Counters counters = search_->counters();
  assemble_terms();  // new and empty: the old ones' storage freed
  search_->set_box(box_);
  search_->set_counters(counters);
  for (const StaticBody& b : added_bodies_) add_body_term(b);
  for (auto& t : terms_) t->reconfigure(box_, boundary_);
  lists_fresh_ = false;
#if defined(__GLIBC__)
  malloc_trim(0);  // the freed arrays back to the system, not kept in the heap
#endif
}

Simulation::~Simulation() = default;

void Simulation::add_body(const StaticBody& body) {
  added_bodies_.push_back(body);
  add_body_term(body);
  refresh_forces();
}

void Simulation::add_body_term(const StaticBody& body) {
  with_law_type(scene_.contacts.default_law, [&](auto law_type) {
        using L = typename decltype(law_type)::type;
        const LawTable<L> table = make_table<L>(scene_);
        if (frictional_)
          terms_.push_back(body_term<L, true>(table, body, box_, 0.5 * max_diameter_));
        else
          terms_.push_back(body_term<L, false>(table, body, box_, 0.5 * max_diameter_));
      });
}

}  // namespace granflow
