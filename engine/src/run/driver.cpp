#include "granflow/run/driver.hpp"

#include <omp.h>
#include <spdlog/spdlog.h>

#include <algorithm>
#include <bit>
#include <cmath>
#include <csignal>
#include <filesystem>
#include <limits>
#include <utility>

#include "driver_impl.hpp"
#include "granflow/h5_copy.hpp"

namespace granflow::run {
namespace {

Observables observe(const Simulation& sim, const ChannelProtocol* channel) {
  const Energies e = sim.energies();
  const ContactStats c = sim.contact_stats();
  Observables out = {
      {"kinetic_energy", e.kinetic()},           {"translational_energy", e.translational},
      {"rotational_energy", e.rotational},       {"elastic_energy", e.elastic},
      {"potential_energy", e.potential},         {"contacts", static_cast<double>(c.contacts)},
      {"max_overlap_ratio", c.max_overlap_ratio}};
  if (channel) {
    out.emplace_back("discharged_grains", static_cast<double>(channel->discharged()));
    out.emplace_back("discharged_mass", channel->discharged_mass());
  }
  return out;
}

// The bodies the layout names (an unnamed wall counts as one).
std::size_t static_bodies(const Layout& layout) {
  std::size_t n = layout.inserts ? 1 : 0;
  for (const StaticBody& b : layout.bodies) n += body_names(b).size();
  return n;
}

}  // namespace

void log_time_scales(const Simulation& sim) {
  const TimeStepReport& r = sim.time_step_report();
  for (const PairTiming& p : r.pairs)
    spdlog::info("contact {}-{}: m_eff {:.4g}, t_c {:.4g}, undamped {:.4g}", p.a, p.b, p.m_eff,
                 p.t_c, p.t_limit);
  spdlog::info("time step {:.4g} (guard limit {:.4g} = {:.3g} x {:.4g})", r.dt, r.dt_max(),
               r.fraction, r.pairs.empty() ? 0.0 : r.pairs[r.shortest].t_limit);
  if (!r.pairs.empty() && r.dt > r.stable_dt_max())
    spdlog::warn(
        "time step {:.4g} is {:.3g} x the integrator's stability limit {:.4g} (2/pi of the time "
        "scale of {}-{} contacts), admitted by run.time_step_fraction {:.3g}: the run will go bad",
        r.dt, r.dt / r.stable_dt_max(), r.stable_dt_max(), r.pairs[r.shortest].a,
        r.pairs[r.shortest].b, r.fraction);
  const HealthSpec& h = sim.scene().run.health;
  if (h.check_interval > 0)
    spdlog::info("health check every {} steps: finite state, overlap <= {:.3g} d, energy growth "
                 "without input < {:.3g}x",
                 h.check_interval, h.max_overlap, h.energy_growth);
  else
    spdlog::warn("run.health.check_interval 0: no health check");
}

Driver::Driver(Scene scene, std::string scene_json, Options options, Observer& observer,
               Ranks* ranks)
    : impl_(std::make_unique<Impl>(std::move(scene), std::move(scene_json), std::move(options),
                                   observer, ranks)) {}
Driver::~Driver() = default;
int Driver::execute() { return impl_->execute(); }
const std::vector<std::string>& Driver::xdmf_paths() const { return impl_->xdmf_paths; }

int Driver::Impl::execute() {
  try {
    return execute_unguarded();
  } catch (const HealthError& e) {
    finish_report(false, e.what(), false, &e.diagnostic());
    throw;
  } catch (const std::exception& e) {
    finish_report(false, e.what(), false);
    throw;
  }
}

double Driver::Impl::wall() const {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0_).count();
}

