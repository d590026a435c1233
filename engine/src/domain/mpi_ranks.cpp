#include "granflow/domain/mpi_ranks.hpp"

#include <algorithm>
#include <stdexcept>
#include <string>
#include <utility>
#if defined(__GLIBC__)
#include <malloc.h>
#endif

#include "granflow/state_io.hpp"

namespace granflow::domain {

MpiRanks::MpiRanks(MPI_Comm comm) {
  MPI_Comm_dup(comm, &comm_);
  MPI_Comm_rank(comm_, &rank_);
  MPI_Comm_size(comm_, &size_);
}

MpiRanks::~MpiRanks() {
  run_.reset();
  if (comm_ != MPI_COMM_NULL) MPI_Comm_free(&comm_);
}

std::vector<std::int64_t> MpiRanks::broadcast(std::vector<std::int64_t> values) const {
  if (!values.empty())
    MPI_Bcast(values.data(), static_cast<int>(values.size()), MPI_INT64_T, 0, comm_);
  return values;
}

namespace {
// The heap's free pages back to the system after a split or a join, whose
// copies of the whole set are gone by then (glibc keeps them otherwise).
void trim_heap() {
#if defined(__GLIBC__)
  malloc_trim(0);
#endif
}
}  // namespace

void MpiRanks::split(Simulation& whole) {
  if (run_) throw std::logic_error("MpiRanks::split: split already (join() first)");
  split_from_state(whole);
  trim_heap();
}

void MpiRanks::split_from_state(Simulation& whole) {
  StateWriter w;
  whole.save_state(w);  // rebuilds the whole set's lists unless fresh, alike on every rank
  const std::string state = w.take();
  // Every rank settled the same set: a rank whose bits went another way
  // (another build, another thread count) would split another set.
  std::uint64_t lo = fnv1a64(state), hi = lo;
  MPI_Allreduce(MPI_IN_PLACE, &lo, 1, MPI_UINT64_T, MPI_MIN, comm_);
  MPI_Allreduce(MPI_IN_PLACE, &hi, 1, MPI_UINT64_T, MPI_MAX, comm_);
  if (lo != hi)
    throw std::runtime_error(
        "the ranks' whole sets differ at the split (their settling went apart: every rank "
        "must run the same engine with the same --threads)");
  // The whole set is rank 0's alone while split (its mirror; join() brings
  // it back on every rank): the others free theirs before their share is cut.
  if (rank_ != 0) whole.release();
  run_ = std::make_unique<DistributedRun>(Scene(whole.scene()), comm_, [&](Simulation& s) {
    StateReader r(state, "the whole set at the split");
    s.release();  // the scene's own fill freed before the state's is built
    s.restore_state(r);
  });
}

void MpiRanks::join(Simulation& whole) {
  split_run().gather_into(whole, true, 0);
  std::string state;
  if (rank_ == 0) {
    StateWriter w;
    whole.save_state(w);  // the lists fresh from the gather: no rebuild
    state = w.take();
  }
  // The size, then the bytes in pieces that fit an int count.
  std::uint64_t size = state.size();
  MPI_Bcast(&size, 1, MPI_UINT64_T, 0, comm_);
  state.resize(size);
  constexpr std::uint64_t kPiece = std::uint64_t{1} << 30;
  for (std::uint64_t at = 0; at < size; at += kPiece)
    MPI_Bcast(state.data() + at, static_cast<int>(std::min(kPiece, size - at)), MPI_BYTE, 0, comm_);
  // On rank 0 too, so that every rank's whole set is the same restored one.
  StateReader r(state, "the whole set joined from the ranks");
  whole.restore_state(r);
  run_.reset();
  trim_heap();
}

const DistributedRun& MpiRanks::split_run() const {
  if (!run_) throw std::logic_error("MpiRanks: not split yet");
  return *run_;
}

void MpiRanks::advance(std::int64_t steps) {
  if (!run_) throw std::logic_error("MpiRanks: not split yet");
  run_->advance(steps);
}

void MpiRanks::gather(Simulation& whole, bool lists) { split_run().gather_into(whole, lists, 0); }

double MpiRanks::max_overlap_ratio() const { return split_run().max_overlap_ratio(); }

const Simulation& MpiRanks::local() const { return split_run().simulation(); }

double MpiRanks::imbalance() const { return split_run().imbalance(); }

long MpiRanks::recuts() const { return split_run().recuts(); }

}  // namespace granflow::domain
