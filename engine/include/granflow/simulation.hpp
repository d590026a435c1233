// A simulation: the world assembled from a scene, and the step loop.
#pragma once

#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "granflow/contact/pair_term.hpp"
#include "granflow/guard.hpp"
#include "granflow/health.hpp"
#include "granflow/layout.hpp"
#include "granflow/neighbor.hpp"
#include "granflow/scene.hpp"
#include "granflow/state_io.hpp"
#include "granflow/world.hpp"

namespace granflow {

struct Energies {
  double translational = 0.0;  // sum 1/2 m v^2
  double rotational = 0.0;     // sum 1/2 I w^2
  double elastic = 0.0;        // springs of every contact
  double potential = 0.0;      // -sum m g . x (gravity; zero at the origin)
  double kinetic() const { return translational + rotational; }
  double total() const { return kinetic() + elastic + potential; }
};

// Wall-clock seconds spent in each phase of the step loop.
struct PhaseTimes {
  double neighbor = 0.0;
  double force = 0.0;
  double integrate = 0.0;
};

class Simulation;

// What a run split over ranks (domain/distributed.hpp) adds to the step
// loop; a Simulation without hooks (the engine alone) pays one test of a
// null pointer per step.
class StepHooks {
 public:
  virtual ~StepHooks() = default;
  // Each step after the drift, before the rebuild test and the forces: the
  // ghosts take their owners' new state.
  virtual void before_forces(Grains& g) = 0;
  // Whether to rebuild the lists, given this process's own test (every rank
  // must answer alike).
  virtual bool rebuild_due(bool here) = 0;
  // At a rebuild, after the terms stashed their history by grain id and
  // before the lists are rebuilt at the grains' new order: grains may leave
  // and arrive (the terms' import_history() then gives the stash the next
  // rebuild restores from). Returns whether the health check must take a new
  // energy reference: whether the grains it counts changed other than by
  // moving (not over ranks, whose check counts the whole run's grains).
  virtual bool redistribute(Simulation& sim) = 0;
  // The health check over the ranks (health.hpp): whether it is one, with
  // `own` set to the grains this rank counts (1 its own, 0 a ghost another
  // rank owns; by index), and then every rank's tally combined into the
  // whole run's, alike on every rank, so that all reach the same verdict at
  // the same check. The defaults are one process's.
  virtual bool health_share(const Grains& /*g*/, std::vector<char>& /*own*/) const { return false; }
  virtual void combine_health(HealthTally& /*t*/) const {}
};

class Simulation {
 public:
  // Validates the scene, expands it once into its layout (layout_of), places
  // the layout's grains, assembles a contact term per kind of body it lists
  // and checks the time step; throws SceneError naming the field. The scene
  // is not changed afterwards: what a protocol changes (the box, bodies
  // added) is the world's (box(), add_body()).
  explicit Simulation(Scene scene);
  // The world `like` was built as, without its grains: what Simulation(
  // like.scene()) would be before any protocol change, but with no grain
  // placed (the layout, the box, the time step and its report, the range
  // and count of the grains the scene places are `like`'s), and no body
  // added. restore_state() then brings a world into it, as into one
  // released: a rank's share of a run over ranks (domain/distributed.hpp)
  // is built so, without the whole fill a Simulation of the scene places.
  struct WithoutGrains {};
  Simulation(const Simulation& like, WithoutGrains);
  // The world `scene` builds, with none of its grains placed: the range, the
  // count and the time step's report are those of the grains it would place
  // (taken from a probe of the scene that places one grain of each species a
  // fill places, and the explicit grains), so restore_state() and a share of
  // a run over ranks fit it as they fit Simulation(scene). Where the fill is
  // another process's (the ranks of a run but the one that places it).
  // Throws what Simulation(scene) throws but a fill too dense to place.
  Simulation(Scene scene, WithoutGrains);
  ~Simulation();
  Simulation(const Simulation&) = delete;
  Simulation& operator=(const Simulation&) = delete;

  // One velocity Verlet step; every run.health.check_interval steps it ends
  // with the health check (health.hpp), which throws HealthError when the
  // run has gone bad.
  void step();
  void advance(std::int64_t steps);

  const Scene& scene() const { return scene_; }
  const Layout& layout() const { return layout_; }
  // The box now: the layout's at the start, then what set_boundaries() gave.
  const Box& box() const { return box_; }
  Grains& grains() { return grains_; }
  const Grains& grains() const { return grains_; }
  double time() const { return time_; }
  std::int64_t step_index() const { return step_; }
  double dt() const { return dt_; }

  Energies energies() const;
  ContactStats contact_stats(const std::vector<char>* own = nullptr) const;  // ContactTerm::stats
  const TimeStepReport& time_step_report() const { return timing_; }
  // The health check now, whatever the interval (throws HealthError).
  void check_health() { health_.check(*this); }
  const HealthMonitor& health() const { return health_; }
  const PhaseTimes& phase_times() const { return times_; }
  long neighbor_rebuilds() const;
  const NeighborSearch& neighbor_search() const { return *search_; }
  // Names of the contact terms this world was assembled with.
  std::vector<std::string> term_names() const;
  bool frictional() const { return frictional_; }
  const std::vector<std::unique_ptr<ContactTerm>>& terms() const { return terms_; }

  // Rebuilds the neighbour lists now (after grains were moved by hand; the
  // health check takes a new energy reference).
  void rebuild_neighbors();