int Driver::Impl::execute_unguarded() {
  if (options_.threads > 0) omp_set_num_threads(options_.threads);
  // Over ranks the fill is rank 0's: the others hold a world without grains
  // until the split sends them their share (run/ranks.hpp).
  if (lead())
    sim_.emplace(std::move(*scene_));
  else
    sim_.emplace(std::move(*scene_), Simulation::WithoutGrains{});
  scene_.reset();
  spdlog::info(
      "scene '{}': {} grains, {} static bodies{}, law {}, friction {}, {} threads", scene().name,
      sim_->grains().size(), static_bodies(sim_->layout()), scene().channel ? ", channel" : "",
      std::visit([](const auto& l) { return std::string(l.name); }, scene().contacts.default_law),
      sim_->frictional() ? "on" : "off", omp_get_max_threads());
  log_time_scales(*sim_);
  if (options_.checkpoint_interval > 0.0)
    checkpoint_every_ =
        std::max<std::int64_t>(1, std::llround(options_.checkpoint_interval / sim_->dt()));
  total_ = static_cast<std::int64_t>(std::llround(scene().run.duration / sim_->dt()));
  every_ = std::max<std::int64_t>(1, std::llround(scene().run.output_interval / sim_->dt()));
  energy_unit_ = settle_energy_unit(scene());

  bool resumed = false;
  if (checkpointing()) {
    if (lead()) lock_checkpoint(options_.checkpoint);
    // Over ranks the checkpoint is rank 0's to find and read (the others
    // read no file but the scene).
    bool found = lead() && std::filesystem::exists(options_.checkpoint);
    if (ranks_) found = ranks_->broadcast({found ? 1 : 0})[0] != 0;
    if (options_.resume && found) {
      resume();
      resumed = true;
    } else if (options_.resume) {
      spdlog::info("no checkpoint at {}: starting afresh", options_.checkpoint);
    } else if (found) {
      spdlog::warn("{} exists; without --resume the run starts afresh and overwrites it",
                   options_.checkpoint);
    }
  }
  Started s;
  s.grains = sim_->grains().size();
  s.time_step = sim_->dt();
  s.duration = scene().run.duration;
  s.resumed = resumed;
  s.resumed_step = resumed ? step_ : 0;
  s.scene_name = scene().name;
  observer_.started(s);

  // A bed another run settled (the cache), resumed from as a settling
  // checkpoint: the run repeats the settling's last steps and goes on.
  const bool bed_reused = !resumed && scene().channel && using_bed_cache() &&
                          (ranks_ ? take_bed_over_ranks() : take_bed());
  if (!resumed && !bed_reused) {
    if (scene().channel) {
      channel_ = std::make_unique<ChannelProtocol>(*sim_);
      phase_ = Phase::settling;
      spdlog::info("settling: slot closed, until kinetic energy per grain < {:.3g} m g d",
                   scene().channel->settle_kinetic_energy);
    } else {
      start_flow();
    }
  }
  if (ranks_ && !split_) split();  // the settling (or the resumed flow) over the ranks
  phase_wall_ = wall(), phase_step_ = step_, last_progress_ = wall();

  for (;;) {
    decision_ = decide();
    if (decision_.stop) return interrupt();
    if (phase_ == Phase::flow && flow_step() >= total_) break;
    advance(decision_.steps);
    step_ += decision_.steps;
    boundary();
  }
  finish();
  return 0;
}

namespace {
// Steps from `now` to the next multiple of `every` (every > 0).
std::int64_t to_next(std::int64_t now, std::int64_t every) { return every - now % every; }

// Rank 0's settling report on every rank (its doubles' bits as integers).
SettleReport broadcast_report(const Ranks& ranks, const SettleReport& r) {
  auto bits = [](double v) { return std::bit_cast<std::int64_t>(v); };
  const std::vector<std::int64_t> v = ranks.broadcast(
      {bits(r.time), bits(r.kinetic_per_grain), bits(r.threshold), bits(r.bed_height),
       static_cast<std::int64_t>(r.grains), r.covered, r.cover_due, r.settled, r.timed_out});
  auto real = [](std::int64_t b) { return std::bit_cast<double>(b); };
  SettleReport out;
  out.time = real(v[0]), out.kinetic_per_grain = real(v[1]), out.threshold = real(v[2]);
  out.bed_height = real(v[3]), out.grains = static_cast<std::size_t>(v[4]);
  out.covered = v[5] != 0, out.cover_due = v[6] != 0, out.settled = v[7] != 0;
  out.timed_out = v[8] != 0;
  return out;
}
}  // namespace

Driver::Impl::Decision Driver::Impl::decide() {
  Decision d;
  d.stop = observer_.stop_signal() != 0 && ready_to_stop();
  d.steps = steps_to_next_boundary();
  if (!ranks_) return d;  // progress and tracks: boundary() sees to them
  d.progress = wall() - last_progress_ >= kProgressSeconds;
  d.track = phase_ == Phase::flow && measurements_ &&
            measurements_->steps_to_next_track(flow_step()) == d.steps;
  const std::vector<std::int64_t> v = ranks_->broadcast(
      {d.stop ? 1 : 0, d.steps, d.progress ? 1 : 0, d.track ? 1 : 0});
  return Decision{v[0] != 0, v[1], v[2] != 0, v[3] != 0};
}

