// The job manager's API (job_manager.hpp): submit, get, list, cancel; and
// what its files share (jobs_internal.hpp).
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

bool visible(const v1::Job& job, const Identity& who) {
  return who.admin || job.owner() == who.user;
}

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
    throw ServerError(Problem::unavailable,
                      "the server is shutting down; submit elsewhere or later");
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
                          "request_id: '" + printable(request.request_id()) +
                              "' was used for job " + r->job.id() +
                              " with a different request; use a new request id");
      return get(r->job.id(), who);
    }
  }
  const ResolvedJob resolved = resolve(request, config_);
  // The caller gave up (its deadline passed, it cancelled) while the scene was
  // checked: nothing is queued for an answer nobody reads.
  if (abandoned && abandoned())
    throw ServerError(
        Problem::cancelled,
        "the call ended (deadline or cancel) before the job was queued; nothing submitted");

  std::lock_guard lock(mu_);
  if (!accepting_)
    throw ServerError(Problem::unavailable,
                      "the server is shutting down; submit elsewhere or later");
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
    j.set_ranks(static_cast<std::uint32_t>(resolved.ranks));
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
  j.set_ranks(static_cast<std::uint32_t>(resolved.ranks));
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
  spdlog::info("job {} queued: scene '{}', {} grains, {} threads{}{}{}", j.id(),
               printable(j.scene_name(), 200), j.grains(), j.threads(),
               j.ranks() > 1 ? " x " + std::to_string(j.ranks()) + " ranks" : std::string(),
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
    throw ServerError(Problem::resource_exhausted, "queue: " + std::to_string(queued) +
                                                       " of your jobs are waiting, this server's "
                                                       "quota per user (--max-queued-per-user " +
                                                       std::to_string(config_.max_queued_per_user) +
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

v1::ListJobsResponse JobManager::list(const v1::ListJobsRequest& request,
                                      const Identity& who) const {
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
  if (static_cast<int>(rows.size()) > size)
    out.set_next_page_token(std::to_string(rows[size - 1].seq));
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

}  // namespace granflow::server
