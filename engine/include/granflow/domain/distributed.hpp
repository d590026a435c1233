// One simulation over MPI ranks (issue 36; library granflow_domain_mpi):
// each rank steps the grains of its sub-domain (domain/decomposition.hpp)
// with the ghosts within reach of it (domain/halo.hpp), through the engine's
// own Simulation and its step hooks:
//   - every step, after the drift, the ghosts take their owners' new
//     positions and velocities (Exchange::refresh_ghosts);
//   - the lists are rebuilt when any rank's grains have moved half the skin
//     (the same test as one process's, over the same grains);
//   - at a rebuild the ghosts are dropped, the grains that left the
//     sub-domain migrate to their new owner with the tangential history of
//     their contacts, and the ghosts are planned and sent again.
// A rank computes the forces on its own grains from every pair within
// reach (its own and its ghosts); the forces on its ghosts it discards (their
// owners compute them), so no force crosses ranks. A contact's history is
// kept by every rank that lists it, and a rank that owns one of its grains
// has it exactly; a migrant brings its contacts' history from its old owner.
//
// A run starts from a share of a whole set that one rank holds (Shares,
// below), or from a scene every rank builds whole. The channel protocol, the
// measurements, the output and the checkpoints over ranks are the run
// driver's (run/ranks.hpp: rank 0 sends every rank its share at a split;
// gather_into() brings the grains back for the rest). The health check is
// the whole run's (combine_health): every rank reaches the same verdict at
// the same check, so a run gone bad throws the same HealthError on every
// rank rather than ending them.
#pragma once

#include <mpi.h>

#include <cstddef>
#include <cstdint>
#include <functional>
#include <vector>

#include "granflow/domain/decomposition.hpp"
#include "granflow/domain/exchange.hpp"
#include "granflow/history.hpp"
#include "granflow/simulation.hpp"

namespace granflow::domain {

class DistributedRun final : public StepHooks {
 public:
  // Every rank builds `scene` whole (the same grains, forces and lists as
  // one process), splits the box over the ranks of `comm` by grain count
  // (min_width: the interaction range plus the skin), keeps its own grains
  // with the forces the whole set gave them and takes its ghosts; the box
  // stays periodic on every rank. Throws what Simulation's constructor
  // throws (SceneError).
  // `prepare`, when given, runs on every rank on the whole set before the
  // split (a state read back, the slot opened: whatever a protocol does
  // before the flow), and must do the same on each.
  //
  // Rebalancing: every kRecutEvery rebuilds the ranks compare their grain
  // counts, and where the most exceeds the mean by `recut_above` (a bed that
  // settles away from its cut, a flow that moves its grains), the box is cut
  // again from every grain's position (the same bisection, on every rank
  // alike) and the grains migrate to their new owners at that rebuild, with
  // their history. 0: never.
  static constexpr long kRecutEvery = 20;
  static constexpr double kRecutAbove = 1.1;
  DistributedRun(Scene scene, MPI_Comm comm,
                 const std::function<void(Simulation&)>& prepare = nullptr,
                 double recut_above = kRecutAbove);
  // This rank's share of a whole set held elsewhere (Shares::share on the
  // rank that holds it), in a world built as `like` was (a Simulation of the
  // same scene, released or not: Simulation::WithoutGrains), placing no
  // fill: the same run as the constructor above gives from that whole set.
  // Collective (the ghosts). Throws std::runtime_error for a share that does
  // not read, StateError for a world that does not fit `like`'s scene.
  DistributedRun(const Simulation& like, MPI_Comm comm, const std::vector<std::byte>& share,
                 double recut_above = kRecutAbove);
  ~DistributedRun() override;
  DistributedRun(const DistributedRun&) = delete;
  DistributedRun& operator=(const DistributedRun&) = delete;

  // Collective, on every rank alike. The health check's HealthError comes
  // on every rank alike and is thrown; another error on a rank (a grain
  // leaving the box) ends every rank: MPI_Abort after the message, so that
  // none waits for ever on the one that stopped.
  void advance(std::int64_t steps);