void Driver::Impl::advance(std::int64_t steps) {
  if (!split_) {
    sim_->advance(steps);
    return;
  }
  ranks_->advance(steps);
  sim_->set_clock(ranks_->local().step_index());
}

void Driver::Impl::split() {
  ranks_->split(*sim_);
  split_ = true;
  const double imbalance = ranks_->imbalance();
  spdlog::info("{} split over {} ranks: {} grains, imbalance {:.3f} (max / mean grains)",
               phase_ == Phase::flow ? "flow" : "settling", ranks_->size(), sim_->grains().size(),
               imbalance);
}

void Driver::Impl::resplit() { ranks_->resplit(*sim_); }

void Driver::Impl::join() {
  ranks_->join(*sim_);
  split_ = false;
}

std::int64_t Driver::Impl::steps_to_next_boundary() const {
  // A stop, or a bed snapshot, waits for a step that rebuilds the lists.
  if (observer_.stop_signal() != 0 || bed_snapshot_due_) return 1;
  std::int64_t n = std::numeric_limits<std::int64_t>::max();
  if (phase_ == Phase::settling) {
    n = to_next(sim_->step_index(), channel_->settle_check_steps());
  } else {
    n = std::min({total_ - flow_step(), to_next(flow_step(), every_)});
    if (measurements_) n = std::min(n, measurements_->steps_to_next_track(flow_step()));
  }
  if (checkpoint_every_ > 0) n = std::min(n, to_next(step_, checkpoint_every_));
  if (options_.debug_stop_at_step > step_) n = std::min(n, options_.debug_stop_at_step - step_);
  const double rate = particle_step_rate();
  const double grains = static_cast<double>(std::max<std::size_t>(1, sim_->grains().size()));
  const double cap = rate > 0.0 ? std::floor(kChunkSeconds * rate / grains) : 1.0;
  return std::max<std::int64_t>(1, std::min(n, static_cast<std::int64_t>(std::max(1.0, cap))));
}

void Driver::Impl::boundary() {
  if (phase_ == Phase::settling) {
    if (sim_->step_index() % channel_->settle_check_steps() == 0) settle_check();
    // The bed's snapshot where the lists were just rebuilt (no rebuild of its
    // own: the trajectory is the same with or without the cache).
    if (phase_ == Phase::settling && bed_snapshot_due_ && lists_fresh()) snapshot_bed();
  } else {
    if (!split_) {
      if (measurements_) measurements_->track(*sim_, flow_step());
    } else if (decision_.track) {
      gather(false);
      if (measurements_) measurements_->track(*sim_, flow_step());
    }
    if (flow_step() % every_ == 0 || flow_step() == total_) frame();
  }
  if (checkpoint_every_ > 0 && step_ % checkpoint_every_ == 0) write_checkpoint();
  if (ranks_ ? decision_.progress : wall() - last_progress_ >= kProgressSeconds) progress();
  if (step_ == options_.debug_stop_at_step) {
    spdlog::info("--debug-stop-at-step {}: stopping (SIGSTOP)", step_);
    std::raise(SIGSTOP);
  }
}

