// The job manager's storage (job_manager.hpp): each job's folder made before
// its journal row, the stored bytes the quota counts, the journal's and the
// folders' faults and their retries, deleting a job's files, the retention
// of finished ones, the settled-bed cache's bound.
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

void JobManager::storage_failed(const std::string& what, const std::string& why) {
  const std::string error = what + " cannot be written (" + why + ")";
  if (storage_ok_) {
    spdlog::error("{}: NOT_SERVING, no submits and no new runs until it can; reads are served",
                  error);
    if (on_health_) on_health_(false);
    // Failing again soon after it recovered (a disk that takes the probe but
    // not a run): each time the probes wait twice as long, up to 5 minutes.
    const double now = unix_now();
    storage_backoff_ = now - storage_ok_since_ < kStorageSettle
                           ? std::min(kStorageBackoffMax, 2.0 * storage_backoff_)
                           : kJournalProbeInterval;
    last_journal_probe_ = now;
  }
  storage_error_ = error;
  storage_ok_ = false;
}

namespace {
// Creates and removes a file in `dir`: throws what stops a job being written there.
void probe_directory(const std::string& dir) {
  const std::string path = dir + "/.write-probe";
  {
    std::ofstream out(path, std::ios::trunc);
    out << "granflow\n";
    if (!out.flush())
      throw std::runtime_error("cannot write " + path + ": " + std::strerror(errno));
  }
  std::error_code ec;
  fs::remove(path, ec);
}
}  // namespace

void JobManager::storage_retry() {
  const double now = unix_now();
  if (storage_ok_ || now - last_journal_probe_ < storage_backoff_) return;
  last_journal_probe_ = now;
  try {
    journal_.probe();
  } catch (const std::exception& e) {
    storage_error_ = "the journal cannot be written (" + std::string(e.what()) + ")";
    return;
  }
  try {
    probe_directory(config_.jobs_dir);
  } catch (const std::exception& e) {
    storage_error_ = "the jobs directory cannot be written (" + std::string(e.what()) + ")";
    return;
  }
  try {
    for (auto it = pending_.begin(); it != pending_.end();) {
      journal_.transition(it->second, it->second.error());
      it = pending_.erase(it);
    }
  } catch (const std::exception& e) {
    storage_error_ = "the journal cannot be written (" + std::string(e.what()) + ")";
    return;
  }
  storage_ok_ = true;
  storage_ok_since_ = now;
  spdlog::info("the journal and the jobs directory take writes again: SERVING");
  if (on_health_ && accepting_) on_health_(true);
  sched_cv_.notify_all();
}

void JobManager::record_stored_bytes(const std::string& id) {
  std::uint64_t bytes = 0;
  std::error_code ec;
  for (auto it = fs::recursive_directory_iterator(job_dir(id), ec);
       !ec && it != fs::recursive_directory_iterator(); it.increment(ec))
    if (it->is_regular_file(ec)) bytes += it->file_size(ec);
  try {
    journal_.set_stored_bytes(id, static_cast<std::int64_t>(bytes));
  } catch (const std::exception& e) {
    journal_failed(e.what());  // the quota then counts its result bytes alone
  }
}

void JobManager::prepare_job_dir(const std::string& id, const std::string& scene_json) {
  const std::string dir = job_dir(id);
  try {
    fs::create_directories(dir);
    std::ofstream out(dir + "/scene.json", std::ios::trunc);
    out << scene_json;
    if (!out.flush())
      throw std::runtime_error("cannot write " + dir + "/scene.json: " + std::strerror(errno));
  } catch (const std::exception& e) {
    std::error_code ec;
    fs::remove_all(dir, ec);
    storage_failed("the jobs directory", e.what());
    throw ServerError(Problem::unavailable, storage_error_ + ": nothing submitted; retry later");
  }
}

void JobManager::prune_beds() const {
  if (config_.bed_cache_bytes <= 0) return;
  struct Bed {
    fs::path path;
    std::uintmax_t bytes;
    fs::file_time_type used;  // the engine touches a bed it reuses
  };
  std::vector<Bed> beds;
  std::uintmax_t total = 0;
  std::error_code ec;
  for (auto it = fs::directory_iterator(config_.bed_cache, ec);
       !ec && it != fs::directory_iterator(); it.increment(ec)) {
    if (it->path().extension() != ".bed") continue;
    Bed b{it->path(), it->file_size(ec), it->last_write_time(ec)};
    if (ec) continue;
    total += b.bytes;
    beds.push_back(std::move(b));
  }
  std::sort(beds.begin(), beds.end(), [](const Bed& x, const Bed& y) { return x.used < y.used; });
  for (const Bed& b : beds) {
    if (total <= static_cast<std::uintmax_t>(config_.bed_cache_bytes)) break;
    // A run reading it keeps its open file; one about to start settles again.
    if (fs::remove(b.path, ec)) {
      total -= b.bytes;
      spdlog::info("bed cache: removed {} ({} bytes; the cache is kept under {} bytes)",
                   b.path.filename().string(), b.bytes, config_.bed_cache_bytes);
    }
  }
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
    throw ServerError(Problem::internal,
                      "cannot remove the files of job " + id + ": " + ec.message());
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

}  // namespace granflow::server
