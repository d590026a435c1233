#include "study.hpp"

#include <google/protobuf/struct.pb.h>
#include <google/protobuf/util/json_util.h>

#include <algorithm>
#include <charconv>
#include <cstdio>
#include <map>
#include <stdexcept>

#include "watch.hpp"

namespace granflow::client {

namespace {

constexpr std::size_t kMaxWord = 64;

std::string seed_text(std::uint64_t seed) { return std::to_string(seed); }

bool terminal(v1::JobState s) {
  return s == v1::SUCCEEDED || s == v1::FAILED || s == v1::CANCELLED;
}

// A queued or running job's planned request: the common one with its scene,
// request id, label and its set's settings (after the common ones).
v1::SubmitJobRequest member_request(const StudyPlan& plan, const std::string& key,
                                    const ParameterSet* set, std::uint64_t seed) {
  v1::SubmitJobRequest r = plan.common;
  const std::string member = set ? key + "@" + set->name : key;
  r.set_request_id(study_prefix(plan.name) + member + ":seed-" + seed_text(seed));
  r.set_label("study " + plan.name + ": " + key + (set ? ", set " + set->name : "") + ", seed " +
              seed_text(seed));
  if (set)
    for (const v1::SceneSetting& setting : set->settings) *r.add_settings() = setting;
  return r;
}

bool word_char(char c) {
  return (c >= 'a' && c <= 'z') || (c >= 'A' && c <= 'Z') || (c >= '0' && c <= '9') || c == '.' ||
         c == '_' || c == '-';
}

// The last field name of a path, without an index: "inserts[1].height" -> "height".
std::string last_name(const std::string& path) {
  std::string name = path.substr(path.rfind('.') == std::string::npos ? 0 : path.rfind('.') + 1);
  return name.substr(0, name.find('['));
}

// A path or value made a study word's characters: every other character '-'.
std::string as_word(std::string text) {
  for (char& c : text)
    if (!word_char(c)) c = '-';
  return text;
}

void check_set_names(const std::vector<ParameterSet>& sets) {
  if (sets.size() > kMaxStudySets)
    throw std::invalid_argument(std::to_string(sets.size()) + " parameter sets; at most " +
                                std::to_string(kMaxStudySets));
  for (std::size_t i = 0; i < sets.size(); ++i) {
    check_study_word("parameter set name", sets[i].name);
    for (std::size_t j = 0; j < i; ++j)
      if (sets[i].name == sets[j].name)
        throw std::invalid_argument("two parameter sets are named '" + sets[i].name +
                                    "'; name each set once");
  }
}

// A JSON number in its shortest text that reads back as the same double.
std::string shortest(double x) {
  char buf[64];
  const auto [end, ec] = std::to_chars(buf, buf + sizeof buf, x);
  return ec == std::errc() ? std::string(buf, end) : std::to_string(x);
}

}  // namespace

std::vector<ParameterSet> vary_sets(const std::vector<VaryList>& lists) {
  std::vector<ParameterSet> sets = {{}};
  std::map<std::string, int> ends;  // how many lists end in each name
  for (const auto& [path, values] : lists) ++ends[last_name(path)];
  for (const auto& [path, values] : lists) {
    if (path.empty()) throw std::invalid_argument("--vary: a path is empty");
    if (values.empty()) throw std::invalid_argument("--vary " + path + ": no values");
    const std::string field = ends[last_name(path)] > 1 ? as_word(path) : as_word(last_name(path));
    std::vector<ParameterSet> next;
    for (const ParameterSet& base : sets) {
      for (const std::string& value : values) {
        ParameterSet s = base;
        s.name += (s.name.empty() ? "" : "_") + field + "-" + as_word(value);
        v1::SceneSetting& setting = s.settings.emplace_back();
        setting.set_path(path);
        setting.set_value(value);
        next.push_back(std::move(s));
      }
      if (next.size() > kMaxStudySets)
        throw std::invalid_argument("the --vary lists make more than " +
                                    std::to_string(kMaxStudySets) + " sets");
    }
    sets = std::move(next);
  }
  if (lists.empty()) return {};
  check_set_names(sets);
  return sets;
}

std::vector<ParameterSet> parameter_sets_from_json(const std::string& json) {
  google::protobuf::Struct root;
  if (const auto status = google::protobuf::util::JsonStringToMessage(json, &root); !status.ok())
    throw std::invalid_argument("not JSON: " + std::string(status.message()));
  for (const auto& [key, value] : root.fields())
    if (key != "sets")
      throw std::invalid_argument("unknown field '" + key + "' (the file holds \"sets\")");
  const auto it = root.fields().find("sets");
  if (it == root.fields().end() || !it->second.has_list_value() ||
      it->second.list_value().values_size() == 0)
    throw std::invalid_argument("sets: give a list of {\"name\": ..., \"settings\": {...}}");
  std::vector<ParameterSet> out;
  const auto& list = it->second.list_value().values();
  for (int i = 0; i < list.size(); ++i) {
    const std::string where = "sets[" + std::to_string(i) + "]";
    if (!list[i].has_struct_value()) throw std::invalid_argument(where + ": not an object");
    ParameterSet set;
    std::map<std::string, std::string> settings;  // in the order of their paths
    for (const auto& [key, value] : list[i].struct_value().fields()) {
      if (key == "name") {
        if (!value.has_string_value()) throw std::invalid_argument(where + ".name: not a string");
        set.name = value.string_value();
      } else if (key == "settings") {
        if (!value.has_struct_value())
          throw std::invalid_argument(where + ".settings: not an object of path: value");
        for (const auto& [path, v] : value.struct_value().fields()) {
          const std::string at = where + ".settings." + path;
          if (v.has_number_value()) settings[path] = shortest(v.number_value());
          else if (v.has_bool_value()) settings[path] = v.bool_value() ? "true" : "false";
          else if (v.has_string_value()) settings[path] = v.string_value();
          else throw std::invalid_argument(at + ": give a number, true/false or a string");
        }
      } else {
        throw std::invalid_argument(where + ": unknown field '" + key + "' (name, settings)");
      }
    }
    if (set.name.empty()) throw std::invalid_argument(where + ".name: missing");
    for (const auto& [path, value] : settings) {
      v1::SceneSetting& setting = set.settings.emplace_back();
      setting.set_path(path);
      setting.set_value(value);
    }
    out.push_back(std::move(set));
  }
  check_set_names(out);
  return out;
}

std::vector<ParameterSet> combine_sets(const std::vector<ParameterSet>& a,
                                       const std::vector<ParameterSet>& b) {
  if (a.empty()) return b;
  if (b.empty()) return a;
  std::vector<ParameterSet> out;
  for (const ParameterSet& x : a)
    for (const ParameterSet& y : b) {
      ParameterSet s = x;
      s.name += "_" + y.name;
      s.settings.insert(s.settings.end(), y.settings.begin(), y.settings.end());
      out.push_back(std::move(s));
    }
  check_set_names(out);
  return out;
}

const std::vector<std::string>& paper_study_presets() {
  static const std::vector<std::string> presets = {
      "no-insert",      "one-insert-L15",  "two-inserts-L15", "one-insert-L30",
      "one-insert-L45", "two-inserts-L30", "two-inserts-L45"};
  return presets;
}

void check_study_word(std::string_view what, std::string_view word) {
  if (word.empty()) throw std::invalid_argument(std::string(what) + " is empty");
  if (word.size() > kMaxWord)
    throw std::invalid_argument(std::string(what) + " has " + std::to_string(word.size()) +
                                " characters; at most " + std::to_string(kMaxWord));
  for (char c : word) {
    const bool ok = (c >= 'a' && c <= 'z') || (c >= 'A' && c <= 'Z') || (c >= '0' && c <= '9') ||
                    c == '.' || c == '_' || c == '-';
    if (!ok)
      throw std::invalid_argument(std::string(what) + " '" + std::string(word) +
                                  "' may hold only letters, digits, '.', '_' and '-'");
  }
}

std::string study_prefix(std::string_view name) { return "study:" + std::string(name) + ":"; }

std::vector<v1::SubmitJobRequest> study_requests(const StudyPlan& plan) {
  check_study_word("study name", plan.name);
  std::vector<std::uint64_t> seeds = plan.seeds;
  for (std::size_t i = 0; i < seeds.size(); ++i)
    for (std::size_t j = 0; j < i; ++j)
      if (seeds[i] == seeds[j])
        throw std::invalid_argument("seed " + seed_text(seeds[i]) + " is given twice");
  check_set_names(plan.sets);
  // No set: one job per key and seed, as the plain request says.
  std::vector<const ParameterSet*> sets;
  for (const ParameterSet& set : plan.sets) sets.push_back(&set);
  if (sets.empty()) sets.push_back(nullptr);
  std::vector<v1::SubmitJobRequest> out;
  std::vector<std::string> keys;
  auto add_key = [&](const std::string& key) {
    check_study_word("scene key", key);
    if (std::find(keys.begin(), keys.end(), key) != keys.end())
      throw std::invalid_argument("'" + key + "' is in the study twice");
    keys.push_back(key);
  };
  if (!plan.scenes.empty()) {
    if (!plan.presets.empty()) throw std::invalid_argument("give presets or scene files, not both");
    for (const v1::Scene& scene : plan.scenes) {
      add_key(scene.name());
      if (!scene.has_channel())
        throw std::invalid_argument("scene '" + scene.name() +
                                    "' has no channel: a study measures channel flows");
      const std::vector<std::uint64_t> own = {scene.channel().has_seed() ? scene.channel().seed()
                                                                         : 1};
      for (const ParameterSet* set : sets)
        for (std::uint64_t seed : seeds.empty() ? own : seeds) {
          v1::SubmitJobRequest r = member_request(plan, scene.name(), set, seed);
          r.clear_preset();
          *r.mutable_scene() = scene;
          r.mutable_scene()->mutable_channel()->set_seed(seed);
          out.push_back(std::move(r));
        }
    }
    return out;
  }
  if (seeds.empty()) seeds = {1};
  for (const std::string& preset : plan.presets.empty() ? paper_study_presets() : plan.presets) {
    add_key(preset);
    for (const ParameterSet* set : sets)
      for (std::uint64_t seed : seeds) {
        v1::SubmitJobRequest r = member_request(plan, preset, set, seed);
        v1::PresetSpec& p = *r.mutable_preset();
        p.set_name(preset);
        p.set_seed(seed);
        out.push_back(std::move(r));
      }
  }
  return out;
}

std::string StudyMember::case_name() const { return set.empty() ? key : key + "@" + set; }

std::string StudyMember::file_stem() const { return case_name() + "-seed-" + seed_text(seed); }

std::optional<StudyMember> study_member(std::string_view name, std::string_view request_id) {
  const std::string prefix = study_prefix(name);
  if (!request_id.starts_with(prefix)) return std::nullopt;
  std::string_view rest = request_id.substr(prefix.size());
  const auto colon = rest.rfind(":seed-");
  if (colon == std::string_view::npos || colon == 0) return std::nullopt;
  StudyMember m;
  m.key = rest.substr(0, colon);
  const std::string_view digits = rest.substr(colon + 6);
  const auto [end, ec] = std::from_chars(digits.data(), digits.data() + digits.size(), m.seed);
  if (digits.empty() || ec != std::errc() || end != digits.data() + digits.size())
    return std::nullopt;
  if (m.key.find(':') != std::string::npos) return std::nullopt;
  if (const auto at = m.key.find('@'); at != std::string::npos) {
    m.set = m.key.substr(at + 1);
    m.key.resize(at);
    if (m.key.empty() || m.set.empty() || m.set.find('@') != std::string::npos) return std::nullopt;
  }
  return m;
}

std::vector<StudyJob> study_jobs(std::string_view name, const std::vector<v1::Job>& jobs) {
  std::vector<StudyJob> out;
  for (const v1::Job& j : jobs)
    if (std::optional<StudyMember> m = study_member(name, j.request_id())) out.push_back({*m, j});
  // Oldest first: the order they were submitted in, which is the order they run.
  std::stable_sort(out.begin(), out.end(), [](const StudyJob& a, const StudyJob& b) {
    return a.job.created() < b.job.created();
  });
  return out;
}

std::vector<std::string> study_lines(const std::vector<StudyJob>& jobs) {
  std::size_t width = 0;
  for (const StudyJob& j : jobs) width = std::max(width, j.member.case_name().size());
  std::vector<std::string> lines;
  for (const StudyJob& j : jobs) {
    std::string key = j.member.case_name();
    key.resize(width, ' ');
    char head[64];
    std::snprintf(head, sizeof head, "  seed %-3s %-10s ", seed_text(j.member.seed).c_str(),
                  v1::JobState_Name(j.job.state()).c_str());
    std::string line = key + head;
    if (j.job.state() == v1::RUNNING && j.job.has_progress()) {
      line += progress_line(j.job.progress());
    } else if (j.job.state() == v1::SUCCEEDED) {
      line += "done";
      if (j.job.finished() > 0 && j.job.started() > 0)
        line += " in " + format_duration(j.job.finished() - j.job.started());
    } else if (j.job.state() == v1::FAILED || j.job.state() == v1::CANCELLED) {
      line += j.job.error();
    }
    lines.push_back(line + "  [" + j.job.id() + "]");
  }
  return lines;
}

std::optional<double> study_time_left(const std::vector<StudyJob>& jobs) {
  double running_total = 0.0, running_grains = 0.0, left = 0.0, queued_grains = 0.0;
  int running = 0, estimated = 0;
  for (const StudyJob& j : jobs) {
    if (j.job.state() == v1::RUNNING) {
      ++running;
      const v1::Progress& p = j.job.progress();
      if (j.job.has_progress() && p.eta_seconds() >= 0.0 && p.end_time() > 0.0) {
        ++estimated;
        left += p.eta_seconds();
        running_total += p.wall_seconds() + p.eta_seconds();
        running_grains += static_cast<double>(j.job.grains());
      }
    } else if (j.job.state() == v1::QUEUED) {
      queued_grains += static_cast<double>(j.job.grains());
    }
  }
  if (running == 0 && queued_grains == 0.0) return 0.0;
  if (estimated == 0 || running_grains <= 0.0) return std::nullopt;
  left += queued_grains * running_total / running_grains;
  return left / running;
}

std::string study_summary(std::string_view name, const std::vector<StudyJob>& jobs) {
  std::map<v1::JobState, int> n;
  for (const StudyJob& j : jobs) ++n[j.job.state()];
  std::string out = "study " + std::string(name) + ": " + std::to_string(n[v1::SUCCEEDED]) +
                    " of " + std::to_string(jobs.size()) + " succeeded";
  for (v1::JobState s : {v1::RUNNING, v1::QUEUED, v1::FAILED, v1::CANCELLED}) {
    if (n[s] == 0) continue;
    std::string state = v1::JobState_Name(s);
    std::transform(state.begin(), state.end(), state.begin(),
                   [](unsigned char c) { return static_cast<char>(std::tolower(c)); });
    out += ", " + std::to_string(n[s]) + " " + state;
  }
  if (study_finished(jobs)) return out;
  const std::optional<double> left = study_time_left(jobs);
  return out + "; time left " + (left ? "~" + format_duration(*left) : std::string("unknown"));
}

bool study_finished(const std::vector<StudyJob>& jobs) {
  return std::all_of(jobs.begin(), jobs.end(),
                     [](const StudyJob& j) { return terminal(j.job.state()); });
}

namespace {

using google::protobuf::Struct;
using google::protobuf::Value;

Value text(const std::string& s) {
  Value v;
  v.set_string_value(s);
  return v;
}
Value number(double x) {
  Value v;
  v.set_number_value(x);
  return v;
}

Value file_value(const std::optional<FetchedFile>& f) {
  Value v;
  if (!f) {
    v.set_null_value(google::protobuf::NULL_VALUE);
    return v;
  }
  auto& m = *v.mutable_struct_value()->mutable_fields();
  m["name"] = text(f->name);
  m["bytes"] = number(static_cast<double>(f->bytes));
  m["sha256"] = text(f->sha256);
  if (!f->frame_fields.empty()) {
    Value list;
    for (const std::string& name : f->frame_fields)
      *list.mutable_list_value()->add_values() = text(name);
    m["frame_fields"] = list;
  }
  if (f->partial) m["partial"].set_bool_value(true);
  return v;
}

std::optional<FetchedFile> file_of(const Struct& job, const char* key) {
  const auto it = job.fields().find(key);
  if (it == job.fields().end() || !it->second.has_struct_value()) return std::nullopt;
  const auto& f = it->second.struct_value().fields();
  FetchedFile out;
  if (auto n = f.find("name"); n != f.end()) out.name = n->second.string_value();
  if (auto b = f.find("bytes"); b != f.end())
    out.bytes = static_cast<std::uint64_t>(b->second.number_value());
  if (auto s = f.find("sha256"); s != f.end()) out.sha256 = s->second.string_value();
  if (auto l = f.find("frame_fields"); l != f.end() && l->second.has_list_value())
    for (const Value& name : l->second.list_value().values())
      out.frame_fields.push_back(name.string_value());
  if (auto p = f.find("partial"); p != f.end()) out.partial = p->second.bool_value();
  if (out.name.empty() || out.sha256.empty()) return std::nullopt;
  return out;
}

}  // namespace

std::string study_manifest_json(std::string_view name, std::string_view server, double fetched_at,
                                const std::vector<FetchedJob>& jobs, const std::string& earlier,
                                const std::function<bool(const FetchedFile&)>& still_there) {
  Struct root;
  auto& top = *root.mutable_fields();
  top["study"] = text(std::string(name));
  top["server"] = text(std::string(server));
  top["fetched_at"] = number(fetched_at);
  top["request_id_prefix"] = text(study_prefix(name));
  Value list;
  for (const FetchedJob& f : jobs) {
    const v1::Job& j = f.job.job;
    Value v;
    auto& m = *v.mutable_struct_value()->mutable_fields();
    m["key"] = text(f.job.member.key);
    if (!f.job.member.set.empty()) m["set"] = text(f.job.member.set);
    m["seed"] = number(static_cast<double>(f.job.member.seed));
    m["id"] = text(j.id());
    m["request_id"] = text(j.request_id());
    m["label"] = text(j.label());
    m["scene_name"] = text(j.scene_name());
    m["state"] = text(v1::JobState_Name(j.state()));
    m["grains"] = number(static_cast<double>(j.grains()));
    m["threads"] = number(j.threads());
    m["attempts"] = number(j.attempts());
    m["created"] = number(j.created());
    m["started"] = number(j.started());
    m["finished"] = number(j.finished());
    m["error"] = text(j.error());
    m["result_bytes"] = number(static_cast<double>(j.result_bytes()));
    m["result_sha256"] = text(j.result_sha256());
    m["summary"] = file_value(f.summary);
    m["result"] = file_value(f.result);
    *list.mutable_list_value()->add_values() = v;
  }
  // An earlier fetch's members this one has no job for, their files in place.
  Struct before;
  if (!earlier.empty() && google::protobuf::util::JsonStringToMessage(earlier, &before).ok()) {
    const auto from = before.fields().find("server");
    const auto it = before.fields().find("jobs");
    if (it != before.fields().end() && it->second.has_list_value()) {
      for (const Value& v : it->second.list_value().values()) {
        if (!v.has_struct_value()) continue;
        const auto& f = v.struct_value().fields();
        const auto key = f.find("key"), seed = f.find("seed"), set = f.find("set");
        if (key == f.end() || seed == f.end()) continue;
        const std::string set_name = set == f.end() ? "" : set->second.string_value();
        const bool covered = std::any_of(jobs.begin(), jobs.end(), [&](const FetchedJob& j) {
          return j.job.member.key == key->second.string_value() && j.job.member.set == set_name &&
                 static_cast<double>(j.job.member.seed) == seed->second.number_value();
        });
        if (covered) continue;
        const std::optional<FetchedFile> summary = file_of(v.struct_value(), "summary");
        const std::optional<FetchedFile> result = file_of(v.struct_value(), "result");
        if (!summary && !result) continue;
        if (still_there &&
            ((summary && !still_there(*summary)) || (result && !still_there(*result))))
          continue;
        Value kept = v;
        auto& m = *kept.mutable_struct_value()->mutable_fields();
        if (m.find("from_server") == m.end() && from != before.fields().end())
          m["from_server"] = from->second;
        *list.mutable_list_value()->add_values() = kept;
      }
    }
  }
  if (!list.has_list_value()) list.mutable_list_value();
  top["jobs"] = list;
  google::protobuf::util::JsonPrintOptions options;
  options.add_whitespace = true;
  std::string out;
  const auto status = google::protobuf::util::MessageToJsonString(root, &out, options);
  if (!status.ok()) throw std::runtime_error("study.json: " + std::string(status.message()));
  return out;
}

std::vector<RecordedFiles> study_manifest_files(const std::string& json) {
  Struct root;
  if (!google::protobuf::util::JsonStringToMessage(json, &root).ok()) return {};
  const auto it = root.fields().find("jobs");
  if (it == root.fields().end() || !it->second.has_list_value()) return {};
  std::vector<RecordedFiles> out;
  for (const Value& v : it->second.list_value().values()) {
    if (!v.has_struct_value()) continue;
    const Struct& job = v.struct_value();
    RecordedFiles r;
    if (auto id = job.fields().find("id"); id != job.fields().end())
      r.job_id = id->second.string_value();
    r.summary = file_of(job, "summary");
    r.result = file_of(job, "result");
    if (!r.job_id.empty()) out.push_back(std::move(r));
  }
  return out;
}

}  // namespace granflow::client
