// The run driver's state (granflow/run/driver.hpp), shared by driver.cpp
// (the step loop, frames, progress) and driver_checkpoint.cpp (checkpoints
// and resuming). Internal to the engine library.
#pragma once

#include <chrono>
#include <cstdint>
#include <initializer_list>
#include <memory>
#include <optional>
#include <string>

#include "granflow/channel.hpp"
#include "granflow/h5md_writer.hpp"
#include "granflow/measure/component.hpp"
#include "granflow/run/driver.hpp"
#include "granflow/run/ranks.hpp"
#include "granflow/simulation.hpp"
#include "granflow/state_io.hpp"

namespace granflow::run {

// Of a checkpoint's sections (META and RUN carry it): 2 when measurements
// became components, 3 when the world's added bodies became kinds of static
// body (SIM: a kind name per body added).
inline constexpr std::uint32_t kRunStateVersion = 3;

// The exclusive lock on PATH.lock for the process's life.
void lock_checkpoint(const std::string& checkpoint);

class Driver::Impl {
 public:
  Impl(Scene scene, std::string json, Options options, Observer& observer, Ranks* ranks)
      : json_(std::move(json)),
        options_(std::move(options)),
        observer_(observer),
        ranks_(ranks != nullptr && ranks->size() > 1 ? ranks : nullptr),
        t0_(std::chrono::steady_clock::now()),
        scene_(std::move(scene)) {}

  int execute();  // Driver::execute()

  std::vector<std::string> xdmf_paths;  // set by finish()

 private:
  enum class Phase : std::uint8_t { settling, flow };

  double wall() const;
  bool checkpointing() const { return !options_.checkpoint.empty(); }
  // Over ranks (driver.hpp): rank 0 writes, measures and reports; split_
  // while the ranks step their shares (join() ends it).
  bool lead() const { return ranks_ == nullptr || ranks_->rank() == 0; }
  // The split run's step, or the whole set's.
  void advance(std::int64_t steps);
  // The lists were built at the current positions: the split run's, or the
  // whole set's.
  bool lists_fresh() const { return split_ ? ranks_->local().lists_fresh() : sim_->lists_fresh(); }
  // The split run into the whole set (rank 0's mirror); nothing in one process.
  void gather(bool lists) {
    if (split_) ranks_->gather(*sim_, lists);
  }
  // Splits the whole set over the ranks (run/ranks.hpp), and joins it back
  // onto every rank where the protocol changes the world; resplit() after a
  // gather with the lists, where rank 0 alone read the whole set.
  void split();
  void resplit();
  void join();
  // Rank 0's decisions at the top of the step loop, on every rank (over
  // ranks; in one process, its own).
  struct Decision {
    bool stop = false;
    std::int64_t steps = 1;
    bool progress = false;  // a progress report at the boundary after the steps
    bool track = false;     // a measurement tracked there
  };
  Decision decide();
  const Scene& scene() const { return sim_->scene(); }
  std::int64_t flow_step() const { return sim_->step_index(); }  // in the flow phase

  int execute_unguarded();

  // Everything due at the boundary after step step_, in a fixed order:
  // the phase's work (settling check and the opening; the escape tracker,
  // the frame), the checkpoint, a progress report if none for 2 s.
  void boundary();

  // Steps to the next boundary where something is due (a settling check, an
  // escape track, a frame, the flow's end, a checkpoint, the debug stop), so
  // that the steps between run fused (Simulation::advance: the same bits as
  // one at a time). At most about kChunkSeconds of steps at the phase's
  // measured rate, so that progress and a stop signal are seen in time; 1
  // while a stop waits for a neighbour-list rebuild (ready_to_stop).
  std::int64_t steps_to_next_boundary() const;
  static constexpr double kChunkSeconds = 0.25;

  void settle_check();

  // The flow's start (t = 0): the measurements, the file, frame 0.
  void start_flow();

  static H5mdOptions writer_options() { return {.xdmf = true, .lock_file = false}; }

  // Everything one frame records: the grains and observables, then the
  // fields and the escapes since the last frame; its snapshot and progress.
  void frame();

  // Grain-steps per wall second in this phase of this attempt; 0 before any.
  double particle_step_rate() const;

