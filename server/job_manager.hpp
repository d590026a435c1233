// The job queue: submit, run (through an executor: executor.hpp), watch,
// cancel, delete, recover after a restart. Every state change is journaled
// before it is announced, so what a client was told survives any crash of the
// server.
//
// Lifecycle of a job and where its files are (JOBS_DIR/ID/; --jobs-dir, by default DATA_DIR/jobs):
//   submit   -> QUEUED      scene.json, events.bin
//   start    -> RUNNING     granflow-engine run scene.json -o result.h5
//                           --checkpoint checkpoint.bin --resume ... (engine.log;
//                           Slurm: engine.sbatch, reports.bin, engine.exit; the
//                           job stays QUEUED while Slurm holds it: PENDING, requeued)
//   exit 0   -> SUCCEEDED   result.h5 (+ result.xdmf, result.average.xdmf), its SHA-256
//   failure  -> FAILED      the engine's diagnostic, or how it died and its last log lines
//   cancel   -> CANCELLED   (a queued job at once; a running engine is stopped)
// After a restart, QUEUED jobs stay queued; jobs with a run are re-attached to
// when their runs outlive the server (Slurm: the journaled Slurm job id) and
// otherwise start again with --resume, from their last checkpoint (attempts
// counts the engine's starts).
//
// Events: each job's events (state changes, progress, snapshot parts) are
// numbered and logged (event_log.hpp), so every watcher sees the same
// numbers, from where it joined or from where it asks to resume.
//
// The code is in five files: job_manager.cpp (the API: submit, get, list,
// cancel), job_runs.cpp (the scheduler, the runs and their reports,
// shutdown), job_storage.cpp (job folders, stored bytes, the storage's faults
// and retries, deleting files, retention, the bed cache's bound),
// job_results.cpp (downloads, summaries, stream slots), job_watch.cpp
// (watchers).
#pragma once

#include <condition_variable>
#include <cstdint>
#include <deque>
#include <fstream>
#include <functional>
#include <list>
#include <map>
#include <memory>
#include <mutex>
#include <string>
#include <thread>
#include <vector>

#include "auth.hpp"
#include "config.hpp"
#include "executor.hpp"
#include "granflow/v1/service.pb.h"
#include "journal.hpp"
#include "resolve.hpp"

namespace granflow::server {

class EventLog;

class JobManager {
 public:
  JobManager(const Config& config, Journal& journal);
  ~JobManager();  // shutdown() if not done
  JobManager(const JobManager&) = delete;
  JobManager& operator=(const JobManager&) = delete;

  // Loads the unfinished jobs from the journal (re-attaching to runs that
  // outlived the server) and starts the scheduler.
  void start();

  // Each throws ServerError (errors.hpp). `who` is the caller (auth.hpp): a
  // job belongs to the user who submitted it, another user's job is not_found
  // for a non-admin, and request ids are unique per user. `abandoned()` true
  // after the scene is checked (the call's deadline passed, the client
  // cancelled): nothing is queued (cancelled). A user (not an admin) submits
  // within the quotas --max-queued-per-user and --max-storage-per-user.
  v1::Job submit(const v1::SubmitJobRequest& request, const Identity& who,
                 const std::function<bool()>& abandoned = {});
  v1::Job get(const std::string& id, const Identity& who) const;
  // The job's resolved scene as JSON (NOT_FOUND as get()).
  std::string scene_json(const std::string& id, const Identity& who) const;
  v1::ListJobsResponse list(const v1::ListJobsRequest& request, const Identity& who) const;
  v1::Job cancel(const std::string& id, const Identity& who);
  // DeleteJob: removes a finished job's directory; the journal keeps its row
  // with files_removed. failed_precondition while it is queued or running.
  v1::Job remove_files(const std::string& id, const Identity& who);

  // A watcher of one job: the events to send, in order, each once. The first
  // is the job's state as of the last event (numbered as that event), unless
  // `from_sequence` (> 0) asks to resume from an event still kept. One that
  // falls behind what is kept gets the job's state again and goes on from
  // there. `wake` is called (from another thread, without the manager's
  // lock) when next() said wait and an event has come.
  class Watch {
   public:
    enum class Next { event, wait, end, unavailable };
    virtual ~Watch() = default;
    virtual Next next(v1::JobEvent* event) = 0;
    // No wake after this returns (one running now is waited for).
    virtual void close() = 0;
  };
  std::shared_ptr<Watch> open_watch(const std::string& id, const Identity& who,
                                    std::uint64_t from_sequence, std::function<void()> wake);

