// The exit codes of `granflow`, a contract with the scripts that call it (also
// in `granflow --help` and docs/client.md):
//   0  success (watch: the job SUCCEEDED)
//   1  the watched job ended FAILED or CANCELLED
//   2  usage error
//   3  UNAVAILABLE or DEADLINE_EXCEEDED: no server, or it did not answer in time
//   4  NOT_FOUND
//   5  INVALID_ARGUMENT (also a scene file that is not scene JSON)
//   6  RESOURCE_EXHAUSTED
//   7  FAILED_PRECONDITION
//   8  any other error
//   9  UNAUTHENTICATED or PERMISSION_DENIED: no or a wrong token or certificate
#pragma once

#include <grpcpp/support/status_code_enum.h>

#include <string_view>

namespace granflow::client {

enum ExitCode : int {
  kExitOk = 0,
  kExitJobFailed = 1,
  kExitUsage = 2,
  kExitUnavailable = 3,
  kExitNotFound = 4,
  kExitInvalidArgument = 5,
  kExitResourceExhausted = 6,
  kExitFailedPrecondition = 7,
  kExitOther = 8,
  kExitDenied = 9,
};

// The exit code for a call that failed with `code` (not OK).
ExitCode exit_code_for(grpc::StatusCode code);

// The name of the status code as in the gRPC docs: "NOT_FOUND", "UNAVAILABLE".
std::string_view status_code_name(grpc::StatusCode code);

}  // namespace granflow::client