  // A progress report; the kinetic energy and the overlap are computed here
  // unless the caller has them.
  void progress(double kinetic = -1.0, double overlap = -1.0);

  void finish();

  void finish_report(bool ok, const std::string& error, bool interrupted,
                     const HealthDiagnostic* health = nullptr) {
    if (finished_) return;
    finished_ = true;
    observer_.finished(Finished{ok, error, interrupted, health});
  }

  // After SIGTERM / SIGINT, whether to stop at this step boundary. With
  // checkpoints: where the last step rebuilt the neighbour lists (or a
  // checkpoint was just written), since a checkpoint there needs no rebuild of
  // its own and the run resumed from it repeats the uninterrupted one bit for
  // bit; rebuilds come every few to a few hundred steps while grains move. A
  // bed at rest may not rebuild for long: after kStopWaitSeconds the run
  // stops at the next boundary all the same (its checkpoint's rebuild then
  // makes the resumed run depart from the uninterrupted one in the last bits).
  bool ready_to_stop();

  // SIGTERM / SIGINT at a step boundary: checkpoint, close the file, report.
  int interrupt();

  // --------------------------------------------------------------- checkpoints

  // META: u32 version, u64 scene hash, str scene name, i64 interval in
  // steps, i64 threads (the measurements are the scene's: in its hash). RUN: u32 version, i64 step,
  // u8 phase, i64 step at open, bool output file exists, its layout (H5mdLayout) if it does.
  void write_checkpoint();
  void write_partial_summary();

  static const std::string& section(const CheckpointSections& s, const std::string& tag,
                                    const std::string& path) {
    const auto it = s.find(tag);
    if (it == s.end()) throw StateError("checkpoint " + path + ": no section '" + tag + "'");
    return it->second;
  }

  void resume();
  // Over ranks: rank 0's `sections` with the given tags on every rank (the
  // others read no checkpoint or bed file); in one process, `sections`.
  CheckpointSections from_lead(const CheckpointSections& sections,
                               std::initializer_list<const char*> tags) const;

  // Settled beds (driver.hpp): take DIR/KEY.lock and resume from DIR/KEY.bed
  // if it is there (true); the snapshot kept while settling near the
  // threshold, and the bed written from it once settled.
  bool take_bed();
  // Over ranks: rank 0's take_bed(), and the bed's run and channel state,
  // which it sends, taken on every other rank.
  bool take_bed_over_ranks();
  // A bed's sections (read from `path`) into the run; the grains (SIM) on
  // rank 0 alone (throws what a checkpoint's reading throws).
  void read_bed(const CheckpointSections& sections, const std::string& path);
  void snapshot_bed();
  void store_bed();
  bool using_bed_cache() const { return !options_.bed_cache.empty() && !options_.bed_key.empty(); }
  std::string bed_path() const { return options_.bed_cache + "/" + options_.bed_key + ".bed"; }
  int bed_lock_fd_ = -1;           // DIR/KEY.lock, held while this run settles the bed
  bool bed_wanted_ = false;        // this run settles a bed for the cache
  bool bed_snapshot_due_ = false;  // at the next step that rebuilt the lists
  // Over ranks: the sections of the bed rank 0 took that the others need.
  CheckpointSections bed_sections_;
  // Over ranks: the settling checks near the threshold so far, and how many
  // of them go between two snapshots (each costs a gather onto rank 0 and a
  // split: every rank's lists built anew).
  std::int64_t bed_checks_ = 0;
  static constexpr std::int64_t kBedSnapshotChecksOverRanks = 20;
  CheckpointSections bed_snapshot_;
  std::int64_t bed_snapshot_step_ = -1;
  CheckpointSections checkpoint_sections();  // what a checkpoint (and a bed) holds

  const std::string json_;
  const Options options_;
  Observer& observer_;
  Ranks* const ranks_;  // null in one process (or on one rank)
  bool split_ = false;
  Decision decision_;
  const std::chrono::steady_clock::time_point t0_;
  std::optional<Scene> scene_;  // until execute() builds the simulation from it
  std::optional<Simulation> sim_;
  std::unique_ptr<ChannelProtocol> channel_;
  std::unique_ptr<measure::Measurements> measurements_;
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

}  // namespace granflow::run
