// A run split over MPI ranks as the run driver sees it (issue 36). The
// engine library has no MPI in it: granflow_domain_mpi implements this
// (domain/mpi_ranks.hpp) and granflow-engine-mpi hands it to the Driver.
//
// How the driver uses it (driver.hpp, "Over ranks"): rank 0 builds the
// whole Simulation (the fill; the other ranks a world without grains,
// Simulation::WithoutGrains), and split() hands it to the ranks, each of
// which steps its own sub-domain from then on: the settling and the flow
// alike. The whole Simulation stays on rank 0 as the ranks' mirror (no other
// rank ever holds the whole set): gather() brings the split run's grains
// back into it on rank 0 wherever a measurement, a
// settling check, a frame or a progress report reads them, so that every
// measurement and the output are the one-process code over the same grains.
// Where the protocol changes the world (the roof closes, the bed is
// snapshotted for the cache, the bed is settled and the inserts placed, the
// slot opened), join() brings the split run back whole onto rank 0, the
// one-process code does it there (the others apply rank 0's decision to
// their world without grains), and split() follows again. A checkpoint (and
// the bed's snapshot) needs the whole set on rank 0 only: it gathers it
// there with the lists, rank 0 saves it, and resplit() cuts the shares again
// from it. Every decision taken from wall time (the steps to the next
// boundary, a progress report, a stop signal) or from the gathered grains is
// rank 0's, broadcast, so that every rank reaches the same collectives in the
// same order.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "granflow/simulation.hpp"

namespace granflow::run {

class Ranks {
 public:
  virtual ~Ranks() = default;
  virtual int rank() const = 0;
  virtual int size() const = 0;

  // Rank 0's `values` on every rank (the same count on each). Collective.
  virtual std::vector<std::int64_t> broadcast(std::vector<std::int64_t> values) const = 0;
  // Rank 0's `bytes` on every rank, of any size (what the others pass is
  // ignored). Collective.
  virtual std::string broadcast_bytes(std::string bytes) const = 0;

  // Rank 0's whole set `whole` split over the ranks: each steps its share
  // from here, given it by rank 0 (what the other ranks' `whole` holds does
  // not count). While split, `whole` is rank 0's mirror; on the other ranks
  // it holds no grain (released: Simulation::release), so that a rank holds
  // its share, never the whole set. Collective; not while split (join()
  // first).
  virtual void split(Simulation& whole) = 0;
  // After split() and gather(whole, true): the split ended and begun again
  // from rank 0's `whole` as it is (split()), the other ranks' staying
  // released: what a checkpoint over ranks does after rank 0 saved the whole
  // state, so that the run goes on as one resumed from that state splits it,
  // bit for bit, without the whole set on every rank (join()). Collective.
  virtual void resplit(Simulation& whole) = 0;
  // After split(): the split run back into rank 0's `whole`, complete (every
  // array, every contact's history, the lists rebuilt, the clock and the
  // counters: gather(whole, true)), and the split ended. The other ranks'
  // `whole` stays released: they apply the protocol's change to a world
  // without grains, and the next split() sends them their share of rank 0's.
  // `whole` must have had no body added since the split (the settling's
  // protocol adds none). Collective.
  virtual void join(Simulation& whole) = 0;
  // After split(): steps every rank's share. Collective. An error on any rank
  // ends every rank (MPI_Abort after its message).
  virtual void advance(std::int64_t steps) = 0;
  // After split(): the split run into `whole` on rank 0: every grain's arrays
  // by id and the wrap counters summed over the ranks (the grains the slot
  // discharged); with `lists`, also every contact's tangential history and
  // the lists rebuilt at the grains' positions (the contact observables and a
  // checkpoint read them). On the other ranks `whole` is left as it is.
  // Collective.
  virtual void gather(Simulation& whole, bool lists) = 0;
  // After split(): the largest overlap over every rank's contacts (the same
  // on every rank). Collective.
  virtual double max_overlap_ratio() const = 0;
  // After split(): this rank's share (its lists, its phase times).
  virtual const Simulation& local() const = 0;
  // After split(): max / mean grains over the ranks now (1: even).
  virtual double imbalance() const = 0;
  // After split(): how often the box was cut again as the grains moved.
  virtual long recuts() const = 0;
};

}  // namespace granflow::run
