// The measurement components (granflow/measure/component.hpp), one class
// each, built by Measurements from the scene's MeasureSpec. Internal to the
// engine library: a component that uses another holds a reference to it,
// and Measurements builds them in an order where the used one comes first.
#pragma once

#include <cstddef>
#include <initializer_list>
#include <string>
#include <vector>

#include "granflow/measure/component.hpp"
#include "granflow/measure/fields.hpp"
#include "granflow/measure/free_surface.hpp"
#include "granflow/measure/output.hpp"

namespace granflow::measure {

// What the outputs of binned data share (fields.cpp): the grid as attributes
// of a group (x_edges, y_edges, bin_size, depth), as a sidecar collection,
// the check that a sample is of the output's grid, and the columns of a
// group of rows, each a value or a frame of bins per row.
Attributes grid_attributes(const Box& box, const BinGrid& grid);
GridSeries grid_series(const Box& box, const BinGrid& grid, std::string document, std::string name);
void check_grid(const H5mdWriter& out, const BinGrid& ours, const BinGrid& given, const char* what);
struct BinsColumn {
  const char* name;
  ColumnType type;
  bool bins;         // a frame of bins per row, else one value
  const char* unit;  // null: none
};
std::vector<Column> bins_columns(const BinGrid& grid, std::initializer_list<BinsColumn> columns);

// bed_height and bulk_solids_fraction per frame (channel.hpp's bed_height
// and slab_solids_fraction), over the room the inserts leave.
class BedComponent final : public Component {
 public:
  const char* name() const override { return "bed"; }
  void sample(const Simulation& sim, Observables& out) override;
  void write(const Simulation& sim, H5mdWriter& out) override;
};

// coordination_number (Z = 2 C / N) and body_contacts_per_grain per frame
// (granflow/measure/coordination.hpp); their definitions as attributes.
class CoordinationComponent final : public Component {
 public:
  const char* name() const override { return "coordination"; }
  void sample(const Simulation& sim, Observables& out) override;
  void write(const Simulation& sim, H5mdWriter& out) override;
};

// exit_n_large, exit_n_small, exit_difference per frame; at the end the fit
// of (n_l - n_s)(t) = b (1 - e^{-a t}) as attributes of exit_difference.
class ExitComponent final : public Component {
 public:
  ExitComponent(const Scene& scene, const SpeciesClasses& classes);
  const char* name() const override { return "exit"; }
  void sample(const Simulation& sim, Observables& out) override;
  void finish(H5mdWriter& out) override;
  // The finite exit_difference series the fit uses.
  void save_state(StateWriter& out) const override;
  void restore_state(StateReader& in) override;

  const Region& region() const { return region_; }

 private:
  SpeciesClasses classes_;
  Region region_;
  std::vector<double> times_, difference_;
};

// The binned fields (FieldSampler) of every frame, written to /fields.
class FieldsComponent final : public Component {
 public:
  FieldsComponent(const Scene& scene, const Box& box, const SpeciesClasses& classes);
  const char* name() const override { return "fields"; }
  void open(H5mdWriter& out) override { output_.open(out); }
  void sample(const Simulation& sim, Observables& out) override;
  void write(const Simulation& sim, H5mdWriter& out) override;

  // This frame's sample, from sample() on (it lives in the sampler until the
  // next); null before the first.
  const FieldSample* last() const { return sample_; }
  const BinGrid& grid() const { return sampler_.grid(); }
  std::int64_t frames() const { return output_.frames(); }

 private:
  FieldSampler sampler_;
  FieldsOutput output_;
  const FieldSample* sample_ = nullptr;
};

// theta per side of the feed stream, from the solids fraction of the
// fields' sample (free_surface.hpp), as six frame observables; free surfaces
// of other fields (a window's mean) through scalars().
class FreeSurfaceComponent final : public Component {
 public:
  FreeSurfaceComponent(const Scene& scene, const FieldsComponent& fields);
  const char* name() const override { return "free_surface"; }
  void sample(const Simulation& sim, Observables& out) override;
  // At the first frame: the observables' units and how they are defined.
  void write(const Simulation& sim, H5mdWriter& out) override;