  const Simulation& simulation() const { return sim_; }
  const Decomposition& decomposition() const { return d_; }
  int rank() const { return ex_.rank(); }
  int ranks() const { return ex_.size(); }
  // This rank's own grains and its ghosts now.
  std::size_t owned() const;
  std::size_t ghost_count() const { return sim_.grains().size() - owned(); }
  long migrations() const { return migrations_; }  // grains this rank sent so far
  long recuts() const { return recuts_; }          // times the box was cut again
  // max / mean own grains over the ranks now (1: even). Collective.
  double imbalance() const;

  // Every rank's own grains (every array of kGrainDoubles, species, ids), on
  // every rank, in id order. Collective.
  Grains gather() const;
  // Over every rank's own grains: sum m v, and sum 1/2 m v^2 + 1/2 I w^2.
  // Collective.
  Vec3 momentum() const;
  double kinetic_energy() const;

  // The run into `whole` on rank `root` (a Simulation of the same scene that
  // does not step: the mirror run/ranks.hpp describes): each own grain's
  // position, velocity and angular velocity by id (with `lists`, every array),
  // the clock, and the neighbour search's counters, wraps
  // summed over the ranks from where the split began (those of `whole` at
  // the split being every rank's start); with `lists`, the tangential history
  // of every contact one of whose grains a rank owns (the owner has it
  // exactly), then whole.relist(). The other ranks leave `whole` alone.
  // Collective. Throws std::invalid_argument for a grain `whole` does not
  // hold.
  void gather_into(Simulation& whole, bool lists, int root = 0) const;
  // The largest overlap ratio of this rank's contacts (its own grains and its
  // ghosts, all real grains at their current places), over the ranks.
  // Collective.
  double max_overlap_ratio() const;

  // The step hooks (simulation.hpp).
  void before_forces(Grains& g) override;
  bool rebuild_due(bool here) override;
  bool redistribute(Simulation& sim) override;
  // The health check over the ranks: each rank tallies its own grains, and
  // the tallies are summed (energies, the wraps, the non-finite grains) or
  // the largest taken (the overlap, the fastest grains), in one reduction.
  bool health_share(const Grains& g, std::vector<char>& own) const override;
  void combine_health(HealthTally& t) const override;

 private:
  // The share's world, cut, own grains and history into sim_, then the
  // ghosts and the lists (collective).
  void take_share(const std::vector<std::byte>& share);
  void agree(const std::function<void()>& plan) const;
  void add_ghosts();
  // The box cut again from every rank's own grains (collective).
  void recut(const Grains& g);
  bool is_ghost(std::size_t i) const {
    return ghost_[static_cast<std::size_t>(sim_.grains().id[i])] != 0;
  }

  Exchange ex_;
  Simulation sim_;
  Box box_;  // the whole run's
  Decomposition d_;
  double reach_;
  NeighborSearch::Counters start_counters_;  // at the split, on every rank alike
  std::vector<char> ghost_;  // by id: a ghost here
  long migrations_ = 0;
  double recut_above_;
  long rebuilds_ = 0, recuts_ = 0;
};

// A whole set cut into its ranks' shares, on the one rank that holds it:
// the split (the box cut by grain count, as DistributedRun's constructor
// cuts it), then for each rank r its share: the world (Simulation::
// save_world), the cut, r's own grains (every array, in the whole set's
// order, with the forces the whole set gave them) and the tangential
// history of every contact among r's own grains and its ghosts (the grains
// of the others within reach), which is all r's lists can hold. A rank
// needs only its share to step (DistributedRun(like, comm, share)): none but
// the holder ever holds the whole set. `whole` is read as it is: its lists
// must be those of its positions (lists_fresh(), or the history is of other
// pairs) and it must outlive the Shares.
class Shares {
 public:
  Shares(const Simulation& whole, int ranks);
  std::vector<std::byte> share(int rank) const;

 private:
  const Simulation& whole_;
  Decomposition d_;
  std::vector<int> owner_;                           // by index into the whole set
  std::vector<std::vector<std::int64_t>> ghost_ids_;  // by rank: its ghosts' ids
  std::vector<HistoryStash> history_;                 // by term
  std::vector<std::byte> world_;
};

}  // namespace granflow::domain
