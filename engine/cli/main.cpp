// granflow-engine: runs a scene file with the engine alone, no server.
//
//   granflow-engine run SCENE.json -o OUT.h5 [--threads N] [MEASUREMENT FLAGS]
//   granflow-engine run --preset NAME [--depth B] [--duration T] [--output-interval DT]
//                       [--seed S] -o OUT.h5 [--threads N] [MEASUREMENT FLAGS]
//   granflow-engine check SCENE.json       validate, print grains and time scales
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
// Exit codes: 0 success, 1 the run failed, 2 bad command line or scene.
#include <omp.h>
#include <spdlog/spdlog.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <fstream>
#include <functional>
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
#include "granflow/v1/scene.pb.h"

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
      "       granflow-engine check SCENE.json\n"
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
    // Bulk solids fraction: between 5 d_p above the plate and 5 d_p below the surface.
    out.emplace_back("bulk_solids_fraction",
                     h > 12.0 ? slab_solids_fraction(sim, 5.0, h - 5.0) : 0.0);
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
}

// The paper's exit region (its fig. 8e, green): the exit stream just above the
// slot, x in [W - d_E/2, W + d_E/2], y in [0, d_E], all z.
measure::Region default_exit_region(const ChannelSpec& c) {
  const double w = 0.5 * c.width, half = 0.5 * c.slot_width;
  return {w - half, w + half, 0.0, c.slot_width};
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
        exit_(options.exit_region.value_or(default_exit_region(*scene.channel))),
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

// The channel protocol up to the flow: settle with the slot closed, place the
// inserts, open the slot.
std::unique_ptr<ChannelProtocol> start_channel(Simulation& sim,
                                               const std::function<double()>& wall) {
  const Scene& scene = sim.scene();
  auto channel = std::make_unique<ChannelProtocol>(sim);
  spdlog::info("settling: slot closed, until kinetic energy per grain < {:.3g} m g d",
               scene.channel->settle_kinetic_energy);
  double next_log = 0.0;
  const SettleReport rep = channel->settle([&](const Simulation& s, double ke) {
    if (s.time() < next_log) return;
    next_log = s.time() + 5.0;
    spdlog::info("settle t {:.4g}  kinetic energy per grain {:.3g}  ({:.0f} s)", s.time(), ke,
                 wall());
  });
  spdlog::info(
      "settled after {:.4g}: bed height {:.2f} d_p, {} grains, kinetic energy per grain {:.3g} "
      "< {:.3g}",
      rep.time, rep.bed_height, rep.grains, rep.kinetic_per_grain, rep.threshold);
  const std::size_t removed = channel->place_inserts();
  if (!scene.channel->inserts.empty())
    spdlog::info("placed {} inserts, removed {} grains; {} grains flow",
                 scene.channel->inserts.size(), removed, sim.grains().size());
  channel->open();
  spdlog::info("slot open: height {} periodic, flow for {:.4g}", scene.channel->height,
               scene.run.duration);
  return channel;
}

int run(const std::string& json, const std::string& out_path, int threads,
        const MeasureOptions& measure_options) {
  if (threads > 0) omp_set_num_threads(threads);
  Simulation sim(scene_from_json(json));
  const Scene& scene = sim.scene();
  spdlog::info(
      "scene '{}': {} grains, {} walls{}, law {}, friction {}, {} threads", scene.name,
      sim.grains().size(), scene.walls.size(), scene.channel ? ", channel" : "",
      std::visit([](const auto& l) { return std::string(l.name); }, scene.contacts.default_law),
      sim.frictional() ? "on" : "off", omp_get_max_threads());
  print_time_scales(sim);

  const auto t0 = std::chrono::steady_clock::now();
  const std::function<double()> wall = [&] {
    return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  };
  std::unique_ptr<ChannelProtocol> channel;
  std::optional<ChannelMeasurements> measurements;
  if (scene.channel) {
    channel = start_channel(sim, wall);
    measurements.emplace(sim.scene(), measure_options);  // the flow's box, periodic in y
  }
  // Everything one frame records: the grains and observables, then the
  // fields and the escapes since the last frame.
  auto record = [&](H5mdWriter& out) {
    Observables obs = observe(sim, channel.get());
    if (measurements) measurements->observe(sim, obs);
    out.write_frame(sim.step_index(), sim.time(), sim.grains(), obs);
    if (measurements) measurements->write(sim, out);
    return obs;
  };
  // Steps to `end`, calling the escape tracker at every multiple of its interval.
  auto advance_to = [&](std::int64_t end) {
    if (!measurements) return sim.advance(end - sim.step_index());
    constexpr std::int64_t k = ChannelMeasurements::kEscapeSteps;
    while (sim.step_index() < end) {
      sim.advance(std::min(end, (sim.step_index() / k + 1) * k) - sim.step_index());
      if (sim.step_index() % k == 0) measurements->track(sim);
    }
  };

  const auto total = static_cast<std::int64_t>(std::llround(scene.run.duration / sim.dt()));
  const auto every = std::max<std::int64_t>(1, std::llround(scene.run.output_interval / sim.dt()));
  // Unlocked, so that ParaView and h5py open the file while the run goes on.
  H5mdWriter out(out_path, sim.scene().box, json, H5mdOptions{.xdmf = true, .lock_file = false});
  record(out);
  if (measurements) measurements->track(sim);  // primes the tracker at t = 0

  const double t_flow = wall();
  while (sim.step_index() < total) {
    advance_to(std::min(sim.step_index() + every, total));
    const Observables obs = record(out);
    const double rate =
        static_cast<double>(sim.grains().size()) * sim.step_index() / (wall() - t_flow);
    spdlog::info(
        "t {:.4g} / {:.4g}  step {}  KE {:.4g}  max overlap {:.2e} d{}  {:.3g} particle-steps/s",
        sim.time(), scene.run.duration, sim.step_index(), obs[0].second, obs[6].second,
        channel ? fmt::format("  discharged {}", channel->discharged()) : std::string(), rate);
  }
  if (measurements) measurements->finish(out);
  const PhaseTimes& t = sim.phase_times();
  spdlog::info(
      "done: {} steps, {} neighbour rebuilds; seconds in neighbour {:.2f}, force {:.2f}, "
      "integrate {:.2f}",
      sim.step_index(), sim.neighbor_rebuilds(), t.neighbor, t.force, t.integrate);
  std::printf("output: %s\n", out_path.c_str());
  std::printf("xdmf: %s\n", out.xdmf_path().c_str());
  if (out.average_windows() > 0) std::printf("xdmf: %s\n", out.xdmf_average_path().c_str());
  return 0;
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
  MeasureOptions measure_options;
  int threads = 0;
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
      const std::string json =
          preset.empty() ? read_text(scene_path) : scene_to_json(preset_scene(preset, opts));
      return run(json, out, threads, measure_options);
    }
    if (cmd == "check" && !scene_path.empty()) return check(scene_path);
    return usage();
  } catch (const SceneError& e) {
    std::fprintf(stderr, "error in %s: %s\n", what.c_str(), e.what());
    return 2;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "error: %s\n", e.what());
    return 1;
  }
}
