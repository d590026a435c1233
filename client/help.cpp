// The client's help: one entry per command, and the text around them.
#include <array>
#include <string>
#include <string_view>

#include "args_internal.hpp"

namespace granflow::client {
namespace detail {
namespace {

constexpr std::array<CommandHelp, 10> kCommands = {{
    {"submit", Command::kSubmit,
     "  granflow submit SCENE.json [COMMON]\n"
     "  granflow submit --preset NAME [--depth B] [--duration T] [--output-interval DT]\n"
     "                  [--seed S] [--inserts N] [--insert-diameter D] [--insert-height L]\n"
     "                  [--insert-x x1,x2,...] [COMMON]\n"
     "      COMMON: [--request-id ID] [--snapshot-fields a,b,...] [--threads N] [--ranks N]\n"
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
     "  granflow fetch ID -o FILE [--file h5|xdmf|average.xdmf|summary [--frame-fields a,b,...]\n"
     "                            [--partial]]\n"
     "    Downloads a result file of a succeeded job into FILE.part, checks its size\n"
     "    and SHA-256, then renames it to FILE (replacing FILE). On a mismatch it\n"
     "    removes FILE.part and fails. The XDMF sidecars refer to the HDF5 file as\n"
     "    result.h5: save it under that name beside them for ParaView. --file summary: the\n"
     "    result without the grains' data (binned fields, averages, observables, escapes);\n"
     "    --frame-fields keeps only those binned fields per frame (all their averages stay).\n"
     "    --partial: of a job not succeeded (running, queued to resume, failed, cancelled),\n"
     "    the summary as far as it got, as of its last checkpoint of the flow.\n"},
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
     "      JOB: [--threads N] [--ranks N] [--snapshot-fields a,b,...] [--bin-size D]\n"
     "           [--average-window T]\n"
     "  granflow study watch NAME       granflow study status NAME\n"
     "  granflow study fetch NAME -o DIR [--full] [--frame-fields a,b,...|all] [--partial]\n"
     "    A study is a named set of jobs run and reported together (docs/study.md): the\n"
     "    presets (default: the paper's seven) or scene files, each at every seed\n"
     "    (default 1; a scene file's own), each job with the request id\n"
     "    study:NAME:KEY:seed-S, so that submitting a study again submits only what the\n"
     "    server lacks and never a duplicate. watch: one line per job and the study's\n"
     "    time left, until every job has ended (exit 0 when all succeeded, else 1);\n"
     "    status: the same lines once. fetch: every succeeded job's summary (the result\n"
     "    without its particle frames; of the binned fields per frame only the grain\n"
     "    counts count_large and count_small, unless --frame-fields names others or\n"
     "    all; every field's window averages) as DIR/KEY-seed-S.summary.h5, --full also\n"
     "    the result as DIR/KEY-seed-S.h5, and DIR/study.json saying which is which\n"
     "    (files already there with their recorded SHA-256 and fields are kept); exit 1\n"
     "    while some jobs have not succeeded. --partial: a job not succeeded gives its\n"
     "    summary as far as it got (\"partial\": true in study.json; fetched again each\n"
     "    time). scripts/study.py DIR draws the report.\n"},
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
    "                       default $GRANFLOW_CLIENT_CERT, $GRANFLOW_CLIENT_KEY\n"
    "  --token-file FILE    send the token in FILE ('authorization: Bearer ...');\n"
    "                       default $GRANFLOW_CLIENT_TOKEN_FILE, or the token in\n"
    "                       $GRANFLOW_TOKEN (the server's GRANFLOW_TLS_CERT, _KEY and\n"
    "                       GRANFLOW_TOKEN_FILE are not the client's)\n"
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

}  // namespace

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

}  // namespace detail

using detail::command_names;
using detail::CommandHelp;
using detail::find_command;
using detail::kCommands;
using detail::kHelpHead;
using detail::kHelpTail;
using detail::quoted;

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