void Driver::Impl::settle_check() {
  SettleReport rep;
  const bool was_covered = channel_->covered();
  bool settled = false;
  if (!split_) {
    settled = channel_->settle_check(rep);
  } else {
    // Rank 0 assesses its gathered mirror; where the check would change the
    // world (the roof, the settled bed, the time-out's error), the ranks
    // join onto rank 0, which assesses the whole set again, and every rank
    // applies what it found: rank 0 to the whole set, the others to their
    // world without grains (the next split sends them rank 0's).
    gather(false);
    if (lead()) rep = channel_->assess();
    const bool acts = rep.cover_due || rep.settled || rep.timed_out;
    if (ranks_->broadcast({acts ? 1 : 0})[0] != 0) {
      join();
      if (lead()) rep = channel_->assess();
      rep = broadcast_report(*ranks_, rep);
      settled = channel_->apply(rep);
    }
  }
  if (rep.covered && !was_covered)
    spdlog::info("settle t {:.4g}: the fill is below H - d; roof closed (height {} periodic)",
                 sim_->time(), scene().channel->height);
  progress(rep.kinetic_per_grain * static_cast<double>(rep.grains));
  if (sim_->time() >= next_settle_log_) {
    next_settle_log_ = sim_->time() + 5.0;
    spdlog::info("settle t {:.4g}  kinetic energy per grain {:.3g}  ({:.0f} s)", sim_->time(),
                 rep.kinetic_per_grain, wall());
  }
  if (!settled) {
    // Near the threshold (the roof closed): a bed snapshot at the next step
    // that rebuilds the lists, so that the one stored is at most a check or
    // two before the settling ends.
    bool due = bed_wanted_ && rep.covered && rep.kinetic_per_grain < 10.0 * rep.threshold;
    if (ranks_) {
      due = ranks_->broadcast({due ? 1 : 0})[0] != 0;  // rank 0 keeps the cache
      // A snapshot over ranks joins and splits the run again (snapshot_bed):
      // at the first check near the threshold, then every
      // kBedSnapshotChecksOverRanks (a count of checks, not of seconds, so
      // that the run's bits do not depend on the machine's speed).
      if (due) due = bed_checks_++ % kBedSnapshotChecksOverRanks == 0;
    }
    if (due) bed_snapshot_due_ = true;
    if (ranks_ && !split_) split();  // joined for the roof: the settling goes on over the ranks
    return;
  }
  spdlog::info(
      "settled after {:.4g}: bed height {:.2f} d_p, {} grains, kinetic energy per grain {:.3g} "
      "< {:.3g}",
      rep.time, rep.bed_height, rep.grains, rep.kinetic_per_grain, rep.threshold);
  store_bed();
  const std::size_t removed = channel_->place_inserts();
  if (!scene().channel->inserts.empty())
    spdlog::info("placed {} inserts, removed {} grains; {} grains flow",
                 scene().channel->inserts.size(), removed, sim_->grains().size());
  channel_->open();
  spdlog::info("slot open: height {} periodic, flow for {:.4g}", scene().channel->height,
               scene().run.duration);
  open_step_ = step_;
  start_flow();
}

void Driver::Impl::start_flow() {
  phase_ = Phase::flow;
  if (ranks_) split();
  phase_wall_ = wall(), phase_step_ = step_;
  if (lead()) {
    if (channel_) measurements_ = std::make_unique<measure::Measurements>(scene(), sim_->box());
    // Unlocked, so that ParaView and h5py open the file while the run goes on.
    out_ = std::make_unique<H5mdWriter>(options_.out_path, sim_->box(), json_, writer_options());
  }
  frame();
  if (measurements_) measurements_->prime(*sim_);  // the trackers' positions at t = 0
}

void Driver::Impl::frame() {
  gather(true);
  if (!lead()) return;
  Observables obs = observe(*sim_, channel_.get());
  if (measurements_) measurements_->sample(*sim_, obs);
  out_->write_frame(sim_->step_index(), sim_->time(), sim_->grains(), obs);
  if (measurements_) measurements_->write(*sim_, *out_);
  if (measurements_ && observer_.wants_fields() && measurements_->last_sample())
    observer_.fields(static_cast<std::uint64_t>(measurements_->field_frames() - 1), sim_->time(),
                     *measurements_->last_sample());
  progress(obs[0].second, obs[6].second);
  const double rate = particle_step_rate();
  spdlog::info(
      "t {:.4g} / {:.4g}  step {}  KE {:.4g}  max overlap {:.2e} d{}  {:.3g} particle-steps/s",
      sim_->time(), scene().run.duration, sim_->step_index(), obs[0].second, obs[6].second,
      channel_ ? fmt::format("  discharged {}", channel_->discharged()) : std::string(), rate);
}

double Driver::Impl::particle_step_rate() const {
  const double dt = wall() - phase_wall_;
  const auto steps = static_cast<double>(step_ - phase_step_);
  return dt > 0.0 && steps > 0.0 ? static_cast<double>(sim_->grains().size()) * steps / dt : 0.0;
}

