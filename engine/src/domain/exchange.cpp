#include "granflow/domain/exchange.hpp"

#include <array>
#include <cstring>
#include <limits>
#include <stdexcept>
#include <string>

#include "granflow/neighbor.hpp"

namespace granflow::domain {
namespace {

// What a ghost needs beyond its position, velocity and angular velocity.
constexpr std::array<std::vector<double> Grains::*, 4> kGhostConstants{
    &Grains::radius, &Grains::mass, &Grains::inv_mass, &Grains::inv_inertia};
constexpr std::array<std::vector<double> Grains::*, 6> kGhostMotion{
    &Grains::vx, &Grains::vy, &Grains::vz, &Grains::wx, &Grains::wy, &Grains::wz};

class Writer {
 public:
  explicit Writer(std::vector<std::byte>& out) : out_(out) {}
  template <class T>
  void put(const T& v) {
    const std::size_t at = out_.size();
    out_.resize(at + sizeof(T));
    std::memcpy(out_.data() + at, &v, sizeof(T));
  }

 private:
  std::vector<std::byte>& out_;
};

class Reader {
 public:
  explicit Reader(const std::vector<std::byte>& in) : in_(in) {}
  template <class T>
  T get() {
    if (at_ + sizeof(T) > in_.size()) throw std::runtime_error("Exchange: a message ends early");
    T v;
    std::memcpy(&v, in_.data() + at_, sizeof(T));
    at_ += sizeof(T);
    return v;
  }
  bool done() const { return at_ == in_.size(); }

