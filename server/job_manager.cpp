#include "job_manager.hpp"

#include <google/protobuf/util/message_differencer.h>
#include <signal.h>
#include <spdlog/spdlog.h>

#include <algorithm>
#include <chrono>
#include <filesystem>
#include <fstream>
#include <random>

#include "resolve.hpp"
#include "sha256.hpp"
#include "text.hpp"

namespace granflow::server {
namespace fs = std::filesystem;

// Events kept per job for watchers that fall behind (at most this many, and
// this many bytes); one further back resynchronises with the job's state.
constexpr std::size_t kEventsKept = 2048;
constexpr std::size_t kEventBytesKept = 64u << 20;
// A snapshot part stays well under gRPC's 4 MiB default receive limit.
constexpr std::size_t kSnapshotPartBytes = 1u << 20;
// Progress is journaled at most this often (state changes always are) [s].
constexpr double kProgressSaveInterval = 5.0;
// Exit code of an engine stopped by SIGTERM after a checkpoint (EX_TEMPFAIL).
constexpr int kEngineInterrupted = 75;
// A journal that failed a write is tried again this often [s].
constexpr double kJournalProbeInterval = 2.0;
// A stalled engine is killed and its job resumed from its checkpoint this many
// times before the job fails.
constexpr int kStallRestarts = 1;
// How often finished jobs are checked against --retention-days, at most [s].
constexpr double kRetentionInterval = 60.0;

struct JobManager::Active {
  v1::Job job;
  std::string request;  // serialized SubmitJobRequest
  std::vector<std::string> engine_flags;
  std::uint64_t memory_limit = 0;  // the engine's RLIMIT_AS [bytes]
  std::int64_t output_estimate = 0;  // the result's size estimated at submit [bytes]
  std::deque<v1::JobEvent> events;
  std::size_t event_bytes = 0;  // of `events`
  std::uint64_t next_seq = 1;
  mutable std::condition_variable cv;  // a new event, or stopping
  std::unique_ptr<EngineProcess> proc;
  bool cancel_requested = false;
  bool killed_for_shutdown = false;
  std::string limit_error;  // set when a limit stopped the engine
  double last_progress_save = 0.0;
  double last_report = 0.0;  // when the engine last reported (the stall watchdog) [unix s]
  bool stalled = false;      // killed by the watchdog
  int stall_restarts = 0;
  v1::EngineFinished finished;  // the engine's last word, if it had one
  bool have_finished = false;
};

namespace {

std::string new_job_id() {
  static std::mutex m;
  static std::mt19937_64 rng{std::random_device{}()};
  std::lock_guard lock(m);
  char buf[20];
  std::snprintf(buf, sizeof buf, "j%012llx",
                static_cast<unsigned long long>(rng() & 0xffffffffffffULL));
  return buf;
}

// Another user's job does not exist for the caller (NOT_FOUND, as a missing
// one): its existence is not theirs to learn.
bool visible(const v1::Job& job, const Identity& who) { return who.admin || job.owner() == who.user; }

ServerError not_found(const std::string& id) {
  return {Problem::not_found, "id: no job '" + printable(id) + "'"};
}

// The address space an engine may take: twice its estimate (resolve.cpp) and
// 2 GiB for what an estimate does not see (thread stacks, malloc arenas, HDF5
// caches, the libraries mapped in: a 25,000-grain channel maps 180 MB).
std::uint64_t engine_memory_limit(const ResolvedJob& job) {
  return 2 * static_cast<std::uint64_t>(job.memory_estimate) + (std::uint64_t{2} << 30);
}

// An engine that failed to allocate: std::bad_alloc caught (its error) or not
// (the C++ runtime's last words in its log).
bool out_of_memory(const std::string& error, const std::string& log_tail) {
  return error.find("bad_alloc") != std::string::npos ||
         log_tail.find("std::bad_alloc") != std::string::npos;
}

bool same_request(const std::string& a, const std::string& b) {
  v1::SubmitJobRequest x, y;
  x.ParseFromString(a);
  y.ParseFromString(b);
  return google::protobuf::util::MessageDifferencer::Equals(x, y);
}

// Splits a whole snapshot into parts of at most kSnapshotPartBytes of values.
std::vector<v1::Snapshot> split_snapshot(const v1::Snapshot& whole) {
  const std::size_t row_bytes = std::max<std::size_t>(1, whole.nx()) * sizeof(double);
  const std::size_t rows_per_part = std::max<std::size_t>(1, kSnapshotPartBytes / row_bytes);
  std::vector<v1::Snapshot> parts;
  auto new_part = [&] {
    v1::Snapshot p;
    p.set_frame(whole.frame());
    p.set_time(whole.time());
    p.set_nx(whole.nx());
    p.set_ny(whole.ny());
    if (parts.empty()) {
      *p.mutable_x_edges() = whole.x_edges();
      *p.mutable_y_edges() = whole.y_edges();
    }
    parts.push_back(std::move(p));
  };
  new_part();
  std::size_t rows_in_part = 0;
  for (const v1::FieldPart& f : whole.fields()) {
    const std::size_t nx = whole.nx();
    const std::size_t rows = nx ? static_cast<std::size_t>(f.values_size()) / nx : 0;
    std::size_t r = 0;
    do {
      if (rows_in_part >= rows_per_part) {
        new_part();
        rows_in_part = 0;
      }
      const std::size_t take = std::min(rows - r, rows_per_part - rows_in_part);
      v1::FieldPart* out = parts.back().add_fields();
      out->set_name(f.name());
      out->set_unit(f.unit());
      out->set_row_begin(static_cast<std::uint32_t>(f.row_begin() + r));
      out->set_rows(static_cast<std::uint32_t>(take));
      out->mutable_values()->Add(f.values().begin() + static_cast<int>(r * nx),
                                 f.values().begin() + static_cast<int>((r + take) * nx));
      r += take;
      rows_in_part += take;
    } while (r < rows);
  }
  for (std::size_t i = 0; i < parts.size(); ++i) {
    parts[i].set_part_index(static_cast<std::uint32_t>(i));
    parts[i].set_part_count(static_cast<std::uint32_t>(parts.size()));
  }
  return parts;
}

}  // namespace

JobManager::JobManager(const Config& config, Journal& journal)
    : config_(config), journal_(journal) {}

JobManager::~JobManager() { shutdown(config_.shutdown_deadline); }

std::string JobManager::job_dir(const std::string& id) const {
  return config_.data_dir + "/jobs/" + id;
}

void JobManager::on_health(std::function<void(bool serving)> f) {
  std::lock_guard lock(mu_);
  on_health_ = std::move(f);
}

bool JobManager::accepting() const {
  std::lock_guard lock(mu_);
  return accepting_;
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
  std::vector<JobRecord> unfinished = journal_.list({v1::RUNNING, v1::QUEUED}, 0, 1 << 30);
  // Oldest first; the jobs that were running go first (they had their turn).
  std::reverse(unfinished.begin(), unfinished.end());
  std::stable_partition(unfinished.begin(), unfinished.end(),
                        [](const JobRecord& r) { return r.job.state() == v1::RUNNING; });
  std::lock_guard lock(mu_);
  for (JobRecord& r : unfinished) {
    auto a = std::make_shared<Active>();
    a->job = r.job;
    a->request = r.request;
    active_[r.job.id()] = a;
    v1::SubmitJobRequest req;
    try {
      if (!req.ParseFromString(r.request))
        throw ServerError(Problem::internal, "the journaled request does not parse");
      const ResolvedJob resolved = resolve(req, config_);
      a->engine_flags = resolved.engine_flags;
      a->memory_limit = engine_memory_limit(resolved);
      a->output_estimate = resolved.output_bytes_estimate;
    } catch (const ServerError& e) {
      a->job.set_finished(unix_now());
      a->job.set_error(std::string("cannot be restarted under this server's settings: ") + e.what());
      set_state(*a, v1::FAILED, a->job.error());
      active_.erase(r.job.id());
      continue;
    }
    queue_.push_back(r.job.id());
    spdlog::info("job {} {} from the journal: {}", r.job.id(), state_name(r.job.state()),
                 r.job.state() == v1::RUNNING ? "resumes from its last checkpoint" : "stays queued");
  }
  started_ = true;
  scheduler_ = std::thread([this] { scheduler_loop(); });
}

v1::Job JobManager::submit(const v1::SubmitJobRequest& request, const Identity& who,
                           const std::function<bool()>& abandoned) {
  if (!accepting())
    throw ServerError(Problem::unavailable, "the server is shutting down; submit elsewhere or later");
  const std::string bytes = request.SerializeAsString();
  if (!request.request_id().empty()) {
    if (std::optional<JobRecord> r = journal_.find_by_request(who.user, request.request_id())) {
      if (!same_request(r->request, bytes))
        throw ServerError(Problem::invalid_argument,
                       "request_id: '" + printable(request.request_id()) + "' was used for job " + r->job.id() +
                           " with a different request; use a new request id");
      return get(r->job.id(), who);
    }
  }
  const ResolvedJob resolved = resolve(request, config_);
  // The caller gave up (its deadline passed, it cancelled) while the scene was
  // checked: nothing is queued for an answer nobody reads.
  if (abandoned && abandoned())
    throw ServerError(Problem::cancelled,
                   "the call ended (deadline or cancel) before the job was queued; nothing submitted");

  std::lock_guard lock(mu_);
  if (!accepting_)
    throw ServerError(Problem::unavailable, "the server is shutting down; submit elsewhere or later");
  if (!journal_ok_)
    throw ServerError(Problem::unavailable,
                   "the journal cannot be written (" + journal_error_ +
                       "): submits wait until it can; retry later");
  if (static_cast<int>(queue_.size()) >= config_.max_queued)
    throw ServerError(Problem::resource_exhausted,
                   "queue: full with " + std::to_string(queue_.size()) +
                       " jobs waiting (the server's --max-queued); retry when some have started");
  check_quotas(who, resolved);
  JobRecord rec;
  v1::Job& j = rec.job;
  j.set_id(new_job_id());
  j.set_state(v1::QUEUED);
  j.set_label(request.label());
  j.set_scene_name(resolved.scene_name);
  j.set_request_id(request.request_id());
  j.set_owner(who.user);
  j.set_created(unix_now());
  j.set_grains(resolved.grains);
  j.set_threads(static_cast<std::uint32_t>(resolved.threads));
  rec.request = bytes;
  rec.scene_json = resolved.scene_json;
  bool inserted = false;
  JobRecord stored;
  try {
    stored = journal_.insert(rec, &inserted);
  } catch (const std::exception& e) {
    journal_failed(e.what());
    throw ServerError(Problem::unavailable, std::string("the journal cannot be written (") +
                                                      e.what() + "): nothing submitted; retry later");
  }
  if (!inserted) {  // a concurrent submit with the same request id won
    if (!same_request(stored.request, bytes))
      throw ServerError(Problem::invalid_argument,
                     "request_id: '" + printable(request.request_id()) + "' was used for job " +
                         stored.job.id() + " with a different request; use a new request id");
    auto it = active_.find(stored.job.id());
    return it != active_.end() ? it->second->job : stored.job;
  }
  fs::create_directories(job_dir(j.id()));
  std::ofstream(job_dir(j.id()) + "/scene.json") << resolved.scene_json;
  auto a = std::make_shared<Active>();
  a->job = j;
  a->request = bytes;
  a->engine_flags = resolved.engine_flags;
  a->memory_limit = engine_memory_limit(resolved);
  a->output_estimate = resolved.output_bytes_estimate;
  active_[j.id()] = a;
  queue_.push_back(j.id());
  v1::JobEvent e;
  *e.mutable_job() = j;
  push_event(*a, e);
  spdlog::info("job {} queued: scene '{}', {} grains, {} threads{}{}", j.id(),
               printable(j.scene_name(), 200), j.grains(), j.threads(),
               j.label().empty() ? "" : ", label " + printable(j.label(), 200),
               j.request_id().empty() ? "" : ", request id " + printable(j.request_id(), 200));
  sched_cv_.notify_all();
  return j;
}

v1::Job JobManager::get(const std::string& id, const Identity& who) const {
  std::optional<v1::Job> job;
  {
    std::lock_guard lock(mu_);
    if (auto it = active_.find(id); it != active_.end()) job = it->second->job;
  }
  {
    std::lock_guard lock(mu_);
    if (auto it = pending_.find(id); !job && it != pending_.end()) job = it->second;
  }
  if (!job)
    if (std::optional<JobRecord> r = journal_.find(id)) job = r->job;
  if (!job || !visible(*job, who)) throw not_found(id);
  return *job;
}

void JobManager::check_quotas(const Identity& who, const ResolvedJob& job) const {
  if (who.admin || who.user.empty()) return;  // an open server has its global limits only
  int queued = 0;
  std::int64_t pending_bytes = 0;
  for (const auto& [id, a] : active_) {
    if (a->job.owner() != who.user) continue;
    if (a->job.state() == v1::QUEUED) ++queued;
    pending_bytes += a->output_estimate;
  }
  if (config_.max_queued_per_user > 0 && queued >= config_.max_queued_per_user)
    throw ServerError(Problem::resource_exhausted,
                   "queue: " + std::to_string(queued) + " of your jobs are waiting, this server's "
                   "quota per user (--max-queued-per-user " + std::to_string(config_.max_queued_per_user) +
                   "); retry when some have started");
  if (config_.max_storage_per_user > 0) {
    const std::int64_t kept = journal_.result_bytes(who.user);
    if (kept + pending_bytes + job.output_bytes_estimate > config_.max_storage_per_user)
      throw ServerError(Problem::resource_exhausted,
                     "storage: your results (" + std::to_string(kept >> 20) + " MiB), your " +
                         "unfinished jobs' (" + std::to_string(pending_bytes >> 20) +
                         " MiB estimated) and this job's (" +
                         std::to_string(job.output_bytes_estimate >> 20) +
                         " MiB) exceed this server's quota per user of " +
                         std::to_string(config_.max_storage_per_user >> 20) +
                         " MiB (--max-storage-per-user); delete finished jobs first");
  }
}

v1::ListJobsResponse JobManager::list(const v1::ListJobsRequest& request, const Identity& who) const {
  if (request.page_size() > 1000)
    throw ServerError(Problem::invalid_argument,
                   "page_size: at most 1000, got " + std::to_string(request.page_size()));
  const int size = request.page_size() == 0 ? 50 : static_cast<int>(request.page_size());
  std::int64_t before = 0;
  if (!request.page_token().empty()) {
    try {
      std::size_t used = 0;
      before = std::stoll(request.page_token(), &used);
      if (used != request.page_token().size() || before <= 0) throw std::invalid_argument("");
    } catch (const std::exception&) {
      throw ServerError(Problem::invalid_argument,
                     "page_token: '" + printable(request.page_token()) +
                         "' is not a token this server gave");
    }
  }
  std::vector<v1::JobState> states;
  for (int s : request.states()) {
    if (!v1::JobState_IsValid(s) || s == v1::JOB_STATE_UNSPECIFIED)
      throw ServerError(Problem::invalid_argument,
                     "states: unknown state " + std::to_string(s));
    states.push_back(static_cast<v1::JobState>(s));
  }
  check_text("request_id_prefix", request.request_id_prefix(), kMaxRequestIdBytes);
  // One more than asked tells whether another page follows.
  std::vector<JobRecord> rows =
      journal_.list(states, before, size + 1, request.request_id_prefix(),
                    who.admin ? std::nullopt : std::optional<std::string>(who.user));
  v1::ListJobsResponse out;
  std::lock_guard lock(mu_);
  for (int i = 0; i < std::min<int>(size, static_cast<int>(rows.size())); ++i) {
    const std::string& id = rows[i].job.id();
    auto it = active_.find(id);
    auto failed = pending_.find(id);  // failed, not journaled yet
    *out.add_jobs() = it != active_.end()         ? it->second->job
                      : failed != pending_.end() ? failed->second
                                                 : rows[i].job;
  }
  if (static_cast<int>(rows.size()) > size) out.set_next_page_token(std::to_string(rows[size - 1].seq));
  return out;
}

v1::Job JobManager::cancel(const std::string& id, const Identity& who) {
  std::lock_guard lock(mu_);
  auto it = active_.find(id);
  if (it != active_.end() && !visible(it->second->job, who)) throw not_found(id);
  if (it == active_.end()) {
    std::optional<JobRecord> r = journal_.find(id);
    if (!r || !visible(r->job, who)) throw not_found(id);
    throw ServerError(Problem::failed_precondition,
                   "id: job " + id + " has already " +
                       (r->job.state() == v1::CANCELLED ? std::string("been cancelled")
                                                        : std::string(state_name(r->job.state()))) +
                       "; a finished job does not change");
  }
  const ActivePtr a = it->second;
  if (a->proc) {  // running: the monitor journals CANCELLED when the engine is gone
    a->cancel_requested = true;
    a->proc->signal(SIGKILL);
    spdlog::info("job {} cancel requested: stopping its engine (pid {})", id, a->proc->pid());
    return a->job;
  }
  queue_.erase(std::remove(queue_.begin(), queue_.end(), id), queue_.end());
  a->job.set_finished(unix_now());
  a->job.set_error("cancelled by request before it started");
  set_state(*a, v1::CANCELLED, a->job.error());
  active_.erase(id);
  return a->job;
}

v1::Job JobManager::remove_files(const std::string& id, const Identity& who) {
  v1::Job job = get(id, who);
  {
    std::lock_guard lock(mu_);
    if (active_.count(id) || pending_.count(id))
      throw ServerError(Problem::failed_precondition,
                     "id: job " + id + " is " + state_name(job.state()) +
                         "; only a finished job's files can be removed (cancel it first)");
  }
  if (job.files_removed() > 0) return job;
  erase_files(id, "deleted by " + (who.user.empty() ? std::string("request") : who.user));
  return get(id, who);
}

void JobManager::erase_files(const std::string& id, const std::string& why) {
  std::error_code ec;
  const auto removed = fs::remove_all(job_dir(id), ec);
  if (ec) {
    spdlog::error("job {}: cannot remove its files: {}", id, ec.message());
    throw ServerError(Problem::internal, "cannot remove the files of job " + id + ": " + ec.message());
  }
  try {
    journal_.set_files_removed(id, unix_now());
  } catch (const std::exception& e) {
    std::lock_guard lock(mu_);
    journal_failed(e.what());
    throw ServerError(Problem::unavailable,
                   "the files of job " + id + " were removed but the journal cannot say so yet (" +
                       e.what() + ")");
  }
  spdlog::info("job {}: files removed ({} entries; {})", id, removed, why);
}

double JobManager::retention_interval() const {
  return std::min(kRetentionInterval, config_.retention_days * 86400.0 / 4.0);
}

void JobManager::apply_retention() {
  if (config_.retention_days <= 0.0) return;
  const double now = unix_now();
  if (now - last_retention_ < retention_interval()) return;
  last_retention_ = now;
  std::vector<std::string> ids;
  try {
    ids = journal_.expired(now - config_.retention_days * 86400.0);
  } catch (const std::exception& e) {
    journal_failed(e.what());
    return;
  }
  for (const std::string& id : ids) {
    try {
      erase_files(id, "older than --retention-days " + std::to_string(config_.retention_days));
    } catch (const std::exception& e) {
      spdlog::error("retention: job {}: {}", id, e.what());
    }
  }
}

void JobManager::push_event(Active& a, v1::JobEvent event) {
  event.set_sequence(a.next_seq++);
  a.event_bytes += event.ByteSizeLong();
  a.events.push_back(std::move(event));
  while (a.events.size() > 1 &&
         (a.events.size() > kEventsKept || a.event_bytes > kEventBytesKept)) {
    a.event_bytes -= a.events.front().ByteSizeLong();
    a.events.pop_front();
  }
  a.cv.notify_all();
}

bool JobManager::set_state(Active& a, v1::JobState state, const std::string& message) {
  v1::Job next = a.job;
  next.set_state(state);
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
    push_event(a, event);
    spdlog::error("job {} failed: {}", a.job.id(), a.job.error());
    return false;
  }
  a.job = next;
  v1::JobEvent e;
  *e.mutable_job() = a.job;
  push_event(a, e);
  spdlog::info("job {} {}{}", a.job.id(), state_name(state), message.empty() ? "" : ": " + message);
  return true;
}