  // A succeeded job's result file ("" or "h5", "xdmf", "average.xdmf",
  // "summary") opened for reading; *job gets the job. failed_precondition
  // unless succeeded. The summary (result.summary.h5: granflow-engine summary
  // of result.h5, after checking result.h5 against its SHA-256) is made by
  // the first fetch of it, one job at a time, and kept. With `frame_fields`
  // (the engine's --frame-fields list, from field_list; file "summary" only)
  // the summary keeping those per-frame fields is made for this fetch, opened,
  // and removed from disk at once (the open stream still reads it).
  // With `partial` (file "summary" only): a job not succeeded gives the
  // summary as far as its engine got, result.partial-summary.h5 (written with
  // each checkpoint of the flow: kPartialSummary), failed_precondition when it
  // has none (queued, settling, or not yet checkpointed); a succeeded job its
  // whole summary.
  struct OpenedFile {
    std::ifstream in;
    std::string name;  // for messages: "result.h5"
  };
  OpenedFile open_result(const std::string& id, const std::string& file,
                         const std::string& frame_fields, bool partial, const Identity& who,
                         v1::Job* job) const;

  // A stream one user holds open (FetchResult, WatchJob), counted against
  // --max-fetches-per-user / --max-watches-per-user while it lives.
  // stream_slot() throws ServerError resource_exhausted beyond the bound.
  enum class Stream : std::uint8_t { fetch, watch };
  class StreamSlot {
   public:
    StreamSlot(const JobManager& m, Stream kind, std::string user);
    ~StreamSlot();
    StreamSlot(const StreamSlot&) = delete;
    StreamSlot& operator=(const StreamSlot&) = delete;

   private:
    const JobManager& m_;
    Stream kind_;
    std::string user_;
  };
  std::unique_ptr<StreamSlot> stream_slot(Stream kind, const Identity& who) const;

  // Stops intake. Runs that outlive the server (Slurm) are left running and
  // detached from; local engines are asked to checkpoint and stop (SIGTERM),
  // given up to `deadline` seconds, then killed (their last checkpoint
  // stays). Running jobs stay RUNNING in the journal either way.
  void shutdown(double deadline);
  bool accepting() const;
  const char* executor_name() const { return executor_->name(); }

  // Called (from the scheduler's thread or a call's) when the journal stops
  // or starts taking writes again: the server's health status follows it.
  void on_health(std::function<void(bool serving)> f);

 private:
  struct Active;
  class JobWatch;
  using ActivePtr = std::shared_ptr<Active>;

  // job_runs.cpp and job_storage.cpp
  void scheduler_loop();
  void launch(const ActivePtr& a);  // with mu_ held
  void monitor(ActivePtr a, std::uint64_t token);
  void finish_run(const ActivePtr& a, const RunEnd& end);  // the monitor's, after the run
  void on_report(Active& a, const v1::EngineReport& report, std::uint64_t offset);
  // Journals and announces a state change (with mu_ held); false when the job
  // was terminal already or the journal failed it.
  bool set_state(Active& a, v1::JobState state, const std::string& message);
  void push_event(Active& a, v1::JobEvent event, std::uint64_t report_offset);  // with mu_ held
  // The storage's faults (with mu_ held): a failed write to the journal, or
  // to the jobs directory where a job is prepared or started, marks the
  // storage unwritable (health NOT_SERVING, no submits, no new runs: the
  // queued jobs wait, none fails for it); the scheduler probes both every
  // few seconds (kJournalProbeInterval), then journals the changes it could
  // not. `what` is "the journal" or "the jobs directory".
  void storage_failed(const std::string& what, const std::string& why);
  void journal_failed(const std::string& why) { storage_failed("the journal", why); }
  void storage_retry();
  // A new job's directory (its scene.json), before the job is journaled
  // (with mu_ held); throws ServerError unavailable (the storage marked
  // failed) when it cannot be written, having removed what it made.
  void prepare_job_dir(const std::string& id, const std::string& scene_json);
  // The bed cache kept under --bed-cache-bytes: the least recently used
  // beds removed (after each run's end, with mu_ held).
  void prune_beds() const;
  // An ended job's directory measured into the journal (its stored_bytes, which
  // the storage quota counts until its files are removed).
  void record_stored_bytes(const std::string& id);
  // The scene a job's engine runs: JOB/scene.json, else the journal's, else
  // its request resolved again. Throws ServerError once its files are removed.
  std::string resolved_scene(const std::string& id) const;
  // Follows the runs (with mu_ held): QUEUED while the scheduler holds one, RUNNING
  // while it runs; kills engines silent for --stall-timeout.
  void follow_runs();
  RunRequest run_request(const Active& a) const;
  // The first queued job that may start at `now` (with mu_ held): not one
  // waiting to be tried again (Active::start_after); queue_.end() if none.
  std::deque<std::string>::iterator next_startable(double now);
  ActivePtr make_active(const JobRecord& r, const ResolvedJob& resolved);  // with mu_ held

