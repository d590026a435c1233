#include "granflow/domain/mpi_ranks.hpp"

#include <algorithm>
#include <stdexcept>
#include <string>
#include <utility>
#if defined(__GLIBC__)
#include <malloc.h>
#endif

namespace granflow::domain {
namespace {
// The largest piece of one message (its count an int).
constexpr std::uint64_t kPiece = std::uint64_t{1} << 30;
}  // namespace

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

std::string MpiRanks::broadcast_bytes(std::string bytes) const {
  // The size, then the bytes in pieces that fit an int count.
  std::uint64_t size = bytes.size();
  MPI_Bcast(&size, 1, MPI_UINT64_T, 0, comm_);
  bytes.resize(size);
  for (std::uint64_t at = 0; at < size; at += kPiece)
    MPI_Bcast(bytes.data() + at, static_cast<int>(std::min(kPiece, size - at)), MPI_BYTE, 0, comm_);
  return bytes;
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

namespace {
// Bytes from one rank to another: the size, then pieces that fit an int count.

void send_bytes(const std::vector<std::byte>& bytes, int to, MPI_Comm comm) {
  const std::uint64_t size = bytes.size();
  MPI_Send(&size, 1, MPI_UINT64_T, to, 0, comm);
  for (std::uint64_t at = 0; at < size; at += kPiece)
    MPI_Send(bytes.data() + at, static_cast<int>(std::min(kPiece, size - at)), MPI_BYTE, to, 0,
             comm);
}

std::vector<std::byte> receive_bytes(int from, MPI_Comm comm) {
  std::uint64_t size = 0;
  MPI_Recv(&size, 1, MPI_UINT64_T, from, 0, comm, MPI_STATUS_IGNORE);
  std::vector<std::byte> bytes(size);
  for (std::uint64_t at = 0; at < size; at += kPiece)
    MPI_Recv(bytes.data() + at, static_cast<int>(std::min(kPiece, size - at)), MPI_BYTE, from, 0,
             comm, MPI_STATUS_IGNORE);
  return bytes;
}
}  // namespace

void MpiRanks::split(Simulation& whole) {
  if (run_) throw std::logic_error("MpiRanks::split: split already (join() first)");
  split_from_root(whole);
  trim_heap();
}

void MpiRanks::resplit(Simulation& whole) {
  split_run();  // split now
  run_.reset();
  split(whole);
}

void MpiRanks::split_from_root(Simulation& whole) {
  // Rank 0's whole set is the one split: it cuts every rank's share and
  // sends it, one at a time; the others free theirs, and hold their share
  // only. (The lists first, where they are not those of the positions, as
  // a state saved here would have them.)
  std::vector<std::byte> mine;
  if (rank_ == 0) {
    if (!whole.lists_fresh()) whole.rebuild_neighbors();
    const Shares shares(whole, size_);
    for (int r = 1; r < size_; ++r) send_bytes(shares.share(r), r, comm_);
    mine = shares.share(0);
  } else {
    whole.release();
    mine = receive_bytes(0, comm_);
  }
  run_ = std::make_unique<DistributedRun>(whole, comm_, mine);
}

void MpiRanks::join(Simulation& whole) {
  split_run().gather_into(whole, true, 0);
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