  // theta per side with its standard error, and the fitted lines' heights at
  // the stream's edges (what the escape criterion uses; NaN when not fitted).
  std::vector<UnitScalar> scalars(const FreeSurface& s) const;
  // How the free surface is found, as attributes of the groups holding it.
  Attributes attributes() const;
  const FreeSurfaceOptions& options() const { return options_; }
  // This frame's surface (valid from sample() on).
  const FreeSurface& surface() const { return surface_; }
  // The stream's edges, x = W -+ d_E / 2, where surface_left/right are read.
  double left_edge() const { return left_edge_; }
  double right_edge() const { return right_edge_; }

 private:
  const FieldsComponent& fields_;
  FreeSurfaceOptions options_;
  double left_edge_, right_edge_;
  FreeSurface surface_;
};

// The grains leaving the feed stream above the free surface (EscapeTracker),
// tracked every kEscapeSteps steps: rows of /escapes, the counts
// escapes_left/right per frame, and a summary per species in the log.
class EscapesComponent final : public Component {
 public:
  EscapesComponent(const Scene& scene, const Box& box, const FreeSurfaceComponent& surface);
  const char* name() const override { return "escapes"; }
  std::int64_t track_steps() const override { return Measurements::kEscapeSteps; }
  void open(H5mdWriter& out) override { output_.open(out); }
  void track(const Simulation& sim) override { tracker_.observe(sim.grains(), sim.time()); }
  void sample(const Simulation& sim, Observables& out) override;
  // The escapes seen since the last frame; then the tracker compares with
  // this frame's surface.
  void write(const Simulation& sim, H5mdWriter& out) override;
  void finish(H5mdWriter& out) override;
  // The tracker (positions, surfaces, escapes since the last frame), the rows
  // written per edge and the tallies.
  void save_state(StateWriter& out) const override;
  void restore_state(StateReader& in) override;

 private:
  struct Tally {
    std::size_t count = 0, faster = 0;  // escapes; those faster outward than sqrt(g d / 2)
  };

  // The fitted line's height at an edge; the plate where the fit is NaN.
  double edge_height(const LineFit& line, double x) const;
  void describe(H5mdWriter& out);

  const FreeSurfaceComponent& surface_;
  std::vector<Species> species_;
  double gravity_;  // |g|
  double plate_;    // height of the bottom plate (the box's floor)
  double interval_;  // between tracker calls, kEscapeSteps dt
  EscapeTracker tracker_;
  EscapesOutput output_;
  std::size_t written_left_ = 0, written_right_ = 0;  // rows of /escapes per edge
  // Escapes per species and edge, at [2 species + edge] (edge 0 left, 1 right).
  std::vector<Tally> tally_;
};

// The fields averaged over windows of run time [k w, (k + 1) w] (FieldAverager),
// each with the free surface of its mean solids fraction when the scene
// measures the free surface.
class AveragesComponent final : public Component {
 public:
  // surface: null when the scene does not measure the free surface.
  AveragesComponent(const Scene& scene, const FieldsComponent& fields,
                    const FreeSurfaceComponent* surface, const Box& box);
  const char* name() const override { return "averages"; }
  void open(H5mdWriter& out) override;
  // Adds the frame's sample; writes the window this sample ends.
  void write(const Simulation& sim, H5mdWriter& out) override;
  // The partial last window, if it has samples.
  void finish(H5mdWriter& out) override;
  // The window's partial averages and its end.
  void save_state(StateWriter& out) const override;
  void restore_state(StateReader& in) override;

 private:
  void write_window(H5mdWriter& out);

  const FieldsComponent& fields_;
  const FreeSurfaceComponent* surface_;
  FieldAverager averager_;
  AveragesOutput output_;
  double window_, window_end_;
};

}  // namespace granflow::measure