  // job_manager.cpp, job_results.cpp and job_storage.cpp
  std::string job_dir(const std::string& id) const;
  // open_result's, for "summary": the summary of `source` (result.h5, checked
  // against its SHA-256, or the partial summary) made as `name` in the job's
  // directory, with the job's summary lock held (the caller's: summary_lock).
  // Summaries are made one at a time per job and per user, and at most
  // --max-summaries at once server-wide, so that one user's large summary
  // keeps no other user's waiting but behind the server-wide bound.
  class SummaryLock;
  std::unique_ptr<SummaryLock> summary_lock(const std::string& job_id,
                                            const std::string& user) const;
  void make_summary(const v1::Job& job, const std::string& source,
                    const std::string& frame_fields, const std::string& name) const;
  void check_quotas(const Identity& who, const ResolvedJob& job) const;  // with mu_ held
  // Removes the files of jobs finished --retention-days ago (without mu_),
  // at most every minute; erase_files is one job's removal.
  void apply_retention();
  double retention_interval() const;  // a quarter of the retention, at most a minute [s]
  void erase_files(const std::string& id, const std::string& why);

  // job_watch.cpp: wakes watchers outside the lock, on a thread of its own.
  void notifier_loop();
  void wake_watchers(Active& a);  // with mu_ held

  const Config config_;
  Journal& journal_;
  std::unique_ptr<Executor> executor_;
  mutable std::mutex mu_;
  // The per-user and per-job summary locks, and the streams open per user
  // (their counts), under locks_mu_; summaries_running_ against --max-summaries.
  mutable std::mutex locks_mu_;
  mutable std::condition_variable summary_cv_;
  mutable std::map<std::string, std::weak_ptr<std::mutex>> user_summary_locks_, job_summary_locks_;
  mutable int summaries_running_ = 0;
  mutable std::map<std::pair<std::string, int>, int> streams_;  // (user, kind) -> open
  // The event logs of finished jobs that watchers came back to (under mu_),
  // most recent first: loaded once, shared, kFinishedLogsKept of them.
  struct FinishedLog {
    std::string id;
    std::uintmax_t bytes;
    std::shared_ptr<EventLog> log;
  };
  mutable std::list<FinishedLog> finished_logs_;
  static constexpr std::size_t kFinishedLogsKept = 8;
  std::shared_ptr<EventLog> finished_events(const std::string& id) const;
  std::condition_variable sched_cv_;  // queue or running count changed, or stopping
  std::map<std::string, ActivePtr> active_;  // queued and running jobs
  std::deque<std::string> queue_;            // ids waiting to start, in order
  int running_ = 0;
  bool accepting_ = true;
  bool stopping_ = false;
  bool started_ = false;
  std::thread scheduler_;
  std::map<std::uint64_t, std::thread> monitors_;
  std::vector<std::uint64_t> finished_monitors_;  // to join
  std::uint64_t next_token_ = 0;
  bool storage_ok_ = true;
  std::string storage_error_;  // "the journal cannot be written (...)", while !storage_ok_
  double storage_backoff_ =
      2.0;  // seconds between probes while !storage_ok_ (kJournalProbeInterval at first)
  double storage_ok_since_ = 0.0;                   // when it last took writes again
  double last_journal_probe_ = 0.0;
  double last_retention_ = 0.0;
  std::map<std::string, v1::Job> pending_;  // failed jobs whose FAILED is not journaled yet
  std::function<void(bool)> on_health_;
  // Watchers to wake (notifier_loop), and that thread.
  std::condition_variable notify_cv_;
  std::vector<std::shared_ptr<JobWatch>> to_wake_;
  bool notifier_stop_ = false;
  std::thread notifier_;
};

}  // namespace granflow::server