  // Changes of the world during a protocol. Each rebuilds the lists and
  // recomputes the forces, keeping every surviving contact's history.
  // A new box (periodicity, height) and boundary state (the slot open).
  void set_boundaries(const Box& box, const BoundaryState& state);
  // After the grains were replaced by hand (another count, another order)
  // and each term given its history by grain id (import_history): the lists
  // rebuilt at the grains as they are, restoring from that history, with no
  // stash of the old lists (which no longer fit the grains) and the forces
  // kept.
  void relist();
  // The step loop's hooks (nullptr: none); not owned.
  void set_hooks(StepHooks* hooks) { hooks_ = hooks; }
  const StepHooks* hooks() const { return hooks_; }
  // Removes the grains with drop[index] set; ids are renumbered in order.
  void remove_grains(const std::vector<char>& drop);
  // Adds a static body (an insert's coating), a new contact term; its names
  // take their material rows, as the layout's bodies do.
  void add_body(const StaticBody& body);
  // Restarts the clock at t = 0, step 0 (the flow starts when the slot opens).
  void reset_clock();
  // A mirror of a run stepped elsewhere (a run over ranks, run/ranks.hpp,
  // gathers its grains into one Simulation that does not step): the clock at
  // `step`, and the neighbour search's counters (the wraps: the discharge).
  void set_clock(std::int64_t step) {
    step_ = step;
    time_ = static_cast<double>(step) * dt_;
  }
  void set_search_counters(const NeighborSearch::Counters& c) { search_->set_counters(c); }
  const BoundaryState& boundary_state() const { return boundary_; }
  // Recomputes forces at the current state (after grains were moved by hand).
  void refresh_forces();

  // Checkpoints: everything needed to continue this world exactly, at a step
  // boundary. The grains (every array, in their current order: positions,
  // velocities, angular velocities, the forces and torques of the step's
  // end that the next half kick uses, radius, masses, species, ids), the
  // clock, the box and boundary state, the bodies added (add_body), the
  // neighbour search's rebuild and wrap counters, and every contact term's
  // tangential history by grain id.
  //
  // restore_state() rebuilds the lists at the saved positions, in the saved
  // grain order, so it gets the lists the saving run had only if those were
  // built at these very positions: when lists_fresh() (the last step rebuilt
  // them, or a protocol change did). Otherwise save_state() first rebuilds
  // them (without recomputing forces). That rebuild changes the trajectory in
  // its last bits (a wrap, a reorder, other list entries), so a run that is
  // to match a resumed one must save at the same steps: a schedule of step
  // counts does that; or save only where lists_fresh(), which changes
  // nothing. Either way, with the same thread count a restored run is
  // bitwise identical to one that never stopped (tests/test_checkpoint.cpp).
  void save_state(StateWriter& out);
  // save_state()'s layout with no grain and no history: the world alone
  // (the clock, the box and boundary state, the bodies added, the search's
  // counters), which restore_state() brings into a Simulation of the same
  // scene with no grains. Saves the world as it is (no rebuild).
  void save_world(StateWriter& out) const;
  // The neighbour lists were built at the current positions (no drift since).
  bool lists_fresh() const { return lists_fresh_; }
  // Into a Simulation freshly built from the same scene (its own grains are
  // replaced), or one released; throws StateError when the state does not fit
  // the scene (grain or species counts, time step, contact terms).
  void restore_state(StateReader& in);
  // Frees the grains and all that is sized by them (the neighbour search's
  // cells, every term's lists and history: new empty ones take their place),
  // keeping the world (the box, the boundary state, the bodies added, the
  // clock). A placeholder for a whole set held elsewhere, as a rank's whole
  // set is while a run over ranks steps it (run/ranks.hpp), until
  // restore_state() brings a state back; nothing may step or save it
  // meanwhile.
  void release();

 private:
  void assemble_terms();
  Simulation(Scene scene, const Simulation& probe);
  void write_state(StateWriter& out, const Grains& g, bool history) const;
  void add_body_term(const StaticBody& body);
  void rebuild_lists();
  void compute_forces();  // clears the forces, then add_forces()
  // Every term's forces and torques onto the grains'; with `on_complete`, the
  // work to do on grains whose forces are complete (a kick), which a term
  // may do on its threads: returns whether it did (simulation.cpp).
  bool add_forces(const ContactTerm::GrainWork& on_complete = nullptr);
  // Velocity Verlet's half kicks and drift on the grains [begin, end)
  // (simulation.cpp), as work for on_threads() or a term's `on_complete`; and
  // work on every grain, each thread the range [n t / T, n (t + 1) / T).
  template <int kKicks, bool kDrift>
  void kick_range(std::size_t begin, std::size_t end);
  template <int kKicks, bool kDrift>
  ContactTerm::GrainWork kick_work();
  void on_threads(const ContactTerm::GrainWork& work);

  Scene scene_;    // as validated; never changed afterwards
  Layout layout_;  // layout_of(scene_)
  Box box_;
  Grains grains_;
  Vec3 gravity_;
  double dt_;
  double time_ = 0.0;
  std::int64_t step_ = 0;
  bool lists_fresh_ = false;
  bool frictional_ = false;
  double max_diameter_ = 1.0;
  std::size_t placed_ = 0;  // the grains the scene placed (a state has at most these)
  BoundaryState boundary_;
  std::unique_ptr<NeighborSearch> search_;
  std::vector<std::unique_ptr<ContactTerm>> terms_;
  std::vector<ContactTerm*> by_grain_;    // add_forces()'s scratch: the terms with by_grain()
  std::vector<StaticBody> added_bodies_;  // by add_body(), for checkpoints
  TimeStepReport timing_;
  StepHooks* hooks_ = nullptr;
  HealthMonitor health_;
  PhaseTimes times_;
};

// Places the layout's explicit grains and random fills (of the scene's
// species) into `grains`; throws SceneError naming the fill that cannot be
// placed.
void place_grains(const Scene& scene, const Layout& layout, Grains& grains);
// How many grains place_grains() places (it places every one, or throws).
std::size_t placed_count(const Layout& layout);

}  // namespace granflow