void JobManager::journal_failed(const std::string& why) {
  if (journal_ok_) {
    spdlog::error("the journal cannot be written ({}): NOT_SERVING, no submits and no new runs "
                  "until it can; reads are served", why);
    journal_error_ = why;
    if (on_health_) on_health_(false);
  }
  journal_ok_ = false;
}

void JobManager::journal_retry() {
  const double now = unix_now();
  if (journal_ok_ || now - last_journal_probe_ < kJournalProbeInterval) return;
  last_journal_probe_ = now;
  try {
    journal_.probe();
    for (auto it = pending_.begin(); it != pending_.end();) {
      journal_.transition(it->second, it->second.error());
      it = pending_.erase(it);
    }
  } catch (const std::exception& e) {
    journal_error_ = e.what();
    return;
  }
  journal_ok_ = true;
  spdlog::info("the journal takes writes again: SERVING");
  if (on_health_ && accepting_) on_health_(true);
}

void JobManager::watch_stalls() {
  if (config_.stall_timeout <= 0.0) return;
  const double now = unix_now();
  for (auto& [id, a] : active_) {
    if (!a->proc || a->stalled || now - a->last_report < config_.stall_timeout) continue;
    a->stalled = true;
    spdlog::warn("job {}: no report from its engine (pid {}) for {:.0f} s (--stall-timeout): killing it",
                 id, a->proc->pid(), now - a->last_report);
    a->proc->signal(SIGKILL);
  }
}

