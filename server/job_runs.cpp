// The job manager's runs (job_manager.hpp): the scheduler, starting and
// re-attaching runs through the executor, their reports and ends, the stall
// watchdog, shutdown.
#include <signal.h>
#include <spdlog/spdlog.h>

#include <algorithm>
#include <cerrno>
#include <chrono>
#include <cstring>
#include <filesystem>
#include <fstream>

#include "jobs_internal.hpp"
#include "granflow/util/sha256.hpp"
#include "text.hpp"

namespace granflow::server {
namespace fs = std::filesystem;
namespace {

// An engine that failed to allocate: std::bad_alloc caught (its error) or not
// (the C++ runtime's last words in its log).
bool out_of_memory(const std::string& error, const std::string& log_tail) {
  return error.find("bad_alloc") != std::string::npos ||
         log_tail.find("std::bad_alloc") != std::string::npos;
}

// An engine that failed to write (its output, its checkpoint) because the
// disk is full or read-only: the storage's fault, not the run's.
bool storage_fault(const std::string& error, const std::string& log_tail) {
  for (const char* sign : {"No space left on device", "errno = 28", "Disk quota exceeded",
                           "Read-only file system"})
    if (error.find(sign) != std::string::npos || log_tail.find(sign) != std::string::npos)
      return true;
  return false;
}

}  // namespace

JobManager::ActivePtr JobManager::make_active(const JobRecord& r, const ResolvedJob& resolved) {
  auto a = std::make_shared<Active>();
  a->job = r.job;
  a->engine_flags = resolved.engine_flags;
  a->memory_limit = engine_memory_limit(resolved);
  a->output_estimate = resolved.output_bytes_estimate;
  // At a restart on a read-only or full disk this may fail: the job is kept
  // all the same (its events in memory until they can be written; launch()
  // waits for the storage).
  std::error_code ec;
  fs::create_directories(job_dir(r.job.id()), ec);
  a->events = std::make_shared<EventLog>(job_dir(r.job.id()) + "/events.bin");
  active_[r.job.id()] = a;
  return a;
}

void JobManager::start() {
  // A journal that cannot be written (a full disk) still serves reads: the
  // jobs wait, and start when it takes writes again.
  try {
    journal_.probe();
  } catch (const std::exception& e) {
    std::lock_guard lock(mu_);
    journal_failed(e.what());
  }
  std::vector<JobRecord> unfinished =
      journal_.list({v1::RUNNING, v1::QUEUED}, 0, 1 << 30, {}, std::nullopt, true);
  // Oldest first; the jobs that were running go first (they had their turn).
  std::reverse(unfinished.begin(), unfinished.end());
  std::stable_partition(unfinished.begin(), unfinished.end(),
                        [](const JobRecord& r) { return r.job.state() == v1::RUNNING; });
  std::lock_guard lock(mu_);
  notifier_ = std::thread([this] { notifier_loop(); });
  for (JobRecord& r : unfinished) {
    v1::SubmitJobRequest req;
    ResolvedJob resolved;
    try {
      if (!req.ParseFromString(r.request))
        throw ServerError(Problem::internal, "the journaled request does not parse");
      resolved = resolve(req, config_);
    } catch (const ServerError& e) {
      const ActivePtr a = make_active(r, resolved);
      a->job.set_finished(unix_now());
      a->job.set_error(std::string("cannot be restarted under this server's settings: ") +
                       e.what());
      set_state(*a, v1::FAILED, a->job.error());
      active_.erase(r.job.id());
      continue;
    }
    const ActivePtr a = make_active(r, resolved);
    // A run that outlived the server goes on where the events left it.
    // (QUEUED with a Slurm job id: submitted to Slurm, which had not started it.)
    if (executor_->runs_outlive_server() && !r.job.slurm_job_id().empty()) {
      std::unique_ptr<EngineRun> run;
      try {
        run = executor_->attach(run_request(*a), r.job.slurm_job_id(), a->events->report_offset());
      } catch (const std::exception& e) {
        spdlog::error("job {}: cannot re-attach to {}: {}", r.job.id(), r.job.slurm_job_id(),
                      e.what());
      }
      if (run) {
        spdlog::info(
            "job {} running from the journal: re-attached to {}, its reports read from byte {}",
            r.job.id(), run->where(), a->events->report_offset());
        a->run = std::move(run);
        a->last_report = unix_now();
        ++running_;
        const std::uint64_t token = next_token_++;
        monitors_[token] = std::thread([this, a, token] { monitor(a, token); });
        continue;
      }
      spdlog::warn("job {}: its Slurm job {} is gone; starting it again from its checkpoint",
                   r.job.id(), r.job.slurm_job_id());
    }
    queue_.push_back(r.job.id());
    spdlog::info(
        "job {} {} from the journal: {}", r.job.id(), state_name(r.job.state()),
        r.job.state() == v1::RUNNING ? "resumes from its last checkpoint" : "stays queued");
  }
  started_ = true;
  scheduler_ = std::thread([this] { scheduler_loop(); });
}

void JobManager::push_event(Active& a, v1::JobEvent event, std::uint64_t report_offset) {
  a.events->append(std::move(event), report_offset);
  wake_watchers(a);
}

bool JobManager::set_state(Active& a, v1::JobState state, const std::string& message) {
  v1::Job next = a.job;
  next.set_state(state);
  const std::uint64_t offset = a.run ? a.run->report_offset() : a.events->report_offset();
  try {
    if (!journal_.transition(next, message)) {
      spdlog::warn("job {}: state change to {} refused: already {}", a.job.id(), state_name(state),
                   state_name(a.job.state()));
      return false;
    }
  } catch (const std::exception& e) {
    // Not journaled, so not announced: the job fails instead, announced now
    // and journaled when the journal takes writes again (pending_).
    journal_failed(e.what());
    next.set_state(v1::FAILED);
    next.set_finished(unix_now());
    next.set_error("the journal could not record the job " + std::string(state_name(state)) +
                   (message.empty() ? "" : " (" + message + ")") + ": " + e.what());
    pending_[next.id()] = next;
    a.job = next;
    v1::JobEvent event;
    *event.mutable_job() = a.job;
    push_event(a, event, offset);
    spdlog::error("job {} failed: {}", a.job.id(), a.job.error());
    return false;
  }
  a.job = next;
  v1::JobEvent e;
  *e.mutable_job() = a.job;
  push_event(a, e, offset);
  spdlog::info("job {} {}{}", a.job.id(), state_name(state), message.empty() ? "" : ": " + message);
  if (is_terminal(state)) record_stored_bytes(a.job.id());
  return true;
}

void JobManager::follow_runs() {
  const double now = unix_now();
  for (auto& [id, a] : active_) {
    if (!a->run || a->stalled) continue;
    // The scheduler's queue is the job's: QUEUED while Slurm holds the run
    // (PENDING, a requeue), RUNNING while it runs.
    const bool held = a->run->waiting();
    if (held && a->job.state() == v1::RUNNING) {
      set_state(*a, v1::QUEUED, "held by the scheduler (" + a->run->where() + " pending again)");
    } else if (!held && a->job.state() == v1::QUEUED) {
      if (a->job.started() == 0) a->job.set_started(now);
      set_state(*a, v1::RUNNING, "started (" + a->run->where() + ")");
    }
    if (config_.stall_timeout <= 0.0) continue;
    // Waiting for the scheduler (Slurm's queue) is not a stall: the clock
    // starts when the run does.
    if (a->run->waiting()) a->last_report = now;
    if (now - a->last_report < config_.stall_timeout) continue;
    a->stalled = true;
    spdlog::warn(
        "job {}: no report from its engine ({}) for {:.0f} s (--stall-timeout): killing it", id,
        a->run->where(), now - a->last_report);
    a->run->kill();
  }
}

void JobManager::scheduler_loop() {
  std::unique_lock lock(mu_);
  for (;;) {
    // Woken for work it can do: with the storage unwritable, or every queued
    // job waiting to be tried again, no job starts, so the queue does not
    // wake it (it looks again once a second).
    sched_cv_.wait_for(lock, std::chrono::seconds(1), [&] {
      return (stopping_ && running_ == 0) || !finished_monitors_.empty() ||
             (!stopping_ && storage_ok_ && running_ < config_.max_concurrent &&
              next_startable(unix_now()) != queue_.end());
    });
    for (std::uint64_t t : finished_monitors_) {
      auto it = monitors_.find(t);
      if (it == monitors_.end()) continue;
      std::thread th = std::move(it->second);
      monitors_.erase(it);
      lock.unlock();
      th.join();
      lock.lock();
    }
    finished_monitors_.clear();
    // Local engines were forked by this thread, and PR_SET_PDEATHSIG kills
    // them when it exits: it stays until the last one has ended.
    if (stopping_) {
      if (running_ == 0) return;
      continue;
    }
    storage_retry();
    follow_runs();
    if (config_.retention_days > 0.0 && unix_now() - last_retention_ >= retention_interval()) {
      lock.unlock();
      apply_retention();
      lock.lock();
    }
    // A job started now could not be journaled as running: wait for the journal.
    // The first job in the queue that may start now (one waiting to be tried
    // again after its executor could not take it waits its turn).
    const double now = unix_now();
    while (storage_ok_ && running_ < config_.max_concurrent && !queue_.empty()) {
      const auto next = next_startable(now);
      if (next == queue_.end()) break;
      const std::string id = *next;
      queue_.erase(next);
      auto it = active_.find(id);
      if (it == active_.end()) continue;
      try {
        launch(it->second);
      } catch (const std::exception& e) {  // launch fails its job itself; this is the rest
        spdlog::critical("job {}: launching it: {}", id, e.what());
      }
    }
  }
}

std::deque<std::string>::iterator JobManager::next_startable(double now) {
  return std::find_if(queue_.begin(), queue_.end(), [&](const std::string& id) {
    auto it = active_.find(id);
    return it == active_.end() || it->second->start_after <= now;
  });
}

RunRequest JobManager::run_request(const Active& a) const {
  RunRequest run;
  run.job_id = a.job.id();
  run.dir = job_dir(a.job.id());
  run.engine_args = {"run",
                     "scene.json",
                     "-o",
                     "result.h5",
                     "--checkpoint",
                     "checkpoint.bin",
                     "--checkpoint-interval",
                     std::to_string(config_.checkpoint_interval),
                     "--resume",
                     "--partial-summary",
                     kPartialSummary};
  run.engine_args.insert(run.engine_args.end(), a.engine_flags.begin(), a.engine_flags.end());
  if (config_.bed_cache_bytes > 0)
    run.engine_args.insert(run.engine_args.end(), {"--bed-cache", config_.bed_cache});
  run.threads = static_cast<int>(std::max<std::uint32_t>(1, a.job.threads()));
  run.ranks = static_cast<int>(std::max<std::uint32_t>(1, a.job.ranks()));
  run.memory_limit = a.memory_limit;
  run.attempt = static_cast<int>(a.job.attempts()) + 1;
  return run;
}

void JobManager::launch(const ActivePtr& a) {
  const std::string dir = job_dir(a->job.id());
  const bool resuming = a->job.attempts() > 0;
  // Its directory, written and checked: one that cannot be written (a full or
  // read-only disk) is the storage's fault, not the job's: the job goes back
  // to the head of the queue and starts when the storage takes writes again.
  try {
    fs::create_directories(dir);
    if (!fs::exists(dir + "/scene.json")) {
      const std::string scene = resolved_scene(a->job.id());
      std::ofstream out(dir + "/scene.json");
      out << scene;
      if (!out.flush())
        throw std::runtime_error("cannot write " + dir + "/scene.json: " + std::strerror(errno));
    }
    std::ofstream log(dir + "/engine.log", std::ios::app);
    log << "--- granflow-server: start " << (a->job.attempts() + 1) << " of the engine ("
        << executor_->name() << ")\n";
    if (!log.flush())
      throw std::runtime_error("cannot write " + dir + "/engine.log: " + std::strerror(errno));
  } catch (const std::exception& e) {
    storage_failed("the jobs directory", e.what());
    queue_.push_front(a->job.id());
    spdlog::warn(
        "job {}: not started, its directory cannot be written ({}); it waits for the storage",
        a->job.id(), e.what());
    return;
  }
  try {
    a->run = executor_->start(run_request(*a));
  } catch (const ExecutorUnavailable& e) {
    // The scheduler is away for now: the job waits and is tried again, with
    // a growing wait, for up to kStartRetryFor s.
    const double now = unix_now();
    if (a->start_retry_since == 0.0) a->start_retry_since = now;
    if (now - a->start_retry_since < kStartRetryFor) {
      a->start_retry_wait = std::clamp(2.0 * a->start_retry_wait, kStartRetryFirst, kStartRetryMax);
      a->start_after = now + a->start_retry_wait;
      queue_.push_front(a->job.id());
      spdlog::warn("job {}: {} could not take it ({}); trying again in {:.0f} s", a->job.id(),
                   executor_->name(), printable(e.what(), 300), a->start_retry_wait);
      return;
    }
    a->job.set_finished(unix_now());
    a->job.set_error(std::string("the engine could not be started: ") + e.what() + " (for " +
                     std::to_string(static_cast<int>(now - a->start_retry_since)) + " s)");
    set_state(*a, v1::FAILED, a->job.error());
    active_.erase(a->job.id());
    return;
  } catch (const std::exception& e) {
    a->job.set_finished(unix_now());
    a->job.set_error(std::string("the engine could not be started: ") + e.what());
    set_state(*a, v1::FAILED, a->job.error());
    active_.erase(a->job.id());
    return;
  }
  a->start_retry_since = a->start_retry_wait = a->start_after = 0.0;
  a->job.set_attempts(a->job.attempts() + 1);
  a->job.set_slurm_job_id(a->run->external_id());
  // A run the scheduler holds (Slurm's PENDING) leaves the job QUEUED, with
  // its Slurm job id journaled; follow_runs() makes it RUNNING when it runs.
  const bool held = a->run->waiting();
  if (!held && a->job.started() == 0) a->job.set_started(unix_now());
  a->have_finished = false;
  a->starts_seen = 0;
  if (!set_state(*a, held ? v1::QUEUED : v1::RUNNING,
                 (held ? "submitted, start " : resuming ? "resumed, start " : "started, start ") +
                     std::to_string(a->job.attempts()) + " (" + a->run->where() + ")")) {
    a->run->kill();  // the journal failed it: no engine runs for a failed job
    a->run.reset();
    active_.erase(a->job.id());
    return;
  }
  a->last_report = unix_now();
  a->stalled = false;
  ++running_;
  const std::uint64_t token = next_token_++;
  monitors_[token] = std::thread([this, a, token] { monitor(a, token); });
}

void JobManager::on_report(Active& a, const v1::EngineReport& report, std::uint64_t offset) {
  std::lock_guard lock(mu_);
  a.last_report = unix_now();
  switch (report.report_case()) {
    case v1::EngineReport::kStarted:
      a.job.set_grains(report.started().grains());
      // A second start within one run: the scheduler ran it again (a Slurm
      // requeue after a checkpoint, a node failure), resuming.
      if (++a.starts_seen > 1) {
        a.job.set_attempts(a.job.attempts() + 1);
        spdlog::info("job {}: the engine started again within {} (start {}, from step {})",
                     a.job.id(), a.run ? a.run->where() : "its run", a.job.attempts(),
                     report.started().resumed_step());
      }
      break;
    case v1::EngineReport::kProgress: {
      *a.job.mutable_progress() = report.progress();
      v1::JobEvent e;
      *e.mutable_progress() = report.progress();
      push_event(a, e, offset);
      const double now = unix_now();
      if (storage_ok_ && now - a.last_progress_save > kProgressSaveInterval) {
        // Progress is advisory: a journal that cannot take it marks the
        // server not serving, but the run goes on (its state changes are
        // what must be journaled).
        try {
          journal_.save_progress(a.job.id(), report.progress());
        } catch (const std::exception& error) {
          journal_failed(error.what());
        }
        a.last_progress_save = now;
      }
      std::error_code ec;
      const auto size = fs::file_size(job_dir(a.job.id()) + "/result.h5", ec);
      if (!ec && static_cast<std::int64_t>(size) > config_.max_output_bytes &&
          a.limit_error.empty()) {
        a.limit_error = "the result file grew to " + std::to_string(size >> 20) +
                        " MiB, over this server's limit of " +
                        std::to_string(config_.max_output_bytes >> 20) +
                        " MiB (--max-output-bytes)";
        if (a.run) a.run->kill();
      }
      break;
    }
    case v1::EngineReport::kSnapshot:
      for (v1::Snapshot& part : split_snapshot(report.snapshot())) {
        v1::JobEvent e;
        *e.mutable_snapshot() = std::move(part);
        push_event(a, e, offset);
      }
      break;
    case v1::EngineReport::kCheckpointed:
      spdlog::debug("job {} checkpoint at step {} ({} t = {:.4g}), {} bytes", a.job.id(),
                    report.checkpointed().step(), report.checkpointed().phase(),
                    report.checkpointed().time(), report.checkpointed().bytes());
      break;
    case v1::EngineReport::kFinished:
      a.finished = report.finished();
      a.have_finished = true;
      break;
    case v1::EngineReport::kBed:
      a.job.set_bed((report.bed().reused() ? "reused " : "settled, cached as ") +
                    report.bed().key());
      spdlog::info("job {}: bed {}", a.job.id(), a.job.bed());
      break;
    default:
      break;
  }
}

void JobManager::monitor(ActivePtr a, std::uint64_t token) {
  // No exception leaves this thread: a failure here fails the job, and the
  // scheduler always learns that the monitor is done.
  RunEnd end;
  try {
    end = a->run->wait(
        [&](const v1::EngineReport& r, std::uint64_t offset) { on_report(*a, r, offset); });
  } catch (const std::exception& e) {
    spdlog::error("job {}: reading its engine's reports failed: {}", a->job.id(), e.what());
    a->run->kill();
    end.bad_report = true;
  }
  try {
    finish_run(a, end);
  } catch (const std::exception& e) {
    spdlog::critical("job {}: after its engine ended: {}", a->job.id(), e.what());
  }
  std::lock_guard lock(mu_);
  finished_monitors_.push_back(token);
  sched_cv_.notify_all();
}

void JobManager::finish_run(const ActivePtr& a, const RunEnd& end) {
  const std::string dir = job_dir(a->job.id());
  // The checksum of a good result is computed before taking the lock.
  std::string sha;
  std::uint64_t bytes = 0;
  std::string hash_error;
  if (end.exited(0) && !a->cancel_requested) {
    try {
      sha = sha256_file(dir + "/result.h5", &bytes);
    } catch (const std::exception& e) {
      hash_error = e.what();
    }
  }
  std::lock_guard lock(mu_);
  --running_;
  const std::string where = a->run ? a->run->where() : "its run";
  a->run.reset();
  const bool shutdown_stop = stopping_ && !a->cancel_requested &&
                             (end.exited(kEngineInterrupted) || a->killed_for_shutdown ||
                              end.how == RunEnd::How::detached);
  const bool retry_stall =
      a->stalled && !a->cancel_requested && !stopping_ && a->stall_restarts < kStallRestarts;
  if (retry_stall) {
    // Once more from its last checkpoint (still RUNNING in the journal).
    ++a->stall_restarts;
    spdlog::warn("job {}: its stalled engine was killed; resuming from its last checkpoint "
                 "(retry {} of {})", a->job.id(), a->stall_restarts, kStallRestarts);
    queue_.push_front(a->job.id());
    return;
  }
  const std::string engine_error = a->have_finished ? a->finished.error() : "";
  if (end.bad_report && !a->cancel_requested && !stopping_ &&
      a->damaged_report_restarts < kDamagedReportRestarts) {
    // Its reports are damaged (a report file written over, a garbled pipe):
    // the run was stopped; the job resumes from its checkpoint with a new
    // report stream, the damaged one kept beside it.
    ++a->damaged_report_restarts;
    std::error_code ec;
    fs::rename(dir + "/reports.bin",
               dir + "/reports.bin.damaged-" + std::to_string(a->damaged_report_restarts), ec);
    spdlog::warn("job {}: a malformed report in its report stream ({}); resuming it from its "
                 "checkpoint (retry {} of {})", a->job.id(), end.detail, a->damaged_report_restarts,
                 kDamagedReportRestarts);
    queue_.push_front(a->job.id());
    return;
  }
  if (!a->cancel_requested && !stopping_ && !end.exited(0) && a->limit_error.empty() &&
      storage_fault(engine_error, tail_lines(dir + "/engine.log", 8))) {
    // Still RUNNING in the journal: it resumes from its last checkpoint once
    // the storage takes writes again (the probes back off while it does not).
    storage_failed("the jobs directory",
                   "job " + a->job.id() + "'s engine could not write" +
                       (engine_error.empty() ? "" : ": " + printable(engine_error, 300)));
    queue_.push_front(a->job.id());
    spdlog::warn("job {}: its engine could not write ({}); it resumes from its checkpoint when the "
                 "storage takes writes again", a->job.id(), end.describe());
    return;
  }
  if (shutdown_stop) {
    // Still RUNNING in the journal: the next start resumes or re-attaches it.
    spdlog::info(
        "job {}: {} for the shutdown ({}); {} at the next start", a->job.id(),
        end.how == RunEnd::How::detached ? "left running" : "stopped", end.describe(),
        end.how == RunEnd::How::detached ? "re-attached to" : "resumes from its checkpoint");
    return;
  }
  a->job.set_finished(unix_now());
  if (a->cancel_requested) {
    a->job.set_error(a->job.state() == v1::QUEUED
                         ? "cancelled by request before it started (" + where + " was pending)"
                         : "cancelled by request while running");
    set_state(*a, v1::CANCELLED, a->job.error());
  } else if (!a->limit_error.empty()) {
    a->job.set_error(a->limit_error);
    set_state(*a, v1::FAILED, a->job.error());
  } else if (a->stalled) {
    a->job.set_error("the engine stalled: no report for " +
                     std::to_string(static_cast<long>(config_.stall_timeout)) +
                     " s (--stall-timeout), killed, resumed " + std::to_string(a->stall_restarts) +
                     " time(s) from its checkpoint and stalled again; last lines of its log:\n" +
                     tail_lines(dir + "/engine.log", 8));
    set_state(*a, v1::FAILED, a->job.error());
  } else if (end.exited(0) && hash_error.empty() && !end.bad_report) {
    a->job.set_result_bytes(bytes);
    a->job.set_result_sha256(sha);
    set_state(*a, v1::SUCCEEDED,
              "result.h5 " + std::to_string(bytes) + " bytes, sha256 " + sha.substr(0, 12) + "...");
  } else {
    std::string why;
    if (!hash_error.empty())
      why = "the engine finished but its result cannot be read: " + hash_error;
    else if (end.bad_report)
      why = "the engine sent a malformed report and was stopped";
    else if (out_of_memory(a->have_finished ? a->finished.error() : "",
                           tail_lines(dir + "/engine.log", 8)))
      why = "the engine ran out of memory: it runs under an address-space limit of " +
            std::to_string(a->memory_limit >> 20) +
            " MiB (RLIMIT_AS: twice its estimate at submit + 2 GiB) and needed more (engine " +
            end.describe() + ")";
    else if (a->have_finished && !a->finished.error().empty())
      why = a->finished.error() + " (engine " + end.describe() + ")";
    else if (end.how == RunEnd::How::lost)
      why = "Slurm ended " + where + ": " + end.detail +
            (end.detail.rfind("TIMEOUT", 0) == 0
                 ? " (the time limit came before the engine could checkpoint and requeue; raise "
                   "--slurm-time or --slurm-signal-lead)"
                 : "") +
            "; last lines of its log:\n" + tail_lines(dir + "/engine.log", 8);
    else if (end.exited(kEngineInterrupted))
      why = "the engine was interrupted (SIGTERM not sent by this server); its checkpoint is in " +
            dir;
    else
      why = "the engine died (" + end.describe() + "); last lines of its log:\n" +
            tail_lines(dir + "/engine.log", 8);
    a->job.set_error(why);
    set_state(*a, v1::FAILED, why);
  }
  active_.erase(a->job.id());
  prune_beds();
}

void JobManager::shutdown(double deadline) {
  std::unique_lock lock(mu_);
  if (!started_ || stopping_) {
    accepting_ = false;
    return;
  }
  accepting_ = false;
  stopping_ = true;
  const bool detach = executor_->runs_outlive_server();
  for (auto& [id, a] : active_) {
    wake_watchers(*a);  // they see the server stopping
    if (!a->run) continue;
    if (detach) {
      spdlog::info("job {}: leaving {} to run; re-attached to at the next start", id,
                   a->run->where());
      a->run->detach();
    } else {
      spdlog::info("job {}: asking the engine ({}) to checkpoint and stop", id, a->run->where());
      a->run->stop();
    }
  }
  sched_cv_.notify_all();
  const auto until = std::chrono::steady_clock::now() + std::chrono::duration<double>(deadline);
  // The monitors notify sched_cv_ as each run ends.
  while (running_ > 0 && std::chrono::steady_clock::now() < until)
    sched_cv_.wait_until(lock, until);
  for (auto& [id, a] : active_) {
    if (a->run && !detach) {
      spdlog::warn(
          "job {}: the engine did not stop within {:.3g} s; killed (its last checkpoint stays)", id,
          deadline);
      a->killed_for_shutdown = true;
      a->run->kill();
    }
  }
  while (running_ > 0) sched_cv_.wait(lock);
  notifier_stop_ = true;
  notify_cv_.notify_all();
  lock.unlock();
  if (scheduler_.joinable()) scheduler_.join();
  if (notifier_.joinable()) notifier_.join();
  lock.lock();
  std::map<std::uint64_t, std::thread> monitors = std::move(monitors_);
  lock.unlock();
  for (auto& [t, th] : monitors)
    if (th.joinable()) th.join();
}

}  // namespace granflow::server
