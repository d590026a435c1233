// The job manager's watchers (job_manager.hpp, Watch): each one a cursor in
// its job's event log, woken by one notifier thread when an event comes, so
// that a watcher holds no thread while it waits (the WatchJob reactor,
// service.cpp, writes its events from gRPC's callback threads).
#include <spdlog/spdlog.h>

#include <filesystem>

#include "jobs_internal.hpp"

namespace granflow::server {

std::shared_ptr<JobManager::Watch> JobManager::open_watch(const std::string& id,
                                                          const Identity& who,
                                                          std::uint64_t from_sequence,
                                                          std::function<void()> wake) {
  {
    std::lock_guard lock(mu_);
    if (auto it = active_.find(id); it != active_.end()) {
      const ActivePtr& a = it->second;
      if (!visible(a->job, who)) throw not_found(id);
      const EventLog& log = *a->events;
      // The state as of the last event; the stream goes on from the next
      // one. A watcher that resumes from an event still kept skips the state.
      v1::JobEvent first;
      first.set_sequence(log.next() - 1);
      *first.mutable_job() = a->job;
      const bool resume =
          from_sequence > 0 && from_sequence >= log.first_kept() && from_sequence <= log.next();
      return std::make_shared<JobWatch>(*this, a, first, resume ? from_sequence : log.next(),
                                        std::move(wake), !resume);
    }
    if (auto it = pending_.find(id); it != pending_.end()) {
      if (!visible(it->second, who)) throw not_found(id);
      v1::JobEvent first;
      *first.mutable_job() = it->second;
      return std::make_shared<JobWatch>(*this, first);
    }
  }
  std::optional<JobRecord> r = journal_.find(id);
  if (!r || !visible(r->job, who)) throw not_found(id);
  // Unfinished in the journal but not held: a server starting (before start()
  // has taken the journal's jobs up) or stopping. Its events are not ours to
  // send yet, and "the end" would be a lie: the watcher is to come back.
  if (!is_terminal(r->job.state()))
    throw ServerError(Problem::unavailable, "job " + id + " is " + state_name(r->job.state()) +
                                                " and the server is starting or stopping; watch "
                                                "again (from_sequence resumes)");
  v1::JobEvent first;
  *first.mutable_job() = r->job;
  if (from_sequence == 0) return std::make_shared<JobWatch>(*this, first);
  // A watcher coming back after the job finished (it was away while the
  // server restarted, say): the events it missed from the job's log on disk,
  // the last of them its final state, as a running job's watcher gets them.
  auto a = std::make_shared<Active>();
  a->job = r->job;
  a->events = finished_events(id);
  const EventLog& log = *a->events;
  first.set_sequence(log.next() - 1);
  const bool resume = from_sequence >= log.first_kept() && from_sequence <= log.next();
  return std::make_shared<JobWatch>(*this, a, first, resume ? from_sequence : log.next(),
                                    std::function<void()>(), !resume);
}

std::shared_ptr<EventLog> JobManager::finished_events(const std::string& id) const {
  const std::string path = job_dir(id) + "/events.bin";
  std::error_code ec;
  const std::uintmax_t bytes = std::filesystem::file_size(path, ec);
  std::lock_guard lock(mu_);
  for (auto it = finished_logs_.begin(); it != finished_logs_.end(); ++it)
    if (it->id == id && it->bytes == bytes) {
      finished_logs_.splice(finished_logs_.begin(), finished_logs_, it);  // most recent first
      return it->log;
    }
  // Loaded once (a bounded file: EventLog keeps it within kCompactBytes) and
  // shared by every watcher of the job coming back; the last few are kept.
  auto log = std::make_shared<EventLog>(path, /*read_only=*/true);
  finished_logs_.push_front({id, ec ? 0 : bytes, log});
  while (finished_logs_.size() > kFinishedLogsKept) finished_logs_.pop_back();
  return log;
}

JobManager::Watch::Next JobManager::JobWatch::next(v1::JobEvent* event) {
  std::lock_guard lock(m_.mu_);
  if (have_first_) {
    have_first_ = false;
    *event = first_;
    return Next::event;
  }
  if (!a_) return Next::end;  // a finished job: its state was all
  const EventLog& log = *a_->events;
  if (next_ < log.next()) {
    if (const v1::JobEvent* e = log.find(next_)) {
      *event = *e;
      ++next_;
      return Next::event;
    }
    // Fell behind what is kept: resynchronise with the state.
    event->Clear();
    event->set_sequence(log.next() - 1);
    *event->mutable_job() = a_->job;
    next_ = log.next();
    return Next::event;
  }
  if (is_terminal(a_->job.state())) return Next::end;
  if (m_.stopping_) return Next::unavailable;
  a_->waiting.push_back(shared_from_this());
  return Next::wait;
}

void JobManager::JobWatch::close() {
  std::lock_guard lock(wake_mu_);
  closed_ = true;
  wake_ = nullptr;
}

void JobManager::JobWatch::wake() {
  std::lock_guard lock(wake_mu_);
  if (!closed_ && wake_) wake_();
}

void JobManager::wake_watchers(Active& a) {
  if (a.waiting.empty()) return;
  for (auto& w : a.waiting) to_wake_.push_back(std::move(w));
  a.waiting.clear();
  notify_cv_.notify_one();
}

void JobManager::notifier_loop() {
  std::unique_lock lock(mu_);
  for (;;) {
    notify_cv_.wait(lock, [&] { return notifier_stop_ || !to_wake_.empty(); });
    if (to_wake_.empty() && notifier_stop_) return;
    std::vector<std::shared_ptr<JobWatch>> batch;
    batch.swap(to_wake_);
    lock.unlock();
    for (const auto& w : batch) w->wake();
    lock.lock();
  }
}

}  // namespace granflow::server