void JobManager::scheduler_loop() {
  std::unique_lock lock(mu_);
  for (;;) {
    sched_cv_.wait_for(lock, std::chrono::seconds(1), [&] {
      return (stopping_ && running_ == 0) || !finished_monitors_.empty() ||
             (!stopping_ && running_ < config_.max_concurrent && !queue_.empty());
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
    // The engines were forked by this thread, and PR_SET_PDEATHSIG kills them
    // when it exits: it stays until the last one has ended.
    if (stopping_) {
      if (running_ == 0) return;
      continue;
    }
    journal_retry();
    watch_stalls();
    if (config_.retention_days > 0.0 && unix_now() - last_retention_ >= retention_interval()) {
      lock.unlock();
      apply_retention();
      lock.lock();
    }
    // A job started now could not be journaled as running: wait for the journal.
    while (journal_ok_ && running_ < config_.max_concurrent && !queue_.empty()) {
      const std::string id = queue_.front();
      queue_.pop_front();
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

void JobManager::launch(const ActivePtr& a) {
  const std::string dir = job_dir(a->job.id());
  const bool resuming = a->job.state() == v1::RUNNING;
  try {
    fs::create_directories(dir);
    if (!fs::exists(dir + "/scene.json")) {
      std::optional<JobRecord> r = journal_.find(a->job.id());
      std::ofstream(dir + "/scene.json") << (r ? r->scene_json : std::string());
    }
    std::vector<std::string> argv = {config_.engine,
                                     "run",
                                     "scene.json",
                                     "-o",
                                     "result.h5",
                                     "--threads",
                                     std::to_string(std::max<std::uint32_t>(1, a->job.threads())),
                                     "--report-fd",
                                     "3",
                                     "--checkpoint",
                                     "checkpoint.bin",
                                     "--checkpoint-interval",
                                     std::to_string(config_.checkpoint_interval),
                                     "--resume"};
    argv.insert(argv.end(), a->engine_flags.begin(), a->engine_flags.end());
    std::ofstream(dir + "/engine.log", std::ios::app)
        << "--- granflow-server: start " << (a->job.attempts() + 1) << " of the engine\n";
    a->proc = std::make_unique<EngineProcess>(argv, dir, dir + "/engine.log", a->memory_limit);
  } catch (const std::exception& e) {
    a->job.set_finished(unix_now());
    a->job.set_error(std::string("the engine could not be started: ") + e.what());
    set_state(*a, v1::FAILED, a->job.error());
    active_.erase(a->job.id());
    return;
  }
  a->job.set_attempts(a->job.attempts() + 1);
  if (!resuming) a->job.set_started(unix_now());
  a->have_finished = false;
  if (!set_state(*a, v1::RUNNING,
                 (resuming ? "resumed, start " : "started, start ") +
                     std::to_string(a->job.attempts()) + " (pid " + std::to_string(a->proc->pid()) +
                     ")")) {
    a->proc.reset();  // the journal failed it: no engine runs for a failed job
    active_.erase(a->job.id());
    return;
  }
  a->last_report = unix_now();
  a->stalled = false;
  ++running_;
  const std::uint64_t token = next_token_++;
  monitors_[token] = std::thread([this, a, token] { monitor(a, token); });
}

void JobManager::on_report(Active& a, const v1::EngineReport& report) {
  std::lock_guard lock(mu_);
  a.last_report = unix_now();
  switch (report.report_case()) {
    case v1::EngineReport::kStarted:
      a.job.set_grains(report.started().grains());
      break;
    case v1::EngineReport::kProgress: {
      *a.job.mutable_progress() = report.progress();
      v1::JobEvent e;
      *e.mutable_progress() = report.progress();
      push_event(a, e);
      const double now = unix_now();
      if (journal_ok_ && now - a.last_progress_save > kProgressSaveInterval) {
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
      if (!ec && static_cast<std::int64_t>(size) > config_.max_output_bytes && a.limit_error.empty()) {
        a.limit_error = "the result file grew to " + std::to_string(size >> 20) +
                        " MiB, over this server's limit of " +
                        std::to_string(config_.max_output_bytes >> 20) + " MiB (--max-output-bytes)";
        a.proc->signal(SIGKILL);
      }
      break;
    }
    case v1::EngineReport::kSnapshot:
      for (v1::Snapshot& part : split_snapshot(report.snapshot())) {
        v1::JobEvent e;
        *e.mutable_snapshot() = std::move(part);
        push_event(a, e);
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
    default:
      break;
  }
}

void JobManager::monitor(ActivePtr a, std::uint64_t token) {
  // No exception leaves this thread: a failure here fails the job, and the
  // scheduler always learns that the monitor is done.
  ExitStatus status;
  try {
    status = a->proc->run([&](const v1::EngineReport& r) { on_report(*a, r); });
  } catch (const std::exception& e) {
    spdlog::error("job {}: reading its engine's reports failed: {}", a->job.id(), e.what());
    a->proc->signal(SIGKILL);
    status.bad_report = true;
  }
  try {
    finish_run(a, status);
  } catch (const std::exception& e) {
    spdlog::critical("job {}: after its engine ended: {}", a->job.id(), e.what());
  }
  std::lock_guard lock(mu_);
  finished_monitors_.push_back(token);
  sched_cv_.notify_all();
}

void JobManager::finish_run(const ActivePtr& a, const ExitStatus& status) {
  const std::string dir = job_dir(a->job.id());
  // The checksum of a good result is computed before taking the lock.
  std::string sha;
  std::uint64_t bytes = 0;
  std::string hash_error;
  if (status.exited && status.code == 0) {
    try {
      sha = sha256_file(dir + "/result.h5", &bytes);
    } catch (const std::exception& e) {
      hash_error = e.what();
    }
  }
  std::lock_guard lock(mu_);
  --running_;
  a->proc.reset();
  const bool shutdown_stop =
      stopping_ && !a->cancel_requested &&
      ((status.exited && status.code == kEngineInterrupted) || a->killed_for_shutdown);
  const bool retry_stall = a->stalled && !a->cancel_requested && !stopping_ &&
                           a->stall_restarts < kStallRestarts;
  if (retry_stall) {
    // Once more from its last checkpoint (still RUNNING in the journal).
    ++a->stall_restarts;
    spdlog::warn("job {}: its stalled engine was killed; resuming from its last checkpoint "
                 "(retry {} of {})", a->job.id(), a->stall_restarts, kStallRestarts);
    queue_.push_front(a->job.id());
  } else if (shutdown_stop) {
    // Still RUNNING in the journal: the next start resumes it.
    spdlog::info("job {} stopped for the shutdown ({}); resumes from its checkpoint at the next start",
                 a->job.id(), status.describe());
  } else {
    a->job.set_finished(unix_now());
    if (a->cancel_requested) {
      a->job.set_error("cancelled by request while running");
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
    } else if (status.exited && status.code == 0 && hash_error.empty()) {
      a->job.set_result_bytes(bytes);
      a->job.set_result_sha256(sha);
      set_state(*a, v1::SUCCEEDED,
                "result.h5 " + std::to_string(bytes) + " bytes, sha256 " + sha.substr(0, 12) + "...");
    } else {
      std::string why;
      if (!hash_error.empty())
        why = "the engine finished but its result cannot be read: " + hash_error;
      else if (status.bad_report)
        why = "the engine sent a malformed report and was stopped";
      else if (out_of_memory(a->have_finished ? a->finished.error() : "",
                             tail_lines(dir + "/engine.log", 8)))
        why = "the engine ran out of memory: it runs under an address-space limit of " +
              std::to_string(a->memory_limit >> 20) +
              " MiB (RLIMIT_AS: twice its estimate at submit + 2 GiB) and needed more (engine " +
              status.describe() + ")";
      else if (a->have_finished && !a->finished.error().empty())
        why = a->finished.error() + " (engine " + status.describe() + ")";
      else if (status.exited && status.code == kEngineInterrupted)
        why = "the engine was interrupted (SIGTERM not sent by this server); its checkpoint is in " + dir;
      else
        why = "the engine died (" + status.describe() + "); last lines of its log:\n" +
              tail_lines(dir + "/engine.log", 8);
      a->job.set_error(why);
      set_state(*a, v1::FAILED, why);
    }
    active_.erase(a->job.id());
  }
}

void JobManager::watch(const std::string& id, const Identity& who,
                       const std::function<bool(const v1::JobEvent&)>& write,
                       const std::function<bool()>& cancelled) const {
  ActivePtr a;
  v1::JobEvent first;
  std::uint64_t next = 0;
  {
    std::lock_guard lock(mu_);
    if (auto it = active_.find(id); it != active_.end()) {
      if (!visible(it->second->job, who)) throw not_found(id);
      a = it->second;
      // The state as of the last event; the stream goes on from the next one.
      first.set_sequence(a->next_seq - 1);
      *first.mutable_job() = a->job;
      next = a->next_seq;
    }
  }
  if (!a) {
    std::optional<JobRecord> r = journal_.find(id);
    if (!r || !visible(r->job, who)) throw not_found(id);
    *first.mutable_job() = r->job;
    write(first);
    return;
  }
  if (!write(first) || is_terminal(first.job().state())) return;
  for (;;) {
    std::vector<v1::JobEvent> batch;
    {
      std::unique_lock lock(mu_);
      a->cv.wait_for(lock, std::chrono::milliseconds(250),
                     [&] { return a->next_seq > next || stopping_; });
      if (a->next_seq > next) {
        if (a->events.empty() || a->events.front().sequence() > next) {
          // Fell behind what is kept: resynchronise with the state.
          v1::JobEvent sync;
          sync.set_sequence(a->next_seq - 1);
          *sync.mutable_job() = a->job;
          batch.push_back(sync);
        } else {
          for (const v1::JobEvent& e : a->events)
            if (e.sequence() >= next) batch.push_back(e);
        }
        next = a->next_seq;
      } else if (stopping_) {
        throw ServerError(Problem::unavailable,
                       "the server is shutting down; watch again when it is back (the job resumes)");
      }
    }
    for (const v1::JobEvent& e : batch) {
      if (!write(e)) return;
      if (e.has_job() && is_terminal(e.job().state())) return;
    }
    if (cancelled()) return;
  }
}

std::string JobManager::result_path(const std::string& id, const std::string& file,
                                    const Identity& who, v1::Job* job) const {
  *job = get(id, who);
  std::string name;
  if (file.empty() || file == "h5") name = "result.h5";
  else if (file == "xdmf") name = "result.xdmf";
  else if (file == "average.xdmf") name = "result.average.xdmf";
  else if (file == "summary") name = "result.summary.h5";
  else
    throw ServerError(Problem::invalid_argument,
                   "file: '" + printable(file) + "' is not one of h5, xdmf, average.xdmf, summary");
  if (job->state() != v1::SUCCEEDED)
    throw ServerError(Problem::failed_precondition,
                   "id: job " + id + " is " + state_name(job->state()) +
                       "; only a succeeded job has a result");
  if (job->files_removed() > 0)
    throw ServerError(Problem::failed_precondition,
                   "id: the files of job " + id + " were removed (DeleteJob, or the server's "
                   "--retention-days); the job's record stays");
  const std::string path = job_dir(id) + "/" + name;
  if (file == "summary") make_summary(*job);
  if (!fs::exists(path))
    throw ServerError(Problem::not_found,
                   "file: job " + id + " has no " + name + " (this scene writes none)");
  return path;
}

void JobManager::make_summary(const v1::Job& job) const {
  const std::string dir = job_dir(job.id());
  // One at a time: a second fetcher waits, then finds the summary made.
  std::lock_guard lock(summary_mu_);
  if (fs::exists(dir + "/result.summary.h5") || !fs::exists(dir + "/result.h5")) return;
  // The summary is the result's: check that the result is still the file the
  // job made before deriving anything from it.
  if (!job.result_sha256().empty()) {
    std::uint64_t bytes = 0;
    const std::string sha = sha256_file(dir + "/result.h5", &bytes);
    if (sha != job.result_sha256())
      throw ServerError(Problem::data_loss,
                     "file: result.h5 of job " + job.id() + " no longer matches its checksum " +
                         job.result_sha256() + " (changed on disk); no summary made from it");
  }
  const std::string log = dir + "/summary.log";
  EngineProcess p({config_.engine, "summary", "result.h5", "-o", "result.summary.h5"}, dir, log);
  const ExitStatus s = p.run([](const v1::EngineReport&) {});
  if (!s.exited || s.code != 0) {
    spdlog::error("job {}: granflow-engine summary ended with {}", job.id(), s.describe());
    throw ServerError(Problem::internal, "file: the summary of job " + job.id() +
                                                   " could not be made (" + s.describe() +
                                                   "): " + tail_lines(log, 3));
  }
  spdlog::info("job {}: summary made ({} bytes)", job.id(),
               fs::file_size(dir + "/result.summary.h5"));
}

void JobManager::shutdown(double deadline) {
  std::unique_lock lock(mu_);
  if (!started_ || stopping_) {
    accepting_ = false;
    return;
  }
  accepting_ = false;
  stopping_ = true;
  for (auto& [id, a] : active_) {
    if (a->proc) {
      spdlog::info("job {}: asking the engine (pid {}) to checkpoint and stop", id, a->proc->pid());
      a->proc->signal(SIGTERM);
    }
    a->cv.notify_all();
  }
  sched_cv_.notify_all();
  const auto until = std::chrono::steady_clock::now() + std::chrono::duration<double>(deadline);
  // The monitors notify sched_cv_ as each engine ends.
  while (running_ > 0 && std::chrono::steady_clock::now() < until)
    sched_cv_.wait_until(lock, until);
  for (auto& [id, a] : active_) {
    if (a->proc) {
      spdlog::warn("job {}: the engine did not stop within {:.3g} s; killed (its last checkpoint stays)",
                   id, deadline);
      a->killed_for_shutdown = true;
      a->proc->signal(SIGKILL);
    }
  }
  while (running_ > 0) sched_cv_.wait(lock);
  lock.unlock();
  if (scheduler_.joinable()) scheduler_.join();
  lock.lock();
  std::map<std::uint64_t, std::thread> monitors = std::move(monitors_);
  lock.unlock();
  for (auto& [t, th] : monitors)
    if (th.joinable()) th.join();
}

}  // namespace granflow::server
