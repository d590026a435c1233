// The job manager's API (job_manager.hpp): submit, get, list, cancel,
// delete, results; and what the three files share (jobs_internal.hpp).
#include <google/protobuf/util/message_differencer.h>
#include <spdlog/spdlog.h>

#include <algorithm>
#include <filesystem>
#include <fstream>
#include <random>

#include "jobs_internal.hpp"
#include "local_executor.hpp"
#include "resolve.hpp"
#include "granflow/util/sha256.hpp"
#include "text.hpp"

namespace granflow::server {
namespace fs = std::filesystem;

std::string new_job_id() {
  static std::mutex m;
  static std::mt19937_64 rng{std::random_device{}()};
  std::lock_guard lock(m);
  char buf[20];
  std::snprintf(buf, sizeof buf, "j%012llx",
                static_cast<unsigned long long>(rng() & 0xffffffffffffULL));
  return buf;
}

bool visible(const v1::Job& job, const Identity& who) { return who.admin || job.owner() == who.user; }

ServerError not_found(const std::string& id) {
  return {Problem::not_found, "id: no job '" + printable(id) + "'"};
}

std::uint64_t engine_memory_limit(const ResolvedJob& job) {
  // Thread stacks, malloc arenas, HDF5 caches, the libraries mapped in: a
  // 25,000-grain channel maps 180 MB.
  return 2 * static_cast<std::uint64_t>(job.memory_estimate) + (std::uint64_t{2} << 30);
}

bool same_request(const std::string& a, const std::string& b) {
  v1::SubmitJobRequest x, y;
  x.ParseFromString(a);
  y.ParseFromString(b);
  return google::protobuf::util::MessageDifferencer::Equals(x, y);
}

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

JobManager::JobManager(const Config& config, Journal& journal)
    : config_(config), journal_(journal), executor_(make_executor(config)) {}

JobManager::~JobManager() { shutdown(config_.shutdown_deadline); }

std::string JobManager::job_dir(const std::string& id) const {
  return config_.jobs_dir + "/" + id;
}

void JobManager::on_health(std::function<void(bool serving)> f) {
  std::lock_guard lock(mu_);
  on_health_ = std::move(f);
}

bool JobManager::accepting() const {
  std::lock_guard lock(mu_);
  return accepting_;
}

v1::Job JobManager::submit(const v1::SubmitJobRequest& request, const Identity& who,
                           const std::function<bool()>& abandoned) {
  if (!accepting())
    throw ServerError(Problem::unavailable, "the server is shutting down; submit elsewhere or later");
  // What the journal keeps and a retried submit is compared with: the request
  // as a submit makes it (a validate_only check of it is the same request).
  const std::string bytes = [&] {
    if (!request.validate_only()) return request.SerializeAsString();
    v1::SubmitJobRequest r = request;
    r.clear_validate_only();
    return r.SerializeAsString();
  }();
  const std::string digest = sha256_hex(bytes);
  // The request a request id was first used with: its SHA-256, or (a row from
  // before the journal kept it) the request itself.
  auto same = [&](const JobRecord& r) {
    return r.request_sha256.empty() ? same_request(r.request, bytes) : r.request_sha256 == digest;
  };
  if (!request.request_id().empty()) {
    if (std::optional<JobRecord> r = journal_.find_by_request(who.user, request.request_id())) {
      if (!same(*r))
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
  if (!storage_ok_)
    throw ServerError(Problem::unavailable,
                      storage_error_ + ": submits wait until it can; retry later");
  if (static_cast<int>(queue_.size()) >= config_.max_queued)
    throw ServerError(Problem::resource_exhausted,
                   "queue: full with " + std::to_string(queue_.size()) +
                       " jobs waiting (the server's --max-queued); retry when some have started");
  check_quotas(who, resolved);
  // What the job would be; nothing queued or recorded. (A request id already
  // used answered above as a submit does: its job, or the refusal.)
  if (request.validate_only()) {
    v1::Job j;
    j.set_label(request.label());
    j.set_scene_name(resolved.scene_name);
    j.set_request_id(request.request_id());
    j.set_owner(who.user);
    j.set_grains(resolved.grains);
    j.set_threads(static_cast<std::uint32_t>(resolved.threads));
    return j;
  }
  // The job's directory first: a job the journal records is one whose files
  // are there, and a refusal records nothing (prepare_job_dir removes what it
  // made; a failed insert or a lost race removes the directory).
  const std::string id = new_job_id();
  prepare_job_dir(id, resolved.scene_json);
  auto unprepare = [&] {
    std::error_code ec;
    fs::remove_all(job_dir(id), ec);
  };
  JobRecord rec;
  v1::Job& j = rec.job;
  j.set_id(id);
  j.set_state(v1::QUEUED);
  j.set_label(request.label());
  j.set_scene_name(resolved.scene_name);
  j.set_request_id(request.request_id());
  j.set_owner(who.user);
  j.set_created(unix_now());
  j.set_grains(resolved.grains);
  j.set_threads(static_cast<std::uint32_t>(resolved.threads));
  rec.request = bytes;  // the scene once: in the request (and the engine's in JOB/scene.json)
  rec.request_sha256 = digest;
  bool inserted = false;
  JobRecord stored;
  try {
    stored = journal_.insert(rec, &inserted);
  } catch (const std::exception& e) {
    unprepare();
    journal_failed(e.what());
    throw ServerError(Problem::unavailable, std::string("the journal cannot be written (") +
                                                      e.what() + "): nothing submitted; retry later");
  }
  if (!inserted) {  // a concurrent submit with the same request id won
    unprepare();
    if (!same(stored))
      throw ServerError(Problem::invalid_argument,
                     "request_id: '" + printable(request.request_id()) + "' was used for job " +
                         stored.job.id() + " with a different request; use a new request id");
    auto it = active_.find(stored.job.id());
    return it != active_.end() ? it->second->job : stored.job;
  }
  const ActivePtr a = make_active(stored, resolved);
  queue_.push_back(j.id());
  v1::JobEvent e;
  *e.mutable_job() = j;
  push_event(*a, e, 0);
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

std::string JobManager::scene_json(const std::string& id, const Identity& who) const {
  get(id, who);  // NOT_FOUND for a job the caller may not see
  return resolved_scene(id);
}

std::string JobManager::resolved_scene(const std::string& id) const {
  if (std::ifstream in(job_dir(id) + "/scene.json"); in) {
    std::ostringstream text;
    text << in.rdbuf();
    if (in.good() || in.eof()) return text.str();
  }
  // Not in its directory: the journal's (a row from before), or its request
  // resolved again (what resolve() made of it then, it makes now).
  std::optional<JobRecord> r = journal_.find(id, true);
  if (!r) throw not_found(id);
  if (!r->scene_json.empty()) return r->scene_json;
  v1::SubmitJobRequest request;
  if (r->request.empty() || !request.ParseFromString(r->request))
    throw ServerError(Problem::failed_precondition,
                      "job " + id + ": its scene was removed with its files");
  return resolve(request, config_).scene_json;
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
    // Every job counts whatever its state: a cancelled or failed one keeps
    // its files (a partial result, a checkpoint) until deleted, and every
    // one its request (its scene) in the journal.
    const std::int64_t kept = journal_.stored_bytes(who.user);
    const std::int64_t mine =
        job.output_bytes_estimate + static_cast<std::int64_t>(2 * job.scene_json.size());
    if (kept + pending_bytes + mine > config_.max_storage_per_user)
      throw ServerError(Problem::resource_exhausted,
                     "storage: your jobs' files and requests (" + std::to_string(kept >> 20) +
                         " MiB, whatever their state), your unfinished jobs' results (" +
                         std::to_string(pending_bytes >> 20) +
                         " MiB estimated) and this job's (" + std::to_string(mine >> 20) +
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
  if (a->run) {  // running: the monitor journals CANCELLED when the run is gone
    a->cancel_requested = true;
    a->run->kill();
    spdlog::info("job {} cancel requested: stopping its engine ({})", id, a->run->where());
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
    std::lock_guard lock(mu_);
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

JobManager::OpenedFile JobManager::open_result(const std::string& id, const std::string& file,
                                               const std::string& frame_fields, bool partial,
                                               const Identity& who, v1::Job* job) const {
  std::string name;
  if (file.empty() || file == "h5") name = "result.h5";
  else if (file == "xdmf") name = "result.xdmf";
  else if (file == "average.xdmf") name = "result.average.xdmf";
  else if (file == "summary") name = "result.summary.h5";
  else
    throw ServerError(Problem::invalid_argument,
                   "file: '" + printable(file) + "' is not one of h5, xdmf, average.xdmf, summary");
  if (!frame_fields.empty() && file != "summary")
    throw ServerError(Problem::invalid_argument,
                      "frame_fields: only with file \"summary\" (per-frame fields are left out of "
                      "a summary; the result file holds them all)");
  if (partial && file != "summary")
    throw ServerError(Problem::invalid_argument,
                      "partial: only with file \"summary\" (a job's other files are whole only "
                      "once it has succeeded)");
  *job = get(id, who);
  const std::string dir = job_dir(id);
  // A job not succeeded, asked for as far as it got: its engine's partial
  // summary, replaced (renamed over) at each checkpoint; the stream opened
  // here keeps reading the one it opened.
  const bool so_far = partial && job->state() != v1::SUCCEEDED;
  if (job->state() != v1::SUCCEEDED && !so_far)
    throw ServerError(Problem::failed_precondition,
                   "id: job " + id + " is " + state_name(job->state()) +
                       "; only a succeeded job has a result (a summary so far: partial)");
  if (job->files_removed() > 0)
    throw ServerError(Problem::failed_precondition,
                   "id: the files of job " + id + " were removed (DeleteJob, or the server's "
                   "--retention-days); the job's record stays");
  if (so_far && !fs::exists(dir + "/" + kPartialSummary))
    throw ServerError(Problem::failed_precondition,
                      "id: job " + id + " is " + state_name(job->state()) +
                          " and has no summary so far (the engine writes one with each "
                          "checkpoint of the flow; none yet)");
  OpenedFile out;
  out.name = so_far ? kPartialSummary : name;
  if (file == "summary") {
    // One at a time per job and per user, a few at once server-wide: a second
    // fetcher of the same job waits, then finds the summary made.
    const std::unique_ptr<SummaryLock> lock = summary_lock(id, who.user);
    if (!frame_fields.empty()) {
      // Made for this fetch: opened, then removed, before another is made.
      out.name = "result.summary-fields.h5";
      if (so_far) {
        // A second name for the partial summary of this moment: the engine may
        // rename a newer one over it, or remove it at the run's end, meanwhile.
        const std::string held = std::string(kPartialSummary) + ".held";
        std::error_code ec;
        fs::remove(dir + "/" + held, ec);
        fs::create_hard_link(dir + "/" + kPartialSummary, dir + "/" + held, ec);
        if (ec)
          throw ServerError(Problem::failed_precondition,
                            "id: job " + id + " ended while its summary so far was asked for; fetch again");
        struct Unlink {
          std::string path;
          ~Unlink() {
            std::error_code ignored;
            fs::remove(path, ignored);
          }
        } unlink{dir + "/" + held};
        make_summary(*job, held, frame_fields, out.name);
      } else {
        make_summary(*job, "result.h5", frame_fields, out.name);
      }
      out.in.open(dir + "/" + out.name, std::ios::binary);
      std::error_code ignored;
      fs::remove(dir + "/" + out.name, ignored);
      if (!out.in) throw ServerError(Problem::internal, "cannot read " + dir + "/" + out.name);
      return out;
    }
    if (!so_far && !fs::exists(dir + "/" + name)) make_summary(*job, "result.h5", "", name);
  }
  out.in.open(dir + "/" + out.name, std::ios::binary);
  if (!out.in && so_far)  // the run ended since: its engine removed the partial summary
    throw ServerError(Problem::failed_precondition,
                      "id: job " + id + " ended while its summary so far was asked for; fetch again");
  if (!out.in && !fs::exists(dir + "/" + out.name))
    throw ServerError(Problem::not_found,
                   "file: job " + id + " has no " + out.name + " (this scene writes none)");
  if (!out.in) throw ServerError(Problem::internal, "cannot read " + dir + "/" + out.name);
  return out;
}

// The lock a named thing (a job, a user) has while anyone holds it.
namespace {
std::shared_ptr<std::mutex> named_lock(std::map<std::string, std::weak_ptr<std::mutex>>& locks,
                                       const std::string& name) {
  for (auto it = locks.begin(); it != locks.end();)  // the ones nobody holds go
    it = it->second.expired() ? locks.erase(it) : std::next(it);
  std::weak_ptr<std::mutex>& slot = locks[name];
  std::shared_ptr<std::mutex> lock = slot.lock();
  if (!lock) slot = lock = std::make_shared<std::mutex>();
  return lock;
}
}  // namespace

class JobManager::SummaryLock {
 public:
  SummaryLock(const JobManager& m, std::shared_ptr<std::mutex> user, std::shared_ptr<std::mutex> job)
      : m_(m), user_(std::move(user)), job_(std::move(job)), held_(*user_, *job_) {
    std::unique_lock lock(m_.locks_mu_);
    m_.summary_cv_.wait(lock, [&] { return m_.summaries_running_ < m_.config_.max_summaries; });
    ++m_.summaries_running_;
  }
  ~SummaryLock() {
    {
      std::lock_guard lock(m_.locks_mu_);
      --m_.summaries_running_;
    }
    m_.summary_cv_.notify_one();
  }

 private:
  const JobManager& m_;
  std::shared_ptr<std::mutex> user_, job_;
  std::scoped_lock<std::mutex, std::mutex> held_;  // both, in a deadlock-free order
};

std::unique_ptr<JobManager::SummaryLock> JobManager::summary_lock(const std::string& job_id,
                                                                  const std::string& user) const {
  std::shared_ptr<std::mutex> u, j;
  {
    std::lock_guard lock(locks_mu_);
    u = named_lock(user_summary_locks_, user);
    j = named_lock(job_summary_locks_, job_id);
  }
  return std::make_unique<SummaryLock>(*this, std::move(u), std::move(j));
}

JobManager::StreamSlot::StreamSlot(const JobManager& m, Stream kind, std::string user)
    : m_(m), kind_(kind), user_(std::move(user)) {}

JobManager::StreamSlot::~StreamSlot() {
  std::lock_guard lock(m_.locks_mu_);
  auto it = m_.streams_.find({user_, static_cast<int>(kind_)});
  if (it != m_.streams_.end() && --it->second <= 0) m_.streams_.erase(it);
}

std::unique_ptr<JobManager::StreamSlot> JobManager::stream_slot(Stream kind, const Identity& who) const {
  const bool fetch = kind == Stream::fetch;
  const int bound = fetch ? config_.max_fetches_per_user : config_.max_watches_per_user;
  std::lock_guard lock(locks_mu_);
  int& open = streams_[{who.user, static_cast<int>(kind)}];
  if (open >= bound) {
    if (open == 0) streams_.erase({who.user, static_cast<int>(kind)});
    throw ServerError(Problem::resource_exhausted,
                      std::string(fetch ? "FetchResult" : "WatchJob") + ": " + std::to_string(open) +
                          " of your " + (fetch ? "fetches" : "watches") +
                          " are open, this server's bound per user (" +
                          (fetch ? "--max-fetches-per-user " : "--max-watches-per-user ") +
                          std::to_string(bound) + "); retry when one has ended");
  }
  ++open;
  return std::make_unique<StreamSlot>(*this, kind, who.user);
}

void JobManager::make_summary(const v1::Job& job, const std::string& source,
                              const std::string& frame_fields, const std::string& name) const {
  const std::string dir = job_dir(job.id());
  if (!fs::exists(dir + "/" + source))
    throw ServerError(Problem::not_found, "file: job " + job.id() + " has no " + source + " to summarise");
  // The summary is the result's: check that the result is still the file the
  // job made before deriving anything from it.
  if (source == "result.h5" && !job.result_sha256().empty()) {
    std::uint64_t bytes = 0;
    const std::string sha = sha256_file(dir + "/result.h5", &bytes);
    if (sha != job.result_sha256())
      throw ServerError(Problem::data_loss,
                     "file: result.h5 of job " + job.id() + " no longer matches its checksum " +
                         job.result_sha256() + " (changed on disk); no summary made from it");
  }
  const std::string log = dir + "/summary.log";
  std::error_code ignored;
  fs::remove(log, ignored);  // this run's words only
  std::vector<std::string> argv{config_.engine, "summary", source, "-o", name};
  if (!frame_fields.empty()) argv.insert(argv.end(), {"--frame-fields", frame_fields});
  const RunEnd s = run_to_end(argv, dir, log);
  // Exit 2: the result lacks a field asked for (the engine's message names it).
  if (s.exited(2) && !frame_fields.empty()) {
    std::string why = tail_lines(log, 1);
    for (const char* head : {"error: ", "frame_fields: "})
      if (why.starts_with(head)) why.erase(0, std::string_view(head).size());
    while (!why.empty() && (why.back() == '\n' || why.back() == '\r')) why.pop_back();
    throw ServerError(Problem::invalid_argument,
                      "frame_fields: job " + job.id() + ": " + printable(why, 1024));
  }
  if (!s.exited(0)) {
    spdlog::error("job {}: granflow-engine summary ended with {}", job.id(), s.describe());
    throw ServerError(Problem::internal, "file: the summary of job " + job.id() +
                                                   " could not be made (" + s.describe() +
                                                   "): " + tail_lines(log, 3));
  }
  spdlog::info("job {}: summary {} made ({} bytes)", job.id(), name, fs::file_size(dir + "/" + name));
}

}  // namespace granflow::server
