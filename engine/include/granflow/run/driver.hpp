// The run driver: runs a scene to its end the way granflow-engine and the
// server run it. For a channel scene it runs the protocol (fill and settle
// with the slot closed, the roof, the inserts, the opening, then the flow for
// run.duration, the output clock starting when the slot opens); every frame
// of the flow writes the grains and the measurements the scene asks for
// (granflow/measure/component.hpp) through the H5mdWriter; it
// writes checkpoints on a schedule and when asked to stop, resumes from one,
// and tells an Observer what happens (the CLI turns that into the server's
// EngineReport messages; the engine itself knows no protobuf).
//
// Checkpoints (granflow/state_io.hpp), one section each: META (the scene's
// hash and name, the interval, the threads), RUN
// (step, phase, the output file's layout), SIM (Simulation::save_state),
// CHAN (the channel protocol), MEAS (each measurement's state under its
// name). A resumed run rebuilds
// the neighbour lists from the saved grains; to get the very lists the saving
// run had, a checkpoint is taken where the lists were built at the current
// positions: a scheduled checkpoint rebuilds them first unless the step just
// did (so the schedule is part of every attempt's trajectory), and a stop
// checkpoint waits for a step that rebuilt them (at most kStopWaitSeconds).
// Either way the resumed run repeats the uninterrupted one (same schedule,
// same threads) bit for bit; the output file is cut back to the checkpoint's
// layout and written on, and rewritten object by object at the end
// (granflow/h5_copy.hpp), so it ends with the same bytes too. A checkpoint of
// another scene (the measurements are part of it) is refused (UsageError), one
// of an earlier format with its version named; an
// exclusive lock on PATH.lock keeps two runs off one checkpoint.
//
// Settled beds (Options::bed_cache, bed_key): every preset of a study at one
// depth and fill seed settles the same bed (the paper places the inserts by
// removing grains from it), so a run settles it once and the others reuse
// it. The key is everything that determines the settling (bed_key(): the
// scene less what only acts after it, the engine, the threads, the checkpoint
// schedule). A run with a key takes DIR/KEY.lock (waiting while another run
// settles that bed), and if DIR/KEY.bed is there resumes from it; else it
// settles and, once settled, stores DIR/KEY.bed (through a rename). A bed is
// a settling checkpoint taken where the lists were just rebuilt at the first
// such step after a settling check near the threshold, so that a run resumed
// from it repeats the settling from there, bit for bit, up to the check that
// settles it: a run that reused a bed writes the same file as one that settled
// its own.
//
// Over ranks (run/ranks.hpp; granflow-engine-mpi): rank 0 builds the whole set
// (the fill; the other ranks a world without grains, and none of them ever
// holds the whole set), and the settling and the flow are split over the ranks;
// the whole Simulation is rank 0's mirror of the split run, gathered wherever
// it is read (a settling check, an escape track, a frame, a progress report),
// so that the measurements and the output are the one-process code's. Where the
// protocol changes the world (the roof closes, the bed is settled and the
// inserts placed, the slot opens) the split run is joined back onto rank 0, the
// one-process code does it there (the other ranks apply rank 0's settling
// report to their world), and rank 0's set is split again (rank 0 sends each
// rank its share); a resume, and a bed reused from the cache, restore the whole
// set on rank 0 alone. A checkpoint, and a bed snapshotted for the cache,
// gather the split run onto rank 0, which saves it, and split again from it
// (Ranks::resplit). A checkpoint is the whole set's, as one process writes it,
// and resumes on any number of ranks, or in granflow-engine without MPI; on as
// many ranks, the resumed run goes on bit for bit as the run that wrote it,
// which split again from the same state. The steps between boundaries, a
// progress report, a stop and what a settling check finds are rank 0's
// decisions, broadcast. The settled-bed cache: rank 0 takes the bed (or settles
// and stores it) as one process does, and sends the other ranks the bed's run
// and channel state (they read no file but the scene: the cache, the
// checkpoints and the output need only be where rank 0 runs); the bed depends
// on the number of ranks (its key has it), and a run that reuses one splits it
// as the run that stored it did at the snapshot, so the two go on bit for bit.
// Not bit for bit: a run resumed on another number of ranks, or in one process
// (each split sums a grain's forces in another order).
#pragma once

#include <cstdint>
#include <stdexcept>
#include <string>
#include <vector>

#include "granflow/health.hpp"
#include "granflow/measure/fields.hpp"
#include "granflow/scene.hpp"
#include "granflow/simulation.hpp"

