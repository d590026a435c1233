// The flow measurements of a channel scene (docs/measurements.md), as the run
// driver (granflow/run/driver.hpp) calls them: per frame the binned fields,
// the exit region's composition and the free surface; per window the
// fields' averages and the free surface of the mean; between frames the
// escapes from the feed stream; at the end the fit of (n_l - n_s)(t). It
// writes through the H5mdWriter and saves and restores its state for a
// checkpoint (the MEAS section).
#pragma once

#include <cstddef>
#include <cstdint>
#include <optional>
#include <vector>

#include "granflow/h5md_writer.hpp"
#include "granflow/measure/fields.hpp"
#include "granflow/measure/free_surface.hpp"
#include "granflow/scene.hpp"
#include "granflow/simulation.hpp"
#include "granflow/state_io.hpp"

namespace granflow {

// What the flow of a channel scene measures (granflow-engine's measurement flags).
struct MeasureOptions {
  double bin_size = measure::kPaperBinSize;       // [d_p]
  double average_window = measure::kPaperWindow;  // [sqrt(d_p/g)]
  std::optional<measure::Region> exit_region;     // absent: default_exit_region()
};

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

  ChannelMeasurements(const Scene& scene, const MeasureOptions& options);

  // Samples the fields and finds the free surface of this frame; appends the
  // exit region's composition, the surface and the escape counts to `out`.
  // write() then writes the same frame's fields and escapes.
  void observe(const Simulation& sim, Observables& out);

  // Between frames, every kEscapeSteps steps: the grains leaving the stream.
  void track(const Simulation& sim) { tracker_.observe(sim.grains(), sim.time()); }

  // Writes the frame's fields (sampled by observe()) and the escapes seen
  // since the last frame; writes the window when this sample ends it. The
  // tracker then compares with this frame's surface.
  void write(const Simulation& sim, H5mdWriter& out);

  // The partial last window, if it has samples, and the fit of the exit series.
  void finish(H5mdWriter& out);

  // The last frame's sample (valid after observe(), until the next).
  const measure::FieldSample* last_sample() const { return sample_; }

  // Checkpoints (the MEAS section), at a step boundary after a frame's
  // observe() and write(): the window's partial averages and its end, the
  // exit series the fit uses, the escape tracker (positions, surfaces, the
  // escapes since the last frame) and the counts of escapes written. The
  // frame's sample and surface are not kept: write() has used them.
  void save_state(StateWriter& out) const;
  void restore_state(StateReader& in);

 private:
  // theta per side with its standard error, and the fitted lines' heights at
  // the stream's edges (what the escape criterion uses; NaN when not fitted).
  std::vector<UnitScalar> surface_scalars(const measure::FreeSurface& s) const;

  // How the free surface is found, as attributes of the groups holding it.
  ObservableAttributes surface_attributes() const;

  // The height of a fitted line at the stream's edge; where the fit is NaN
  // (fewer than 2 columns found on that side: no bed there, or a bed up to
  // the top) the plate, so that every crossing above the plate counts, and
  // the escape's `surface` says so.
  double edge_height(const measure::LineFit& line, double x) const;

  // Units and definitions of the frame observables, and the empty /escapes
  // group: once, at the first frame.
  void describe(H5mdWriter& out) const;

  void write_escapes(H5mdWriter& out);

  void log_escapes() const;

  void write_window(H5mdWriter& out);

  // (n_l - n_s)(t) = b (1 - e^{-a t}), unweighted over every frame with a
  // classified grain in the region. The limits treat frames as independent;
  // successive frames are correlated, so they are optimistic.
  ObservableAttributes fit_exit_difference() const;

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

}  // namespace granflow
