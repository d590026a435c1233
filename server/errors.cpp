#include "errors.hpp"

namespace granflow::server {

const char* problem_name(Problem p) {
  switch (p) {
    case Problem::invalid_argument: return "invalid_argument";
    case Problem::not_found: return "not_found";
    case Problem::failed_precondition: return "failed_precondition";
    case Problem::resource_exhausted: return "resource_exhausted";
    case Problem::unavailable: return "unavailable";
    case Problem::unauthenticated: return "unauthenticated";
    case Problem::permission_denied: return "permission_denied";
    case Problem::data_loss: return "data_loss";
    case Problem::cancelled: return "cancelled";
    case Problem::internal: return "internal";
  }
  return "unknown";
}

}  // namespace granflow::server
