// libFuzzer target: the server's request resolution (server/resolve.cpp) and,
// through it, the scene's conversion and validation (engine/scenefile, the
// engine's validate and time-step guard), on hostile input.
//
// An input is 'J' and the JSON form of a SubmitJobRequest (the corpus in
// tests/fuzz/corpus/ is written so, readable), or anything else and a binary
// SubmitJobRequest after its first byte. Besides crashes, hangs and sanitizer
// reports (ASan, UBSan: a cast that overflows is a report), the target traps
// when resolve() accepts a request that breaks a limit, when an error message
// quotes more than a bounded amount of input, when an error is not an
// ServerError, and when an accepted scene does not convert back.
#include <google/protobuf/util/json_util.h>

#include <cmath>
#include <cstdint>
#include <cstdio>
#include <cstring>
#include <string>

#include "config.hpp"
#include "granflow/accuracy.hpp"
#include "granflow/guard.hpp"
#include "granflow/scenefile.hpp"
#include "resolve.hpp"

using namespace granflow;
using namespace granflow::server;

namespace {

[[noreturn]] void broken(const char* what, const std::string& detail = {}) {
  std::fprintf(stderr, "fuzz_resolve: %s %s\n", what, detail.substr(0, 300).c_str());
  __builtin_trap();
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  if (size == 0) return 0;
  v1::SubmitJobRequest request;
  const std::string body(reinterpret_cast<const char*>(data) + 1, size - 1);
  if (data[0] == 'J') {
    google::protobuf::util::JsonParseOptions options;
    options.ignore_unknown_fields = false;
    if (!google::protobuf::util::JsonStringToMessage(body, &request, options).ok()) return 0;
  } else if (!request.ParseFromString(body)) {
    return 0;
  }
  Config config;
  config.threads_per_job = 2;
  ResolvedJob job;
  try {
    job = resolve(request, config);
  } catch (const ServerError& e) {
    // A refusal names its field in a message of bounded size, whatever the input.
    if (std::strlen(e.what()) > 4096)
      broken("an error message of", std::to_string(std::strlen(e.what())) + " bytes");
    if (e.kind() == Problem::internal) broken("a refusal of kind", problem_name(e.kind()));
    return 0;
  } catch (const std::exception& e) {
    broken("an exception that is not an ServerError:", e.what());
  }
  // Accepted: every limit holds.
  if (job.grains < 1 || job.grains > static_cast<std::uint64_t>(config.max_grains))
    broken("accepted grains", std::to_string(job.grains));
  if (job.steps < 1 || job.steps > config.max_steps)
    broken("accepted steps", std::to_string(job.steps));
  if (job.output_bytes_estimate < 0 || job.output_bytes_estimate > config.max_output_bytes)
    broken("accepted output bytes", std::to_string(job.output_bytes_estimate));
  if (job.memory_estimate < 0 || job.memory_estimate > config.max_memory_bytes)
    broken("accepted memory", std::to_string(job.memory_estimate));
  if (job.threads < 1 || job.threads > config.threads_per_job) broken("accepted threads");
  if (request.label().size() > kMaxLabelBytes || request.request_id().size() > kMaxRequestIdBytes)
    broken("accepted a label or request id over its bound");
  if (request.snapshot_fields_size() > kMaxFieldListEntries) broken("accepted snapshot fields");
  // What the engine will run converts again, and every contact of it has a
  // time scale the guard could measure the step against (finite, > 0).
  try {
    const Scene scene = scene_from_json(job.scene_json);
    for (const PairTiming& p : guard_time_scales(scene).pairs)
      if (!(std::isfinite(p.t_limit) && p.t_limit > 0.0))
        broken("accepted a contact whose time scale is",
               std::to_string(p.t_limit) + " (" + p.a + "-" + p.b + ")");
  } catch (const std::exception& e) {
    broken("the resolved scene does not convert back:", e.what());
  }
  return 0;
}
