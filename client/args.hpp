// The command line of the thin client `granflow`, parsed into what each command
// sends (the request messages of proto/granflow/v1/service.proto) and how it
// prints. No gRPC here and no I/O: parse_command_line is a pure function of the
// arguments, so that tests/test_client_args.cpp can check every rule.
//
// The client checks only what a command line can get wrong: syntax, numbers,
// flags that belong together. Whether a scene or a preset makes sense is the
// server's to say (INVALID_ARGUMENT with the field path).
#pragma once

#include <cstdint>
#include <optional>
#include <stdexcept>
#include <string>
#include <string_view>
#include <utility>
#include <vector>

#include "granflow/v1/scene.pb.h"
#include "granflow/v1/service.pb.h"

namespace granflow::client {

// A bad command line; what() names the flag and what is wrong with it, e.g.
// "--depth: expected a number, got 'abc'". Exit code 2.
class UsageError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

// A scene file that is not the JSON form of granflow.v1.Scene. Exit code 5,
// as if the server had refused it.
class SceneJsonError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

inline constexpr std::string_view kDefaultServer = "127.0.0.1:50051";
inline constexpr double kDefaultTimeoutSeconds = 10.0;

enum class Command {
  kHelp, kSubmit, kWatch, kGet, kList, kCancel, kFetch, kHealth, kSuggestDt, kStudy, kDelete
};

// What `granflow study` does (client/study.hpp).
enum class StudyAction { kSubmit, kWatch, kStatus, kFetch };

struct GlobalOptions {
  std::string server;  // HOST:PORT (--server, else $GRANFLOW_SERVER, else kDefaultServer)
  double timeout_seconds = kDefaultTimeoutSeconds;  // connecting, and each unary call
  // TLS and identity (flags; main() fills the empty ones from GRANFLOW_TLS_CA,
  // GRANFLOW_CLIENT_CERT, GRANFLOW_CLIENT_KEY, GRANFLOW_CLIENT_TOKEN_FILE and
  // GRANFLOW_TOKEN).
  std::string tls_ca;               // --tls-ca: CA certificates (PEM): connect with TLS
  std::string tls_cert, tls_key;    // --tls-cert, --tls-key: a client certificate (mTLS)
  std::string token_file;           // --token-file: a file holding the token
  std::string token;                // $GRANFLOW_TOKEN: the token itself
};

struct WatchOptions {
  bool events = false;       // --events: one machine-readable line per event
  std::string snapshot_dir;  // --snapshot-dir: write completed snapshots here; empty: don't
  // A stream the server breaks off (UNAVAILABLE: a restart) is watched again
  // from the event after the last one, for up to 10 minutes (--no-reconnect: not).
  bool reconnect = true;
};

struct Invocation {
  Command command = Command::kHelp;
  std::string help_topic;  // kHelp: a command name, or empty for the whole help
  GlobalOptions global;

  // kSubmit (and kSuggestDt's scene). The preset, when given, is already in
  // `submit`; a scene file is read and parsed (scene_from_json) by the caller
  // into submit.scene.
  v1::SubmitJobRequest submit;
  std::string scene_path;
  bool watch_after_submit = false;  // --watch

  WatchOptions watch;  // kWatch, and kSubmit with --watch

  std::string job_id;  // kWatch, kGet, kCancel, kFetch, kDelete
  bool json = false;   // kGet --json

  v1::ListJobsRequest list;  // kList
  bool all_pages = false;    // kList --all

  std::string output_path;  // kFetch -o FILE
  std::string file;         // kFetch --file: "" (h5), "xdmf", "average.xdmf" or "summary"
  // kFetch with --file summary, and study fetch: --frame-fields, the per-frame
  // binned fields the summary keeps (FetchResultRequest.frame_fields; empty:
  // every one). Unset (nullopt): fetch keeps every one, study fetch
  // kStudyFrameFields; "all" sets it empty.
  std::optional<std::vector<std::string>> frame_fields;
  // kFetch with --file summary, and study fetch: --partial, a job not yet
  // succeeded gives its summary as far as it got (FetchResultRequest.partial).
  bool partial = false;

  std::string health_service;  // kHealth --service: "" (the server) or a service name

  // kSuggestDt: --quantity and --accuracy; its scene or preset is in `submit`
  // (scene_path, submit.preset) as for kSubmit, copied over by the caller.
  v1::SuggestTimeStepRequest suggest;

  // kStudy: the action and the study's name. submit: the presets (empty: the
  // paper's seven) or the scene files (--scene, read by the caller), the
  // seeds (empty: the default), and the request every job starts from in
  // `submit` (the preset overrides in submit.preset, without a name; threads,
  // snapshot fields, measure). fetch: the directory in output_path, and
  // whether to fetch the full result files too.
  StudyAction study_action = StudyAction::kStatus;
  std::string study_name;
  std::vector<std::string> study_presets;
  std::vector<std::string> study_scene_paths;
  std::vector<std::uint64_t> study_seeds;
  // submit: --vary PATH=V1,V2,... (the product of the lists makes the sets)
  // and --sets FILE (named sets, read by the caller); every job's own
  // settings come after the common ones of --set (in submit.settings).
  struct Vary {
    std::string path;
    std::vector<std::string> values;
  };
  std::vector<Vary> study_vary;
  std::string study_sets_path;
  bool study_full = false;
};

// The per-frame fields a study's summaries keep unless --frame-fields says
// otherwise: the grain counts, of which scripts/study.py reads the composition
// of any region over time; every field's window averages come with them.
inline const std::vector<std::string> kStudyFrameFields{"count_large", "count_small"};

// Parses argv[1..] (without the program name). `env_server` is
// $GRANFLOW_SERVER, or nullopt when unset. Throws UsageError.
Invocation parse_command_line(const std::vector<std::string>& args,
                              std::optional<std::string> env_server = std::nullopt);

// The JSON form of a granflow.v1.Scene (the files in engine/scenes/), parsed as
// engine/scenefile does: a misspelt field is an error, not a default. Throws
// SceneJsonError with protobuf's message, which names the field.
v1::Scene scene_from_json(const std::string& json);

// The help text: everything for an empty topic, else that command's part.
// Throws UsageError for an unknown topic.
std::string help_text(std::string_view topic = {});

// Value parsers, each error naming `flag` (exposed for the tests).
double parse_number(std::string_view flag, std::string_view text);    // finite
double parse_positive(std::string_view flag, std::string_view text);  // finite, > 0
// `text` itself, refused when empty: "expected <what>, got ''".
std::string parse_nonempty(std::string_view flag, std::string_view text, std::string_view what);
std::uint64_t parse_unsigned(std::string_view flag, std::string_view text);
std::uint32_t parse_uint32(std::string_view flag, std::string_view text);
std::vector<double> parse_number_list(std::string_view flag, std::string_view text);
std::vector<std::string> parse_name_list(std::string_view flag, std::string_view text);
// "PATH=VALUE" split at its first '=' (PATH not empty).
std::pair<std::string, std::string> parse_assignment(std::string_view flag, std::string_view text);
std::vector<std::uint64_t> parse_unsigned_list(std::string_view flag, std::string_view text);
// "queued,running": JobState names in any case ("canceled" too).
std::vector<v1::JobState> parse_states(std::string_view flag, std::string_view text);

}  // namespace granflow::client