 private:
  const std::vector<std::byte>& in_;
  std::size_t at_ = 0;
};

void check(int err, const char* what) {
  if (err != MPI_SUCCESS) throw std::runtime_error(std::string("MPI: ") + what + " failed");
}

// Appends a grain with the given id and species; every array grows by one
// (the doubles zero), index_of_id too when the id is beyond it.
std::size_t append(Grains& g, std::int64_t id, std::int32_t species) {
  if (id < 0) throw std::invalid_argument("Exchange: grain id " + std::to_string(id) + " < 0");
  const auto u = static_cast<std::size_t>(id);
  if (u < g.index_of_id.size() && g.index_of_id[u] >= 0)
    throw std::invalid_argument("Exchange: grain id " + std::to_string(id) +
                                " arrives at a rank that holds it already");
  const std::size_t i = g.size();
  for (auto m : kGrainDoubles) (g.*m).push_back(0.0);
  g.species.push_back(species);
  g.id.push_back(id);
  if (u >= g.index_of_id.size()) g.index_of_id.resize(u + 1, -1);
  g.index_of_id[u] = static_cast<std::int32_t>(i);
  return i;
}

}  // namespace

Exchange::Exchange(MPI_Comm comm) {
  check(MPI_Comm_dup(comm, &comm_), "MPI_Comm_dup");
  MPI_Comm_rank(comm_, &rank_);
  MPI_Comm_size(comm_, &size_);
  ghost_id_.assign(size_, {});  // no ghosts until build_ghosts()
  received_id_.assign(size_, {});
}

Exchange::~Exchange() {
  int finalized = 0;
  MPI_Finalized(&finalized);
  if (!finalized && comm_ != MPI_COMM_NULL) MPI_Comm_free(&comm_);
}

std::vector<std::vector<std::byte>> Exchange::all_to_all(
    const std::vector<std::vector<std::byte>>& send) const {
  if (send.size() != static_cast<std::size_t>(size_))
    throw std::invalid_argument("Exchange::all_to_all: " + std::to_string(send.size()) +
                                " buffers for " + std::to_string(size_) + " ranks");
  std::vector<int> counts(size_), displs(size_), rcounts(size_), rdispls(size_);
  std::vector<std::byte> flat;
  for (int r = 0; r < size_; ++r) {
    if (send[r].size() > static_cast<std::size_t>(std::numeric_limits<int>::max()))
      throw std::length_error("Exchange::all_to_all: a message over 2 GiB");
    counts[r] = static_cast<int>(send[r].size());
    displs[r] = static_cast<int>(flat.size());
    flat.insert(flat.end(), send[r].begin(), send[r].end());
  }
  check(MPI_Alltoall(counts.data(), 1, MPI_INT, rcounts.data(), 1, MPI_INT, comm_), "MPI_Alltoall");
  long total = 0;
  for (int r = 0; r < size_; ++r) {
    rdispls[r] = static_cast<int>(total);
    total += rcounts[r];
    if (total > std::numeric_limits<int>::max())
      throw std::length_error("Exchange::all_to_all: over 2 GiB to receive");
  }
  std::vector<std::byte> in(static_cast<std::size_t>(total));
  check(MPI_Alltoallv(flat.data(), counts.data(), displs.data(), MPI_BYTE, in.data(),
                      rcounts.data(), rdispls.data(), MPI_BYTE, comm_),
        "MPI_Alltoallv");
  std::vector<std::vector<std::byte>> out(size_);
  for (int r = 0; r < size_; ++r)
    out[r].assign(in.begin() + rdispls[r], in.begin() + rdispls[r] + rcounts[r]);
  return out;
}

void Exchange::migrate(Grains& g, const std::vector<std::vector<std::uint32_t>>& go) const {
  if (go.size() != static_cast<std::size_t>(size_))
    throw std::invalid_argument("Exchange::migrate: lists for " + std::to_string(go.size()) +
                                " ranks, not " + std::to_string(size_));
  std::vector<char> leaving(g.size(), 0);
  std::vector<std::vector<std::byte>> send(size_);
  for (int r = 0; r < size_; ++r) {
    if (r == rank_ && !go[r].empty())
      throw std::invalid_argument("Exchange::migrate: grains listed to this rank itself");
    Writer w(send[r]);
    for (std::uint32_t i : go[r]) {
      if (i >= g.size() || leaving[i])
        throw std::invalid_argument("Exchange::migrate: grain index " + std::to_string(i) +
                                    (i >= g.size() ? " out of range" : " listed twice"));
      leaving[i] = 1;
      w.put(g.id[i]);
      w.put(g.species[i]);
      for (auto m : kGrainDoubles) w.put((g.*m)[i]);
    }
  }
  const std::vector<std::vector<std::byte>> in = all_to_all(send);

  drop_grains(g, leaving);  // the grains that stay, in order
  for (int r = 0; r < size_; ++r) {
    Reader rd(in[r]);
    while (!rd.done()) {
      const auto id = rd.get<std::int64_t>();
      const auto species = rd.get<std::int32_t>();
      const std::size_t i = append(g, id, species);
      for (auto m : kGrainDoubles) (g.*m)[i] = rd.get<double>();
    }
  }
}

Grains Exchange::build_ghosts(const Grains& g, const std::vector<std::vector<Ghost>>& plan,
                              const Box& box) {
  if (plan.size() != static_cast<std::size_t>(size_))
    throw std::invalid_argument("Exchange::build_ghosts: a plan for " +
                                std::to_string(plan.size()) + " ranks, not " +
                                std::to_string(size_));
  ghost_id_.assign(size_, {});
  std::vector<std::vector<std::byte>> send(size_);
  for (int r = 0; r < size_; ++r) {
    Writer w(send[r]);
    for (const Ghost& h : plan[r]) {
      if (h.index >= g.size() || h.shift > 26)
        throw std::invalid_argument("Exchange::build_ghosts: ghost of grain " +
                                    std::to_string(h.index) + " (shift " +
                                    std::to_string(int{h.shift}) + ") out of range");
      ghost_id_[r].push_back(g.id[h.index]);
      w.put(g.id[h.index]);
      w.put(g.species[h.index]);
      for (auto m : kGhostConstants) w.put((g.*m)[h.index]);
      Vec3 p = g.position(h.index);
      for (int a = 0; a < 3; ++a)
        if (box.periodic[a] && (p[a] < box.lo[a] || p[a] >= box.hi[a]))
          p[a] = wrapped_into(p[a], box.lo[a], box.length()[a]);
      w.put(p.x()), w.put(p.y()), w.put(p.z());
      for (auto m : kGhostMotion) w.put((g.*m)[h.index]);
    }
  }
  const std::vector<std::vector<std::byte>> in = all_to_all(send);
  Grains ghosts;
  received_id_.assign(size_, {});
  for (int r = 0; r < size_; ++r) {
    Reader rd(in[r]);
    while (!rd.done()) {
      const auto id = rd.get<std::int64_t>();
      const auto species = rd.get<std::int32_t>();
      // Ghosts of one grain from two images would share an id: halo.cpp
      // refuses such a plan, so each id comes once.
      const std::size_t i = append(ghosts, id, species);
      for (auto m : kGhostConstants) (ghosts.*m)[i] = rd.get<double>();
      ghosts.x[i] = rd.get<double>(), ghosts.y[i] = rd.get<double>();
      ghosts.z[i] = rd.get<double>();
      for (auto m : kGhostMotion) (ghosts.*m)[i] = rd.get<double>();
      received_id_[r].push_back(id);
    }
  }
  return ghosts;
}

void Exchange::refresh_ghosts(const Grains& g, Grains& ghosts) const {
  // By id on both sides: the neighbour search may have sorted either set
  // since build_ghosts() (the ids, and which grains are here, stay).
  auto index = [](const Grains& of, std::int64_t id) {
    const auto u = static_cast<std::size_t>(id);
    if (u >= of.index_of_id.size() || of.index_of_id[u] < 0)
      throw std::invalid_argument("Exchange::refresh_ghosts: grain " + std::to_string(id) +
                                  " is no longer here (the grains changed since the plan)");
    return static_cast<std::size_t>(of.index_of_id[u]);
  };
  std::vector<std::vector<std::byte>> send(size_);
  for (int r = 0; r < size_; ++r) {
    Writer w(send[r]);
    for (std::size_t k = 0; k < ghost_id_[r].size(); ++k) {
      const std::size_t i = index(g, ghost_id_[r][k]);
      w.put(g.x[i]), w.put(g.y[i]), w.put(g.z[i]);
      for (auto m : kGhostMotion) w.put((g.*m)[i]);
    }
  }
  const std::vector<std::vector<std::byte>> in = all_to_all(send);
  for (int r = 0; r < size_; ++r) {
    Reader rd(in[r]);
    for (const std::int64_t id : received_id_[r]) {
      const std::size_t i = index(ghosts, id);
      ghosts.x[i] = rd.get<double>(), ghosts.y[i] = rd.get<double>();
      ghosts.z[i] = rd.get<double>();
      for (auto m : kGhostMotion) (ghosts.*m)[i] = rd.get<double>();
    }
    if (!rd.done()) throw std::runtime_error("Exchange::refresh_ghosts: a longer message");
  }
}

double Exchange::max(double v) const {
  double out = 0.0;
  check(MPI_Allreduce(&v, &out, 1, MPI_DOUBLE, MPI_MAX, comm_), "MPI_Allreduce");
  return out;
}

double Exchange::sum(double v) const {
  double out = 0.0;
  check(MPI_Allreduce(&v, &out, 1, MPI_DOUBLE, MPI_SUM, comm_), "MPI_Allreduce");
  return out;
}

std::vector<double> Exchange::sum(std::vector<double> v) const {
  check(MPI_Allreduce(MPI_IN_PLACE, v.data(), static_cast<int>(v.size()), MPI_DOUBLE, MPI_SUM,
                      comm_),
        "MPI_Allreduce");
  return v;
}

std::int64_t Exchange::sum(std::int64_t v) const {
  std::int64_t out = 0;
  check(MPI_Allreduce(&v, &out, 1, MPI_INT64_T, MPI_SUM, comm_), "MPI_Allreduce");
  return out;
}

}  // namespace granflow::domain
