// The flow measurements of a channel scene as components (docs/measurements.md),
// each chosen by the scene's measure section (MeasureSpec in scene.hpp):
//
//   bed           bed height and bulk solids fraction, per frame
//   exit          the exit region's composition per frame; the fit of
//                 (n_l - n_s)(t) at the end
//   fields        the binned fields of every frame
//   free_surface  theta per side of the feed stream, per frame (and per window
//                 with averages); works on the fields' sample
//   escapes       the grains leaving the feed stream, tracked between frames;
//                 counted above the free surface's lines
//   averages      the fields averaged over windows
//   coordination  contacts per grain, per frame (only when asked for)
//
// The run driver (granflow/run/driver.hpp) calls them in that order at every
// frame of the flow; a measurement the scene leaves out is not built, so it
// costs nothing, and the wall time each one took is logged at the end of the
// run (the profile of the measurements).
#pragma once

#include <cstdint>
#include <memory>
#include <string>
#include <utility>
#include <vector>

#include "granflow/h5md_writer.hpp"
#include "granflow/measure/fields.hpp"
#include "granflow/scene.hpp"
#include "granflow/simulation.hpp"
#include "granflow/state_io.hpp"

namespace granflow::measure {

class FieldsComponent;  // engine/src/measure/components/components.hpp

// A row of the registry of measurements (components/measurements.cpp).
struct MeasurementInfo {
  const char* name;   // its member of the scene's measure section, and its checkpoint entry
  const char* what;   // what it records, one line (docs/measurements.md)
  const char* needs;  // the measurement it uses, which the scene must ask for too; or null
  const char* why;    // why it needs it
};

// Every measurement, in the order they are built and called.
std::vector<MeasurementInfo> registry();
// The names of those a measure section asks for, in that order.
std::vector<std::string> asked(const MeasureSpec& measure);

// One measurement. Each call is made on the run's thread, at a step boundary.
class Component {
 public:
  virtual ~Component() = default;
  // Its member of the scene's measure section, and its entry in checkpoints.
  virtual const char* name() const = 0;
  // When the output file was reopened (a resumed run), before the next
  // frame: finds its groups written before the checkpoint.
  virtual void open(H5mdWriter&) {}
  // Flow steps between track() calls; 0: it is not tracked between frames.
  virtual std::int64_t track_steps() const { return 0; }
  // At flow steps that are multiples of track_steps() (before that step's
  // frame, if it has one), and once at t = 0 after the first frame.
  virtual void track(const Simulation&) {}
  // At every frame, before the frame is written: samples the grains and
  // appends this frame's observables.
  virtual void sample(const Simulation&, Observables&) {}
  // After the frame's grains and observables are written: its own datasets.
  virtual void write(const Simulation&, H5mdWriter&) {}
  // Once, when the flow has run its duration.
  virtual void finish(H5mdWriter&) {}
  // Its state in a checkpoint, taken at a step boundary after a frame's
  // write() or between frames; restore_state() reads what save_state() wrote.
  virtual void save_state(StateWriter&) const {}
  virtual void restore_state(StateReader&) {}
};

// The measurements a channel scene asks for (scene.measure, absent: all).
class Measurements {
 public:
  // Tracked escapes are looked for every kEscapeSteps flow steps (escapes.cpp
  // says why 10 is enough).
  static constexpr std::int64_t kEscapeSteps = 10;

  // scene: a channel scene; box: the flow's (the roof closed).
  Measurements(const Scene& scene, const Box& box);
  ~Measurements();
  Measurements(const Measurements&) = delete;
  Measurements& operator=(const Measurements&) = delete;

  // The components due at this flow step (flow_step > 0 a multiple of their
  // track_steps()); at t = 0 (prime) every tracked one.
  void track(const Simulation& sim, std::int64_t flow_step);
  void prime(const Simulation& sim);
  // Flow steps from flow_step to the next one at which a component is
  // tracked; the largest int64 when none is.
  std::int64_t steps_to_next_track(std::int64_t flow_step) const;
  void open(H5mdWriter& out);  // the output file reopened
  void sample(const Simulation& sim, Observables& out);
  // Each component's writes, then a flush of the file.
  void write(const Simulation& sim, H5mdWriter& out);
  void finish(H5mdWriter& out);

  // The last frame's binned fields (valid after sample(), until the next);
  // null when the scene does not measure fields.
  const FieldSample* last_sample() const;
  // Frames of binned fields in the output so far (0 when not measured).
  std::int64_t field_frames() const;

  // The MEAS section: the count of components, then each one's name and its
  // state as a string. restore_state() refuses a section whose components are
  // not this scene's, naming them.
  void save_state(StateWriter& out) const;
  void restore_state(StateReader& in);

  // Each component's name and the wall seconds its calls have taken in this
  // attempt of the run.
  std::vector<std::pair<std::string, double>> seconds() const;

 private:
  struct Entry {
    std::unique_ptr<Component> component;
    double seconds = 0.0;
  };
  template <class Call>
  void each(Call&& call);  // every component, timed
  template <class Call>
  static void timed(Entry& e, Call&& call);  // adds call()'s wall time to e's

  std::vector<Entry> entries_;
  const FieldsComponent* fields_ = nullptr;  // among entries_, if the scene measures fields
};

}  // namespace granflow::measure
