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

#include "args_internal.hpp"

namespace granflow::client {

using detail::command_names;
using detail::CommandHelp;
using detail::fail;
using detail::find_command;
using detail::quoted;

namespace {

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

// The TLS and token files: a path, not empty.
// A count: an integer >= 1 (--threads, --ranks, --page-size).
std::uint32_t parse_count(std::string_view flag, std::string_view v) {
  const std::uint32_t n = parse_uint32(flag, v);
  if (n < 1) fail(flag, "expected an integer >= 1, got " + quoted(v));
  return n;
}

template <auto Member>
void global_file(ParseState& s, std::string_view flag, std::string_view v) {
  s.inv.global.*Member = parse_nonempty(flag, v, "a file");
}

// The insert flags: each noted (finish_inserts checks them together) and its
// value parsed into `Member`.
template <auto Member, auto Parse>
void insert_flag(ParseState& s, std::string_view flag, std::string_view v) {
  s.saw_insert_flag(flag);
  s.*Member = Parse(flag, v);
}

const std::array kFlags = std::to_array<Flag>({
    {"--help", "", kAnyCommand, [](ParseState& s, auto, auto) { s.help = true; }},
    {"-h", "", kAnyCommand, [](ParseState& s, auto, auto) { s.help = true; }},
    {"--server", "HOST:PORT", kAnyCommand,
     [](ParseState& s, auto flag, auto v) {
       s.inv.global.server = parse_nonempty(flag, v, "HOST:PORT");
       s.server_given = true;
     }},
    {"--timeout", "SECONDS", kAnyCommand,
     [](ParseState& s, auto flag, auto v) {
       s.inv.global.timeout_seconds = parse_positive(flag, v);
     }},
    {"--tls-ca", "FILE", kAnyCommand, global_file<&GlobalOptions::tls_ca>},
    {"--tls-cert", "FILE", kAnyCommand, global_file<&GlobalOptions::tls_cert>},
    {"--tls-key", "FILE", kAnyCommand, global_file<&GlobalOptions::tls_key>},
    {"--token-file", "FILE", kAnyCommand, global_file<&GlobalOptions::token_file>},

    // submit: the preset and its overrides
    {"--preset", "NAME", kScene,
     [](ParseState& s, auto flag, auto v) {
       s.inv.submit.mutable_preset()->set_name(parse_nonempty(flag, v, "a preset name"));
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
    {"--inserts", "N", kScene, insert_flag<&ParseState::insert_count, parse_uint32>},
    {"--insert-diameter", "D", kScene, insert_flag<&ParseState::insert_diameter, parse_positive>},
    {"--insert-height", "L", kScene, insert_flag<&ParseState::insert_height, parse_number>},
    {"--insert-x", "x1,x2,...", kScene, insert_flag<&ParseState::insert_x, parse_number_list>},

    // A scene field by its path (SceneSetting), for one job or every job of a study.
    {"--set", "PATH=VALUE", kScene | kStudy,
     [](ParseState& s, auto flag, auto v) {
       if (s.inv.command == Command::kStudy) s.saw_study_submit_flag(flag);
       const auto [path, value] = parse_assignment(flag, v);
       v1::SceneSetting& setting = *s.inv.submit.add_settings();
       setting.set_path(path);
       setting.set_value(value);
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
       s.inv.submit.set_threads(parse_count(flag, v));
     }},
    {"--ranks", "N", kJob,
     [](ParseState& s, auto flag, auto v) {
       s.saw_job_flag(flag);
       s.inv.submit.set_ranks(parse_count(flag, v));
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
       s.saw_watch_flag(flag);
       s.inv.watch.snapshot_dir = parse_nonempty(flag, v, "a directory");
     }},

    // get
    {"--json", "", bit(Command::kGet), [](ParseState& s, auto, auto) { s.inv.json = true; }},

    // list
    {"--state", "STATES", bit(Command::kList),
     [](ParseState& s, auto flag, auto v) {
       for (v1::JobState state : parse_states(flag, v)) s.inv.list.add_states(state);
     }},
    {"--page-size", "N", bit(Command::kList),
     [](ParseState& s, auto flag, auto v) { s.inv.list.set_page_size(parse_count(flag, v)); }},
    {"--page-token", "TOKEN", bit(Command::kList),
     [](ParseState& s, auto, auto v) { s.inv.list.set_page_token(std::string(v)); }},
    {"--all", "", bit(Command::kList), [](ParseState& s, auto, auto) { s.inv.all_pages = true; }},

    // fetch
    {"-o", "FILE", bit(Command::kFetch) | kStudy,
     [](ParseState& s, auto flag, auto v) {
       s.inv.output_path = parse_nonempty(flag, v, "a file name");
     }},
    {"--output", "FILE", bit(Command::kFetch) | kStudy,
     [](ParseState& s, auto flag, auto v) {
       s.inv.output_path = parse_nonempty(flag, v, "a file name");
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

    {"--frame-fields", "a,b,...|all", bit(Command::kFetch) | kStudy,
     [](ParseState& s, auto flag, auto v) {
       if (v == "all") s.inv.frame_fields.emplace();
       else s.inv.frame_fields = parse_name_list(flag, v);
     }},

    // study
    {"--presets", "P1,P2,...", kStudy,
     [](ParseState& s, auto flag, auto v) {
       s.saw_study_submit_flag(flag);
       for (std::string& name : parse_name_list(flag, v))
         s.inv.study_presets.push_back(std::move(name));
     }},
    {"--scene", "FILE", kStudy,
     [](ParseState& s, auto flag, auto v) {
       s.saw_study_submit_flag(flag);
       s.inv.study_scene_paths.emplace_back(parse_nonempty(flag, v, "a scene file"));
     }},
    {"--seeds", "S1,S2,...", kStudy,
     [](ParseState& s, auto flag, auto v) {
       s.saw_study_submit_flag(flag);
       for (std::uint64_t seed : parse_unsigned_list(flag, v)) s.inv.study_seeds.push_back(seed);
     }},
    {"--vary", "PATH=V1,V2,...", kStudy,
     [](ParseState& s, auto flag, auto v) {
       s.saw_study_submit_flag(flag);
       const auto [path, values] = parse_assignment(flag, v);
       for (const Invocation::Vary& earlier : s.inv.study_vary)
         if (earlier.path == path) fail(flag, quoted(path) + " is varied twice; give one list");
       s.inv.study_vary.push_back({path, parse_name_list(flag, values)});
     }},
    {"--sets", "FILE", kStudy,
     [](ParseState& s, auto flag, auto v) {
       s.saw_study_submit_flag(flag);
       if (!s.inv.study_sets_path.empty()) fail(flag, "given twice; one file holds every set");
       s.inv.study_sets_path = parse_nonempty(flag, v, "a parameter set file");
     }},
    {"--full", "", kStudy, [](ParseState& s, auto, auto) { s.inv.study_full = true; }},
    {"--partial", "", bit(Command::kFetch) | kStudy,
     [](ParseState& s, auto, auto) { s.inv.partial = true; }},
    {"--service", "NAME", bit(Command::kHealth),
     [](ParseState& s, auto, auto v) { s.inv.health_service = v; }},

    // suggest-dt: which quantity, and the error asked for. Only the syntax is
    // checked here (a finite number); the server says what is out of range.
    {"--quantity", "Q", bit(Command::kSuggestDt),
     [](ParseState& s, auto flag, auto v) {
       s.inv.suggest.set_quantity(parse_nonempty(flag, v, "a quantity name"));
     }},
    {"--accuracy", "E", bit(Command::kSuggestDt),
     [](ParseState& s, auto flag, auto v) { s.inv.suggest.set_accuracy(parse_number(flag, v)); }},
});

const Flag* find_flag(std::string_view name) {
  for (const Flag& f : kFlags)
    if (f.name == name) return &f;
  return nullptr;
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
    fail("study",
         "unknown action " + quoted(s.positionals[0]) + " (submit, watch, status or fetch)");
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
  if (!fetch && s.inv.frame_fields) fail("--frame-fields", "only with 'study fetch'");
  if (!fetch && s.inv.partial) fail("--partial", "only with 'study fetch'");
}

}  // namespace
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
      if (s.inv.frame_fields && s.inv.file != "summary")
        fail("--frame-fields", "only with --file summary (the result file holds every field)");
      if (s.inv.partial && s.inv.file != "summary")
        fail("--partial", "only with --file summary (a job's other files are whole only once it "
                          "has succeeded)");
      break;
    case Command::kList:
      if (!s.positionals.empty()) fail("list", "unexpected argument " + quoted(s.positionals[0]));
      break;
    case Command::kHealth:
      if (!s.positionals.empty()) fail("health", "unexpected argument " + quoted(s.positionals[0]));
      break;
    case Command::kSuggestDt:
      finish_scene(s, "suggest-dt");
      if (s.inv.suggest.quantity().empty()) fail("suggest-dt", "missing --quantity Q");
      if (!std::any_of(args.begin(), args.end(), [](const std::string& a) {
            return a == "--accuracy" || a.starts_with("--accuracy=");
          }))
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

}  // namespace granflow::client
