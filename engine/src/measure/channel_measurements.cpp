#include "granflow/measure/channel_measurements.hpp"

#include <spdlog/spdlog.h>

#include <algorithm>
#include <cmath>
#include <stdexcept>
#include <string>

#include "granflow/fit_attributes.hpp"
#include "granflow/measure/exponential_fit.hpp"
#include "granflow/measure/stair_model.hpp"

namespace granflow {
namespace {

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


}  // namespace

ChannelMeasurements::ChannelMeasurements(const Scene& scene, const MeasureOptions& options)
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

void ChannelMeasurements::observe(const Simulation& sim, Observables& out) {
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

void ChannelMeasurements::write(const Simulation& sim, H5mdWriter& out) {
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

void ChannelMeasurements::finish(H5mdWriter& out) {
  if (averager_.samples() > 0) write_window(out);
  out.set_observable_attributes("exit_difference", fit_exit_difference());
  log_escapes();
}

void ChannelMeasurements::save_state(StateWriter& out) const {
  averager_.save_state(out);
  out.f64(window_end_);
  out.array(times_);
  out.array(difference_);
  tracker_.save_state(out);
  out.u64(written_left_), out.u64(written_right_);
  out.u64(tally_.size());
  for (const Tally& t : tally_) out.u64(t.count), out.u64(t.faster);
}

void ChannelMeasurements::restore_state(StateReader& in) {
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

std::vector<UnitScalar> ChannelMeasurements::surface_scalars(const measure::FreeSurface& s) const {
  return {{"theta_left_deg", s.theta_left_deg, "deg"},
          {"theta_right_deg", s.theta_right_deg, "deg"},
          {"theta_left_se_deg", s.se_theta_left_deg, "deg"},
          {"theta_right_se_deg", s.se_theta_right_deg, "deg"},
          {"surface_left", s.left.at(tracker_.left_edge()), "d_p"},
          {"surface_right", s.right.at(tracker_.right_edge()), "d_p"}};
}

ObservableAttributes ChannelMeasurements::surface_attributes() const {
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

double ChannelMeasurements::edge_height(const measure::LineFit& line, double x) const {
  const double h = line.at(x);
  return std::isfinite(h) ? h : plate_;
}

void ChannelMeasurements::describe(H5mdWriter& out) const {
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

void ChannelMeasurements::write_escapes(H5mdWriter& out) {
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

void ChannelMeasurements::log_escapes() const {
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

void ChannelMeasurements::write_window(H5mdWriter& out) {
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

ObservableAttributes ChannelMeasurements::fit_exit_difference() const {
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

}  // namespace granflow
