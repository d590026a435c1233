// Assembly: the world is built from only the parts the scene declares.
#include <algorithm>
#include <limits>
#include <variant>

#include "granflow/channel.hpp"
#include "granflow/contact/static_bodies.hpp"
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
// pair of these is the stiffest contact the species pair can form.
template <ContactLaw L>
TimeStepReport time_scales(const Scene& scene, const Grains& g, const LawTable<L>& t) {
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
  for (std::size_t a = 0; a < ns; ++a) {
    if (m[a] == inf) continue;
    for (std::size_t b = a; b < ns; ++b) {
      if (m[b] == inf) continue;
      add(a, scene.species[b].name, m[a] * m[b] / (m[a] + m[b]), r[a] * r[b] / (r[a] + r[b]),
          t.between(static_cast<int>(a), static_cast<int>(b)));
    }
    if (!scene.walls.empty()) add(a, "wall", m[a], r[a], t.wall[a]);
    for (std::size_t b = 0; b < t.body_names.size(); ++b)
      add(a, t.body_names[b], m[a], r[a], t.body[b][a]);
  }
  return rep;
}

template <ContactLaw L, bool kFriction>
void add_terms(const Scene& scene, const LawTable<L>& table,
               std::vector<std::unique_ptr<ContactTerm>>& terms) {
  terms.push_back(std::make_unique<PairTerm<L, kFriction>>(table));
  if (!scene.walls.empty()) {
    std::vector<PlaneWalls::Plane> planes;
    for (const PlaneWall& w : scene.walls) planes.push_back({w.normal, w.normal.dot(w.point), w.name});
    terms.push_back(std::make_unique<StaticBodyTerm<L, kFriction, PlaneWalls>>(
        table, PlaneWalls(std::move(planes))));
  }
  if (scene.channel) {
    const ChannelSpec& c = *scene.channel;
    terms.push_back(std::make_unique<StaticBodyTerm<L, kFriction, SlotPlate>>(
        table, SlotPlate(0.0, 0.0, c.width, 0.5 * c.width, c.slot_width)));
  }
}

}  // namespace

Simulation::Simulation(Scene scene) : scene_(std::move(scene)) {
  validate(scene_);
  if (scene_.channel) {
    expand_channel(scene_);
    validate(scene_);
  }
  place_grains(scene_, grains_);
  gravity_ = scene_.gravity;
  dt_ = scene_.run.time_step;

  double dmax = 0.0;
  for (double r : grains_.radius) dmax = std::max(dmax, 2.0 * r);
  if (dmax == 0.0) dmax = 1.0;  // no grains: any positive range will do
  max_diameter_ = dmax;
  search_ = std::make_unique<NeighborSearch>(scene_.box, dmax, scene_.run.skin * dmax,
                                             scene_.run.sort_every_rebuilds);

  with_law_type(scene_.contacts.default_law, [&](auto law_type) {
        using L = typename decltype(law_type)::type;
        const LawTable<L> table = make_table<L>(scene_);
        frictional_ = table.frictional();
        if (frictional_) add_terms<L, true>(scene_, table, terms_);
        else add_terms<L, false>(scene_, table, terms_);
        timing_ = time_scales<L>(scene_, grains_, table);
      });
  enforce_time_step(timing_);
  health_ = HealthMonitor(scene_.run.health);

  for (auto& t : terms_) t->reconfigure(scene_.box, boundary_);
  rebuild_lists();
  compute_forces();
}

Simulation::~Simulation() = default;

void Simulation::add_fixed_spheres(std::vector<Vec3> centres, double radius) {
  fixed_sets_.push_back({centres, radius});
  add_fixed_term(std::move(centres), radius);
  refresh_forces();
}

void Simulation::add_fixed_term(std::vector<Vec3> centres, double radius) {
  with_law_type(scene_.contacts.default_law, [&](auto law_type) {
        using L = typename decltype(law_type)::type;
        const LawTable<L> table = make_table<L>(scene_);
        FixedSpheres geo(std::move(centres), radius, scene_.box, 0.5 * max_diameter_);
        if (frictional_)
          terms_.push_back(std::make_unique<StaticBodyTerm<L, true, FixedSpheres>>(table, std::move(geo)));
        else
          terms_.push_back(std::make_unique<StaticBodyTerm<L, false, FixedSpheres>>(table, std::move(geo)));
      });
}

}  // namespace granflow
