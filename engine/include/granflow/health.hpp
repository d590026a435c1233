// The run-time health check: a run that has gone bad stops at once, with a
// diagnostic naming the step, the grains and the quantity.
//
// Every run.health.check_interval steps (default 100) Simulation::step()
// checks, in this order:
// - non-finite: every position, velocity and angular velocity is finite;
// - overlap: no contact's overlap exceeds run.health.max_overlap (default
//   0.2) of the pair's smaller diameter (the grain's own against a wall, the
//   plate or an insert's coating);
// - energy: no energy appeared without an input (below).
// A check that fails throws HealthError. The check runs after the step's
// work, so the step it names is the first checked step found bad: the state
// went bad after the last good check (also named) and at or before it.
//
// Energy. The total energy E = kinetic + elastic + potential (gravity, as
// Simulation::energies()) can change only by an input; the contact laws and
// the static bodies (walls, plate, coating) only dissipate it. The one input
// the engine has is the periodic wrap along gravity: a grain carried from
// below the box to its top (a channel's feed stream) gains m |g_a| L_a of
// potential energy, one carried the other way loses it. The neighbour search
// counts the masses wrapped across each face, so the check accounts for them
// exactly: E_adj = E - W, W the potential energy the wraps added since the
// reference was taken. E_adj never grows, up to the integrator's error
// (velocity Verlet's energy at whole steps departs from a conserved shadow
// energy by about (omega dt)^2 / 4 of a contact's energy: 2.5% at the
// guard's default step) and round-off.
//
// The check keeps E_min, the lowest E_adj of all checks since the
// reference, and the gain G = E_adj - E_min, energy no input explains. With M
// the mechanical energy now (kinetic + elastic), a run fails when
//   M > energy_growth x (M - G)        (energy_growth > 1, default 2)
// that is when the mechanical energy is more than energy_growth times what it
// would be without the gain, and G > 1e-9 x (M + sum m |g . x|) (round-off of
// the sums). The test is relative to the energy now, so it does not fire when
// a bed at rest has almost none, and an instability, whose energy grows
// geometrically from step to step, reaches any factor within a few checks.
//
// The reference is taken at the first check after the world was assembled or
// changed by a protocol or by hand (Simulation::set_boundaries,
// remove_grains, add_body, refresh_forces, rebuild_neighbors,
// restore_state), so that grains placed or kicked before the first step do
// not count as a gain. It is not part of a checkpoint: a resumed run starts a
// new reference (the check reads the state, it never changes it, so a resumed
// run's trajectory is the same either way).
#pragma once

#include <array>
#include <cstdint>
#include <stdexcept>
#include <string>
#include <utility>
#include <vector>

#include "granflow/scene.hpp"

namespace granflow {

class Simulation;

enum class HealthQuantity : std::uint8_t { non_finite, overlap, energy };
const char* health_quantity_name(HealthQuantity q);  // "non-finite", "overlap", "energy"

// What a failed check found.
struct HealthDiagnostic {
  std::int64_t step = 0;            // the check that failed (Simulation::step_index())
  double time = 0.0;                // Simulation::time() there
  std::int64_t last_good_step = -1;  // the last check passed (-1: none since the start)
  HealthQuantity quantity = HealthQuantity::non_finite;
  // non-finite: how many grains; overlap: overlap / smaller diameter; energy:
  // the growth factor M / (M - G) (infinite when G >= M).
  double value = 0.0;
  double bound = 0.0;                // the bound it broke (0 for non-finite)
  std::vector<std::int64_t> grains;  // ids: the first non-finite ones; the
                                     // overlapping pair (one for a static
                                     // body); the grains of largest kinetic energy
  std::string detail;                // the sentence that names them all
};

class HealthError : public std::runtime_error {
 public:
  explicit HealthError(HealthDiagnostic d);
  const HealthDiagnostic& diagnostic() const { return d_; }

 private:
  HealthDiagnostic d_;
};

// What one check measures, over the grains a process counts (all of them,
// or a rank's own: StepHooks::health_share); StepHooks::combine_health makes
// it the whole run's over the ranks before the verdict.
struct HealthTally {
  double kinetic = 0.0, potential = 0.0;  // as Simulation::energies()
  double magnitude = 0.0;                 // sum m |g . x| (the round-off's scale)
  double elastic = 0.0;                   // the contacts' springs (ContactStats)
  std::array<std::array<double, 2>, 3> wrapped{};  // NeighborSearch::wrap_masses()
  std::int64_t bad_count = 0;           // grains whose state is not finite
  std::vector<std::int64_t> bad;        // the first of them (ids, at most 5)
  std::string first_bad;                // "grain 7 has velocity (nan, 0, 0)"
  double max_overlap_ratio = 0.0;       // the largest overlap (ContactStats)
  std::int64_t worst_a = -1, worst_b = -1;
  std::string worst_term;               // the term of that contact
  std::array<std::pair<double, std::int64_t>, 3> fastest{};  // largest kinetic energies, ids
  static constexpr std::size_t kBadListed = 5;
};

class HealthMonitor {
 public:
  HealthMonitor() = default;
  explicit HealthMonitor(const HealthSpec& spec) : spec_(spec) {}

  bool due(std::int64_t step) const {
    return spec_.check_interval > 0 && step % spec_.check_interval == 0;
  }
  // Checks the simulation now; throws HealthError when it has gone bad.
  void check(const Simulation& sim);
  // Drops the energy reference: the next check takes a new one.
  void rebase() { referenced_ = false; }

  const HealthSpec& spec() const { return spec_; }
  std::int64_t checks() const { return checks_; }
  // The energy bookkeeping as of the last check (for tests and reports).
  double adjusted_energy() const { return last_adjusted_; }  // E_adj = E - W
  double lowest_energy() const { return e_min_; }            // E_min
  double wrap_work() const { return wrap_work_; }            // W

 private:
  // This process's figures (its own grains over ranks), then combined.
  static HealthTally tally(const Simulation& sim);
  [[noreturn]] void fail(const Simulation& sim, HealthDiagnostic d) const;

  HealthSpec spec_;
  bool referenced_ = false;
  double e_min_ = 0.0;
  std::int64_t e_min_step_ = 0;
  double wrap_work_ = 0.0;
  double last_adjusted_ = 0.0;
  std::array<std::array<double, 2>, 3> wrap_mass_{};  // the search's counters at the last check
  std::int64_t last_good_ = -1;
  std::int64_t checks_ = 0;
};

}  // namespace granflow
