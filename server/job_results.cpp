// The job manager's results (job_manager.hpp): opening a job's files for a
// download, the summaries made on demand (one at a time per job, a bounded
// number at once), the slots that bound each user's streams.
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
          throw ServerError(
              Problem::failed_precondition,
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
    throw ServerError(
        Problem::failed_precondition,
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
  SummaryLock(const JobManager& m, std::shared_ptr<std::mutex> user,
              std::shared_ptr<std::mutex> job)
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

std::unique_ptr<JobManager::StreamSlot> JobManager::stream_slot(Stream kind,
                                                                const Identity& who) const {
  const bool fetch = kind == Stream::fetch;
  const int bound = fetch ? config_.max_fetches_per_user : config_.max_watches_per_user;
  std::lock_guard lock(locks_mu_);
  int& open = streams_[{who.user, static_cast<int>(kind)}];
  if (open >= bound) {
    if (open == 0) streams_.erase({who.user, static_cast<int>(kind)});
    throw ServerError(Problem::resource_exhausted,
                      std::string(fetch ? "FetchResult" : "WatchJob") + ": " +
                          std::to_string(open) + " of your " + (fetch ? "fetches" : "watches") +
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
    throw ServerError(Problem::not_found,
                      "file: job " + job.id() + " has no " + source + " to summarise");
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
  spdlog::info("job {}: summary {} made ({} bytes)", job.id(), name,
               fs::file_size(dir + "/" + name));
}

}  // namespace granflow::server
