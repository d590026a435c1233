// The run driver's ranks (run/ranks.hpp) over MPI: a DistributedRun made at
// the split from the whole set's state, and rank 0's decisions broadcast.
#pragma once

#include <mpi.h>

#include <memory>

#include "granflow/domain/distributed.hpp"
#include "granflow/run/ranks.hpp"

namespace granflow::domain {

class MpiRanks final : public run::Ranks {
 public:
  // Works on a duplicate of `comm`.
  explicit MpiRanks(MPI_Comm comm);
  ~MpiRanks() override;
  MpiRanks(const MpiRanks&) = delete;
  MpiRanks& operator=(const MpiRanks&) = delete;

  int rank() const override { return rank_; }
  int size() const override { return size_; }
  std::vector<std::int64_t> broadcast(std::vector<std::int64_t> values) const override;
  std::string broadcast_bytes(std::string bytes) const override;
  // Rank 0's whole set cut into shares (Shares), each sent to its rank,
  // whose DistributedRun is built from it alone; on the other ranks `whole`
  // is released (Simulation::release): only rank 0 holds the whole set,
  // before the split and while split, as its mirror.
  void split(Simulation& whole) override;
  void resplit(Simulation& whole) override;
  // gather() with the lists onto rank 0, and the split ended.
  void join(Simulation& whole) override;
  void advance(std::int64_t steps) override;
  void gather(Simulation& whole, bool lists) override;
  double max_overlap_ratio() const override;
  const Simulation& local() const override;
  double imbalance() const override;
  long recuts() const override;

  const DistributedRun* run() const { return run_.get(); }

 private:
  const DistributedRun& split_run() const;
  void split_from_root(Simulation& whole);  // split()'s work, its copies freed on return

  MPI_Comm comm_ = MPI_COMM_NULL;
  int rank_ = 0, size_ = 1;
  std::unique_ptr<DistributedRun> run_;
};

}  // namespace granflow::domain
