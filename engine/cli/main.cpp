// granflow-engine: runs a scene file with the engine alone, no server.
//
//   granflow-engine run SCENE.json -o OUT.h5 [--threads N] [MEASUREMENT FLAGS]
//   granflow-engine run --preset NAME [--depth B] [--duration T] [--output-interval DT]
//                       [--seed S] -o OUT.h5 [--threads N] [MEASUREMENT FLAGS]
//   granflow-engine check SCENE.json       validate, print grains and time scales
//   granflow-engine summary RESULT.h5 -o SUMMARY.h5
//                                          the result without its particle frames
//                                          (granflow/h5_copy.hpp; the server's
//                                          FetchResult file "summary")
//   granflow-engine preset NAME [--depth B] [--duration T]   print the preset's scene JSON
//   granflow-engine presets                list the presets
//
// A channel scene runs its protocol: fill and settle with the slot closed,
// place the inserts, open the slot, then flow for run.duration (the output
// clock starts when the slot opens). Every frame of the flow also records the
// paper's measurements (docs/measurements.md): the binned fields, their
// averages over windows, and the composition of the exit region, whose
// (n_l - n_s)(t) is fitted with b (1 - e^{-a t}) at the end, the free-surface
// angle on each side of the feed stream (per frame and per window), and the
// grains escaping the feed stream's edges (/escapes, every 10 steps).
// Measurement flags (channel scenes only):
//   --bin-size D           bins of D x D in x-y [d_p] (default 2, the paper's)
//   --average-window T     averaging window [sqrt(d_p/g)] (default 125, the paper's)
//   --exit-region x0,x1,y0,y1   the exit region [d_p]
//                          (default [W - d_E/2, W + d_E/2] x [0, d_E])
// OUT.xdmf (and OUT.average.xdmf) beside OUT.h5 let ParaView open the file.
//
// Flags of run for a server that runs the engine as a child process:
//   --report-fd N          write granflow.v1.EngineReport messages to fd N, each
//                          preceded by its varint size (engine_report.proto):
//                          `started` once after assembly (or after a resume,
//                          resumed = true); `progress` at every settling check,
//                          every flow frame and at least every 2 s of wall time
//                          between; `snapshot` at every flow frame (with
//                          --snapshot-fields); `checkpointed` after each
//                          checkpoint is in place; `finished` at the end (ok; or
//                          the error; or interrupted). If writing fails (EPIPE:
//                          the reader died) reports stop and the run goes on.
//   --report-file PATH     the same reports appended to PATH, one whole report
//                          per write (for a server that follows the file on a
//                          shared filesystem: its Slurm executor); a report cut
//                          short at the end of PATH is cut off first.
//   --snapshot-fields a,b  binned fields sent in each snapshot, by their names
//                          under /fields in the file (ux, solids_fraction, ...)
//   --checkpoint PATH      where checkpoints go (PATH.tmp, fsync, rename: PATH
//                          always holds a whole one). Written every
//                          --checkpoint-interval T (simulated time, both phases:
//                          every round(T / dt) steps counted from the start of
//                          the run, so the schedule is the same in every attempt)
//                          and on SIGTERM / SIGINT.
//   --resume               continue from PATH if it exists (else start afresh,
//                          and say so): the output file is reopened and cut back
//                          to the checkpoint (frames written after it are
//                          dropped and recomputed). A run resumed with the same
//                          flags and thread count writes the same file, bit for
//                          bit, as a run never stopped (see "Checkpoints" below).
//   --debug-stop-at-step N raise SIGSTOP after step N's work (tests use it to
//                          kill the engine at a known point).
// SIGTERM or SIGINT: the engine writes a checkpoint (with --checkpoint) at
// the first step boundary where the last step rebuilt the neighbour lists
// (tens of steps while grains move; at most 5 s of wall time later, then at
// the next boundary), flushes the file, reports finished {interrupted} and
// exits with 75. Without --checkpoint it stops at the next step boundary.
//
// Checkpoints (format: granflow/state_io.hpp; sections written by
// write_checkpoint() below): META (the scene's hash and name, the
// measurement flags, the interval), RUN (step, phase, the output file's
// layout), SIM (Simulation::save_state: every grain array, the clock, box,
// boundaries, inserts, neighbour counters, tangential history by grain id),
// CHAN (the channel protocol's phase and counters), MEAS (the flow
// measurements: the window's partial averages, the window's end, the exit
// series for the fit, the escape tracker and its counts). A resumed run
// rebuilds the neighbour lists from the saved grains; to get the very lists
// the saving run had, a checkpoint is taken where the lists were built at the
// current positions: a scheduled checkpoint rebuilds them first unless the
// step just did (so the schedule is part of every attempt's trajectory), and
// a SIGTERM checkpoint waits for a step that rebuilt them. Either way the
// resumed run repeats the uninterrupted one (with the same schedule) exactly.
// A checkpoint of another scene, or of other measurement flags, is refused
// (exit 2); a damaged one is an error (exit 1). An exclusive lock on
// PATH.lock, held while the run lives, keeps two engines off one checkpoint
// (a second waits up to 60 s for it, then fails).
//
// Exit codes: 0 success, 1 the run failed, 2 bad command line or scene,
// 3 the run went bad (the health check, granflow/health.hpp: a non-finite
// state, an overlap or an energy growth past run.health's bounds; the
// diagnostic names the step, the grains and the quantity, on stderr and in
// the finished report), 75 interrupted by SIGTERM or SIGINT (EX_TEMPFAIL;
// resumable with --resume when --checkpoint was given).
#include <fcntl.h>
#include <omp.h>
#include <spdlog/spdlog.h>
#include <sys/file.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <chrono>
#include <cmath>
#include <csignal>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <functional>
#include <limits>
#include <memory>
#include <optional>
#include <sstream>
#include <string>
#include <vector>

#include "granflow/channel.hpp"
#include "granflow/fit_attributes.hpp"
#include "granflow/h5md_writer.hpp"
#include "granflow/measure/exponential_fit.hpp"
#include "granflow/measure/fields.hpp"
#include "granflow/measure/free_surface.hpp"
#include "granflow/measure/stair_model.hpp"
#include "granflow/scenefile.hpp"
#include "granflow/simulation.hpp"
#include "granflow/state_io.hpp"
#include "granflow/h5_copy.hpp"
#include "granflow/v1/scene.pb.h"
#include "report.hpp"

using namespace granflow;

