#include "args.hpp"

#include <google/protobuf/util/json_util.h>

#include <algorithm>
#include <array>
#include <cctype>
#include <charconv>
#include <cmath>
#include <limits>
#include <string>
#include <system_error>

namespace granflow::client {

namespace {

// Built by appending: GCC 12's -Wrestrict misfires on "'" + std::string(text) + "'".
std::string quoted(std::string_view text) {
  std::string out;
  out.reserve(text.size() + 2);
  out.push_back('\'');
  out.append(text);
  out.push_back('\'');
  return out;
}

[[noreturn]] void fail(std::string_view flag, const std::string& what) {
  throw UsageError(std::string(flag) + ": " + what);
}

// ---- help ----

struct CommandHelp {
  std::string_view name;
  Command command;
  std::string_view text;  // synopsis and description
};

constexpr std::array<CommandHelp, 10> kCommands = {{
    {"submit", Command::kSubmit,
     "  granflow submit SCENE.json [COMMON]\n"
     "  granflow submit --preset NAME [--depth B] [--duration T] [--output-interval DT]\n"
     "                  [--seed S] [--inserts N] [--insert-diameter D] [--insert-height L]\n"
     "                  [--insert-x x1,x2,...] [COMMON]\n"
     "      COMMON: [--request-id ID] [--snapshot-fields a,b,...] [--threads N]\n"
     "              [--label TEXT] [--bin-size D] [--average-window T]\n"
     "              [--watch [--events] [--snapshot-dir DIR]]\n"
     "    Submits a scene file (the JSON form of granflow.v1.Scene, as in engine/scenes/)\n"
     "    or a preset of the paper's channel with overrides, and prints the job id alone\n"
     "    on stdout: id=$(granflow submit ...). The server validates the scene.\n"
     "    --request-id ID makes the submit idempotent: a second submit with the same ID\n"
     "    returns the first job instead of starting another. Scripts should pass one\n"
     "    (e.g. a UUID) so that retrying after a timeout is safe; without it every\n"
     "    submit is a new job.\n"
     "    --inserts N replaces the preset's inserts by N of them (0: none), of diameter\n"
     "    --insert-diameter and axis height --insert-height (absent: the preset's), at\n"
     "    the x positions --insert-x (N of them; absent: the paper's layout). Giving\n"
     "    only --insert-x means as many inserts as positions.\n"
     "    --snapshot-fields names the binned fields streamed while the job runs\n"
     "    (docs/measurements.md); none: no snapshots. --watch then watches the job.\n"},
    {"watch", Command::kWatch,
     "  granflow watch ID [--events] [--snapshot-dir DIR] [--no-reconnect]\n"
     "    Follows the job until it ends. On a terminal: a progress bar redrawn in place;\n"
     "    otherwise one line per progress event. --events: one line per event instead,\n"
     "    'seq=<n> kind=<job|progress|snapshot> key=value ...' (docs/client.md).\n"
     "    --snapshot-dir DIR writes each completed snapshot as DIR/snapshot-<frame>.json.\n"
     "    A stream the server breaks off (a restart) is watched again from the next event,\n"
     "    each event printed once, for up to 10 minutes (--no-reconnect: exit 3 at once).\n"
     "    Exit 0 when the job SUCCEEDED, 1 when it FAILED or was CANCELLED (its error\n"
     "    on stderr). Interrupting watch does not cancel the job.\n"},
    {"get", Command::kGet,
     "  granflow get ID [--json]\n"
     "    Shows the job; --json prints the granflow.v1.Job message as JSON.\n"},
    {"list", Command::kList,
     "  granflow list [--state queued,running,...] [--page-size N] [--page-token T] [--all]\n"
     "    A table of jobs, newest first: id, state, label or scene, created, progress.\n"
     "    --all follows the pages to the end; otherwise a note on stderr gives the\n"
     "    token of the next page.\n"},
    {"cancel", Command::kCancel,
     "  granflow cancel ID\n"
     "    Cancels a queued or running job; prints its id and new state.\n"},
    {"delete", Command::kDelete,
     "  granflow delete ID\n"
     "    Removes a finished job's files (result, checkpoint, logs) from the server; the\n"
     "    job stays listed, with its files marked removed. Prints its id.\n"},
    {"fetch", Command::kFetch,
     "  granflow fetch ID -o FILE [--file h5|xdmf|average.xdmf|summary]\n"
     "    Downloads a result file of a succeeded job into FILE.part, checks its size\n"
     "    and SHA-256, then renames it to FILE (replacing FILE). On a mismatch it\n"
     "    removes FILE.part and fails. The XDMF sidecars refer to the HDF5 file as\n"
     "    result.h5: save it under that name beside them for ParaView. --file summary: the\n"
     "    result without the grains' data (binned fields, averages, observables, escapes).\n"},
    {"health", Command::kHealth,
     "  granflow health [--service NAME]\n"
     "    Asks the server's gRPC health service (grpc.health.v1) whether it serves\n"
     "    (NAME: e.g. granflow.v1.Granflow; default the server as a whole). Prints\n"
     "    SERVING or NOT_SERVING; exit 0 when serving, 1 when not, 3 when unreachable.\n"},
    {"suggest-dt", Command::kSuggestDt,
     "  granflow suggest-dt SCENE.json --quantity Q --accuracy E\n"
     "  granflow suggest-dt --preset NAME [--depth B] [--seed S] [--inserts N ...]\n"
     "                      --quantity Q --accuracy E\n"
     "    Asks the server for the largest time step whose predicted error of Q is at\n"
     "    most E (relative; absolute for exit_difference), from the error models that\n"
     "    bench_accuracy measured (docs/accuracy.md), never above the guard's limit.\n"
     "    Q: restitution, contact_duration, discharge_rate, exit_difference,\n"
     "    solids_fraction, uy_profile. Prints 'key value' lines: time_step, fraction\n"
     "    (of the stability time scale), predicted_error, stability_time_scale,\n"
     "    stiffest_pair, guard_time_step_max, limited_by (guard, range or accuracy).\n"},
    {"study", Command::kStudy,
     "  granflow study submit NAME [--presets P1,P2,...] [--depth B] [--duration T]\n"
     "                        [--output-interval DT] [--seeds S1,S2,...] [JOB]\n"
     "  granflow study submit NAME --scene FILE [--scene FILE ...] [--seeds ...] [JOB]\n"
     "      JOB: [--threads N] [--snapshot-fields a,b,...] [--bin-size D] [--average-window T]\n"
     "  granflow study watch NAME       granflow study status NAME\n"
     "  granflow study fetch NAME -o DIR [--full]\n"
     "    A study is a named set of jobs run and reported together (docs/study.md): the\n"
     "    presets (default: the paper's seven) or scene files, each at every seed\n"
     "    (default 1; a scene file's own), each job with the request id\n"
     "    study:NAME:KEY:seed-S, so that submitting a study again submits only what the\n"
     "    server lacks and never a duplicate. watch: one line per job and the study's\n"
     "    time left, until every job has ended (exit 0 when all succeeded, else 1);\n"
     "    status: the same lines once. fetch: every succeeded job's summary (the result\n"
     "    without its particle frames) as DIR/KEY-seed-S.summary.h5, --full also the\n"
     "    result as DIR/KEY-seed-S.h5, and DIR/study.json saying which is which (files\n"
     "    already there with their recorded SHA-256 are kept); exit 1 while some jobs\n"
     "    have not succeeded. scripts/study.py DIR draws the report.\n"},
}};

constexpr std::string_view kHelpHead =
    "granflow: the client of the granflow DEM simulation server.\n"
    "\n"
    "usage: granflow [--server HOST:PORT] [--timeout SECONDS] COMMAND [ARGS]\n"
    "       granflow help [COMMAND]      (or granflow COMMAND --help)\n"
    "\n"
    "commands:\n";

constexpr std::string_view kHelpTail =
    "global options (before or after the command):\n"
    "  --server HOST:PORT   the server; default $GRANFLOW_SERVER, else 127.0.0.1:50051\n"
    "  --timeout SECONDS    how long to wait for the server to answer: connecting, and\n"
    "                       each call other than the watch and fetch streams (default 10)\n"
    "  --tls-ca FILE        connect with TLS, trusting these CA certificates (PEM);\n"
    "                       default $GRANFLOW_TLS_CA, else plaintext\n"
    "  --tls-cert FILE, --tls-key FILE   a client certificate and its key (mutual TLS);\n"
    "                       default $GRANFLOW_TLS_CERT, $GRANFLOW_TLS_KEY\n"
    "  --token-file FILE    send the token in FILE ('authorization: Bearer ...');\n"
    "                       default $GRANFLOW_TOKEN_FILE, or the token in $GRANFLOW_TOKEN\n"
    "\n"
    "exit codes:\n"
    "  0  success (watch: the job SUCCEEDED)\n"
    "  1  the watched job ended FAILED or CANCELLED\n"
    "  2  usage error (a bad command line, an unreadable scene file)\n"
    "  3  server unavailable, or deadline exceeded (UNAVAILABLE, DEADLINE_EXCEEDED)\n"
    "  4  NOT_FOUND: no such job\n"
    "  5  INVALID_ARGUMENT: the server refused the request (or the scene file is not\n"
    "     scene JSON)\n"
    "  6  RESOURCE_EXHAUSTED: the queue is full or the job is over a server limit\n"
    "  7  FAILED_PRECONDITION: e.g. fetching the result of a job that has not succeeded\n"
    "  8  any other error (another status code, a corrupt download, a local I/O error)\n"
    "  9  UNAUTHENTICATED or PERMISSION_DENIED: no token or certificate, or a wrong one\n"
    "Every gRPC error prints 'granflow: <STATUS_CODE>: <message>' on stderr.\n";

// ---- flags ----

constexpr unsigned bit(Command c) { return 1u << static_cast<unsigned>(c); }
constexpr unsigned kAnyCommand = ~0u;
constexpr unsigned kSubmit = bit(Command::kSubmit);
// The scene flags: submit's, and suggest-dt's.
constexpr unsigned kScene = bit(Command::kSubmit) | bit(Command::kSuggestDt);
constexpr unsigned kStudy = bit(Command::kStudy);
// The preset overrides a study applies to all its presets.
constexpr unsigned kPresetOverride = kScene | kStudy;
// What a job asks for besides its scene: a submit's, and every job of a study's.
constexpr unsigned kJob = kSubmit | kStudy;
constexpr unsigned kWatching = bit(Command::kSubmit) | bit(Command::kWatch);

struct ParseState {
  Invocation inv;
  std::vector<std::string> positionals;
  bool help = false;
  bool server_given = false;
  std::string preset_flag;  // the first preset override given, for the error with a scene file
  std::string watch_flag;   // the first of --events / --snapshot-dir, for the check of --watch
  std::optional<std::uint32_t> insert_count;
  std::optional<double> insert_diameter, insert_height;
  std::optional<std::vector<double>> insert_x;
  std::string insert_flag;  // the first insert flag given

