// The client's connection to the server: the channel (TLS or plaintext, the
// token on every call, keepalive), unary calls with the --timeout deadline,
// the verified download of a result file, and the failures that end the
// program with an exit code (status.hpp).
#pragma once

#include <grpcpp/grpcpp.h>

#include <chrono>
#include <filesystem>
#include <memory>
#include <stdexcept>
#include <string>

#include "args.hpp"
#include "granflow/v1/service.grpc.pb.h"
#include "study.hpp"

namespace granflow::client {

// A failure that ends the program with `code` after printing its message.
class Failure : public std::runtime_error {
 public:
  Failure(int code, const std::string& message) : std::runtime_error(message), code_(code) {}
  int code() const { return code_; }

 private:
  int code_;
};

// A call that returned a status other than OK.
class RpcFailure : public std::runtime_error {
 public:
  explicit RpcFailure(grpc::Status status)
      : std::runtime_error(status.error_message()), status_(std::move(status)) {}
  const grpc::Status& status() const { return status_; }

 private:
  grpc::Status status_;
};

class Connection {
 public:
  explicit Connection(const GlobalOptions& options);

  v1::Granflow::Stub& stub() { return *stub_; }
  const std::shared_ptr<grpc::Channel>& channel() const { return channel_; }
  std::chrono::milliseconds timeout() const { return timeout_; }

  // Every call carries the token, when there is one.
  void prepare(grpc::ClientContext& context) const {
    if (!token_.empty()) context.AddMetadata("authorization", "Bearer " + token_);
  }

  // A unary call with the deadline --timeout; throws RpcFailure unless OK.
  template <typename Request, typename Response>
  Response call(grpc::Status (v1::Granflow::Stub::*method)(grpc::ClientContext*, const Request&,
                                                           Response*),
                const Request& request) {
    grpc::ClientContext context;
    context.set_deadline(std::chrono::system_clock::now() + timeout_);
    prepare(context);
    Response response;
    grpc::Status status = (stub_.get()->*method)(&context, request, &response);
    if (status.error_code() == grpc::StatusCode::DEADLINE_EXCEEDED) {
      status = grpc::Status(status.error_code(), status.error_message() + " (no answer within " +
                                                     seconds_ + " s; --timeout)");
    }
    if (!status.ok()) throw RpcFailure(std::move(status));
    return response;
  }

 private:
  std::string seconds_;  // --timeout as given, for messages
  std::chrono::milliseconds timeout_;
  std::string token_;
  std::shared_ptr<grpc::Channel> channel_;
  std::unique_ptr<v1::Granflow::Stub> stub_;
};

// Downloads one result file of job `id` to `path` (verified: fetch.hpp); a
// summary with only the per-frame fields `frame_fields` (empty: every one);
// with `partial`, a summary as far as a job not succeeded got.
FetchedFile download(Connection& connection, const std::string& id, const std::string& file,
                     const std::filesystem::path& path,
                     const std::vector<std::string>& frame_fields = {}, bool partial = false);

// The text of a file the client is given: a regular file (a FIFO, a device
// such as /dev/zero or a directory is refused at once, never read or waited
// on) of at most max_bytes; a Failure (usage) naming `what` and the path
// otherwise.
std::string read_bounded_file(const std::string& what, const std::string& path,
                              std::size_t max_bytes);
// A scene file (or a parameter set file), at most kMaxSceneFileBytes: its
// request must pass gRPC's 4 MiB, which a JSON text many times that cannot.
inline constexpr std::size_t kMaxSceneFileBytes = 64u << 20;
inline constexpr std::size_t kMaxCredentialFileBytes = 1u << 20;  // tokens, certificates
std::string read_file(const std::string& path);

}  // namespace granflow::client
