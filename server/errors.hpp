// What goes wrong in the server, in the server's own terms. The job manager,
// the journal's users, the request resolution and the executors throw
// ServerError with a Problem; only the service layer (service.cpp) turns a
// Problem into a gRPC status code, so nothing below it knows gRPC's codes.
#pragma once

#include <stdexcept>
#include <string>

namespace granflow::server {

enum class Problem {
  invalid_argument,     // the request is wrong: the message starts with the field path
  not_found,            // no such job (or not the caller's)
  failed_precondition,  // the job is not in a state for this (a result of an unfinished job)
  resource_exhausted,   // over a limit or a quota: the message names it and its flag
  unavailable,          // shutting down, or the journal cannot be written: try later
  unauthenticated,      // no token or certificate, or an unknown one
  permission_denied,    // a known peer without an account here
  data_loss,            // a stored file no longer matches its checksum
  cancelled,            // the call ended before the work was done
  internal,             // the server's own fault
};

class ServerError : public std::runtime_error {
 public:
  ServerError(Problem kind, const std::string& message)
      : std::runtime_error(message), kind_(kind) {}
  Problem kind() const { return kind_; }

 private:
  Problem kind_;
};

// Its name, for logs and tests: "invalid_argument".
const char* problem_name(Problem p);

}  // namespace granflow::server
