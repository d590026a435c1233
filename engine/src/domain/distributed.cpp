#include "granflow/domain/distributed.hpp"

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <functional>
#include <map>
#include <set>
#include <span>
#include <stdexcept>
#include <string>
#include <utility>

#include "granflow/domain/halo.hpp"
#include "granflow/history.hpp"

namespace granflow::domain {
namespace {

template <class T>
void put(std::vector<std::byte>& out, const T& v) {
  const std::size_t at = out.size();
  out.resize(at + sizeof(T));
  std::memcpy(out.data() + at, &v, sizeof(T));
}

template <class T>
T get(const std::vector<std::byte>& in, std::size_t& at) {
  if (at + sizeof(T) > in.size()) throw std::runtime_error("DistributedRun: a message ends early");
  T v;
  std::memcpy(&v, in.data() + at, sizeof(T));
  at += sizeof(T);
  return v;
}

// One tangential-history entry in a message: the ids a and b, then the three
// components.
void put_entry(std::vector<std::byte>& out, std::int64_t a, std::int64_t b, const Vec3& v) {
  put(out, a), put(out, b);
  put(out, v.x()), put(out, v.y()), put(out, v.z());
}

struct Entry {
  std::int64_t a, b;
  Vec3 v;
};

using Members = std::span<std::vector<double> Grains::* const>;

// What a grain's state between frames is: where it is and how it moves (the
// rest changes only with the forces, or never).
constexpr std::array<std::vector<double> Grains::*, 9> kMoving{
    &Grains::x, &Grains::y, &Grains::z, &Grains::vx, &Grains::vy,
    &Grains::vz, &Grains::wx, &Grains::wy, &Grains::wz};

// The grains of `g` that `own` picks, for a gather: each one's id and
// species, then its arrays `members`, in that order.
template <class Own>
std::vector<std::byte> pack(const Grains& g, Own own, Members members) {
  std::vector<std::byte> out;
  for (std::size_t i = 0; i < g.size(); ++i) {
    if (!own(i)) continue;
    put(out, g.id[i]);
    put(out, g.species[i]);
    for (auto member : members) put(out, (g.*member)[i]);
  }
  return out;
}

Entry get_entry(const std::vector<std::byte>& in, std::size_t& at) {
  const auto a = get<std::int64_t>(in, at);
  const auto b = get<std::int64_t>(in, at);
  const double x = get<double>(in, at), y = get<double>(in, at), z = get<double>(in, at);
  return {a, b, Vec3(x, y, z)};
}

}  // namespace

DistributedRun::DistributedRun(Scene scene, MPI_Comm comm,
                               const std::function<void(Simulation&)>& prepare,
                               double recut_above)
    : ex_(comm),
      sim_(std::move(scene)),
      reach_(sim_.neighbor_search().range() + sim_.neighbor_search().skin()),
      recut_above_(recut_above) {
  if (prepare) prepare(sim_);
  // One rank keeps the whole set, lists and all: one process's run, bit for
  // bit (a rebuild here would sort the grains at another step).
  if (ex_.size() == 1) {
    start_counters_ = sim_.neighbor_search().counters();
    box_ = sim_.box();
    const Grains& g = sim_.grains();
    d_ = bisect(box_, g.x, g.y, g.z, 1, reach_);
    ghost_.assign(g.index_of_id.size(), 0);
    sim_.set_hooks(this);
    return;
  }
  // Every rank holds the whole set here: each cuts its own share from it,
  // as the rank that holds a whole set cuts everyone's (Shares).
  std::vector<std::byte> mine = Shares(sim_, ex_.size()).share(ex_.rank());
  sim_.release();  // the arrays and lists built for the whole set freed
  take_share(mine);
}

DistributedRun::DistributedRun(const Simulation& like, MPI_Comm comm,
                               const std::vector<std::byte>& share, double recut_above)
    : ex_(comm),
      sim_(like, Simulation::WithoutGrains{}),
      reach_(sim_.neighbor_search().range() + sim_.neighbor_search().skin()),
      recut_above_(recut_above) {
  take_share(share);
}

namespace {

void put_vec(std::vector<std::byte>& out, const Vec3& v) {
  put(out, v.x()), put(out, v.y()), put(out, v.z());
}

Vec3 get_vec(const std::vector<std::byte>& in, std::size_t& at) {
  const double x = get<double>(in, at), y = get<double>(in, at), z = get<double>(in, at);
  return {x, y, z};
}

// A decomposition in a message: the box, then each sub-domain's corners and
// count (exact: the doubles' bits).
void put_decomposition(std::vector<std::byte>& out, const Decomposition& d) {
  put_vec(out, d.box.lo), put_vec(out, d.box.hi);
  for (const bool p : d.box.periodic) put(out, static_cast<std::uint8_t>(p));
  put(out, static_cast<std::uint64_t>(d.domains.size()));
  for (const SubDomain& s : d.domains) {
    put_vec(out, s.lo), put_vec(out, s.hi);
    put(out, static_cast<std::uint64_t>(s.grains));
  }
}

Decomposition get_decomposition(const std::vector<std::byte>& in, std::size_t& at) {
  Decomposition d;
  d.box.lo = get_vec(in, at), d.box.hi = get_vec(in, at);
  for (bool& p : d.box.periodic) p = get<std::uint8_t>(in, at) != 0;
  const auto n = get<std::uint64_t>(in, at);
  if (n > in.size() - at) throw std::runtime_error("DistributedRun: a share's cut does not read");
  d.domains.resize(n);
  for (SubDomain& s : d.domains) {
    s.lo = get_vec(in, at), s.hi = get_vec(in, at);
    s.grains = get<std::uint64_t>(in, at);
  }
  return d;
}

}  // namespace

Shares::Shares(const Simulation& whole, int ranks) : whole_(whole) {
  const Grains& g = whole.grains();
  const double reach = whole.neighbor_search().range() + whole.neighbor_search().skin();
  d_ = bisect(whole.box(), g.x, g.y, g.z, ranks, reach);
  owner_.resize(g.size());
  std::vector<std::vector<std::uint32_t>> own(static_cast<std::size_t>(ranks));
  for (std::size_t i = 0; i < g.size(); ++i) {
    owner_[i] = d_.owner(g.position(i));
    own[static_cast<std::size_t>(owner_[i])].push_back(static_cast<std::uint32_t>(i));
  }
  // Each rank's ghosts, as its neighbours will plan them from their own
  // grains (add_ghosts).
  ghost_ids_.resize(own.size());
  for (std::size_t r = 0; r < own.size(); ++r) {
    std::vector<double> x, y, z;
    for (std::uint32_t i : own[r]) x.push_back(g.x[i]), y.push_back(g.y[i]), z.push_back(g.z[i]);
    const auto plan = ghosts(d_, static_cast<int>(r), x, y, z, reach);
    for (std::size_t to = 0; to < plan.size(); ++to)
      for (const Ghost& h : plan[to]) ghost_ids_[to].push_back(g.id[own[r][h.index]]);
  }
  history_.resize(whole.terms().size());
  for (std::size_t t = 0; t < history_.size(); ++t)
    whole.terms()[t]->export_history(g, history_[t]);
  StateWriter w;
  whole.save_world(w);
  const std::string world = w.take();
  put(world_, static_cast<std::uint64_t>(world.size()));
  const auto* bytes = reinterpret_cast<const std::byte*>(world.data());
  world_.insert(world_.end(), bytes, bytes + world.size());
}

std::vector<std::byte> Shares::share(int rank) const {
  const Grains& g = whole_.grains();
  std::vector<std::byte> out = world_;
  put_decomposition(out, d_);
  put(out, static_cast<std::uint64_t>(g.index_of_id.size()));
  std::vector<char> held(g.index_of_id.size(), 0);  // by id: own or a ghost of `rank`
  std::uint64_t owned = 0;
  for (std::size_t i = 0; i < g.size(); ++i)
    if (owner_[i] == rank) held[static_cast<std::size_t>(g.id[i])] = 1, ++owned;
  for (std::int64_t id : ghost_ids_[static_cast<std::size_t>(rank)])
    held[static_cast<std::size_t>(id)] = 1;
  put(out, owned);
  const std::vector<std::byte> grains =
      pack(g, [&](std::size_t i) { return owner_[i] == rank; }, kGrainDoubles);
  out.insert(out.end(), grains.begin(), grains.end());
  for (const HistoryStash& h : history_) {
    std::vector<std::size_t> keep;
    for (std::size_t e = 0; e < h.size(); ++e) {
      const std::int64_t a = h.keys_a()[e], b = h.keys_b()[e];
      if (held[static_cast<std::size_t>(a)] && (b < 0 || held[static_cast<std::size_t>(b)]))
        keep.push_back(e);
    }
    put(out, static_cast<std::uint64_t>(keep.size()));
    for (std::size_t e : keep) put_entry(out, h.keys_a()[e], h.keys_b()[e], h.values()[e]);
  }
  return out;
}

void DistributedRun::take_share(const std::vector<std::byte>& share) {
  std::size_t at = 0;
  const auto world_size = get<std::uint64_t>(share, at);
  if (world_size > share.size() - at)
    throw std::runtime_error("DistributedRun: a share's world does not read");
  {
    const std::string world(reinterpret_cast<const char*>(share.data() + at), world_size);
    at += world_size;
    StateReader r(world, "the world at the split");
    sim_.restore_state(r);
  }
  start_counters_ = sim_.neighbor_search().counters();
  box_ = sim_.box();
  d_ = get_decomposition(share, at);
  if (d_.domains.size() != static_cast<std::size_t>(ex_.size()))
    throw std::runtime_error("DistributedRun: a share cut for " +
                             std::to_string(d_.domains.size()) + " ranks, not " +
                             std::to_string(ex_.size()));
  const auto ids = get<std::uint64_t>(share, at);
  const auto owned = get<std::uint64_t>(share, at);
  if (owned > ids || ids > share.size())
    throw std::runtime_error("DistributedRun: a share of " + std::to_string(owned) +
                             " grains and " + std::to_string(ids) + " ids");
  Grains own;
  own.index_of_id.assign(ids, -1);
  for (std::uint64_t k = 0; k < owned; ++k) {
    const auto id = get<std::int64_t>(share, at);
    if (id < 0 || static_cast<std::uint64_t>(id) >= ids ||
        own.index_of_id[static_cast<std::size_t>(id)] >= 0)
      throw std::runtime_error("DistributedRun: a share holds grain id " + std::to_string(id) +
                               " out of range or twice");
    own.species.push_back(get<std::int32_t>(share, at));
    for (auto member : kGrainDoubles) (own.*member).push_back(get<double>(share, at));
    own.index_of_id[static_cast<std::size_t>(id)] = static_cast<std::int32_t>(own.id.size());
    own.id.push_back(id);
  }
  const auto& terms = sim_.terms();
  std::vector<HistoryStash> hist(terms.size());
  for (HistoryStash& h : hist) {
    const auto n = get<std::uint64_t>(share, at);
    if (n > share.size())
      throw std::runtime_error("DistributedRun: a share's history does not read");
    std::vector<std::int64_t> ka, kb;
    std::vector<Vec3> kv;
    for (std::uint64_t k = 0; k < n; ++k) {
      const Entry e = get_entry(share, at);
      ka.push_back(e.a), kb.push_back(e.b), kv.push_back(e.v);
    }
    h.assign(ids, std::move(ka), std::move(kb), std::move(kv));
  }
  if (at != share.size()) throw std::runtime_error("DistributedRun: a share runs on past its end");

  // The own grains, then the ghosts; every term takes the history of the
  // pairs among them.
  ghost_.assign(ids, 0);
  sim_.set_hooks(this);
  sim_.grains() = std::move(own);
  add_ghosts();
  for (std::size_t t = 0; t < terms.size(); ++t) terms[t]->import_history(std::move(hist[t]));
  sim_.relist();
}

DistributedRun::~DistributedRun() { sim_.set_hooks(nullptr); }

void DistributedRun::advance(std::int64_t steps) {
  try {
    sim_.advance(steps);
  } catch (const HealthError&) {
    throw;  // the whole run's verdict, on every rank (combine_health)
  } catch (const std::exception& e) {
    // The other ranks are in (or on their way to) a collective this one will
    // not join: end them all, as one process's run ends on the error.
    std::fprintf(stderr, "granflow rank %d of %d: %s\n", ex_.rank(), ex_.size(), e.what());
    std::fflush(stderr);
    MPI_Abort(ex_.comm(), 1);
  }
}

std::size_t DistributedRun::owned() const {
  std::size_t n = 0;
  for (std::size_t i = 0; i < sim_.grains().size(); ++i) n += !is_ghost(i);
  return n;
}

void DistributedRun::before_forces(Grains& g) { ex_.refresh_ghosts(g, g); }

// Runs `plan` (this rank's part of a decision every rank makes) and throws on
// every rank when it threw on any, so that no rank waits in a collective for
// one that gave up: its own error, or which rank failed.
void DistributedRun::agree(const std::function<void()>& plan) const {
  std::string error;
  try {
    plan();
  } catch (const std::invalid_argument& e) {
    error = e.what();
  }
  const double failed = ex_.max(error.empty() ? -1.0 : ex_.rank());
  if (failed >= 0.0)
    throw std::invalid_argument(
        !error.empty() ? error : "rank " + std::to_string(static_cast<int>(failed)) + " failed");
}

bool DistributedRun::rebuild_due(bool here) { return ex_.max(here ? 1.0 : 0.0) > 0.5; }

bool DistributedRun::redistribute(Simulation& sim) {
  Grains& g = sim.grains();
  const auto& terms = sim.terms();
  // The terms' history by id: what their stash() has just kept.
  std::vector<HistoryStash> hist(terms.size());
  for (std::size_t t = 0; t < terms.size(); ++t) terms[t]->export_history(g, hist[t]);

  // The ghosts go. (The own grains past a periodic face wrap in the
  // neighbour search's rebuild after this, as in one process; migrants()
  // wraps to find their owner.)
  std::vector<char> drop(g.size());
  for (std::size_t i = 0; i < g.size(); ++i) drop[i] = is_ghost(i);
  drop_grains(g, drop);
  std::fill(ghost_.begin(), ghost_.end(), 0);

  // Every kRecutEvery rebuilds, the counts compared and the box cut again
  // where they have drifted apart: migrants() below then sends the grains to
  // their new owners.
  if (ex_.size() > 1 && recut_above_ > 0.0 && ++rebuilds_ % kRecutEvery == 0 &&
      imbalance() > recut_above_)
    recut(g);

  // The migrants, and the history of their contacts to go with them.
  std::vector<std::vector<std::uint32_t>> go;
  agree([&] { go = migrants(d_, ex_.rank(), g.x, g.y, g.z); });
  std::vector<int> dest(g.index_of_id.size(), -1);
  for (std::size_t r = 0; r < go.size(); ++r)
    for (std::uint32_t i : go[r]) dest[static_cast<std::size_t>(g.id[i])] = static_cast<int>(r);
  std::vector<std::vector<std::byte>> send(static_cast<std::size_t>(ex_.size()));
  for (std::size_t t = 0; t < terms.size(); ++t) {
    std::vector<std::vector<std::byte>> part(send.size());
    std::vector<std::uint64_t> count(send.size(), 0);
    const HistoryStash& h = hist[t];
    for (std::size_t e = 0; e < h.size(); ++e) {
      const std::int64_t a = h.keys_a()[e], b = h.keys_b()[e];
      const int ra = dest[static_cast<std::size_t>(a)];
      const int rb = b >= 0 ? dest[static_cast<std::size_t>(b)] : -1;
      auto emit = [&](int r) {
        put_entry(part[static_cast<std::size_t>(r)], a, b, h.values()[e]);
        ++count[static_cast<std::size_t>(r)];
      };
      if (ra >= 0) emit(ra);
      if (rb >= 0 && rb != ra) emit(rb);
    }
    for (std::size_t r = 0; r < send.size(); ++r) {
      put(send[r], count[r]);
      send[r].insert(send[r].end(), part[r].begin(), part[r].end());
    }
  }
  for (const auto& list : go) migrations_ += static_cast<long>(list.size());
  std::vector<char> was_here(g.index_of_id.size(), 0);
  for (std::int64_t id : g.id) was_here[static_cast<std::size_t>(id)] = 1;
  ex_.migrate(g, go);
  const std::vector<std::vector<std::byte>> in = ex_.all_to_all(send);
  std::vector<char> arrived(g.index_of_id.size(), 0);
  for (std::int64_t id : g.id)
    if (!was_here[static_cast<std::size_t>(id)]) arrived[static_cast<std::size_t>(id)] = 1;

  // Each term's new stash: its own entries but those of an arrived grain,
  // whose old owner's come instead.
  std::vector<std::size_t> at(in.size(), 0);
  for (std::size_t t = 0; t < terms.size(); ++t) {
    const HistoryStash& h = hist[t];
    std::vector<std::int64_t> ka, kb;
    std::vector<Vec3> kv;
    for (std::size_t e = 0; e < h.size(); ++e) {
      const std::int64_t a = h.keys_a()[e], b = h.keys_b()[e];
      if (arrived[static_cast<std::size_t>(a)] || (b >= 0 && arrived[static_cast<std::size_t>(b)]))
        continue;
      ka.push_back(a), kb.push_back(b), kv.push_back(h.values()[e]);
    }
    for (std::size_t r = 0; r < in.size(); ++r) {
      const auto n = get<std::uint64_t>(in[r], at[r]);
      for (std::uint64_t k = 0; k < n; ++k) {
        const Entry e = get_entry(in[r], at[r]);
        ka.push_back(e.a), kb.push_back(e.b), kv.push_back(e.v);
      }
    }
    HistoryStash stash;
    stash.assign(g.index_of_id.size(), std::move(ka), std::move(kb), std::move(kv));
    terms[t]->import_history(std::move(stash));
  }

  add_ghosts();
  return false;  // the health check's tally is the whole run's: migrants change nothing of it
}

bool DistributedRun::health_share(const Grains& g, std::vector<char>& own) const {
  own.resize(g.size());
  for (std::size_t i = 0; i < g.size(); ++i) own[i] = !is_ghost(i);
  return true;
}

namespace {
// One rank's HealthTally as doubles (ids below 2^53 are exact), in a slot of
// its own: the slots of every rank summed are every rank's tally on each.
constexpr std::size_t kTallySlot = 4 + 6 + 1 + HealthTally::kBadListed + 4 + 6;
}  // namespace

void DistributedRun::combine_health(HealthTally& t) const {
  const std::vector<std::string> terms = sim_.term_names();
  std::vector<double> all(kTallySlot * static_cast<std::size_t>(ex_.size()), 0.0);
  {
    double* const slot = all.data() + kTallySlot * static_cast<std::size_t>(ex_.rank());
    double* p = slot;
    *p++ = t.kinetic, *p++ = t.potential, *p++ = t.magnitude, *p++ = t.elastic;
    for (const auto& axis : t.wrapped) *p++ = axis[0], *p++ = axis[1];
    *p++ = static_cast<double>(t.bad_count);
    for (std::size_t k = 0; k < HealthTally::kBadListed; ++k)
      *p++ = k < t.bad.size() ? static_cast<double>(t.bad[k]) : -1.0;
    const auto term = std::find(terms.begin(), terms.end(), t.worst_term);
    *p++ = t.max_overlap_ratio, *p++ = static_cast<double>(t.worst_a);
    *p++ = static_cast<double>(t.worst_b), *p++ = static_cast<double>(term - terms.begin());
    for (const auto& [e, id] : t.fastest) *p++ = e, *p++ = static_cast<double>(id);
    if (p != slot + kTallySlot)
      throw std::logic_error("combine_health: kTallySlot is not the size of the tally packed");
  }
  all = ex_.sum(std::move(all));

  const std::string first_bad = t.bad_count > 0 ? t.first_bad : std::string();
  HealthTally w;  // the whole run's
  w.fastest.fill({-1.0, -1});
  int first_bad_rank = -1;
  for (int r = 0; r < ex_.size(); ++r) {
    const double* p = all.data() + kTallySlot * static_cast<std::size_t>(r);
    w.kinetic += *p++, w.potential += *p++, w.magnitude += *p++, w.elastic += *p++;
    for (auto& axis : w.wrapped) axis[0] += *p++, axis[1] += *p++;
    const auto bad = static_cast<std::int64_t>(*p++);
    if (bad > 0 && first_bad_rank < 0) first_bad_rank = r;
    w.bad_count += bad;
    for (std::size_t k = 0; k < HealthTally::kBadListed; ++k, ++p)
      if (*p >= 0.0 && w.bad.size() < HealthTally::kBadListed)
        w.bad.push_back(static_cast<std::int64_t>(*p));
    const double overlap = *p++;
    const auto a = static_cast<std::int64_t>(*p++), b = static_cast<std::int64_t>(*p++);
    const auto term = static_cast<std::size_t>(*p++);
    if (overlap > w.max_overlap_ratio) {
      w.max_overlap_ratio = overlap, w.worst_a = a, w.worst_b = b;
      w.worst_term = term < terms.size() ? terms[term] : "?";
    }
    for (int k = 0; k < 3; ++k, p += 2) {
      const std::pair<double, std::int64_t> f{p[0], static_cast<std::int64_t>(p[1])};
      if (f.first > w.fastest[2].first) {
        w.fastest[2] = f;
        std::sort(w.fastest.begin(), w.fastest.end(),
                  [](const auto& x, const auto& y) { return x.first > y.first; });
      }
    }
  }
  if (first_bad_rank >= 0)
    w.first_bad = first_bad_rank == ex_.rank()
                      ? first_bad
                      : "grain " + std::to_string(w.bad.front()) + " is on rank " +
                            std::to_string(first_bad_rank);
  t = std::move(w);
}

void DistributedRun::recut(const Grains& g) {
  std::vector<std::byte> mine;
  for (std::size_t i = 0; i < g.size(); ++i)
    put(mine, g.x[i]), put(mine, g.y[i]), put(mine, g.z[i]);
  const auto in = ex_.all_to_all(
      std::vector<std::vector<std::byte>>(static_cast<std::size_t>(ex_.size()), mine));
  std::vector<double> x, y, z;
  for (const auto& msg : in)
    for (std::size_t at = 0; at < msg.size();) {
      x.push_back(get<double>(msg, at));
      y.push_back(get<double>(msg, at));
      z.push_back(get<double>(msg, at));
    }
  agree([&] { d_ = bisect(box_, x, y, z, ex_.size(), reach_); });
  ++recuts_;
}

double DistributedRun::imbalance() const {
  const auto own = static_cast<double>(owned());
  const double most = ex_.max(own), mean = ex_.sum(own) / ex_.size();
  return mean > 0.0 ? most / mean : 1.0;
}

// The ghosts of this rank's own grains, planned and sent, after them.
void DistributedRun::add_ghosts() {
  Grains& g = sim_.grains();
  std::vector<std::vector<Ghost>> plan;
  plan = ghosts(d_, ex_.rank(), g.x, g.y, g.z, reach_);
  const Grains gh = ex_.build_ghosts(g, plan, box_);
  append_grains(g, gh);
  for (std::int64_t id : gh.id) ghost_[static_cast<std::size_t>(id)] = 1;
}

Grains DistributedRun::gather() const {
  const std::vector<std::byte> mine =
      pack(sim_.grains(), [&](std::size_t i) { return !is_ghost(i); }, kGrainDoubles);
  const auto in = ex_.all_to_all(
      std::vector<std::vector<std::byte>>(static_cast<std::size_t>(ex_.size()), mine));
  std::map<std::int64_t, std::pair<std::int32_t, std::array<double, kGrainDoubles.size()>>> by_id;
  for (const auto& msg : in) {
    std::size_t at = 0;
    while (at < msg.size()) {
      const auto id = get<std::int64_t>(msg, at);
      auto& row = by_id[id];
      row.first = get<std::int32_t>(msg, at);
      for (double& v : row.second) v = get<double>(msg, at);
    }
  }
  Grains all;
  for (const auto& [id, row] : by_id) {
    for (std::size_t k = 0; k < kGrainDoubles.size(); ++k)
      (all.*kGrainDoubles[k]).push_back(row.second[k]);
    all.species.push_back(row.first);
    all.id.push_back(id);
    all.index_of_id.push_back(static_cast<std::int32_t>(all.id.size() - 1));
  }
  return all;
}

Vec3 DistributedRun::momentum() const {
  const Grains& g = sim_.grains();
  Vec3 p = Vec3::Zero();
  for (std::size_t i = 0; i < g.size(); ++i)
    if (!is_ghost(i)) p += g.mass[i] * g.velocity(i);
  return Vec3(ex_.sum(p.x()), ex_.sum(p.y()), ex_.sum(p.z()));
}

double DistributedRun::kinetic_energy() const {
  const Grains& g = sim_.grains();
  double e = 0.0;
  for (std::size_t i = 0; i < g.size(); ++i)
    if (!is_ghost(i))
      e += 0.5 * g.mass[i] * g.velocity(i).squaredNorm() +
           0.5 / g.inv_inertia[i] * g.angular_velocity(i).squaredNorm();
  return ex_.sum(e);
}

void DistributedRun::gather_into(Simulation& whole, bool lists, int root) const {
  const Grains& g = sim_.grains();
  const auto ranks = static_cast<std::size_t>(ex_.size());
  const bool here = ex_.rank() == root;
  // Between frames (an escape track, a progress report) the grains' motion;
  // at a frame or a checkpoint, every array (the forces the next half kick
  // uses, for a checkpoint).
  const Members members = lists ? Members(kGrainDoubles) : Members(kMoving);
  std::vector<std::vector<std::byte>> send(ranks);
  send[static_cast<std::size_t>(root)] =
      pack(g, [&](std::size_t i) { return !is_ghost(i); }, members);
  std::vector<std::vector<std::byte>> in = ex_.all_to_all(send);
  if (here) {
    Grains& w = whole.grains();
    for (const auto& msg : in) {
      std::size_t at = 0;
      while (at < msg.size()) {
        const auto id = get<std::int64_t>(msg, at);
        const auto species = get<std::int32_t>(msg, at);
        if (id < 0 || static_cast<std::size_t>(id) >= w.index_of_id.size() ||
            w.index_of_id[static_cast<std::size_t>(id)] < 0)
          throw std::invalid_argument("gather_into: grain id " + std::to_string(id) +
                                      " is not in the whole set");
        const auto i = static_cast<std::size_t>(w.index_of_id[static_cast<std::size_t>(id)]);
        if (w.species[i] != species)
          throw std::invalid_argument("gather_into: grain id " + std::to_string(id) +
                                      " has another species in the whole set");
        for (auto member : members) (w.*member)[i] = get<double>(msg, at);
      }
    }
  }

  // The wraps: each rank's since the split, onto the count every rank began with.
  // (One reduction of the twelve: counts far below 2^53 sum exactly as doubles.)
  const NeighborSearch::Counters mine = sim_.neighbor_search().counters();
  std::vector<double> since(12);
  for (std::size_t a = 0; a < 3; ++a)
    for (std::size_t s = 0; s < 2; ++s) {
      since[4 * a + 2 * s] = static_cast<double>(mine.wraps[a][s] - start_counters_.wraps[a][s]);
      since[4 * a + 2 * s + 1] = mine.wrap_mass[a][s] - start_counters_.wrap_mass[a][s];
    }
  since = ex_.sum(since);
  NeighborSearch::Counters total = start_counters_;
  total.rebuilds = mine.rebuilds;
  for (std::size_t a = 0; a < 3; ++a)
    for (std::size_t s = 0; s < 2; ++s) {
      total.wraps[a][s] += std::lround(since[4 * a + 2 * s]);
      total.wrap_mass[a][s] += since[4 * a + 2 * s + 1];
    }

  if (lists) {
    // Every contact one of whose grains this rank owns, by term.
    const auto& terms = sim_.terms();
    std::vector<std::vector<std::byte>> hsend(ranks);
    std::vector<std::byte>& hout = hsend[static_cast<std::size_t>(root)];
    auto owned_id = [&](std::int64_t id) {
      return id >= 0 && g.index_of_id[static_cast<std::size_t>(id)] >= 0 &&
             !ghost_[static_cast<std::size_t>(id)];
    };
    for (const auto& term : terms) {
      HistoryStash h;
      term->export_history(g, h);
      std::vector<std::size_t> keep;
      for (std::size_t e = 0; e < h.size(); ++e)
        if (owned_id(h.keys_a()[e]) || owned_id(h.keys_b()[e])) keep.push_back(e);
      put(hout, static_cast<std::uint64_t>(keep.size()));
      for (std::size_t e : keep) put_entry(hout, h.keys_a()[e], h.keys_b()[e], h.values()[e]);
    }
    in = ex_.all_to_all(hsend);
    if (here) {
      const auto& whole_terms = whole.terms();
      if (whole_terms.size() != terms.size())
        throw std::invalid_argument("gather_into: the whole set has " +
                                    std::to_string(whole_terms.size()) + " contact terms, a rank " +
                                    std::to_string(terms.size()));
      std::vector<std::size_t> at(in.size(), 0);
      const std::size_t ids = whole.grains().index_of_id.size();
      for (std::size_t t = 0; t < terms.size(); ++t) {
        // A pair two ranks own a grain each of is listed by both, with the
        // same history (seen from either grain): the first one kept.
        std::set<std::pair<std::int64_t, std::int64_t>> seen;
        std::vector<std::int64_t> ka, kb;
        std::vector<Vec3> kv;
        for (std::size_t r = 0; r < in.size(); ++r) {
          const auto n = get<std::uint64_t>(in[r], at[r]);
          for (std::uint64_t k = 0; k < n; ++k) {
            const Entry e = get_entry(in[r], at[r]);
            const auto key = e.b >= 0 ? std::pair{std::min(e.a, e.b), std::max(e.a, e.b)}
                                      : std::pair{e.a, e.b};
            if (!seen.insert(key).second) continue;
            ka.push_back(e.a), kb.push_back(e.b), kv.push_back(e.v);
          }
        }
        HistoryStash stash;
        stash.assign(ids, std::move(ka), std::move(kb), std::move(kv));
        whole_terms[t]->import_history(std::move(stash));
      }
    }
  }
  if (!here) return;
  whole.set_clock(sim_.step_index());
  if (lists) whole.relist();  // wraps what drifted past a periodic face: counted by its owner
  whole.set_search_counters(total);
}

double DistributedRun::max_overlap_ratio() const {
  return ex_.max(sim_.contact_stats().max_overlap_ratio);
}

}  // namespace granflow::domain