namespace granflow::run {

// execute()'s result when it stopped for a stop signal (EX_TEMPFAIL).
inline constexpr int kInterrupted = 75;
// Progress goes to the observer at least this often [s of wall time].
inline constexpr double kProgressSeconds = 2.0;
// After a stop signal, how long to wait for a neighbour rebuild [s].
inline constexpr double kStopWaitSeconds = 5.0;

// Options or a checkpoint that do not fit the run (granflow-engine: exit 2).
class UsageError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

struct Options {
  std::string out_path;
  int threads = 0;  // 0: OpenMP's default
  std::string checkpoint;            // empty: no checkpoints
  double checkpoint_interval = 0.0;  // simulated time; 0: only when stopped
  bool resume = false;               // from `checkpoint` if it exists
  // Non-empty (with `checkpoint`): after each checkpoint of the flow, the
  // summary of the output file as far as it is written (granflow/h5_copy.hpp,
  // every per-frame field) goes here, through PATH.tmp and a rename; removed
  // when the run ends complete (the result's own summary supersedes it).
  std::string partial_summary;
  std::int64_t debug_stop_at_step = -1;  // raise SIGSTOP after this step's work (tests)
  // The settled-bed cache of a channel scene ("Settled beds" below): a
  // directory shared by the runs, and the key of this run's settling.
  std::string bed_cache;
  std::string bed_key;
};

struct Started {
  std::size_t grains = 0;
  double time_step = 0.0, duration = 0.0;
  bool resumed = false;
  std::int64_t resumed_step = 0;
  std::string scene_name;
};

struct Progress {
  bool flow = false;  // else settling
  std::int64_t step = 0;  // since the run's start, both phases
  double time = 0.0, end_time = 0.0, wall_seconds = 0.0;
  double eta_seconds = -1.0;  // unknown: -1
  double particle_steps_per_second = 0.0;
  std::size_t grains = 0;
  double max_overlap_ratio = 0.0, kinetic_energy = 0.0, kinetic_per_grain = 0.0;
  std::uint64_t discharged = 0;
};

struct Checkpointed {
  std::int64_t step = 0;
  bool flow = false;
  double time = 0.0;
  std::uint64_t bytes = 0;
};

// The settled bed: reused from the cache, or settled here and stored in it.
struct BedUsed {
  std::string key;
  bool reused = false;
};

struct Finished {
  bool ok = false;
  std::string error;
  bool interrupted = false;
  const HealthDiagnostic* health = nullptr;  // a run that went bad
};

// What a run tells whoever runs it, each on the run's thread. Defaults do
// nothing.
class Observer {
 public:
  virtual ~Observer() = default;
  // Whether progress() is wanted (its energies cost a pass over the grains).
  virtual bool wants_progress() const { return false; }
  // Whether fields() is wanted at every flow frame.
  virtual bool wants_fields() const { return false; }
  virtual void started(const Started&) {}
  virtual void progress(const Progress&) {}
  // A flow frame's binned fields (field frame `frame` of the output file).
  virtual void fields(std::uint64_t /*frame*/, double /*time*/, const measure::FieldSample&) {}
  virtual void checkpointed(const Checkpointed&) {}
  virtual void bed(const BedUsed&) {}
  // Once, last; also before execute() throws.
  virtual void finished(const Finished&) {}
  // Non-zero (a signal number) when the run should checkpoint and stop at
  // the next step boundary that allows it.
  virtual int stop_signal() const { return 0; }
};

class Ranks;  // run/ranks.hpp

class Driver {
 public:
  // `scene_json`: the scene's text, written into the output file and hashed
  // into checkpoints. `ranks` (not owned; null or one rank: one process):
  // the run over MPI ranks ("Over ranks" above); every rank makes its Driver
  // alike, and rank 0's does the output, the measurements, the checkpoints
  // and the reports.
  Driver(Scene scene, std::string scene_json, Options options, Observer& observer,
         Ranks* ranks = nullptr);
  ~Driver();
  Driver(const Driver&) = delete;
  Driver& operator=(const Driver&) = delete;

  // Runs to the end (0) or to a stop signal (kInterrupted). Errors are
  // thrown (HealthError for a run gone bad, UsageError, std::exception)
  // after observer.finished() has carried them.
  int execute();

  // The output's XDMF sidecars when execute() returned 0: the main one and
  // those of the measurements' collections with frames.
  const std::vector<std::string>& xdmf_paths() const;

 private:
  class Impl;
  std::unique_ptr<Impl> impl_;
};

// Logs each contact pair's time scale and the guard's limit (warns when the
// step is above the integrator's stability limit) and the health check.
void log_time_scales(const Simulation& sim);

}  // namespace granflow::run