void Driver::Impl::progress(double kinetic, double overlap) {
  last_progress_ = wall();
  // Over ranks, what the caller has not measured is gathered on every rank
  // alike, whoever reports.
  if (split_ && kinetic < 0.0) gather(false);
  if (split_ && overlap < 0.0) overlap = ranks_->max_overlap_ratio();
  if (!lead() || !observer_.wants_progress()) return;
  if (kinetic < 0.0) kinetic = sim_->energies().kinetic();
  if (overlap < 0.0) overlap = sim_->contact_stats().max_overlap_ratio;
  const double n = static_cast<double>(sim_->grains().size());
  Progress p;
  p.flow = phase_ == Phase::flow;
  p.step = step_;
  p.time = sim_->time();
  p.end_time = p.flow ? scene().run.duration : 0.0;
  p.wall_seconds = wall();
  const double rate = particle_step_rate();
  // Steps left over the measured step rate; unknown while settling (its end
  // is not known) and before any step of the flow.
  p.eta_seconds =
      p.flow && rate > 0.0 ? static_cast<double>(total_ - flow_step()) * n / rate : -1.0;
  p.particle_steps_per_second = rate;
  p.grains = sim_->grains().size();
  p.max_overlap_ratio = overlap;
  p.kinetic_energy = kinetic;
  p.kinetic_per_grain = n > 0.0 ? kinetic / n / energy_unit_ : 0.0;
  p.discharged = channel_ && p.flow ? static_cast<std::uint64_t>(channel_->discharged()) : 0;
  observer_.progress(p);
}

void Driver::Impl::finish() {
  if (measurements_) measurements_->finish(*out_);
  // Over ranks: rank 0's share's since the last split (the flow's).
  const Simulation& stepped = split_ ? ranks_->local() : *sim_;
  const PhaseTimes& t = stepped.phase_times();
  spdlog::info(
      "done: {} steps, {} neighbour rebuilds; seconds in neighbour {:.2f}, force {:.2f}, "
      "integrate {:.2f}",
      step_, stepped.neighbor_rebuilds(), t.neighbor, t.force, t.integrate);
  if (measurements_) {
    std::string profile;
    for (const auto& [name, seconds] : measurements_->seconds())
      profile += fmt::format("{}{} {:.2f}", profile.empty() ? "" : ", ", name, seconds);
    spdlog::info("seconds in measurements: {}", profile.empty() ? "none measured" : profile);
  }
  if (split_) {
    const double imbalance = ranks_->imbalance();  // collective
    spdlog::info("over {} ranks: imbalance {:.3f} at the end (max / mean grains), the box cut "
                 "again {} times",
                 ranks_->size(), imbalance, ranks_->recuts());
  }
  if (!lead()) {
    finish_report(true, "", false);
    return;
  }
  out_->close();
  xdmf_paths = out_->sidecar_paths();
  // Closed, then written again object by object, so that the file is a
  // function of its content: a resumed run (whose file was cut back and
  // written on) ends with the same bytes as a run never stopped.
  out_.reset();
  rewrite_canonical(options_.out_path);
  if (!options_.partial_summary.empty()) {
    std::error_code ignored;  // none written (a run too short to checkpoint) is fine
    std::filesystem::remove(options_.partial_summary, ignored);
  }
  finish_report(true, "", false);
}

bool Driver::Impl::ready_to_stop() {
  if (!checkpointing() || last_checkpoint_step_ == step_ || lists_fresh()) return true;
  if (stop_requested_at_ < 0.0) {
    stop_requested_at_ = wall();
    spdlog::info("signal at step {}: stopping at the next neighbour-list rebuild", step_);
  }
  if (wall() - stop_requested_at_ < kStopWaitSeconds) return false;
  spdlog::warn("no neighbour-list rebuild within {} s: stopping at step {} without one",
               kStopWaitSeconds, step_);
  return true;
}

int Driver::Impl::interrupt() {
  const int sig = observer_.stop_signal();
  const char* name = sig == SIGINT ? "SIGINT" : sig == SIGUSR1 ? "SIGUSR1" : "SIGTERM";
  spdlog::warn("{} at step {}: stopping", name, step_);
  std::string what = std::string("interrupted by ") + name + " at step " + std::to_string(step_);
  if (checkpointing()) {
    if (last_checkpoint_step_ != step_) write_checkpoint();
    what += "; checkpoint " + options_.checkpoint + " resumes it (--resume)";
  } else {
    what += "; no --checkpoint: not resumable";
  }
  out_.reset();  // closes (flushes) the file
  spdlog::warn("{}", what);
  finish_report(false, what, true);
  return kInterrupted;
}

}  // namespace granflow::run