  v1::PresetSpec& preset(std::string_view flag) {
    if (preset_flag.empty()) preset_flag = flag;
    return *inv.submit.mutable_preset();
  }
  void saw_insert_flag(std::string_view flag) {
    if (insert_flag.empty()) insert_flag = flag;
    preset(flag);
  }
  void saw_watch_flag(std::string_view flag) {
    if (watch_flag.empty()) watch_flag = flag;
  }
  std::string job_flag;  // the first of --threads, --snapshot-fields, --bin-size, --average-window
  void saw_job_flag(std::string_view flag) {
    if (job_flag.empty()) job_flag = flag;
  }
  std::string study_submit_flag;  // the first flag only `study submit` takes
  void saw_study_submit_flag(std::string_view flag) {
    if (study_submit_flag.empty()) study_submit_flag = flag;
  }
};

// One row per flag: its name, its value's name ("" for a switch), the commands
// that take it, and what it does.
struct Flag {
  std::string_view name;
  std::string_view value;
  unsigned commands;
  void (*apply)(ParseState& s, std::string_view flag, std::string_view value);
};

const std::array kFlags = std::to_array<Flag>({
    {"--help", "", kAnyCommand, [](ParseState& s, auto, auto) { s.help = true; }},
    {"-h", "", kAnyCommand, [](ParseState& s, auto, auto) { s.help = true; }},
    {"--server", "HOST:PORT", kAnyCommand,
     [](ParseState& s, auto flag, auto v) {
       if (v.empty()) fail(flag, "expected HOST:PORT, got ''");
       s.inv.global.server = v;
       s.server_given = true;
     }},
    {"--timeout", "SECONDS", kAnyCommand,
     [](ParseState& s, auto flag, auto v) {
       s.inv.global.timeout_seconds = parse_positive(flag, v);
     }},
    {"--tls-ca", "FILE", kAnyCommand,
     [](ParseState& s, auto flag, auto v) {
       if (v.empty()) fail(flag, "expected a file, got ''");
       s.inv.global.tls_ca = v;
     }},
    {"--tls-cert", "FILE", kAnyCommand,
     [](ParseState& s, auto flag, auto v) {
       if (v.empty()) fail(flag, "expected a file, got ''");
       s.inv.global.tls_cert = v;
     }},
    {"--tls-key", "FILE", kAnyCommand,
     [](ParseState& s, auto flag, auto v) {
       if (v.empty()) fail(flag, "expected a file, got ''");
       s.inv.global.tls_key = v;
     }},
    {"--token-file", "FILE", kAnyCommand,
     [](ParseState& s, auto flag, auto v) {
       if (v.empty()) fail(flag, "expected a file, got ''");
       s.inv.global.token_file = v;
     }},

    // submit: the preset and its overrides
    {"--preset", "NAME", kScene,
     [](ParseState& s, auto flag, auto v) {
       if (v.empty()) fail(flag, "expected a preset name, got ''");
       s.inv.submit.mutable_preset()->set_name(std::string(v));
     }},
    {"--depth", "B", kPresetOverride,
     [](ParseState& s, auto flag, auto v) { s.preset(flag).set_depth(parse_positive(flag, v)); }},
    {"--duration", "T", kPresetOverride,
     [](ParseState& s, auto flag, auto v) {
       s.preset(flag).set_duration(parse_positive(flag, v));
     }},
    {"--output-interval", "DT", kPresetOverride,
     [](ParseState& s, auto flag, auto v) {
       s.preset(flag).set_output_interval(parse_positive(flag, v));
     }},
    {"--seed", "S", kScene,
     [](ParseState& s, auto flag, auto v) { s.preset(flag).set_seed(parse_unsigned(flag, v)); }},
    {"--inserts", "N", kScene,
     [](ParseState& s, auto flag, auto v) {
       s.saw_insert_flag(flag);
       s.insert_count = parse_uint32(flag, v);
     }},
    {"--insert-diameter", "D", kScene,
     [](ParseState& s, auto flag, auto v) {
       s.saw_insert_flag(flag);
       s.insert_diameter = parse_positive(flag, v);
     }},
    {"--insert-height", "L", kScene,
     [](ParseState& s, auto flag, auto v) {
       s.saw_insert_flag(flag);
       s.insert_height = parse_number(flag, v);
     }},
    {"--insert-x", "x1,x2,...", kScene,
     [](ParseState& s, auto flag, auto v) {
       s.saw_insert_flag(flag);
       s.insert_x = parse_number_list(flag, v);
     }},

    // submit: what every submit may say
    {"--request-id", "ID", kSubmit,
     [](ParseState& s, auto, auto v) { s.inv.submit.set_request_id(std::string(v)); }},
    {"--snapshot-fields", "a,b,...", kJob,
     [](ParseState& s, auto flag, auto v) {
       s.saw_job_flag(flag);
       for (std::string& name : parse_name_list(flag, v))
         s.inv.submit.add_snapshot_fields(std::move(name));
     }},
    {"--threads", "N", kJob,
     [](ParseState& s, auto flag, auto v) {
       s.saw_job_flag(flag);
       const std::uint32_t n = parse_uint32(flag, v);
       if (n < 1) fail(flag, "expected an integer >= 1, got " + quoted(v));
       s.inv.submit.set_threads(n);
     }},
    {"--label", "TEXT", kSubmit,
     [](ParseState& s, auto, auto v) { s.inv.submit.set_label(std::string(v)); }},
    {"--bin-size", "D", kJob,
     [](ParseState& s, auto flag, auto v) {
       s.saw_job_flag(flag);
       s.inv.submit.mutable_measure()->set_bin_size(parse_positive(flag, v));
     }},
    {"--average-window", "T", kJob,
     [](ParseState& s, auto flag, auto v) {
       s.saw_job_flag(flag);
       s.inv.submit.mutable_measure()->set_average_window(parse_positive(flag, v));
     }},
    {"--watch", "", kSubmit, [](ParseState& s, auto, auto) { s.inv.watch_after_submit = true; }},

    // watch (and submit --watch)
    {"--events", "", kWatching,
     [](ParseState& s, auto flag, auto) {
       s.saw_watch_flag(flag);
       s.inv.watch.events = true;
     }},
    {"--no-reconnect", "", kWatching,
     [](ParseState& s, auto flag, auto) {
       s.saw_watch_flag(flag);
       s.inv.watch.reconnect = false;
     }},
    {"--snapshot-dir", "DIR", kWatching,
     [](ParseState& s, auto flag, auto v) {
       if (v.empty()) fail(flag, "expected a directory, got ''");
       s.saw_watch_flag(flag);
       s.inv.watch.snapshot_dir = v;
     }},

    // get
    {"--json", "", bit(Command::kGet), [](ParseState& s, auto, auto) { s.inv.json = true; }},

    // list
    {"--state", "STATES", bit(Command::kList),
     [](ParseState& s, auto flag, auto v) {
       for (v1::JobState state : parse_states(flag, v)) s.inv.list.add_states(state);
     }},
    {"--page-size", "N", bit(Command::kList),
     [](ParseState& s, auto flag, auto v) {
       const std::uint32_t n = parse_uint32(flag, v);
       if (n < 1) fail(flag, "expected an integer >= 1, got " + quoted(v));
       s.inv.list.set_page_size(n);
     }},
    {"--page-token", "TOKEN", bit(Command::kList),
     [](ParseState& s, auto, auto v) { s.inv.list.set_page_token(std::string(v)); }},
    {"--all", "", bit(Command::kList), [](ParseState& s, auto, auto) { s.inv.all_pages = true; }},

    // fetch
    {"-o", "FILE", bit(Command::kFetch) | kStudy,
     [](ParseState& s, auto flag, auto v) {
       if (v.empty()) fail(flag, "expected a file name, got ''");
       s.inv.output_path = v;
     }},
    {"--output", "FILE", bit(Command::kFetch) | kStudy,
     [](ParseState& s, auto flag, auto v) {
       if (v.empty()) fail(flag, "expected a file name, got ''");
       s.inv.output_path = v;
     }},
    {"--file", "h5|xdmf|average.xdmf|summary", bit(Command::kFetch),
     [](ParseState& s, auto flag, auto v) {
       if (v == "h5" || v == "") {
         s.inv.file.clear();
       } else if (v == "xdmf" || v == "average.xdmf" || v == "summary") {
         s.inv.file = v;
       } else {
         fail(flag, "expected h5, xdmf, average.xdmf or summary, got " + quoted(v));
       }
     }},

    // study
    {"--presets", "P1,P2,...", kStudy,
     [](ParseState& s, auto flag, auto v) {
       s.saw_study_submit_flag(flag);
       for (std::string& name : parse_name_list(flag, v)) s.inv.study_presets.push_back(std::move(name));
     }},
    {"--scene", "FILE", kStudy,
     [](ParseState& s, auto flag, auto v) {
       if (v.empty()) fail(flag, "expected a scene file, got ''");
       s.saw_study_submit_flag(flag);
       s.inv.study_scene_paths.emplace_back(v);
     }},
    {"--seeds", "S1,S2,...", kStudy,
     [](ParseState& s, auto flag, auto v) {
       s.saw_study_submit_flag(flag);
       for (std::uint64_t seed : parse_unsigned_list(flag, v)) s.inv.study_seeds.push_back(seed);
     }},
    {"--full", "", kStudy, [](ParseState& s, auto, auto) { s.inv.study_full = true; }},
    {"--service", "NAME", bit(Command::kHealth),
     [](ParseState& s, auto, auto v) { s.inv.health_service = v; }},

    // suggest-dt: which quantity, and the error asked for. Only the syntax is
    // checked here (a finite number); the server says what is out of range.
    {"--quantity", "Q", bit(Command::kSuggestDt),
     [](ParseState& s, auto flag, auto v) {
       if (v.empty()) fail(flag, "expected a quantity name, got ''");
       s.inv.suggest.set_quantity(std::string(v));
     }},
    {"--accuracy", "E", bit(Command::kSuggestDt),
     [](ParseState& s, auto flag, auto v) { s.inv.suggest.set_accuracy(parse_number(flag, v)); }},
});

const Flag* find_flag(std::string_view name) {
  for (const Flag& f : kFlags)
    if (f.name == name) return &f;
  return nullptr;
}

const CommandHelp* find_command(std::string_view name) {
  for (const CommandHelp& c : kCommands)
    if (c.name == name) return &c;
  return nullptr;
}

std::string command_names() {
  std::string out;
  for (const CommandHelp& c : kCommands) out.append(out.empty() ? "" : ", ").append(c.name);
  return out;
}

// Applies the option args[i] (and its value, args[i + 1] when it takes one);
// returns the index of the last argument used.
std::size_t apply_option(ParseState& s, const std::vector<std::string>& args, std::size_t i,
                         std::string_view command) {
  std::string_view arg = args[i];
  std::optional<std::string_view> inline_value;
  if (const auto eq = arg.find('='); arg.starts_with("--") && eq != std::string_view::npos) {
    inline_value = arg.substr(eq + 1);
    arg = arg.substr(0, eq);
  }
  const Flag* flag = find_flag(arg);
  if (!flag) {
    fail(arg, command.empty() ? "unknown option (before the command)"
                              : "unknown option of '" + std::string(command) + "'");
  }
  if (!(flag->commands & bit(s.inv.command))) {
    fail(arg, command.empty() ? "goes after the command"
                              : "not an option of '" + std::string(command) + "'");
  }
  if (flag->value.empty()) {
    if (inline_value) fail(arg, "takes no value");
    flag->apply(s, arg, {});
    return i;
  }
  if (inline_value) {
    flag->apply(s, arg, *inline_value);
    return i;
  }
  if (i + 1 >= args.size()) fail(arg, "expects a value (" + std::string(flag->value) + ")");
  flag->apply(s, arg, args[i + 1]);
  return i + 1;
}

std::string one_job_id(const ParseState& s, std::string_view command) {
  if (s.positionals.empty()) fail(command, "missing the job ID");
  if (s.positionals.size() > 1) fail(command, "unexpected argument " + quoted(s.positionals[1]));
  if (s.positionals[0].empty()) fail(command, "the job ID is empty");
  return s.positionals[0];
}

void finish_inserts(ParseState& s) {
  if (s.insert_flag.empty()) return;
  std::uint32_t count = 0;
  if (s.insert_count) {
    count = *s.insert_count;
  } else if (s.insert_x) {
    count = static_cast<std::uint32_t>(s.insert_x->size());
  } else {
    fail(s.insert_flag, "give the number of inserts with --inserts N (or their --insert-x)");
  }
  if (count == 0 && (s.insert_diameter || s.insert_height || s.insert_x)) {
    fail("--inserts", "0 means no inserts; drop --insert-diameter, --insert-height and --insert-x");
  }
  if (s.insert_x && s.insert_x->size() != count) {
    fail("--insert-x", std::to_string(s.insert_x->size()) + " position(s) for --inserts " +
                           std::to_string(count));
  }
  v1::InsertOverride* out = s.inv.submit.mutable_preset()->mutable_inserts();
  out->set_count(count);
  if (s.insert_diameter) out->set_diameter(*s.insert_diameter);
  if (s.insert_height) out->set_height(*s.insert_height);
  if (s.insert_x)
    for (double x : *s.insert_x) out->add_x(x);
}

// The scene of submit and suggest-dt: a scene file or a preset with overrides.
void finish_scene(ParseState& s, const std::string& command) {
  if (s.positionals.size() > 1) fail(command, "unexpected argument " + quoted(s.positionals[1]));
  const bool has_scene = !s.positionals.empty();
  const bool has_preset = s.inv.submit.has_preset() && !s.inv.submit.preset().name().empty();
  if (has_scene && has_preset) fail(command, "give a scene file or --preset NAME, not both");
  if (has_scene && !s.preset_flag.empty()) {
    fail(s.preset_flag, "only with --preset; a scene file says this itself");
  }
  if (!has_scene && !has_preset) {
    if (!s.preset_flag.empty()) fail(s.preset_flag, "only with --preset NAME");
    fail(command, "give a scene file or --preset NAME");
  }
  if (has_scene) {
    if (s.positionals[0].empty()) fail(command, "the scene file name is empty");
    s.inv.scene_path = s.positionals[0];
  }
  finish_inserts(s);
}

void finish_submit(ParseState& s) {
  finish_scene(s, "submit");
  if (!s.watch_flag.empty() && !s.inv.watch_after_submit) fail(s.watch_flag, "only with --watch");
}

// study ACTION NAME [flags]: which flags go with which action.
void finish_study(ParseState& s) {
  static constexpr std::array<std::pair<std::string_view, StudyAction>, 4> kActions = {{
      {"submit", StudyAction::kSubmit},
      {"watch", StudyAction::kWatch},
      {"status", StudyAction::kStatus},
      {"fetch", StudyAction::kFetch},
  }};
  if (s.positionals.empty()) fail("study", "missing the action (submit, watch, status or fetch)");
  const auto action = std::find_if(kActions.begin(), kActions.end(),
                                   [&](const auto& a) { return a.first == s.positionals[0]; });
  if (action == kActions.end())
    fail("study", "unknown action " + quoted(s.positionals[0]) +
                      " (submit, watch, status or fetch)");
  s.inv.study_action = action->second;
  const std::string where = "study " + s.positionals[0];
  if (s.positionals.size() < 2) fail(where, "missing the study's NAME");
  if (s.positionals.size() > 2) fail(where, "unexpected argument " + quoted(s.positionals[2]));
  s.inv.study_name = s.positionals[1];

  if (s.inv.study_action == StudyAction::kSubmit) {
    if (!s.inv.study_scene_paths.empty() && !s.inv.study_presets.empty())
      fail("--scene", "give --presets or --scene files, not both");
    if (!s.inv.study_scene_paths.empty() && !s.preset_flag.empty())
      fail(s.preset_flag, "only with presets; a scene file says this itself");
  } else {
    if (!s.study_submit_flag.empty()) fail(s.study_submit_flag, "only with 'study submit'");
    if (!s.preset_flag.empty()) fail(s.preset_flag, "only with 'study submit'");
    if (!s.job_flag.empty()) fail(s.job_flag, "only with 'study submit'");
  }
  const bool fetch = s.inv.study_action == StudyAction::kFetch;
  if (fetch && s.inv.output_path.empty()) fail(where, "missing -o DIR");
  if (!fetch && !s.inv.output_path.empty()) fail("-o", "only with 'study fetch'");
  if (!fetch && s.inv.study_full) fail("--full", "only with 'study fetch'");
}

// Splits on commas, keeping empty items (so that they can be refused).
std::vector<std::string_view> split(std::string_view text) {
  std::vector<std::string_view> items;
  for (std::size_t start = 0;;) {
    const auto comma = text.find(',', start);
    items.push_back(text.substr(start, comma - start));
    if (comma == std::string_view::npos) return items;
    start = comma + 1;
  }
}

}  // namespace

// ---- values ----

double parse_number(std::string_view flag, std::string_view text) {
  std::string_view digits = text;
  if (digits.starts_with('+')) digits.remove_prefix(1);  // from_chars takes no '+'
  double v = 0.0;
  const auto [end, ec] = std::from_chars(digits.data(), digits.data() + digits.size(), v);
  if (digits.empty() || digits.starts_with('+') || end != digits.data() + digits.size() ||
      (ec != std::errc() && ec != std::errc::result_out_of_range)) {
    fail(flag, "expected a number, got " + quoted(text));
  }
  if (ec == std::errc::result_out_of_range || !std::isfinite(v)) {
    fail(flag, "expected a finite number, got " + quoted(text));
  }
  return v;
}

double parse_positive(std::string_view flag, std::string_view text) {
  const double v = parse_number(flag, text);
  if (!(v > 0.0)) fail(flag, "expected a number > 0, got " + quoted(text));
  return v;
}

std::uint64_t parse_unsigned(std::string_view flag, std::string_view text) {
  std::uint64_t v = 0;
  const auto [end, ec] = std::from_chars(text.data(), text.data() + text.size(), v);
  if (ec == std::errc::result_out_of_range) {
    fail(flag, quoted(text) + " is too large (at most " +
                   std::to_string(std::numeric_limits<std::uint64_t>::max()) + ")");
  }
  if (text.empty() || ec != std::errc() || end != text.data() + text.size()) {
    fail(flag, "expected a non-negative integer, got " + quoted(text));
  }
  return v;
}

std::uint32_t parse_uint32(std::string_view flag, std::string_view text) {
  const std::uint64_t v = parse_unsigned(flag, text);
  constexpr std::uint64_t kMax = std::numeric_limits<std::uint32_t>::max();
  if (v > kMax) fail(flag, quoted(text) + " is too large (at most " + std::to_string(kMax) + ")");
  return static_cast<std::uint32_t>(v);
}

std::vector<double> parse_number_list(std::string_view flag, std::string_view text) {
  if (text.empty()) fail(flag, "expected numbers separated by commas, got ''");
  std::vector<double> out;
  const std::vector<std::string_view> items = split(text);
  for (std::size_t i = 0; i < items.size(); ++i) {
    const std::string where = " (item " + std::to_string(i + 1) + " of " + quoted(text) + ")";
    if (items[i].empty()) fail(flag, "empty item" + where);
    try {
      out.push_back(parse_number(flag, items[i]));
    } catch (const UsageError& e) {
      throw UsageError(e.what() + where);
    }
  }
  return out;
}

std::vector<std::string> parse_name_list(std::string_view flag, std::string_view text) {
  if (text.empty()) fail(flag, "expected names separated by commas, got ''");
  std::vector<std::string> out;
  const std::vector<std::string_view> items = split(text);
  for (std::size_t i = 0; i < items.size(); ++i) {
    if (items[i].empty()) {
      fail(flag, "empty item (item " + std::to_string(i + 1) + " of " + quoted(text) + ")");
    }
    out.emplace_back(items[i]);
  }
  return out;
}

std::vector<std::uint64_t> parse_unsigned_list(std::string_view flag, std::string_view text) {
  std::vector<std::uint64_t> out;
  for (const std::string& item : parse_name_list(flag, text)) {
    try {
      out.push_back(parse_unsigned(flag, item));
    } catch (const UsageError& e) {
      throw UsageError(std::string(e.what()) + " (in " + quoted(text) + ")");
    }
  }
  return out;
}

std::vector<v1::JobState> parse_states(std::string_view flag, std::string_view text) {
  std::vector<v1::JobState> out;
  for (const std::string& name : parse_name_list(flag, text)) {
    std::string upper = name;
    std::transform(upper.begin(), upper.end(), upper.begin(),
                   [](unsigned char c) { return static_cast<char>(std::toupper(c)); });
    if (upper == "CANCELED") upper = "CANCELLED";
    v1::JobState state = v1::JOB_STATE_UNSPECIFIED;
    if (upper == "JOB_STATE_UNSPECIFIED" || !v1::JobState_Parse(upper, &state)) {
      fail(flag, "expected queued, running, succeeded, failed or cancelled, got " + quoted(name));
    }
    out.push_back(state);
  }
  return out;
}

// ---- the command line ----

Invocation parse_command_line(const std::vector<std::string>& args,
                              std::optional<std::string> env_server) {
  ParseState s;
  std::string_view command;
  std::size_t i = 0;
  // Global options before the command; the command; then its arguments.
  for (; i < args.size() && args[i].starts_with('-') && args[i] != "-"; ++i)
    i = apply_option(s, args, i, {});
  if (i < args.size()) {
    command = args[i++];
    if (command == "help") {
      s.inv.command = Command::kHelp;
    } else if (const CommandHelp* c = find_command(command)) {
      s.inv.command = c->command;
    } else {
      throw UsageError("unknown command " + quoted(command) + " (commands: " + command_names() +
                       ")");
    }
  } else if (!s.help) {
    throw UsageError("no command given (commands: " + command_names() + ")");
  }
  for (bool options = true; i < args.size(); ++i) {
    if (options && args[i] == "--") {
      options = false;
    } else if (options && args[i].size() > 1 && args[i].starts_with('-')) {
      i = apply_option(s, args, i, command);
    } else {
      s.positionals.push_back(args[i]);
    }
  }

  if (!s.server_given) {
    s.inv.global.server =
        env_server && !env_server->empty() ? *env_server : std::string(kDefaultServer);
  }
  if (s.help || s.inv.command == Command::kHelp) {
    std::string topic = s.inv.command == Command::kHelp
                            ? (s.positionals.empty() ? std::string() : s.positionals[0])
                            : std::string(command);
    help_text(topic);  // throws for an unknown topic
    Invocation out;
    out.command = Command::kHelp;
    out.help_topic = std::move(topic);
    out.global = s.inv.global;
    return out;
  }

  switch (s.inv.command) {
    case Command::kSubmit:
      finish_submit(s);
      break;
    case Command::kWatch:
    case Command::kGet:
    case Command::kCancel:
    case Command::kDelete:
      s.inv.job_id = one_job_id(s, command);
      break;
    case Command::kFetch:
      s.inv.job_id = one_job_id(s, command);
      if (s.inv.output_path.empty()) fail("fetch", "missing -o FILE");
      break;
    case Command::kList:
      if (!s.positionals.empty()) fail("list", "unexpected argument " + quoted(s.positionals[0]));
      break;
    case Command::kHealth:
      if (!s.positionals.empty())
        fail("health", "unexpected argument " + quoted(s.positionals[0]));
      break;
    case Command::kSuggestDt:
      finish_scene(s, "suggest-dt");
      if (s.inv.suggest.quantity().empty()) fail("suggest-dt", "missing --quantity Q");
      if (!std::any_of(args.begin(), args.end(),
                       [](const std::string& a) { return a == "--accuracy" || a.starts_with("--accuracy="); }))
        fail("suggest-dt", "missing --accuracy E");
      break;
    case Command::kStudy:
      finish_study(s);
      break;
    case Command::kHelp:
      break;
  }
  return std::move(s.inv);
}

v1::Scene scene_from_json(const std::string& json) {
  v1::Scene scene;
  google::protobuf::util::JsonParseOptions options;
  options.ignore_unknown_fields = false;  // a misspelt field is an error, not a default
  const auto status = google::protobuf::util::JsonStringToMessage(json, &scene, options);
  if (!status.ok()) throw SceneJsonError("invalid scene JSON: " + std::string(status.message()));
  return scene;
}

std::string help_text(std::string_view topic) {
  if (topic.empty()) {
    std::string out(kHelpHead);
    for (const CommandHelp& c : kCommands) out.append(c.text).append("\n");
    out.append(kHelpTail);
    return out;
  }
  const CommandHelp* c = find_command(topic);
  if (!c) {
    throw UsageError("help: unknown command " + quoted(topic) + " (commands: " + command_names() +
                     ")");
  }
  return "usage:\n" + std::string(c->text) +
         "\nglobal options: --server HOST:PORT, --timeout SECONDS (granflow --help)\n";
}

}  // namespace granflow::client
