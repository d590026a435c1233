// The messages of one run split over MPI ranks (issue 36), built only with
// GRANFLOW_MPI (library granflow_domain_mpi; the engine library itself has no
// MPI in it): the grains that migrate to their new owner with every array
// they carry, and the ghosts, copies of grains within reach of another rank's
// sub-domain, sent once per rebuild with all a force needs (id, species,
// radius, masses, position, velocity, angular velocity) and then
// refreshed each step with their new state only, in the same order
// (domain/halo.hpp plans both).
//
// A rank's grains keep their run-wide ids: index_of_id is sized by the
// largest id any rank holds, with -1 for the ids held elsewhere.
#pragma once

#include <mpi.h>

#include <cstddef>
#include <cstdint>
#include <vector>

#include "granflow/domain/halo.hpp"
#include "granflow/world.hpp"

namespace granflow::domain {

class Exchange {
 public:
  // Works on a duplicate of `comm`, so that its messages meet no others.
  explicit Exchange(MPI_Comm comm);
  ~Exchange();
  Exchange(const Exchange&) = delete;
  Exchange& operator=(const Exchange&) = delete;

  int rank() const { return rank_; }
  int size() const { return size_; }
  MPI_Comm comm() const { return comm_; }

  // Sends send[r] to rank r (send.size() == size()); returns what each rank
  // sent this one, by rank. Collective.
  std::vector<std::vector<std::byte>> all_to_all(
      const std::vector<std::vector<std::byte>>& send) const;

  // Moves the grains go[r] (local indices, as migrants() lists them) to rank
  // r: removes them from g, keeping the others in order, and appends what the
  // other ranks send, by rank and in their order, every array bit for bit.
  // Collective. Throws std::invalid_argument for an index out of range or
  // listed twice, or an id a rank already holds.
  void migrate(Grains& g, const std::vector<std::vector<std::uint32_t>>& go) const;

  // Sends rank r copies of the grains plan[r] (ghosts() lists them, r not
  // this rank), each at its own position wrapped into `box` on its periodic
  // axes as a rebuild wraps it (neighbor.hpp), not shifted: the receiving
  // rank keeps the box periodic and its own neighbour search makes the
  // images across the faces, each pair's separation then formed as one
  // process forms it (x_i - x_j - shift). Returns the ghosts the other ranks
  // sent here, by rank and in their order; forces and torques zero. Keeps
  // the plan for refresh_ghosts(). Collective.
  Grains build_ghosts(const Grains& g, const std::vector<std::vector<Ghost>>& plan, const Box& box);
  // The same grains' current positions, velocities and angular velocities
  // into `ghosts`: the grains build_ghosts() returned, by
  // id, wherever they are now (a sort may have moved them; `ghosts` may be
  // `g` itself, holding its ghosts beside its own grains). Throws
  // std::invalid_argument when a grain of the plan is gone. Collective.
  void refresh_ghosts(const Grains& g, Grains& ghosts) const;
  // The ids of the ghosts received from each rank, in their order.
  const std::vector<std::vector<std::int64_t>>& received_ids() const { return received_id_; }

  // Reductions over the ranks.
  double max(double v) const;
  double sum(double v) const;
  std::int64_t sum(std::int64_t v) const;
  std::vector<double> sum(std::vector<double> v) const;  // element by element

 private:
  MPI_Comm comm_ = MPI_COMM_NULL;
  int rank_ = 0, size_ = 1;
  // The last plan by rank: the ids sent, the ids received.
  std::vector<std::vector<std::int64_t>> ghost_id_;
  std::vector<std::vector<std::int64_t>> received_id_;
};

}  // namespace granflow::domain
