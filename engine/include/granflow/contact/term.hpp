// Contact terms: the families of contacts a world is assembled from (grain
// pairs, grains against planar walls, ...). Each term owns its contact list and
// the tangential history beside it, and evaluates every contact through one
// law. The term is chosen once, at assembly, for the scene's law and for
// whether it has friction at all: the step loop makes one virtual call per
// term, never one per contact, and a frictionless scene keeps no history.
#pragma once

#include <cstdint>
#include <functional>
#include <string>
#include <vector>

#include "granflow/contact/law.hpp"
#include "granflow/history.hpp"
#include "granflow/neighbor.hpp"
#include "granflow/world.hpp"

namespace granflow {

struct ContactStats {
  std::size_t contacts = 0;        // touching pairs
  double elastic_energy = 0.0;     // normal and tangential springs
  double max_overlap_ratio = 0.0;  // largest overlap / smaller diameter of the pair
  // The contact with that overlap: grain ids (b = -1 for a static body) and
  // the name of its term ("grain-grain", "grain-wall", ...); -1 and null when
  // nothing touches.
  std::int64_t worst_a = -1, worst_b = -1;
  const char* worst_term = nullptr;
};

// What boundaries can change during a run.
struct BoundaryState {
  bool slot_open = false;
};

class ContactTerm {
 public:
  virtual ~ContactTerm() = default;
  virtual const char* name() const = 0;
  // Before the neighbour search rebuilds (and may reorder grains): keep the
  // tangential history of touching contacts by grain id.
  virtual void stash(const Grains& g) = 0;
  // Checkpoints: the tangential history of the current list by grain id, the
  // entries stash() would keep, into `out` (emptied first; nothing for a
  // frictionless term) ...
  virtual void export_history(const Grains& g, HistoryStash& out) const = 0;
  // ... and back: the next rebuild() restores the history from `in` instead
  // of from its own list.
  virtual void import_history(HistoryStash in) = 0;
  // Grains were removed after stash(): rename the stashed ids.
  virtual void remap_stash(const std::vector<std::int64_t>& new_of_old, std::size_t count) = 0;
  // After it: rebuild the contact list and restore the stashed history.
  virtual void rebuild(const Grains& g, const NeighborSearch& search) = 0;
  // Adds this term's forces and torques to the grains.
  virtual void compute(Grains& g, double dt) = 0;
  // Terms whose every list entry acts on one grain only, listed in grain
  // order (the static bodies), can add their forces range by range of
  // grains: compute_grains() adds those on the grains [begin, end) and writes
  // nothing else shared, so threads may run it on disjoint ranges at once. A
  // grain's forces are summed in list order whatever the ranges.
  virtual bool by_grain() const { return false; }
  virtual void compute_grains(Grains& /*g*/, double /*dt*/, std::size_t /*begin*/,
                              std::size_t /*end*/) {}
  // Like compute(), for a term with a parallel region over the grains (the
  // pair term), which can carry other work in it:
  //   by_grain(begin, end): called on each thread t of T for the grains
  //     [n t / T, n (t + 1) / T) (those the first half kick gives it) before
  //     the term adds any force of its own: the by-grain terms' work rides in
  //     its region (Simulation::add_forces);
  //   on_complete(begin, end): called on each thread for grains whose forces
  //     the term has completed (ranges covering every grain once): right only
  //     when no term adds forces after it (Simulation::add_forces passes the
  //     second half kick so, the pair term being the only term not by grain).
  // Returns which of them it called; a term without such a region calls
  // neither and returns {false, false}.
  using GrainWork = std::function<void(std::size_t begin, std::size_t end)>;
  struct GrainWorkDone {
    bool by_grain = false, on_complete = false;
  };
  virtual GrainWorkDone compute_with_grain_work(Grains& g, double dt, const GrainWork& /*by_grain*/,
                                                const GrainWork& /*on_complete*/) {
    compute(g, dt);
    return {};
  }
  // The contacts now. With `own` (by grain index; a run split over ranks,
  // whose ghosts are another rank's grains), the elastic energy counts each
  // contact by its grains' shares: a pair half for each grain it owns, a
  // grain on a static body whole when it owns it, so that the ranks' sums are
  // one process's; the largest overlap is taken over the contacts with a
  // grain it owns.
  virtual ContactStats stats(const Grains& g, const std::vector<char>* own = nullptr) const = 0;
  // Whether its contacts are between two grains (the pair term) rather than
  // between a grain and a static body.
  virtual bool between_grains() const { return false; }
  // Where each thread's time in the pair loop went, summed over the steps
  // (seconds, one entry per thread; empty for a term that does not keep
  // them): what bench_peer_state prints to find where a second thread loses.
  struct ThreadTimes {
    double by_grain = 0.0;   // the by-grain terms it hosts (the static bodies)
    double pairs = 0.0;      // passes 1-2: which pairs touch, their forces
    double wait = 0.0;       // at the barrier after them
    double reactions = 0.0;  // pass 3: the reactions from earlier threads' rows
    double onto = 0.0;       // pass 3: its rows' forces onto its grains
    double kick = 0.0;       // the kick on its grains (on_complete)
  };
  virtual std::vector<ThreadTimes> thread_times() const { return {}; }
  // Candidate contacts in the list (touching or within the skin).
  virtual std::size_t list_size() const = 0;
  // Tangential history entries held (0 when the scene is frictionless).
  virtual std::size_t history_size() const = 0;
  // The box or the boundaries changed (a channel's slot opened, its height
  // made periodic); the next rebuild follows.
  virtual void reconfigure(const Box& /*box*/, const BoundaryState& /*state*/) {}
  // The listed grain pairs as (id, id), for checks against brute force; terms
  // that are not grain pairs list nothing.
  virtual void list_pairs(const Grains&,
                          std::vector<std::pair<std::int64_t, std::int64_t>>&) const {}
};

// Derived law parameters for every species pair, and for each species against
// a wall.
template <ContactLaw L>
struct LawTable {
  int species = 1;
  std::vector<typename L::Params> grain;  // species x species, symmetric
  std::vector<typename L::Params> wall;   // per species: every static body's
  // The static bodies with a row of their own (a contact pair naming them),
  // per species.
  std::vector<std::string> body_names;
  std::vector<std::vector<typename L::Params>> body;
  const typename L::Params& between(int a, int b) const { return grain[a * species + b]; }
  // The row of the static body `name` (empty: an unnamed wall): its own, or `wall`.
  const std::vector<typename L::Params>& row_of(const std::string& name) const {
    for (std::size_t k = 0; k < body_names.size(); ++k)
      if (body_names[k] == name) return body[k];
    return wall;
  }
  bool frictional() const {
    auto any = [](const std::vector<typename L::Params>& row) {
      for (const auto& p : row)
        if (L::friction(p) > 0.0) return true;
      return false;
    };
    if (any(grain) || any(wall)) return true;
    for (const auto& row : body)
      if (any(row)) return true;
    return false;
  }
};
}  // namespace granflow
