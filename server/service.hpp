// granflow.v1.Granflow over gRPC (synchronous API): each call is identified
// (Accounts: UNAUTHENTICATED, PERMISSION_DENIED), hands over to the JobManager
// and turns its ServerError (errors.hpp) into the status: the one place where
// the server's problems become gRPC status codes. SuggestTimeStep runs nothing and
// touches no job, but is identified all the same: only accounts use a server.
#pragma once

#include <map>
#include <mutex>

#include "granflow/v1/service.grpc.pb.h"
#include "auth.hpp"
#include "job_manager.hpp"

namespace granflow::server {

// The gRPC status code of a Problem.
grpc::StatusCode status_code(Problem p);

// A status whose message is at most kMaxStatusBytes: a message travels in the
// response's trailing metadata, which clients bound (8 KiB by default), so a
// longer one would reach them as "metadata size exceeds limit" instead.
inline constexpr std::size_t kMaxStatusBytes = 2048;
grpc::Status bounded_status(grpc::StatusCode code, const std::string& message);

// WatchJob and FetchResult on gRPC's callback API (a reactor per stream: no
// thread blocked per watcher or per slow reader); the other methods synchronous.
class GranflowService final
    : public v1::Granflow::WithCallbackMethod_WatchJob<
          v1::Granflow::WithCallbackMethod_FetchResult<v1::Granflow::Service>> {
 public:
  GranflowService(JobManager& jobs, const Accounts& accounts) : jobs_(jobs), accounts_(accounts) {}

  // A stream that a revoked credential must end: each WatchJob and
  // FetchResult reactor registers itself while it is open.
  class Revocable {
   public:
    virtual ~Revocable() = default;
    // Ends the stream with UNAUTHENTICATED (at its next chance: a write in
    // flight completes first). Called with the registry's lock held.
    virtual void revoke() = 0;
  };
  void open_stream(Revocable* stream, const Identity& who);
  void close_stream(Revocable* stream);
  // After the accounts were reloaded (SIGHUP): ends every open stream whose
  // credential no longer names its account. Returns how many.
  int revoke_stale_streams();

  grpc::Status SubmitJob(grpc::ServerContext*, const v1::SubmitJobRequest*, v1::Job*) override;
  grpc::Status GetJob(grpc::ServerContext*, const v1::GetJobRequest*, v1::Job*) override;
  grpc::Status ListJobs(grpc::ServerContext*, const v1::ListJobsRequest*,
                        v1::ListJobsResponse*) override;
  grpc::Status CancelJob(grpc::ServerContext*, const v1::CancelJobRequest*, v1::Job*) override;
  grpc::Status DeleteJob(grpc::ServerContext*, const v1::DeleteJobRequest*, v1::Job*) override;
  grpc::ServerWriteReactor<v1::JobEvent>* WatchJob(grpc::CallbackServerContext*,
                                                   const v1::WatchJobRequest*) override;
  grpc::ServerWriteReactor<v1::ResultChunk>* FetchResult(grpc::CallbackServerContext*,
                                                        const v1::FetchResultRequest*) override;
  grpc::Status SuggestTimeStep(grpc::ServerContext*, const v1::SuggestTimeStepRequest*,
                               v1::SuggestTimeStepResponse*) override;

 private:
  JobManager& jobs_;
  const Accounts& accounts_;  // who each call is (auth.hpp)
  // Recursive: a stream revoked may finish, and gRPC may end it (close_stream)
  // on the same thread.
  std::recursive_mutex streams_mu_;
  std::map<Revocable*, Identity> streams_;
};

}  // namespace granflow::server
