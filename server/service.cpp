#include "service.hpp"

#include <google/protobuf/util/json_util.h>
#include <spdlog/spdlog.h>

#include <fstream>
#include <mutex>
#include <thread>
#include <vector>

#include "resolve.hpp"
#include "granflow/scenefile.hpp"
#include "granflow/util/sha256.hpp"
#include "text.hpp"

namespace granflow::server {
namespace {

// Result chunks: 1 MiB of data per message, under gRPC's 4 MiB limit.
constexpr std::size_t kChunkBytes = 1u << 20;

}  // namespace

grpc::Status bounded_status(grpc::StatusCode code, const std::string& message) {
  if (message.size() <= kMaxStatusBytes) return {code, message};
  // Cut where no UTF-8 sequence is split; the field comes first in every message.
  std::size_t cut = kMaxStatusBytes - 64;
  while (cut > 0 && (static_cast<unsigned char>(message[cut]) & 0xC0) == 0x80) --cut;
  return {code,
          message.substr(0, cut) + " ... (" + std::to_string(message.size()) + " bytes in all)"};
}

grpc::StatusCode status_code(Problem p) {
  switch (p) {
    case Problem::invalid_argument: return grpc::StatusCode::INVALID_ARGUMENT;
    case Problem::not_found: return grpc::StatusCode::NOT_FOUND;
    case Problem::failed_precondition: return grpc::StatusCode::FAILED_PRECONDITION;
    case Problem::resource_exhausted: return grpc::StatusCode::RESOURCE_EXHAUSTED;
    case Problem::unavailable: return grpc::StatusCode::UNAVAILABLE;
    case Problem::unauthenticated: return grpc::StatusCode::UNAUTHENTICATED;
    case Problem::permission_denied: return grpc::StatusCode::PERMISSION_DENIED;
    case Problem::data_loss: return grpc::StatusCode::DATA_LOSS;
    case Problem::cancelled: return grpc::StatusCode::CANCELLED;
    case Problem::internal: return grpc::StatusCode::INTERNAL;
  }
  return grpc::StatusCode::UNKNOWN;
}

namespace {

// Runs `body`, mapping a ServerError to its status and anything else to INTERNAL.
template <class F>
grpc::Status guarded(const char* method, F&& body) {
  try {
    body();
    return grpc::Status::OK;
  } catch (const ServerError& e) {
    return bounded_status(status_code(e.kind()), e.what());
  } catch (const std::exception& e) {
    spdlog::error("{}: {}", method, printable(e.what(), 400));
    return bounded_status(grpc::StatusCode::INTERNAL, std::string(method) + ": " + e.what());
  }
}

// A job id as the API takes it: not empty, and no longer than an id can be (a
// longer one is not looked up, nor echoed back whole).
void check_id(const std::string& id) {
  if (id.empty()) throw ServerError(Problem::invalid_argument, "id: is empty");
  if (id.size() > kMaxJobIdBytes)
    throw ServerError(Problem::invalid_argument,
                   "id: " + std::to_string(id.size()) + " bytes ('" + printable(id) +
                       "'); a job id is at most " + std::to_string(kMaxJobIdBytes));
}

}  // namespace

grpc::Status GranflowService::SubmitJob(grpc::ServerContext* ctx, const v1::SubmitJobRequest* req,
                                        v1::Job* out) {
  return guarded("SubmitJob",
                 [&] {
                   *out = jobs_.submit(*req, accounts_.identify(*ctx),
                                       [ctx] { return ctx->IsCancelled(); });
                 });
}

grpc::Status GranflowService::GetJob(grpc::ServerContext* ctx, const v1::GetJobRequest* req,
                                     v1::Job* out) {
  return guarded("GetJob", [&] {
    const Identity who = accounts_.identify(*ctx);
    check_id(req->id());
    *out = jobs_.get(req->id(), who);
    if (req->with_scene()) {
      google::protobuf::util::JsonParseOptions lenient;
      lenient.ignore_unknown_fields = true;  // a job journaled under an older schema
      const google::protobuf::util::Status parsed = google::protobuf::util::JsonStringToMessage(
          jobs_.scene_json(req->id(), who), out->mutable_scene(), lenient);
      if (!parsed.ok())
        throw ServerError(Problem::internal, "job " + req->id() +
                                                 ": its stored scene does not parse: " +
                                                 std::string(parsed.message()));
      granflow::fill_defaults(*out->mutable_scene());  // every number as the engine runs it
    }
  });
}

grpc::Status GranflowService::ListJobs(grpc::ServerContext* ctx, const v1::ListJobsRequest* req,
                                       v1::ListJobsResponse* out) {
  return guarded("ListJobs", [&] { *out = jobs_.list(*req, accounts_.identify(*ctx)); });
}

grpc::Status GranflowService::CancelJob(grpc::ServerContext* ctx, const v1::CancelJobRequest* req,
                                        v1::Job* out) {
  return guarded("CancelJob", [&] {
    const Identity who = accounts_.identify(*ctx);
    check_id(req->id());
    *out = jobs_.cancel(req->id(), who);
  });
}

grpc::Status GranflowService::DeleteJob(grpc::ServerContext* ctx, const v1::DeleteJobRequest* req,
                                        v1::Job* out) {
  return guarded("DeleteJob", [&] {
    const Identity who = accounts_.identify(*ctx);
    check_id(req->id());
    *out = jobs_.remove_files(req->id(), who);
  });
}

namespace {

grpc::Status revoked_status() {
  return {grpc::StatusCode::UNAUTHENTICATED,
          "the credential of this stream was revoked (the server reloaded its accounts): "
          "the stream is closed"};
}

// One watcher's stream (gRPC's callback API): the job's events written one at
// a time as they come, from the Watch cursor, with no thread held while it
// waits. Its reactions and the notifier's wake may come on different threads;
// a mutex orders them, and no gRPC call is made while it is held.
class WatchReactor final : public grpc::ServerWriteReactor<v1::JobEvent>,
                           public GranflowService::Revocable {
 public:
  WatchReactor(GranflowService& service, JobManager& jobs, const Accounts& accounts,
               grpc::CallbackServerContext* ctx, const v1::WatchJobRequest& req)
      : service_(service) {
    try {
      const Identity who = accounts.identify(*ctx);
      check_id(req.id());
      slot_ = jobs.stream_slot(JobManager::Stream::watch, who);
      watch_ = jobs.open_watch(req.id(), who, req.from_sequence(), [this] { pump(); });
      service_.open_stream(this, who);
      registered_ = true;
    } catch (const ServerError& e) {
      Finish(bounded_status(status_code(e.kind()), e.what()));
      return;
    } catch (const std::exception& e) {
      Finish({grpc::StatusCode::INTERNAL, std::string("WatchJob: ") + e.what()});
      return;
    }
    pump();
  }

  void OnWriteDone(bool ok) override {
    {
      std::lock_guard lock(mu_);
      writing_ = false;
      if (!ok) {  // the client has gone
        if (finished_) return;
        finished_ = true;
      }
    }
    if (!ok) return Finish({grpc::StatusCode::CANCELLED, "the watcher has gone"});
    pump();
  }

  void OnCancel() override {
    {
      std::lock_guard lock(mu_);
      if (finished_ || writing_) {
        cancelled_ = true;  // OnWriteDone(false) will follow a write in flight
        return;
      }
      finished_ = true;
    }
    Finish({grpc::StatusCode::CANCELLED, "the watcher cancelled"});
  }

  void OnDone() override {
    if (registered_) service_.close_stream(this);
    if (watch_) watch_->close();
    delete this;
  }

  void revoke() override {
    {
      std::lock_guard lock(mu_);
      if (finished_) return;
      revoked_ = true;
      if (writing_) return;  // OnWriteDone finishes it
      finished_ = true;
    }
    Finish(revoked_status());
  }

 private:
  // Writes the next event, or finishes, or waits to be woken.
  void pump() {
    grpc::Status finish;
    {
      std::lock_guard lock(mu_);
      if (writing_ || finished_) return;
      if (revoked_) {
        finished_ = true;
        finish = revoked_status();
      } else if (cancelled_) {
        finished_ = true;
        finish = {grpc::StatusCode::CANCELLED, "the watcher cancelled"};
      } else {
        switch (watch_->next(&event_)) {
          case JobManager::Watch::Next::event:
            writing_ = true;
            break;
          case JobManager::Watch::Next::wait:
            return;
          case JobManager::Watch::Next::end:
            finished_ = true;
            finish = grpc::Status::OK;
            break;
          case JobManager::Watch::Next::unavailable:
            finished_ = true;
            finish = {grpc::StatusCode::UNAVAILABLE,
                      "the server is shutting down; watch again (from_sequence resumes)"};
            break;
        }
      }
    }
    if (finished_) return Finish(finish);
    StartWrite(&event_);
  }

  GranflowService& service_;
  bool registered_ = false;  // with the service, for revocation
  std::unique_ptr<JobManager::StreamSlot> slot_;  // counted against --max-watches-per-user
  std::shared_ptr<JobManager::Watch> watch_;
  std::mutex mu_;
  v1::JobEvent event_;  // the one write in flight
  bool writing_ = false;
  bool finished_ = false;
  bool cancelled_ = false;
  bool revoked_ = false;
};

}  // namespace

grpc::ServerWriteReactor<v1::JobEvent>* GranflowService::WatchJob(grpc::CallbackServerContext* ctx,
                                                                const v1::WatchJobRequest* req) {
  return new WatchReactor(*this, jobs_, accounts_, ctx, *req);
}

namespace {

// One fetch's stream (gRPC's callback API): the file opened on a thread of its
// own (opening may make a summary, seconds of an engine's work: no callback
// thread waits for it), then sent one chunk at a time, the next read when the
// last write is done, so that a reader who stops reading holds no thread and
// at most one chunk of memory. A mutex orders the reactions, the opening
// thread's end and a cancel; no gRPC call is made while it is held.
class FetchReactor final : public grpc::ServerWriteReactor<v1::ResultChunk>,
                           public GranflowService::Revocable {
 public:
  FetchReactor(GranflowService& service, JobManager& jobs, const Accounts& accounts,
               grpc::CallbackServerContext* ctx, const v1::FetchResultRequest& req)
      : service_(service), req_(req) {
    try {
      who_ = accounts.identify(*ctx);
      check_id(req_.id());
      frame_fields_ = field_list("frame_fields", req_.frame_fields());
      slot_ = jobs.stream_slot(JobManager::Stream::fetch, who_);
      service_.open_stream(this, who_);
      registered_ = true;
    } catch (const ServerError& e) {
      Finish(bounded_status(status_code(e.kind()), e.what()));
      return;
    } catch (const std::exception& e) {
      Finish({grpc::StatusCode::INTERNAL, std::string("FetchResult: ") + e.what()});
      return;
    }
    opening_ = true;
    std::thread([this, &jobs] { open(jobs); }).detach();
  }

  void OnWriteDone(bool ok) override {
    {
      std::lock_guard lock(mu_);
      writing_ = false;
      if (!ok) {
        if (finished_) return;
        finished_ = true;
      }
    }
    if (!ok) return Finish({grpc::StatusCode::CANCELLED, "the fetcher has gone"});
    pump();
  }

  void OnCancel() override {
    {
      std::lock_guard lock(mu_);
      cancelled_ = true;  // the opening thread or a write in flight finishes
      if (finished_ || writing_ || opening_) return;
      finished_ = true;
    }
    Finish({grpc::StatusCode::CANCELLED, "the fetcher cancelled"});
  }

  void OnDone() override {
    if (registered_) service_.close_stream(this);
    delete this;
  }

  void revoke() override {
    {
      std::lock_guard lock(mu_);
      if (finished_) return;
      revoked_ = true;
      if (writing_ || opening_) return;  // OnWriteDone, or the opening's end, finishes it
      finished_ = true;
    }
    Finish(revoked_status());
  }

 private:
  void open(JobManager& jobs) {
    grpc::Status failed;
    try {
      opened_ =
          jobs.open_result(req_.id(), req_.file(), frame_fields_, req_.partial(), who_, &job_);
      opened_.in.seekg(0, std::ios::end);
      total_ = static_cast<std::uint64_t>(opened_.in.tellg());
      opened_.in.seekg(0);
      if (!opened_.in) throw ServerError(Problem::internal, "cannot read " + opened_.name);
    } catch (const ServerError& e) {
      failed = bounded_status(status_code(e.kind()), e.what());
    } catch (const std::exception& e) {
      spdlog::error("FetchResult: {}", e.what());
      failed = {grpc::StatusCode::INTERNAL, std::string("FetchResult: ") + e.what()};
    }
    {
      std::lock_guard lock(mu_);
      opening_ = false;
      if (!failed.ok()) finished_ = true;
    }
    if (!failed.ok()) return Finish(failed);
    pump();
  }

  // The next chunk written, or the end.
  void pump() {
    grpc::Status finish;
    bool end = false;
    {
      std::lock_guard lock(mu_);
      if (writing_ || finished_ || opening_) return;
      try {
        if (revoked_) throw ServerError(Problem::unauthenticated, revoked_status().error_message());
        if (cancelled_) throw ServerError(Problem::cancelled, "the fetcher cancelled");
        if (sent_last_) {
          end = true;
        } else {
          next_chunk();
          writing_ = true;
        }
      } catch (const ServerError& e) {
        finish = bounded_status(status_code(e.kind()), e.what());
        end = true;
      } catch (const std::exception& e) {
        finish = {grpc::StatusCode::INTERNAL, std::string("FetchResult: ") + e.what()};
        end = true;
      }
      if (end) finished_ = true;
    }
    if (end) return Finish(finish);
    StartWrite(&chunk_);
  }

  // Reads the next chunk into chunk_ (with mu_ held); the last carries the
  // file's SHA-256, checked against the job's for its result.
  void next_chunk() {
    buf_.resize(kChunkBytes);
    opened_.in.read(buf_.data(), static_cast<std::streamsize>(buf_.size()));
    const auto n = static_cast<std::size_t>(opened_.in.gcount());
    if (n == 0 && offset_ < total_)
      throw ServerError(Problem::data_loss, opened_.name + " shrank while being sent");
    hash_.update(buf_.data(), n);
    chunk_.Clear();
    chunk_.set_data(buf_.data(), n);
    chunk_.set_offset(offset_);
    chunk_.set_total_bytes(total_);
    offset_ += n;
    if (offset_ >= total_) {
      chunk_.set_last(true);
      chunk_.set_sha256(hash_.hex());
      sent_last_ = true;
      // The stored checksum guards against a file changed on disk since.
      if ((req_.file().empty() || req_.file() == "h5") && !job_.result_sha256().empty() &&
          chunk_.sha256() != job_.result_sha256())
        throw ServerError(Problem::data_loss,
                          "result.h5 of job " + job_.id() + " no longer matches its checksum " +
                              job_.result_sha256() + " (changed on disk)");
    }
  }

  GranflowService& service_;
  bool registered_ = false;  // with the service, for revocation
  const v1::FetchResultRequest req_;
  Identity who_;
  std::string frame_fields_;
  std::unique_ptr<JobManager::StreamSlot> slot_;  // counted against --max-fetches-per-user
  JobManager::OpenedFile opened_;
  v1::Job job_;
  std::uint64_t total_ = 0, offset_ = 0;
  Sha256 hash_;
  std::vector<char> buf_;
  v1::ResultChunk chunk_;  // the one write in flight
  std::mutex mu_;
  bool opening_ = false, writing_ = false, finished_ = false, cancelled_ = false,
       sent_last_ = false;
  bool revoked_ = false;
};

}  // namespace

grpc::ServerWriteReactor<v1::ResultChunk>* GranflowService::FetchResult(
    grpc::CallbackServerContext* ctx, const v1::FetchResultRequest* req) {
  return new FetchReactor(*this, jobs_, accounts_, ctx, *req);
}

void GranflowService::open_stream(Revocable* stream, const Identity& who) {
  std::lock_guard lock(streams_mu_);
  streams_[stream] = who;
}

void GranflowService::close_stream(Revocable* stream) {
  std::lock_guard lock(streams_mu_);
  streams_.erase(stream);
}

int GranflowService::revoke_stale_streams() {
  std::lock_guard lock(streams_mu_);
  std::vector<Revocable*> stale;
  for (const auto& [stream, who] : streams_)
    if (!accounts_.still_valid(who)) stale.push_back(stream);
  for (Revocable* stream : stale)
    if (streams_.count(stream)) stream->revoke();  // may end it, and close_stream run, here
  return static_cast<int>(stale.size());
}

grpc::Status GranflowService::SuggestTimeStep(grpc::ServerContext* ctx,
                                              const v1::SuggestTimeStepRequest* req,
                                              v1::SuggestTimeStepResponse* out) {
  return guarded("SuggestTimeStep", [&] {
    accounts_.identify(*ctx);
    *out = suggest(*req);
  });
}

}  // namespace granflow::server
