// From a SubmitJobRequest to what the engine runs: the scene (a full scene, or
// a preset with its overrides) converted and validated by the one scene
// library (granflow_scenefile), its size against the server's limits, and the
// engine's measurement flags. The server itself knows no physics: sizes come
// from the validated scene (grains, steps = time / time step, frames).
#pragma once

#include <cstdint>
#include <stdexcept>
#include <string>
#include <vector>

#include "config.hpp"
#include "errors.hpp"
#include "granflow/v1/service.pb.h"

namespace granflow::server {

// What a request may hold (docs/server.md, "Limits"): text in bytes, lists in
// entries. The scene's own lists (species, walls, fills, inserts) are bounded
// by the engine's validation (granflow/scene.hpp).
inline constexpr std::size_t kMaxRequestIdBytes = 128;
inline constexpr std::size_t kMaxLabelBytes = 256;
inline constexpr std::size_t kMaxSceneNameBytes = 128;
inline constexpr std::size_t kMaxNameBytes = 64;  // species, walls, presets, fields
inline constexpr int kMaxFieldListEntries = 64;  // snapshot_fields, frame_fields
inline constexpr int kMaxSettings = 64;          // settings (scene fields by path)
inline constexpr std::size_t kMaxJobIdBytes = 64;
inline constexpr double kMaxBins = 1e6;  // binned-field bins of one job

struct ResolvedJob {
  std::string scene_json;  // the scene the engine runs (scene_to_json)
  std::string scene_name;
  std::uint64_t grains = 0;
  std::int64_t steps = 0;                 // settling at its limit plus the flow
  std::int64_t output_bytes_estimate = 0;
  std::int64_t memory_estimate = 0;       // of the engine process [bytes]
  int threads = 1;
  int ranks = 1;  // MPI ranks (granflow-engine-mpi under mpiexec above 1)
  std::vector<std::string> engine_flags;  // the snapshot flag of `run`, if any
};

// Throws ServerError: invalid_argument with the field path ("scene.channel.depth:
// ...", "preset.name: ...", "snapshot_fields[2]: ...") for a bad request
// (text over its bound or with control characters, a scene the engine would
// refuse, the time-step guard's refusal included, a job that would run no
// step or hold no grain), resource_exhausted for a job over a limit (naming
// the limit and its flag). Every size is computed in floating point and
// compared with its limit before it becomes an integer.
ResolvedJob resolve(const v1::SubmitJobRequest& request, const Config& config);

// SuggestTimeStep: the scene as resolve() converts it, then the engine's
// suggest_time_step (granflow/accuracy.hpp). Throws ServerError invalid_argument
// naming the field: the scene's ("scene.channel.depth: ..."), "quantity",
// "accuracy".
v1::SuggestTimeStepResponse suggest(const v1::SuggestTimeStepRequest& request);

// A request's list of binned-field names (SubmitJobRequest.snapshot_fields,
// FetchResultRequest.frame_fields) as the engine's flag takes it: "a,b,c",
// duplicates once, in the request's order. Throws ServerError invalid_argument
// naming `field` (or `field`[i]) for more than kMaxFieldListEntries entries,
// a name over kMaxNameBytes or with control characters, or one that is not
// one of the engine's fields (the message lists them).
std::string field_list(const std::string& field,
                       const google::protobuf::RepeatedPtrField<std::string>& names);

}  // namespace granflow::server
