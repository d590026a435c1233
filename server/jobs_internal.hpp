// What the job manager's files (job_manager.hpp) share: a job the
// manager holds (queued or running), a watcher's state, the constants.
// Internal to the server library.
#pragma once

#include <memory>
#include <mutex>
#include <string>
#include <vector>

#include "event_log.hpp"
#include "job_manager.hpp"

namespace granflow::server {

// A snapshot part stays well under gRPC's 4 MiB default receive limit.
inline constexpr std::size_t kSnapshotPartBytes = 1u << 20;
// Progress is journaled at most this often (state changes always are) [s].
inline constexpr double kProgressSaveInterval = 5.0;
// Exit code of an engine stopped by SIGTERM after a checkpoint (EX_TEMPFAIL).
inline constexpr int kEngineInterrupted = 75;
// A journal that failed a write is tried again this often [s].
inline constexpr double kJournalProbeInterval = 2.0;
// A storage that fails within kStorageSettle s of recovering doubles the time
// between probes, up to kStorageBackoffMax.
inline constexpr double kStorageSettle = 60.0;
inline constexpr double kStorageBackoffMax = 300.0;
// A stalled engine is killed and its job resumed from its checkpoint this many
// times before the job fails.
inline constexpr int kStallRestarts = 1;
// A run whose reports are damaged (a report file written over on a node) is
// stopped and its job resumed from its checkpoint this many times.
inline constexpr int kDamagedReportRestarts = 2;
// A job the executor cannot start now (ExecutorUnavailable) is tried again
// after kStartRetryFirst s, doubling up to kStartRetryMax, and fails when it
// has not started within kStartRetryFor s of the first try.
inline constexpr double kStartRetryFirst = 2.0;
inline constexpr double kStartRetryMax = 120.0;
inline constexpr double kStartRetryFor = 1800.0;
// The summary of a running job as far as its engine got (the engine's
// --partial-summary, written with each checkpoint of the flow, removed when
// the run ends complete); FetchResult's `partial`.
inline constexpr const char* kPartialSummary = "result.partial-summary.h5";
// How often finished jobs are checked against --retention-days, at most [s].
inline constexpr double kRetentionInterval = 60.0;

struct JobManager::Active {
  v1::Job job;
  std::vector<std::string> engine_flags;
  std::uint64_t memory_limit = 0;    // the engine's address space [bytes]
  std::int64_t output_estimate = 0;  // the result's size estimated at submit [bytes]
  std::shared_ptr<EventLog> events;  // DIR/events.bin (a finished job's: shared, read-only)
  std::unique_ptr<EngineRun> run;    // while a run is started or attached
  bool cancel_requested = false;
  bool killed_for_shutdown = false;
  std::string limit_error;  // set when a limit stopped the engine
  double last_progress_save = 0.0;
  double last_report = 0.0;  // when the engine last reported (the stall watchdog) [unix s]
  bool stalled = false;      // killed by the watchdog
  int stall_restarts = 0;
  int damaged_report_restarts = 0;
  double start_after = 0.0;         // not started before this (a retry after ExecutorUnavailable)
  double start_retry_since = 0.0;   // the first try that failed; 0: none failed
  double start_retry_wait = 0.0;    // the wait before the next try [s]
  int starts_seen = 0;  // `started` reports of this run (a Slurm requeue starts the engine again)
  v1::EngineFinished finished;  // the engine's last word, if it had one
  bool have_finished = false;
  std::vector<std::shared_ptr<JobWatch>> waiting;  // watchers told to wait
};

class JobManager::JobWatch final : public JobManager::Watch,
                                    public std::enable_shared_from_this<JobWatch> {
 public:
  // A queued or running job: `first` (sent unless `send_first` is false: a
  // watcher resuming), then the events from number `next` on.
  JobWatch(JobManager& m, ActivePtr a, v1::JobEvent first, std::uint64_t next,
           std::function<void()> wake, bool send_first)
      : m_(m), a_(std::move(a)), first_(std::move(first)), have_first_(send_first), next_(next),
        wake_(std::move(wake)) {}
  // A finished job: its state, and the end.
  JobWatch(JobManager& m, v1::JobEvent first)
      : m_(m), first_(std::move(first)), have_first_(true) {}

  Next next(v1::JobEvent* event) override;
  void close() override;
  void wake();  // the notifier's call

 private:
  JobManager& m_;
  ActivePtr a_;  // null for a finished job
  v1::JobEvent first_;
  bool have_first_;
  std::uint64_t next_ = 0;  // the next event's number
  std::mutex wake_mu_;      // wake() and close() one at a time
  std::function<void()> wake_;
  bool closed_ = false;
};

std::string new_job_id();
// Another user's job does not exist for the caller (not_found, as a missing
// one): its existence is not theirs to learn.
bool visible(const v1::Job& job, const Identity& who);
ServerError not_found(const std::string& id);
// The address space an engine may take: twice its estimate (resolve.cpp) and
// 2 GiB for what an estimate does not see.
std::uint64_t engine_memory_limit(const ResolvedJob& job);
bool same_request(const std::string& a, const std::string& b);
// A whole snapshot in parts of at most kSnapshotPartBytes of values.
std::vector<v1::Snapshot> split_snapshot(const v1::Snapshot& whole);

}  // namespace granflow::server