namespace {

// What the flow of a channel scene measures (the measurement flags).
struct MeasureOptions {
  double bin_size = measure::kPaperBinSize;       // [d_p]
  double average_window = measure::kPaperWindow;  // [sqrt(d_p/g)]
  std::optional<measure::Region> exit_region;     // absent: default_exit_region()
};

int usage() {
  std::fprintf(
      stderr,
      "usage: granflow-engine run SCENE.json -o OUT.h5 [--threads N]\n"
      "       granflow-engine run --preset NAME [--depth B] [--duration T]\n"
      "                           [--output-interval DT] [--seed S] -o OUT.h5 [--threads N]\n"
      "       measurement flags of run (channel scenes): [--bin-size D]\n"
      "                           [--average-window T] [--exit-region x0,x1,y0,y1]\n"
      "       server flags of run: [--report-fd N | --report-file PATH] [--snapshot-fields a,b,...]\n"
      "                           [--checkpoint PATH [--checkpoint-interval T] [--resume]]\n"
      "       granflow-engine check SCENE.json\n"
      "       granflow-engine summary RESULT.h5 -o SUMMARY.h5\n"
      "       granflow-engine preset NAME [--depth B] [--duration T]\n"
      "       granflow-engine presets\n");
  return 2;
}

std::string read_text(const std::string& path) {
  std::ifstream in(path);
  if (!in) throw SceneError("", "cannot read scene file '" + path + "'");
  std::stringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

Observables observe(const Simulation& sim, const ChannelProtocol* channel) {
  const Energies e = sim.energies();
  const ContactStats c = sim.contact_stats();
  Observables out = {
      {"kinetic_energy", e.kinetic()},           {"translational_energy", e.translational},
      {"rotational_energy", e.rotational},       {"elastic_energy", e.elastic},
      {"potential_energy", e.potential},         {"contacts", static_cast<double>(c.contacts)},
      {"max_overlap_ratio", c.max_overlap_ratio}};
  if (channel) {
    const double h = bed_height(sim);
    out.emplace_back("discharged_grains", static_cast<double>(channel->discharged()));
    out.emplace_back("discharged_mass", channel->discharged_mass());
    out.emplace_back("bed_height", h);
    // Bulk solids fraction: between 5 d_p above the plate and 5 d_p below the
    // surface; NaN for a bed too shallow to have that slab 2 d_p thick.
    out.emplace_back("bulk_solids_fraction", h > 12.0 ? slab_solids_fraction(sim, 5.0, h - 5.0)
                                                      : std::numeric_limits<double>::quiet_NaN());
  }
  return out;
}

void print_time_scales(const Simulation& sim) {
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

// Large and small by diameter; a scene whose species all have one diameter has
// neither (every species "other": fractions and the exit composition are NaN).
measure::SpeciesClasses size_classes(const Scene& scene) {
  try {
    return measure::SpeciesClasses::by_diameter(scene.species);
  } catch (const std::invalid_argument&) {
    spdlog::warn(
        "all species have one diameter: no large and small grains, so the number "
        "fractions and the exit composition are NaN");
    return {std::vector<measure::SizeClass>(scene.species.size(), measure::SizeClass::other)};
  }
}

// Bins of the asked size over the box; stretched (and said so) when the box is
// not a whole number of them.
measure::BinGrid bin_grid(const Box& box, double size) {
  try {
    return measure::make_bin_grid(box, size, measure::BinFit::exact);
  } catch (const std::invalid_argument&) {
    const measure::BinGrid g = measure::make_bin_grid(box, size, measure::BinFit::stretch);
    spdlog::warn("bin size {:.4g} does not divide the box {:.4g} x {:.4g}: bins of {:.4g} x {:.4g}",
                 size, box.length().x(), box.length().y(), g.dx(), g.dy());
    return g;
  }
}

// The flow measurements of a channel scene: per frame the binned fields, the
// exit region's composition and the free surface; per window the fields'
// averages and the free surface of the mean; between frames the escapes from
// the feed stream; at the end the fit of (n_l - n_s)(t).
class ChannelMeasurements {
 public:
  // The escape tracker is called every kEscapeSteps steps. It sees positions
  // only at its calls (free_surface.hpp, "Sampling"): a grain that crosses an
  // edge and comes back in between is missed, and vx is taken at the call
  // after the crossing. The time-step guard keeps dt <= 0.1 t_c of the
  // stiffest contact (its default fraction), so 10 steps are at most one
  // contact duration: a grain in the dilute layer above the surface has had
  // at most about one collision between crossing and being seen, and at
  // |vx| ~ 1 sqrt(g d_p) it moves 10 dt |vx| ~ 1e-3 d_p (the paper's dt =
  // 1e-4), far less than the stream width, so a missed there-and-back is one
  // that turned within about 1e-3 d_p of the edge. The cost, one O(N) pass
  // per 10 steps, is small beside 10 force passes.
  static constexpr std::int64_t kEscapeSteps = 10;

  ChannelMeasurements(const Scene& scene, const MeasureOptions& options)
      : species_(scene.species),
        gravity_(scene.gravity.norm()),
        classes_(size_classes(scene)),
        sampler_(bin_grid(scene.box, options.bin_size), classes_, scene.box.length().z()),
        averager_(sampler_.grid()),
        window_(options.average_window),
        window_end_(options.average_window),
        exit_(options.exit_region.value_or(measure::default_exit_region(*scene.channel))),
        surface_options_(measure::FreeSurfaceOptions::for_channel(*scene.channel)),
        plate_(scene.box.lo.y()),
        tracker_(measure::EscapeOptions::for_channel(*scene.channel, plate_, plate_)),
        escape_interval_(kEscapeSteps * scene.run.time_step),
        tally_(2 * scene.species.size()) {
    const measure::BinGrid& g = sampler_.grid();
    spdlog::info(
        "fields: {} x {} bins of {:.4g} x {:.4g}, averaged over windows of {:.4g}; "
        "exit region x [{:.4g}, {:.4g}) y [{:.4g}, {:.4g}); escapes from the stream's edges "
        "x = {:.4g}, {:.4g}, every {} steps",
        g.nx, g.ny, g.dx(), g.dy(), window_, exit_.x0, exit_.x1, exit_.y0, exit_.y1,
        tracker_.left_edge(), tracker_.right_edge(), kEscapeSteps);
  }

  // Samples the fields and finds the free surface of this frame; appends the
  // exit region's composition, the surface and the escape counts to `out`.
  // write() then writes the same frame's fields and escapes.
  void observe(const Simulation& sim, Observables& out) {
    const measure::RegionComposition c = measure::region_composition(sim.grains(), classes_, exit_);
    out.emplace_back("exit_n_large", static_cast<double>(c.n_large));
    out.emplace_back("exit_n_small", static_cast<double>(c.n_small));
    out.emplace_back("exit_difference", c.difference);
    if (std::isfinite(c.difference)) {
      times_.push_back(sim.time());
      difference_.push_back(c.difference);
    }
    sample_ = &sampler_.sample(sim.grains(), sim.time());
    surface_ = measure::free_surface(*sample_, surface_options_);
    for (const UnitScalar& v : surface_scalars(surface_)) out.emplace_back(v.name, v.value);
    // Escape rows up to this frame: those written and those write() appends.
    std::size_t left = written_left_, right = written_right_;
    for (const measure::Escape& e : tracker_.escapes())
      ++(e.edge == measure::Edge::left ? left : right);
    out.emplace_back("escapes_left", static_cast<double>(left));
    out.emplace_back("escapes_right", static_cast<double>(right));
  }

  // Between frames, every kEscapeSteps steps: the grains leaving the stream.
  void track(const Simulation& sim) { tracker_.observe(sim.grains(), sim.time()); }

  // Writes the frame's fields (sampled by observe()) and the escapes seen
  // since the last frame; writes the window when this sample ends it. The
  // tracker then compares with this frame's surface.
  void write(const Simulation& sim, H5mdWriter& out) {
    if (out.field_frames() == 0) describe(out);
    out.write_fields(sim.step_index(), sim.time(), *sample_);
    averager_.add(*sample_);
    write_escapes(out);
    tracker_.set_surface(edge_height(surface_.left, tracker_.left_edge()),
                         edge_height(surface_.right, tracker_.right_edge()));
    // A window [k w, (k + 1) w] ends with the first sample at or after its end
    // (to rounding of the clock); the sample at t = 0 opens the first.
    const double tolerance = 1e-9 * std::max(1.0, window_);
    if (sim.time() < window_end_ - tolerance) return;
    write_window(out);
    while (window_end_ <= sim.time() + tolerance) window_end_ += window_;
  }

  // The partial last window, if it has samples, and the fit of the exit series.
  void finish(H5mdWriter& out) {
    if (averager_.samples() > 0) write_window(out);
    out.set_observable_attributes("exit_difference", fit_exit_difference());
    log_escapes();
  }

  // The last frame's sample (valid after observe(), until the next).
  const measure::FieldSample* last_sample() const { return sample_; }

  // Checkpoints (the MEAS section), at a step boundary after a frame's
  // observe() and write(): the window's partial averages and its end, the
  // exit series the fit uses, the escape tracker (positions, surfaces, the
  // escapes since the last frame) and the counts of escapes written. The
  // frame's sample and surface are not kept: write() has used them.
  void save_state(StateWriter& out) const {
    averager_.save_state(out);
    out.f64(window_end_);
    out.array(times_);
    out.array(difference_);
    tracker_.save_state(out);
    out.u64(written_left_), out.u64(written_right_);
    out.u64(tally_.size());
    for (const Tally& t : tally_) out.u64(t.count), out.u64(t.faster);
  }
  void restore_state(StateReader& in) {
    averager_.restore_state(in);
    window_end_ = in.f64();
    times_ = in.array<double>();
    difference_ = in.array<double>(times_.size(), "the exit series");
    tracker_.restore_state(in);
    written_left_ = in.u64(), written_right_ = in.u64();
    if (in.u64() != tally_.size()) in.fail("escape tallies for another number of species");
    for (Tally& t : tally_) t.count = in.u64(), t.faster = in.u64();
    in.expect_end();
  }

 private:
  // theta per side with its standard error, and the fitted lines' heights at
  // the stream's edges (what the escape criterion uses; NaN when not fitted).
  std::vector<UnitScalar> surface_scalars(const measure::FreeSurface& s) const {
    return {{"theta_left_deg", s.theta_left_deg, "deg"},
            {"theta_right_deg", s.theta_right_deg, "deg"},
            {"theta_left_se_deg", s.se_theta_left_deg, "deg"},
            {"theta_right_se_deg", s.se_theta_right_deg, "deg"},
            {"surface_left", s.left.at(tracker_.left_edge()), "d_p"},
            {"surface_right", s.right.at(tracker_.right_edge()), "d_p"}};
  }

  // How the free surface is found, as attributes of the groups holding it.
  ObservableAttributes surface_attributes() const {
    const measure::FreeSurfaceOptions& o = surface_options_;
    ObservableAttributes a;
    a.numbers = {{"threshold", o.threshold},
                 {"y_min", o.y_min},
                 {"wall_left", o.wall_left},
                 {"wall_right", o.wall_right},
                 {"wall_margin", o.wall_margin},
                 {"stream_centre", o.stream_centre},
                 {"stream_half_width", o.stream_half_width},
                 {"left_edge", tracker_.left_edge()},
                 {"right_edge", tracker_.right_edge()}};
    a.texts = {{"definition",
                "free surface per bin column where the solids fraction falls below threshold "
                "(scanning up from y_min), a least-squares line per side; theta = atan(slope), "
                "positive when the surface rises towards the stream; surface_left/right = the "
                "line at left_edge/right_edge (docs/measurements.md)"}};
    return a;
  }

  // The height of a fitted line at the stream's edge; where the fit is NaN
  // (fewer than 2 columns found on that side: no bed there, or a bed up to
  // the top) the plate, so that every crossing above the plate counts, and
  // the escape's `surface` says so.
  double edge_height(const measure::LineFit& line, double x) const {
    const double h = line.at(x);
    return std::isfinite(h) ? h : plate_;
  }

  // Units and definitions of the frame observables, and the empty /escapes
  // group: once, at the first frame.
  void describe(H5mdWriter& out) const {
    const ObservableAttributes a = surface_attributes();
    for (const UnitScalar& v : surface_scalars(surface_)) {
      out.set_observable_attributes(v.name, a);
      out.set_observable_unit(v.name, v.unit);
    }
    ObservableAttributes counts;
    counts.texts = {{"definition", "rows of /escapes of this edge up to this frame"}};
    for (const char* name : {"escapes_left", "escapes_right"}) {
      out.set_observable_attributes(name, counts);
      out.set_observable_unit(name, "1");
    }

    EscapeTable table;
    for (const Species& s : species_) {
      table.species_names.push_back(s.name);
      table.species_diameters.push_back(s.diameter);
      table.critical_speeds.push_back(stair::critical_speed(s.diameter, gravity_));
    }
    table.attributes.numbers = {{"left_edge", tracker_.left_edge()},
                                {"right_edge", tracker_.right_edge()},
                                {"sample_steps", static_cast<double>(kEscapeSteps)},
                                {"sample_interval", escape_interval_},
                                {"plate", plate_}};
    table.attributes.texts = {
        {"definition",
         "a grain escapes the left edge when its x crosses left_edge going left between two "
         "tracker calls (every sample_steps steps) with y above the left surface (the last "
         "frame's fitted line at the edge, the plate where that is NaN; kept per row in "
         "surface), likewise right; time, x, y, vx at the call after the crossing "
         "(docs/measurements.md)"}};
    out.create_escapes(table);
  }

  void write_escapes(H5mdWriter& out) {
    const std::vector<measure::Escape>& rows = tracker_.escapes();
    out.append_escapes(rows);
    for (const measure::Escape& e : rows) {
      const bool left = e.edge == measure::Edge::left;
      ++(left ? written_left_ : written_right_);
      Tally& t = tally_[2 * static_cast<std::size_t>(e.species) + (left ? 0 : 1)];
      ++t.count;
      const double u =
          stair::critical_speed(species_[static_cast<std::size_t>(e.species)].diameter, gravity_);
      if (left ? e.vx < -u : e.vx > u) ++t.faster;
    }
    tracker_.clear_escapes();
  }

  void log_escapes() const {
    for (std::size_t s = 0; s < species_.size(); ++s) {
      const double u = stair::critical_speed(species_[s].diameter, gravity_);
      const Tally& l = tally_[2 * s];
      const Tally& r = tally_[2 * s + 1];
      auto share = [](const Tally& t) {
        return t.count > 0 ? fmt::format("{:.0f}%", 100.0 * t.faster / t.count) : "-";
      };
      spdlog::info(
          "escapes of {} (d = {:.3g}): left {}, right {}; faster outward than sqrt(g d / 2) = "
          "{:.3g}: left {}, right {}",
          species_[s].name, species_[s].diameter, l.count, r.count, u, share(l), share(r));
    }
  }

  void write_window(H5mdWriter& out) {
    const measure::FieldAverage avg = averager_.average(0.95);
    const measure::FreeSurface s = measure::free_surface(avg, surface_options_);
    const std::vector<AverageScalars> beside = {{measure::Field::solids_fraction, "free_surface",
                                                 surface_scalars(s), surface_attributes()}};
    out.write_field_average(avg, beside);
    spdlog::info(
        "fields averaged over t [{:.4g}, {:.4g}]: {} samples; free surface theta left {:.3g} "
        "+- {:.2g}, right {:.3g} +- {:.2g} deg",
        avg.t_first, avg.t_last, avg.samples, s.theta_left_deg, s.se_theta_left_deg,
        s.theta_right_deg, s.se_theta_right_deg);
    averager_.reset();
  }

  // (n_l - n_s)(t) = b (1 - e^{-a t}), unweighted over every frame with a
  // classified grain in the region. The limits treat frames as independent;
  // successive frames are correlated, so they are optimistic.
  ObservableAttributes fit_exit_difference() const {
    ObservableAttributes a;
    try {
      const fit::ExponentialFit f = fit::fit_saturating_exponential(times_, difference_);
      a = fit_attributes(f);
      spdlog::info(
          "exit region fit (n_l - n_s)(t) = b (1 - e^(-a t)) over {} frames: "
          "a = {:.4g} [{:.4g}, {:.4g}], b = {:.4g} [{:.4g}, {:.4g}] (95%), rss {:.4g}{}",
          f.n, f.a, f.a_lo, f.a_hi, f.b, f.b_lo, f.b_hi, f.rss,
          f.converged ? "" : "; not converged: " + f.reason);
    } catch (const std::invalid_argument& e) {
      a.texts.emplace_back("fit_model", "b (1 - exp(-a t))");
      a.numbers = {{"fit_samples", static_cast<double>(times_.size())}, {"fit_converged", 0.0}};
      a.texts.emplace_back("fit_reason", e.what());
      spdlog::info("exit region: (n_l - n_s)(t) not fitted: {}", e.what());
    }
    return a;
  }

  struct Tally {
    std::size_t count = 0, faster = 0;  // escapes; those faster outward than sqrt(g d / 2)
  };

  std::vector<Species> species_;
  double gravity_;  // |g|
  measure::SpeciesClasses classes_;
  measure::FieldSampler sampler_;
  measure::FieldAverager averager_;
  double window_, window_end_;
  measure::Region exit_;
  std::vector<double> times_, difference_;  // the finite exit_difference series
  measure::FreeSurfaceOptions surface_options_;
  double plate_;  // height of the bottom plate (the box's floor)
  measure::EscapeTracker tracker_;
  double escape_interval_;
  // This frame's sample (it lives in sampler_ until the next) and surface,
  // from observe() to write().
  const measure::FieldSample* sample_ = nullptr;
  measure::FreeSurface surface_;
  std::size_t written_left_ = 0, written_right_ = 0;  // rows of /escapes per edge
  // Escapes per species and edge, at [2 species + edge] (edge 0 left, 1 right).
  std::vector<Tally> tally_;
};

// ---------------------------------------------------------------------------
// run: the step loop, reports, checkpoints and signals

constexpr int kExitFailed = 1, kExitUsage = 2, kExitUnhealthy = 3,
              kExitInterrupted = 75;  // EX_TEMPFAIL
constexpr std::uint32_t kRunStateVersion = 1;  // of the META / RUN / MEAS sections
constexpr double kProgressSeconds = 2.0;       // at least this often between events
constexpr double kStopWaitSeconds = 5.0;       // after a signal, for a neighbour rebuild

// A command line or checkpoint that does not fit the run: exit 2.
class UsageError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

// The server's flags of run.
struct RunOptions {
  std::string out_path;
  int threads = 0;
  MeasureOptions measure;
  int report_fd = -1;
  std::vector<measure::Field> snapshot_fields;
  std::string checkpoint;            // empty: no checkpoints
  double checkpoint_interval = 0.0;  // 0: only on SIGTERM / SIGINT
  bool resume = false;
  std::int64_t debug_stop_at_step = -1;
};

volatile std::sig_atomic_t g_stop_signal = 0;
extern "C" void on_stop_signal(int signal) { g_stop_signal = signal; }

void install_signal_handlers() {
  struct sigaction sa {};
  sa.sa_handler = on_stop_signal;
  sigemptyset(&sa.sa_mask);
  sa.sa_flags = SA_RESTART;  // writes and HDF5 calls carry on; the loop looks at the flag
  sigaction(SIGTERM, &sa, nullptr);
  sigaction(SIGINT, &sa, nullptr);
  // A reader of --report-fd that has gone must not kill the run (Reporter).
  std::signal(SIGPIPE, SIG_IGN);
}

// The exclusive lock on PATH.lock for the run's life (released by the kernel
// however the process ends).
void lock_checkpoint(const std::string& checkpoint) {
  const std::string path = checkpoint + ".lock";
  const int fd = ::open(path.c_str(), O_RDWR | O_CREAT | O_CLOEXEC, 0644);
  if (fd < 0)
    throw std::runtime_error("cannot open the checkpoint lock " + path + ": " +
                             std::strerror(errno));
  for (int waited = 0; ::flock(fd, LOCK_EX | LOCK_NB) != 0; ++waited) {
    if (errno != EWOULDBLOCK && errno != EINTR)
      throw std::runtime_error("cannot lock " + path + ": " + std::strerror(errno));
    if (waited == 0) spdlog::warn("{} is locked by another engine; waiting up to 60 s", path);
    if (waited >= 600)
      throw std::runtime_error("another granflow-engine holds " + path +
                               " (the same checkpoint); it did not end within 60 s");
    ::usleep(100000);
  }
  // fd stays open: the lock lives as long as the process.
}

std::string hex(std::uint64_t v) { return fmt::format("{:016x}", v); }

class Run {
 public:
  Run(const std::string& json, const RunOptions& options)
      : json_(json),
        options_(options),
        reporter_(options.report_fd),
        t0_(std::chrono::steady_clock::now()) {}

  // Runs to the end; the exit code. Errors are thrown (main() maps them to
  // exit codes) after the finished report that carries them.
  int execute() {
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

 private:
  enum class Phase : std::uint8_t { settling, flow };

  double wall() const {
    return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0_).count();
  }
  bool checkpointing() const { return !options_.checkpoint.empty(); }
  const Scene& scene() const { return sim_->scene(); }
  std::int64_t flow_step() const { return sim_->step_index(); }  // in the flow phase

  int execute_unguarded() {
    if (options_.threads > 0) omp_set_num_threads(options_.threads);
    sim_.emplace(scene_from_json(json_));
    spdlog::info(
        "scene '{}': {} grains, {} walls{}, law {}, friction {}, {} threads", scene().name,
        sim_->grains().size(), scene().walls.size(), scene().channel ? ", channel" : "",
        std::visit([](const auto& l) { return std::string(l.name); }, scene().contacts.default_law),
        sim_->frictional() ? "on" : "off", omp_get_max_threads());
    print_time_scales(*sim_);
    if (!options_.snapshot_fields.empty() && !scene().channel)
      spdlog::warn("--snapshot-fields: a scene without a channel has no binned fields");
    if (options_.checkpoint_interval > 0.0)
      checkpoint_every_ =
          std::max<std::int64_t>(1, std::llround(options_.checkpoint_interval / sim_->dt()));
    total_ = static_cast<std::int64_t>(std::llround(scene().run.duration / sim_->dt()));
    every_ = std::max<std::int64_t>(1, std::llround(scene().run.output_interval / sim_->dt()));
    energy_unit_ = settle_energy_unit(scene());

    bool resumed = false;
    if (checkpointing()) {
      lock_checkpoint(options_.checkpoint);
      if (options_.resume && std::filesystem::exists(options_.checkpoint)) {
        resume();
        resumed = true;
      } else if (options_.resume) {
        spdlog::info("no checkpoint at {}: starting afresh", options_.checkpoint);
      } else if (std::filesystem::exists(options_.checkpoint)) {
        spdlog::warn("{} exists; without --resume the run starts afresh and overwrites it",
                     options_.checkpoint);
      }
    }
    v1::EngineReport started;
    v1::EngineStarted& s = *started.mutable_started();
    s.set_grains(sim_->grains().size());
    s.set_time_step(sim_->dt());
    s.set_duration(scene().run.duration);
    s.set_resumed(resumed);
    s.set_resumed_step(resumed ? static_cast<std::uint64_t>(step_) : 0);
    s.set_scene_name(scene().name);
    reporter_.send(started);

    if (!resumed) {
      if (scene().channel) {
        channel_ = std::make_unique<ChannelProtocol>(*sim_);
        phase_ = Phase::settling;
        spdlog::info("settling: slot closed, until kinetic energy per grain < {:.3g} m g d",
                     scene().channel->settle_kinetic_energy);
      } else {
        start_flow();
      }
    }
    phase_wall_ = wall(), phase_step_ = step_, last_progress_ = wall();

    for (;;) {
      if (g_stop_signal != 0 && ready_to_stop()) return interrupt();
      if (phase_ == Phase::flow && flow_step() >= total_) break;
      sim_->step();
      ++step_;
      boundary();
    }
    finish();
    return 0;
  }

  // Everything due at the boundary after step step_, in a fixed order:
  // the phase's work (settling check and the opening; the escape tracker,
  // the frame), the checkpoint, a progress report if none for 2 s.
  void boundary() {
    if (phase_ == Phase::settling) {
      if (sim_->step_index() % channel_->settle_check_steps() == 0) settle_check();
    } else {
      if (measurements_ && flow_step() % ChannelMeasurements::kEscapeSteps == 0)
        measurements_->track(*sim_);
      if (flow_step() % every_ == 0 || flow_step() == total_) frame();
    }
    if (checkpoint_every_ > 0 && step_ % checkpoint_every_ == 0) write_checkpoint();
    if (wall() - last_progress_ >= kProgressSeconds) progress();
    if (step_ == options_.debug_stop_at_step) {
      spdlog::info("--debug-stop-at-step {}: stopping (SIGSTOP)", step_);
      std::raise(SIGSTOP);
    }
  }

  void settle_check() {
    SettleReport rep;
    const bool was_covered = channel_->covered();
    const bool settled = channel_->settle_check(rep);
    if (rep.covered && !was_covered)
      spdlog::info("settle t {:.4g}: the fill is below H - d; roof closed (height {} periodic)",
                   sim_->time(), scene().channel->height);
    progress(rep.kinetic_per_grain * static_cast<double>(rep.grains));
    if (sim_->time() >= next_settle_log_) {
      next_settle_log_ = sim_->time() + 5.0;
      spdlog::info("settle t {:.4g}  kinetic energy per grain {:.3g}  ({:.0f} s)", sim_->time(),
                   rep.kinetic_per_grain, wall());
    }
    if (!settled) return;
    spdlog::info(
        "settled after {:.4g}: bed height {:.2f} d_p, {} grains, kinetic energy per grain {:.3g} "
        "< {:.3g}",
        rep.time, rep.bed_height, rep.grains, rep.kinetic_per_grain, rep.threshold);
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

  // The flow's start (t = 0): the measurements, the file, frame 0.
  void start_flow() {
    phase_ = Phase::flow;
    phase_wall_ = wall(), phase_step_ = step_;
    if (channel_) measurements_.emplace(scene(), options_.measure);  // the flow's box
    // Unlocked, so that ParaView and h5py open the file while the run goes on.
    out_ = std::make_unique<H5mdWriter>(options_.out_path, scene().box, json_, writer_options());
    frame();
    if (measurements_) measurements_->track(*sim_);  // primes the tracker at t = 0
  }

  static H5mdOptions writer_options() { return {.xdmf = true, .lock_file = false}; }

  // Everything one frame records: the grains and observables, then the
  // fields and the escapes since the last frame; its snapshot and progress.
  void frame() {
    Observables obs = observe(*sim_, channel_.get());
    if (measurements_) measurements_->observe(*sim_, obs);
    out_->write_frame(sim_->step_index(), sim_->time(), sim_->grains(), obs);
    if (measurements_) measurements_->write(*sim_, *out_);
    if (measurements_ && !options_.snapshot_fields.empty()) snapshot();
    progress(obs[0].second, obs[6].second);
    const double rate = particle_step_rate();
    spdlog::info(
        "t {:.4g} / {:.4g}  step {}  KE {:.4g}  max overlap {:.2e} d{}  {:.3g} particle-steps/s",
        sim_->time(), scene().run.duration, sim_->step_index(), obs[0].second, obs[6].second,
        channel_ ? fmt::format("  discharged {}", channel_->discharged()) : std::string(), rate);
  }

  void snapshot() {
    const measure::FieldSample* sample = measurements_->last_sample();
    if (!sample) return;
    const measure::BinGrid& g = sample->grid;
    v1::EngineReport r;
    v1::Snapshot& s = *r.mutable_snapshot();
    s.set_frame(static_cast<std::uint64_t>(out_->field_frames() - 1));
    s.set_time(sim_->time());
    s.set_nx(static_cast<std::uint32_t>(g.nx));
    s.set_ny(static_cast<std::uint32_t>(g.ny));
    for (int i = 0; i <= g.nx; ++i) s.add_x_edges(g.x_edge(i));
    for (int j = 0; j <= g.ny; ++j) s.add_y_edges(g.y_edge(j));
    s.set_part_index(0);
    s.set_part_count(1);
    for (const measure::Field f : options_.snapshot_fields) {
      v1::FieldPart& part = *s.add_fields();
      part.set_name(std::string(measure::field_name(f)));
      part.set_unit(measure::field_unit(f));
      part.set_row_begin(0);
      part.set_rows(static_cast<std::uint32_t>(g.ny));
      const std::span<const double> v = (*sample)[f];
      part.mutable_values()->Assign(v.begin(), v.end());
    }
    reporter_.send(r);
  }

  // Grain-steps per wall second in this phase of this attempt; 0 before any.
  double particle_step_rate() const {
    const double dt = wall() - phase_wall_;
    const auto steps = static_cast<double>(step_ - phase_step_);
    return dt > 0.0 && steps > 0.0 ? static_cast<double>(sim_->grains().size()) * steps / dt : 0.0;
  }

  // A progress report; the kinetic energy and the overlap are computed here
  // unless the caller has them.
  void progress(double kinetic = -1.0, double overlap = -1.0) {
    last_progress_ = wall();
    if (!reporter_.active()) return;
    if (kinetic < 0.0) kinetic = sim_->energies().kinetic();
    if (overlap < 0.0) overlap = sim_->contact_stats().max_overlap_ratio;
    const double n = static_cast<double>(sim_->grains().size());
    v1::EngineReport r;
    v1::Progress& p = *r.mutable_progress();
    const bool flow = phase_ == Phase::flow;
    p.set_phase(flow ? "flow" : "settling");
    p.set_step(static_cast<std::uint64_t>(step_));
    p.set_time(sim_->time());
    p.set_end_time(flow ? scene().run.duration : 0.0);
    p.set_wall_seconds(wall());
    const double rate = particle_step_rate();
    // Steps left over the measured step rate; unknown while settling (its end
    // is not known) and before any step of the flow.
    p.set_eta_seconds(flow && rate > 0.0 ? static_cast<double>(total_ - flow_step()) * n / rate
                                         : -1.0);
    p.set_particle_steps_per_second(rate);
    p.set_grains(sim_->grains().size());
    p.set_max_overlap_ratio(overlap);
    p.set_kinetic_energy(kinetic);
    p.set_kinetic_per_grain(n > 0.0 ? kinetic / n / energy_unit_ : 0.0);
    p.set_discharged(channel_ && flow ? static_cast<std::uint64_t>(channel_->discharged()) : 0);
    reporter_.send(r);
  }

  void finish() {
    if (measurements_) measurements_->finish(*out_);
    const PhaseTimes& t = sim_->phase_times();
    spdlog::info(
        "done: {} steps, {} neighbour rebuilds; seconds in neighbour {:.2f}, force {:.2f}, "
        "integrate {:.2f}",
        step_, sim_->neighbor_rebuilds(), t.neighbor, t.force, t.integrate);
    out_->close();
    const std::string xdmf = out_->xdmf_path(), xdmf_average = out_->xdmf_average_path();
    const bool averages = out_->average_windows() > 0;
    // Closed, then written again object by object, so that the file is a
    // function of its content: a resumed run (whose file was cut back and
    // written on) ends with the same bytes as a run never stopped.
    out_.reset();
    rewrite_canonical(options_.out_path);
    std::printf("output: %s\n", options_.out_path.c_str());
    std::printf("xdmf: %s\n", xdmf.c_str());
    if (averages) std::printf("xdmf: %s\n", xdmf_average.c_str());
    std::fflush(stdout);
    finish_report(true, "", false);
  }

  void finish_report(bool ok, const std::string& error, bool interrupted,
                     const HealthDiagnostic* health = nullptr) {
    if (finished_) return;
    finished_ = true;
    v1::EngineReport r;
    v1::EngineFinished& f = *r.mutable_finished();
    f.set_ok(ok);
    f.set_error(error);
    f.set_interrupted(interrupted);
    if (health) {
      v1::HealthFailure& h = *f.mutable_health();
      h.set_step(static_cast<std::uint64_t>(health->step));
      h.set_time(health->time);
      h.set_last_good_step(health->last_good_step);
      h.set_quantity(health_quantity_name(health->quantity));
      h.set_value(health->value);
      h.set_bound(health->bound);
      for (const std::int64_t id : health->grains) h.add_grains(id);
    }
    reporter_.send(r);
  }

  // After SIGTERM / SIGINT, whether to stop at this step boundary. With
  // checkpoints: where the last step rebuilt the neighbour lists (or a
  // checkpoint was just written), since a checkpoint there needs no rebuild of
  // its own and the run resumed from it repeats the uninterrupted one bit for
  // bit; rebuilds come every few to a few hundred steps while grains move. A
  // bed at rest may not rebuild for long: after kStopWaitSeconds the run
  // stops at the next boundary all the same (its checkpoint's rebuild then
  // makes the resumed run depart from the uninterrupted one in the last bits).
  bool ready_to_stop() {
    if (!checkpointing() || last_checkpoint_step_ == step_ || sim_->lists_fresh()) return true;
    if (stop_requested_at_ < 0.0) {
      stop_requested_at_ = wall();
      spdlog::info("signal at step {}: stopping at the next neighbour-list rebuild", step_);
    }
    if (wall() - stop_requested_at_ < kStopWaitSeconds) return false;
    spdlog::warn("no neighbour-list rebuild within {} s: stopping at step {} without one",
                 kStopWaitSeconds, step_);
    return true;
  }

  // SIGTERM / SIGINT at a step boundary: checkpoint, close the file, report.
  int interrupt() {
    const char* name = g_stop_signal == SIGINT ? "SIGINT" : "SIGTERM";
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
    return kExitInterrupted;
  }

  // --------------------------------------------------------------- checkpoints

  // META: u32 version, u64 scene hash, str scene name, f64 bin size, f64
  // window, bool exit region given (+ 4 f64), i64 interval in steps, i64
  // threads. RUN: u32 version, i64 step, u8 phase, i64 step at open, bool
  // output file exists, its layout (H5mdLayout) if it does.
  void write_checkpoint() {
    const auto t = std::chrono::steady_clock::now();
    CheckpointSections sections;
    {
      StateWriter w;
      sim_->save_state(w);  // first: it rebuilds the neighbour lists (and may wrap grains)
      sections["SIM "] = w.take();
    }
    {
      StateWriter w;
      w.u32(kRunStateVersion);
      w.u64(fnv1a64(json_));
      w.str(scene().name);
      w.f64(options_.measure.bin_size);
      w.f64(options_.measure.average_window);
      w.boolean(options_.measure.exit_region.has_value());
      if (const auto& r = options_.measure.exit_region)
        w.f64(r->x0), w.f64(r->x1), w.f64(r->y0), w.f64(r->y1);
      w.i64(checkpoint_every_);
      w.i64(omp_get_max_threads());
      sections["META"] = w.take();
    }
    {
      StateWriter w;
      w.u32(kRunStateVersion);
      w.i64(step_);
      w.u8(static_cast<std::uint8_t>(phase_));
      w.i64(open_step_);
      w.boolean(out_ != nullptr);
      if (out_) out_->layout().save_state(w);
      sections["RUN "] = w.take();
    }
    if (channel_) {
      StateWriter w;
      channel_->save_state(w);
      sections["CHAN"] = w.take();
    }
    if (measurements_) {
      StateWriter w;
      measurements_->save_state(w);
      sections["MEAS"] = w.take();
    }
    const std::uint64_t bytes = write_checkpoint_file(options_.checkpoint, sections);
    last_checkpoint_step_ = step_;
    const double seconds =
        std::chrono::duration<double>(std::chrono::steady_clock::now() - t).count();
    spdlog::info("checkpoint at step {} ({} t {:.4g}): {} bytes in {:.3f} s", step_,
                 phase_ == Phase::flow ? "flow" : "settling", sim_->time(), bytes, seconds);
    v1::EngineReport r;
    v1::Checkpointed& c = *r.mutable_checkpointed();
    c.set_step(static_cast<std::uint64_t>(step_));
    c.set_phase(phase_ == Phase::flow ? "flow" : "settling");
    c.set_time(sim_->time());
    c.set_bytes(bytes);
    reporter_.send(r);
  }

  static const std::string& section(const CheckpointSections& s, const std::string& tag,
                                    const std::string& path) {
    const auto it = s.find(tag);
    if (it == s.end()) throw StateError("checkpoint " + path + ": no section '" + tag + "'");
    return it->second;
  }

  void resume() {
    const std::string& path = options_.checkpoint;
    const CheckpointSections sections = read_checkpoint_file(path);
    const std::string where = "checkpoint " + path;
    {
      StateReader r(section(sections, "META", path), where + ", META");
      if (const std::uint32_t v = r.u32(); v != kRunStateVersion)
        r.fail("run state version " + std::to_string(v) + ", this engine writes " +
               std::to_string(kRunStateVersion));
      const std::uint64_t hash = r.u64();
      const std::string name = r.str();
      if (hash != fnv1a64(json_))
        throw UsageError(where + " is of another scene: its scene '" + name + "' has hash " +
                         hex(hash) + ", this run's scene '" + scene().name + "' has hash " +
                         hex(fnv1a64(json_)) + " (the hash of the scene JSON text)");
      const double bin = r.f64(), window = r.f64();
      std::optional<measure::Region> region;
      if (r.boolean()) {
        measure::Region g;
        g.x0 = r.f64(), g.x1 = r.f64(), g.y0 = r.f64(), g.y1 = r.f64();
        region = g;
      }
      const MeasureOptions& m = options_.measure;
      if (bin != m.bin_size)
        throw UsageError(where + " was written with --bin-size " + fmt::format("{}", bin) +
                         ", this run has --bin-size " + fmt::format("{}", m.bin_size));
      if (window != m.average_window)
        throw UsageError(where + " was written with --average-window " + fmt::format("{}", window) +
                         ", this run has --average-window " + fmt::format("{}", m.average_window));
      const auto same_region = [](const std::optional<measure::Region>& a,
                                  const std::optional<measure::Region>& b) {
        if (a.has_value() != b.has_value()) return false;
        return !a || (a->x0 == b->x0 && a->x1 == b->x1 && a->y0 == b->y0 && a->y1 == b->y1);
      };
      if (!same_region(region, m.exit_region))
        throw UsageError(where + " was written with another --exit-region than this run's");
      const std::int64_t every = r.i64(), threads = r.i64();
      if (every != checkpoint_every_)
        spdlog::warn(
            "{} was written every {} steps, this run checkpoints every {}: the resumed run will "
            "not repeat an uninterrupted run of either schedule bit for bit",
            where, every, checkpoint_every_);
      if (threads != omp_get_max_threads())
        spdlog::warn(
            "{} was written with {} threads, this run has {}: the sums of forces go in another "
            "order, so the resumed run matches an uninterrupted one only to round-off",
            where, threads, omp_get_max_threads());
      r.expect_end();
    }
    bool has_file = false;
    H5mdLayout layout;
    {
      StateReader r(section(sections, "RUN ", path), where + ", RUN");
      if (const std::uint32_t v = r.u32(); v != kRunStateVersion)
        r.fail("run state version " + std::to_string(v));
      step_ = r.i64();
      const std::uint8_t phase = r.u8();
      if (phase > 1) r.fail("phase " + std::to_string(phase));
      phase_ = static_cast<Phase>(phase);
      open_step_ = r.i64();
      has_file = r.boolean();
      if (has_file) layout = H5mdLayout::restore_state(r);
      r.expect_end();
      if (phase_ == Phase::flow && !has_file) r.fail("a flow without an output file");
      if (scene().channel.has_value() == (sections.count("CHAN") == 0))
        r.fail("a channel section that does not fit the scene");
    }
    {
      StateReader r(section(sections, "SIM ", path), where + ", SIM");
      sim_->restore_state(r);
    }
    if (scene().channel) {
      channel_ = std::make_unique<ChannelProtocol>(*sim_);
      StateReader r(section(sections, "CHAN", path), where + ", CHAN");
      channel_->restore_state(r);
      if ((channel_->phase() == ChannelPhase::flowing) != (phase_ == Phase::flow))
        r.fail("the channel's phase differs from the run's");
    }
    if (phase_ == Phase::flow) {
      if (channel_) {
        measurements_.emplace(scene(), options_.measure);
        StateReader r(section(sections, "MEAS", path), where + ", MEAS");
        measurements_->restore_state(r);
      }
      if (!std::filesystem::exists(options_.out_path))
        throw std::runtime_error("cannot resume: the output file " + options_.out_path +
                                 " of the checkpoint's run is missing");
      out_ = H5mdWriter::reopen(options_.out_path, layout, writer_options());
    }
    last_checkpoint_step_ = step_;
    spdlog::info(
        "resuming from {} at step {} ({}, t {:.4g}){}", path, step_,
        phase_ == Phase::flow ? "flow" : "settling", sim_->time(),
        out_ ? fmt::format(": {} frames, {} field frames, {} windows kept in {}", out_->frames(),
                           out_->field_frames(), out_->average_windows(), options_.out_path)
             : std::string());
  }

  const std::string json_;
  const RunOptions options_;
  cli::Reporter reporter_;
  const std::chrono::steady_clock::time_point t0_;
  std::optional<Simulation> sim_;
  std::unique_ptr<ChannelProtocol> channel_;
  std::optional<ChannelMeasurements> measurements_;
  std::unique_ptr<H5mdWriter> out_;
  Phase phase_ = Phase::flow;
  std::int64_t step_ = 0;              // steps since the start of the run, both phases
  std::int64_t open_step_ = 0;         // step_ when the slot opened (the flow's step 0)
  std::int64_t total_ = 0;             // flow steps
  std::int64_t every_ = 1;             // flow steps per frame
  std::int64_t checkpoint_every_ = 0;  // 0: none scheduled
  std::int64_t last_checkpoint_step_ = -1;
  double energy_unit_ = 1.0;  // m g d of the largest species
  double next_settle_log_ = 0.0;
  double phase_wall_ = 0.0, last_progress_ = 0.0;
  std::int64_t phase_step_ = 0;
  bool finished_ = false;
  double stop_requested_at_ = -1.0;  // wall time of the first stop signal seen
};

int run(const std::string& json, const RunOptions& options) {
  Run r(json, options);
  return r.execute();
}

int check(const std::string& scene_path) {
  Simulation sim(load_scene_file(scene_path));
  spdlog::info("scene '{}' is valid: {} grains", sim.scene().name, sim.grains().size());
  print_time_scales(sim);
  return 0;
}

}  // namespace

int main(int argc, char** argv) {
  if (argc < 2) return usage();
  const std::string cmd = argv[1];
  std::string scene_path, out, preset;
  PresetOptions opts;
  RunOptions run_options;
  MeasureOptions& measure_options = run_options.measure;
  int& threads = run_options.threads;
  int a = 2;
  if (a < argc && argv[a][0] != '-') scene_path = argv[a++];
  auto number = [&](const char* flag, const char* text) {
    char* end = nullptr;
    const double v = std::strtod(text, &end);
    if (end == text || *end != '\0') {
      std::fprintf(stderr, "%s: '%s' is not a number\n", flag, text);
      std::exit(2);
    }
    return v;
  };
  auto positive = [&](const char* flag, const char* text) {
    const double v = number(flag, text);
    if (!(v > 0.0 && std::isfinite(v))) {
      std::fprintf(stderr, "%s: '%s' is not a positive number\n", flag, text);
      std::exit(2);
    }
    return v;
  };
  // "x0,x1,y0,y1" with x0 < x1 and y0 < y1.
  auto region = [&](const char* flag, const char* text) {
    std::vector<double> v;
    std::stringstream ss(text);
    for (std::string item; std::getline(ss, item, ',');) v.push_back(number(flag, item.c_str()));
    if (v.size() != 4 || !(v[0] < v[1]) || !(v[2] < v[3])) {
      std::fprintf(stderr, "%s: '%s' is not x0,x1,y0,y1 with x0 < x1 and y0 < y1\n", flag, text);
      std::exit(2);
    }
    return measure::Region{v[0], v[1], v[2], v[3]};
  };
  for (; a < argc; ++a) {
    const std::string flag = argv[a];
    const bool has_value = a + 1 < argc;
    if ((flag == "-o" || flag == "--output") && has_value) {
      out = argv[++a];
    } else if (flag == "--threads" && has_value) {
      threads = std::atoi(argv[++a]);
      if (threads < 1) {
        std::fprintf(stderr, "--threads: '%s' is not a positive integer\n", argv[a]);
        return 2;
      }
    } else if (flag == "--preset" && has_value) {
      preset = argv[++a];
    } else if (flag == "--depth" && has_value) {
      opts.depth = number("--depth", argv[++a]);
    } else if (flag == "--duration" && has_value) {
      opts.duration = number("--duration", argv[++a]);
    } else if (flag == "--output-interval" && has_value) {
      opts.output_interval = number("--output-interval", argv[++a]);
    } else if (flag == "--seed" && has_value) {
      opts.seed = static_cast<std::uint64_t>(number("--seed", argv[++a]));
    } else if (flag == "--bin-size" && has_value) {
      measure_options.bin_size = positive("--bin-size", argv[++a]);
    } else if (flag == "--average-window" && has_value) {
      measure_options.average_window = positive("--average-window", argv[++a]);
    } else if (flag == "--exit-region" && has_value) {
      measure_options.exit_region = region("--exit-region", argv[++a]);
    } else if (flag == "--report-fd" && has_value) {
      const double fd = number("--report-fd", argv[++a]);
      if (fd < 0 || fd != std::floor(fd) || fd > 1e6 ||
          ::fcntl(static_cast<int>(fd), F_GETFD) == -1) {
        std::fprintf(stderr, "--report-fd: '%s' is not an open file descriptor\n", argv[a]);
        return 2;
      }
      run_options.report_fd = static_cast<int>(fd);
    } else if (flag == "--report-file" && has_value) {
      try {
        run_options.report_fd = cli::open_report_file(argv[++a]);
      } catch (const std::exception& e) {
        std::fprintf(stderr, "%s\n", e.what());
        return 2;
      }
    } else if (flag == "--snapshot-fields" && has_value) {
      std::stringstream ss(argv[++a]);
      for (std::string name; std::getline(ss, name, ',');) {
        const auto it =
            std::find_if(measure::kAllFields.begin(), measure::kAllFields.end(),
                         [&](measure::Field f) { return measure::field_name(f) == name; });
        if (it == measure::kAllFields.end()) {
          std::string known;
          for (const measure::Field f : measure::kAllFields)
            known += (known.empty() ? "" : ", ") + std::string(measure::field_name(f));
          std::fprintf(stderr, "--snapshot-fields: no field '%s'; the fields are %s\n",
                       name.c_str(), known.c_str());
          return 2;
        }
        run_options.snapshot_fields.push_back(*it);
      }
    } else if (flag == "--checkpoint" && has_value) {
      run_options.checkpoint = argv[++a];
    } else if (flag == "--checkpoint-interval" && has_value) {
      run_options.checkpoint_interval = positive("--checkpoint-interval", argv[++a]);
    } else if (flag == "--resume") {
      run_options.resume = true;
    } else if (flag == "--debug-stop-at-step" && has_value) {
      run_options.debug_stop_at_step =
          static_cast<std::int64_t>(positive("--debug-stop-at-step", argv[++a]));
    } else {
      std::fprintf(stderr, "unknown argument '%s'\n", argv[a]);
      return usage();
    }
  }
  const std::string what = !preset.empty() ? "preset " + preset : "scene " + scene_path;
  try {
    if (cmd == "presets") {
      for (const std::string& name : preset_names()) std::printf("%s\n", name.c_str());
      return 0;
    }
    if (cmd == "preset") {
      if (scene_path.empty()) return usage();
      std::printf("%s\n", scene_to_json(preset_scene(scene_path, opts)).c_str());
      return 0;
    }
    if (cmd == "run") {
      if (out.empty() || scene_path.empty() == preset.empty()) return usage();
      if (run_options.checkpoint.empty() &&
          (run_options.resume || run_options.checkpoint_interval > 0.0)) {
        std::fprintf(stderr, "--resume and --checkpoint-interval need --checkpoint PATH\n");
        return 2;
      }
      run_options.out_path = out;
      install_signal_handlers();
      const std::string json =
          preset.empty() ? read_text(scene_path) : scene_to_json(preset_scene(preset, opts));
      return run(json, run_options);
    }
    if (cmd == "check" && !scene_path.empty()) return check(scene_path);
    if (cmd == "summary") {
      // scene_path is the result file here.
      if (scene_path.empty() || out.empty()) return usage();
      write_summary(scene_path, out);
      return 0;
    }
    return usage();
  } catch (const SceneError& e) {
    std::fprintf(stderr, "error in %s: %s\n", what.c_str(), e.what());
    return kExitUsage;
  } catch (const UsageError& e) {
    std::fprintf(stderr, "error: %s\n", e.what());
    return kExitUsage;
  } catch (const HealthError& e) {
    std::fprintf(stderr, "error in %s: %s\n", what.c_str(), e.what());
    return kExitUnhealthy;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "error: %s\n", e.what());
    return kExitFailed;
  }
}
