// Simulation::save_state / restore_state: the SIM section of a checkpoint.
//
// Layout (StateWriter values, in order):
//   u64 grains n, u64 ids, u64 species count, f64 dt           (checked on restore)
//   i64 step, f64 time
//   box: vec3 lo, vec3 hi, 3 x bool periodic; bool slot_open
//   grains: f64[n] x, y, z, vx, vy, vz, wx, wy, wz, fx, fy, fz, tx, ty, tz,
//           radius, mass, inv_mass, inv_inertia; i32[n] species; i64[n] id;
//           i32[ids] index_of_id
//   u64 bodies added (add_body); per body: str kind, the kind's fields
//     (granflow/bodies.hpp, save_body)
//   neighbour counters: i64 rebuilds, i64[6] wraps, f64[6] wrap masses
//   u64 contact terms; per term: str name, u64 id count, i64[m] a, i64[m] b,
//     f64[3m] history (HistoryStash entries in their order)
#include <algorithm>
#include <string>

#include "granflow/simulation.hpp"

namespace granflow {
namespace {

std::vector<double> flatten(const std::vector<Vec3>& v) {
  std::vector<double> out;
  out.reserve(3 * v.size());
  for (const Vec3& p : v) out.push_back(p.x()), out.push_back(p.y()), out.push_back(p.z());
  return out;
}

std::vector<Vec3> unflatten(const std::vector<double>& v, StateReader& in, const char* what) {
  if (v.size() % 3 != 0) in.fail(std::string(what) + " is not a list of 3-vectors");
  std::vector<Vec3> out;
  out.reserve(v.size() / 3);
  for (std::size_t k = 0; k < v.size(); k += 3) out.emplace_back(v[k], v[k + 1], v[k + 2]);
  return out;
}

using DoubleArray = std::vector<double> Grains::*;

}  // namespace

// (Here, not in assemble.cpp: code added to that file changes how GCC inlines
// the contact kernels it instantiates, and with them the last bits of a run.)
// It copies `like`'s validated scene and layout rather than validating again:
// validate() divides each wall's normal by its length, which need not leave a
// normal already divided the same to the last bit.
Simulation::Simulation(const Simulation& like, WithoutGrains)
    : scene_(like.scene_),
      layout_(like.layout_),
      box_(like.layout_.box),
      gravity_(like.gravity_),
      dt_(like.dt_),
      max_diameter_(like.max_diameter_),
      placed_(like.placed_),
      timing_(like.timing_),
      health_(scene_.run.health) {
  assemble_terms();
  for (auto& t : terms_) t->reconfigure(box_, boundary_);
}

namespace {
// The scene with every fill cut to one grain of each of its species (none
// where it had none): the same species, explicit grains, bodies and time
// step, so the same range and time step report (accuracy.cpp's guard probes
// a scene so too).
Scene one_of_each(Scene scene) {
  auto one_each = [](std::vector<std::pair<std::string, std::uint64_t>>& counts) {
    for (auto& [name, n] : counts) n = std::min<std::uint64_t>(n, 1);
  };
  if (scene.channel) {
    one_each(scene.channel->counts);
    scene.channel->fill_height = 0.0;
  }
  for (RandomFill& f : scene.fills) one_each(f.counts);
  return scene;
}
}  // namespace

Simulation::Simulation(Scene scene, WithoutGrains)
    : Simulation(scene, Simulation(one_of_each(scene))) {}

Simulation::Simulation(Scene scene, const Simulation& probe) : scene_(std::move(scene)) {
  validate(scene_);
  layout_ = layout_of(scene_);
  box_ = layout_.box;
  gravity_ = scene_.gravity;
  dt_ = scene_.run.time_step;
  max_diameter_ = probe.max_diameter_;
  placed_ = placed_count(layout_);
  timing_ = probe.timing_;
  health_ = HealthMonitor(scene_.run.health);
  assemble_terms();
  for (auto& t : terms_) t->reconfigure(box_, boundary_);
}

void Simulation::save_state(StateWriter& out) {
  if (!lists_fresh_) rebuild_lists();
  write_state(out, grains_, true);
}

void Simulation::save_world(StateWriter& out) const { write_state(out, Grains(), false); }

void Simulation::write_state(StateWriter& out, const Grains& g, bool history) const {
  out.u64(g.size());
  out.u64(g.index_of_id.size());
  out.u64(scene_.species.size());
  out.f64(dt_);
  out.i64(step_);
  out.f64(time_);
  const Box& box = box_;
  out.vec3(box.lo), out.vec3(box.hi);
  for (const bool p : box.periodic) out.boolean(p);
  out.boolean(boundary_.slot_open);
  for (const DoubleArray a : kGrainDoubles) out.array(g.*a);
  out.array(g.species);
  out.array(g.id);
  out.array(g.index_of_id);
  out.u64(added_bodies_.size());
  for (const StaticBody& b : added_bodies_) save_body(out, b);
  const NeighborSearch::Counters c = search_->counters();
  out.i64(c.rebuilds);
  for (const auto& axis : c.wraps)
    for (const long w : axis) out.i64(w);
  for (const auto& axis : c.wrap_mass)
    for (const double m : axis) out.f64(m);
  out.u64(terms_.size());
  HistoryStash h;
  for (const auto& t : terms_) {
    if (history) t->export_history(g, h);
    out.str(t->name());
    out.u64(h.id_count());
    out.array(h.keys_a());
    out.array(h.keys_b());
    out.array(flatten(h.values()));
  }
}

void Simulation::restore_state(StateReader& in) {
  const std::uint64_t n = in.u64(), ids = in.u64(), species = in.u64();
  const double dt = in.f64();
  if (species != scene_.species.size())
    in.fail("the state has " + std::to_string(species) + " species, the scene " +
            std::to_string(scene_.species.size()));
  if (dt != dt_)
    in.fail("the state's time step " + std::to_string(dt) + " differs from the scene's " +
            std::to_string(dt_));
  if (n > placed_ || ids != n)
    in.fail("the state has " + std::to_string(n) + " grains and " + std::to_string(ids) +
            " ids; the scene places " + std::to_string(placed_) +
            " (grains are only ever removed, ids renumbered 0..n-1)");
  const std::int64_t step = in.i64();
  const double time = in.f64();
  Box box;
  box.lo = in.vec3(), box.hi = in.vec3();
  for (bool& p : box.periodic) p = in.boolean();
  BoundaryState boundary;
  boundary.slot_open = in.boolean();

  Grains g;
  for (const DoubleArray a : kGrainDoubles) g.*a = in.array<double>(n, "a grain array");
  g.species = in.array<std::int32_t>(n, "species");
  g.id = in.array<std::int64_t>(n, "id");
  g.index_of_id = in.array<std::int32_t>(ids, "index_of_id");
  for (std::size_t i = 0; i < n; ++i) {
    if (g.species[i] < 0 || static_cast<std::uint64_t>(g.species[i]) >= species)
      in.fail("grain " + std::to_string(i) + " has species " + std::to_string(g.species[i]));
    if (g.id[i] < 0 || static_cast<std::uint64_t>(g.id[i]) >= ids ||
        g.index_of_id[g.id[i]] != static_cast<std::int32_t>(i))
      in.fail("grain " + std::to_string(i) + ": id " + std::to_string(g.id[i]) +
              " and index_of_id disagree");
  }

  const std::uint64_t nadded = in.u64();
  if (nadded < added_bodies_.size() || nadded > in.remaining())
    in.fail("the state has " + std::to_string(nadded) + " bodies added, the world already " +
            std::to_string(added_bodies_.size()));
  std::vector<StaticBody> added;
  for (std::uint64_t k = 0; k < nadded; ++k) added.push_back(restore_body(in));
  NeighborSearch::Counters c;
  c.rebuilds = in.i64();
  for (auto& axis : c.wraps)
    for (long& w : axis) w = in.i64();
  for (auto& axis : c.wrap_mass)
    for (double& m : axis) m = in.f64();

  // The world as it was: the box and boundaries, then the terms of the
  // bodies added (built on that box, as reconfigure() would rebuild them).
  box_ = box;
  boundary_ = boundary;
  search_->set_box(box);
  for (std::size_t k = added_bodies_.size(); k < added.size(); ++k) {
    add_body_term(added[k]);
    added_bodies_.push_back(added[k]);
  }
  for (auto& t : terms_) t->reconfigure(box, boundary);

  const std::uint64_t nterms = in.u64();
  if (nterms != terms_.size())
    in.fail("the state has " + std::to_string(nterms) + " contact terms, the world " +
            std::to_string(terms_.size()));
  for (auto& t : terms_) {
    const std::string name = in.str();
    if (name != t->name())
      in.fail("contact term '" + name + "' where the world has '" + t->name() + "'");
    const std::uint64_t id_count = in.u64();
    std::vector<std::int64_t> a = in.array<std::int64_t>();
    std::vector<std::int64_t> b = in.array<std::int64_t>(a.size(), "history keys");
    std::vector<Vec3> h =
        unflatten(in.array<double>(3 * a.size(), "history values"), in, "history values");
    if (id_count != n)
      in.fail("term '" + name + "': history for " + std::to_string(id_count) + " ids");
    if (!frictional_ && !a.empty()) in.fail("term '" + name + "': history in a frictionless world");
    HistoryStash stash;
    try {
      stash.assign(id_count, std::move(a), std::move(b), std::move(h));
    } catch (const std::invalid_argument& e) {
      in.fail("term '" + name + "': " + e.what());
    }
    t->import_history(std::move(stash));
  }
  in.expect_end();

  // The grains in the order the saving rebuild left them; rebuilding at the
  // same positions without a sort gives the same images, cells and lists, and
  // each term takes its history from the imported stash by grain id.
  for (const DoubleArray a : kGrainDoubles) grains_.*a = std::move(g.*a);
  grains_.species = std::move(g.species);
  grains_.id = std::move(g.id);
  grains_.index_of_id = std::move(g.index_of_id);
  search_->rebuild(grains_, /*allow_sort=*/false);
  search_->set_counters(c);
  for (auto& t : terms_) t->rebuild(grains_, *search_);
  lists_fresh_ = true;
  step_ = step;
  time_ = time;
  health_.rebase();
}

}  // namespace granflow
