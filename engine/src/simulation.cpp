#include "granflow/simulation.hpp"

#include <chrono>

#include "granflow/parallel.hpp"

namespace granflow {
namespace {

using Clock = std::chrono::steady_clock;
double seconds_since(Clock::time_point t0) {
  return std::chrono::duration<double>(Clock::now() - t0).count();
}

}  // namespace

// The step loop: its lines are the phases of velocity Verlet.
void Simulation::step() { advance(1); }

// Steps in a row share a pass over the grains: one step's second half kick
// and the next one's first half kick and drift are one loop (the same
// operations on each grain, in the same order, so the same bits), except
// where the velocities must be whole-step ones in between: before a health
// check, and after the last step.
void Simulation::advance(std::int64_t steps) {
  if (steps <= 0) return;
  auto t0 = Clock::now();
  on_threads(kick_work<1, true>());  // the first half kick and drift
  times_.integrate += seconds_since(t0);
  for (std::int64_t s = 0; s < steps; ++s) {
    lists_fresh_ = false;
    t0 = Clock::now();
    if (hooks_) hooks_->before_forces(grains_);
    bool rebuild = search_->needs_rebuild(grains_);
    if (hooks_) rebuild = hooks_->rebuild_due(rebuild);
    if (rebuild) rebuild_lists();
    times_.neighbor += seconds_since(t0);

    // Onto the zeros the first half kick left; then the second half kick
    // (and the next step's first, and its drift), which the pair term does on
    // its threads as each one's grains are complete, when it can (its time
    // then counts as the force phase's).
    const bool last = s + 1 == steps, check = health_.due(step_ + 1);
    const ContactTerm::GrainWork second =
        last || check ? kick_work<1, false>() : kick_work<2, true>();
    t0 = Clock::now();
    const bool kicked = add_forces(second);
    times_.force += seconds_since(t0);

    t0 = Clock::now();
    if (!kicked) on_threads(second);
    ++step_;
    time_ = static_cast<double>(step_) * dt_;
    times_.integrate += seconds_since(t0);
    if (check) health_.check(*this);
    if (check && !last) {
      t0 = Clock::now();
      on_threads(kick_work<1, true>());
      times_.integrate += seconds_since(t0);
    }
  }
}

void Simulation::rebuild_lists() {
  for (auto& t : terms_) t->stash(grains_);
  if (hooks_ && hooks_->redistribute(*this)) health_.rebase();
  search_->rebuild(grains_);
  for (auto& t : terms_) t->rebuild(grains_, *search_);
  lists_fresh_ = true;
}

void Simulation::relist() {
  search_->rebuild(grains_);
  for (auto& t : terms_) t->rebuild(grains_, *search_);
  lists_fresh_ = true;
  health_.rebase();
}

void Simulation::rebuild_neighbors() {
  rebuild_lists();
  health_.rebase();
}

void Simulation::set_boundaries(const Box& box, const BoundaryState& state) {
  box_ = box;
  boundary_ = state;
  search_->set_box(box);
  for (auto& t : terms_) t->reconfigure(box, state);
  refresh_forces();
}

void Simulation::remove_grains(const std::vector<char>& drop) {
  for (auto& t : terms_) t->stash(grains_);
  const std::vector<std::int64_t> new_of_old = grains_.remove(drop);
  for (auto& t : terms_) t->remap_stash(new_of_old, grains_.size());
  search_->rebuild(grains_);
  for (auto& t : terms_) t->rebuild(grains_, *search_);
  lists_fresh_ = true;
  compute_forces();
  health_.rebase();
}

void Simulation::reset_clock() {
  time_ = 0.0;
  step_ = 0;
}

void Simulation::refresh_forces() {
  rebuild_lists();
  compute_forces();
  health_.rebase();
}

void Simulation::compute_forces() {
  grains_.clear_forces();
  add_forces();
}

// The by-grain terms (the static bodies) ride in the first term's parallel
// region that hosts them (the pair term's), each thread adding them for the
// grains the kick gives it before it takes its share of the pairs: no region
// of their own, and a thread busy with the plate's or an insert's contacts
// (they lie in one thread's grains) leaves more pairs to the other. Each
// grain's forces are summed in the same order on any number of threads: its
// by-grain terms' in term and list order, then its pairs'. `on_complete` goes to
// that term only when it is the one term not by grain (no forces come after
// it).
bool Simulation::add_forces(const ContactTerm::GrainWork& on_complete) {
  by_grain_.clear();
  int others = 0;
  for (auto& t : terms_) {
    if (t->by_grain())
      by_grain_.push_back(t.get());
    else
      ++others;
  }
  ContactTerm::GrainWork by_grain;
  if (!by_grain_.empty())
    by_grain = [this](std::size_t begin, std::size_t end) {
      for (ContactTerm* t : by_grain_) t->compute_grains(grains_, dt_, begin, end);
    };
  bool by_grain_done = by_grain_.empty(), completed = false;
  for (auto& t : terms_) {
    if (t->by_grain()) continue;
    if (by_grain_done && others > 1) {
      t->compute(grains_, dt_);
      continue;
    }
    const ContactTerm::GrainWorkDone done =
        t->compute_with_grain_work(grains_, dt_, by_grain, others == 1 ? on_complete : nullptr);
    by_grain_done = by_grain_done || done.by_grain;
    completed = done.on_complete;
  }
  if (!by_grain_done) by_grain(0, grains_.size());
  return completed;
}

// kKicks half kicks v += dt/2 (f/m + g), w likewise with the torque, each
// written as in a loop of its own (the compiler forms the same fused
// multiply-adds whatever kKicks), then with kDrift x += dt v and the forces
// zeroed: they are spent, and add_forces() adds onto zeros, sparing the force
// phase a pass over six arrays.
//   first half kick and drift:               <1, true>
//   second half kick:                        <1, false>
//   one step's second and the next's first:  <2, true>, in one pass
// It is the one loop every kick runs, whoever calls it (the same operations
// on a grain on any thread and in any range, so the same bits).
template <int kKicks, bool kDrift>
void Simulation::kick_range(std::size_t begin, std::size_t end) {
  Grains& g = grains_;
  const double h = 0.5 * dt_, dt = dt_;
  const double gx = gravity_.x(), gy = gravity_.y(), gz = gravity_.z();
#pragma omp simd
  for (std::size_t i = begin; i < end; ++i) {
    const double im = g.inv_mass[i], ii = g.inv_inertia[i];
    for (int k = 0; k < kKicks; ++k) {
      g.vx[i] += h * (g.fx[i] * im + gx);
      g.vy[i] += h * (g.fy[i] * im + gy);
      g.vz[i] += h * (g.fz[i] * im + gz);
      g.wx[i] += h * g.tx[i] * ii;
      g.wy[i] += h * g.ty[i] * ii;
      g.wz[i] += h * g.tz[i] * ii;
    }
    if constexpr (kDrift) {
      g.x[i] += dt * g.vx[i];
      g.y[i] += dt * g.vy[i];
      g.z[i] += dt * g.vz[i];
      g.fx[i] = g.fy[i] = g.fz[i] = 0.0;
      g.tx[i] = g.ty[i] = g.tz[i] = 0.0;
    }
  }
}

template <int kKicks, bool kDrift>
ContactTerm::GrainWork Simulation::kick_work() {
  return [this](std::size_t begin, std::size_t end) { kick_range<kKicks, kDrift>(begin, end); };
}

void Simulation::on_threads(const ContactTerm::GrainWork& work) {
  const std::size_t n = grains_.size();
  const int threads = threads_for(n);
#pragma omp parallel num_threads(threads)
  {
    const int t = omp_get_thread_num();
    work(n * t / threads, n * (t + 1) / threads);
  }
}

Energies Simulation::energies() const {
  const Grains& g = grains_;
  Energies e;
  for (std::size_t i = 0; i < g.size(); ++i) {
    e.translational +=
        0.5 * g.mass[i] * (g.vx[i] * g.vx[i] + g.vy[i] * g.vy[i] + g.vz[i] * g.vz[i]);
    e.rotational +=
        0.5 / g.inv_inertia[i] * (g.wx[i] * g.wx[i] + g.wy[i] * g.wy[i] + g.wz[i] * g.wz[i]);
    e.potential -= g.mass[i] * gravity_.dot(g.position(i));
  }
  e.elastic = contact_stats().elastic_energy;
  return e;
}

ContactStats Simulation::contact_stats(const std::vector<char>* own) const {
  ContactStats total;
  for (const auto& t : terms_) {
    const ContactStats s = t->stats(grains_, own);
    total.contacts += s.contacts;
    total.elastic_energy += s.elastic_energy;
    if (s.max_overlap_ratio > total.max_overlap_ratio)
      total.max_overlap_ratio = s.max_overlap_ratio, total.worst_a = s.worst_a,
      total.worst_b = s.worst_b, total.worst_term = s.worst_term;
  }
  return total;
}

long Simulation::neighbor_rebuilds() const { return search_->rebuild_count(); }

std::vector<std::string> Simulation::term_names() const {
  std::vector<std::string> names;
  for (const auto& t : terms_) names.emplace_back(t->name());
  return names;
}

}  // namespace granflow
