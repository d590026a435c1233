#include "resolve.hpp"

#include <algorithm>
#include <cmath>
#include <sstream>

#include "granflow/accuracy.hpp"
#include "granflow/guard.hpp"
#include "granflow/measure/fields.hpp"
#include "granflow/scenefile.hpp"
#include "text.hpp"

namespace granflow::server {
namespace {

std::string number(double x) {
  std::ostringstream s;
  s << x;
  return s.str();
}

ServerError invalid(const std::string& field, const std::string& message) {
  return {Problem::invalid_argument, field + ": " + message};
}

// A count the request asks for (threads, ranks), within 1 and the server's
// `flag` limit; compared as the unsigned number it is (2^31 cast to int is
// negative).
int bounded_count(const char* field, std::uint32_t asked, int most, const char* flag) {
  if (asked < 1 || asked > static_cast<std::uint32_t>(most))
    throw invalid(field, std::string("must be between 1 and this server's ") + flag + " " +
                             std::to_string(most) + ", got " + std::to_string(asked));
  return static_cast<int>(asked);
}

// The preset with its overrides, as a proto scene.
v1::Scene preset_with_overrides(const v1::PresetSpec& p) {
  if (p.name().empty())
    throw invalid("preset.name", "is empty; give one of granflow-engine presets");
  PresetOptions o;
  if (p.has_depth()) o.depth = p.depth();
  if (p.has_duration()) o.duration = p.duration();
  if (p.has_output_interval()) o.output_interval = p.output_interval();
  if (p.has_seed()) o.seed = p.seed();
  v1::Scene scene;
  try {
    scene = preset_scene(p.name(), o);
  } catch (const SceneError& e) {
    // preset_scene names its option ("preset", "depth", ...): under preset.
    const std::string field = e.field() == "preset" ? "preset.name" : "preset." + e.field();
    throw invalid(field, e.message());
  }
  if (p.has_inserts()) {
    const v1::InsertOverride& in = p.inserts();
    v1::ChannelScene& ch = *scene.mutable_channel();
    // The preset's own inserts give the defaults of D and L.
    const double d = in.has_diameter() ? in.diameter()
                     : ch.inserts_size() ? ch.inserts(0).diameter()
                                         : 15.0;
    const double l = in.has_height()     ? in.height()
                     : ch.inserts_size() ? ch.inserts(0).height()
                                         : 15.0;
    const double width = ch.has_width() ? ch.width() : 50.0, w = 0.5 * width;
    std::vector<double> xs(in.x().begin(), in.x().end());
    if (xs.empty()) {
      if (in.count() == 1) xs = {w};
      else if (in.count() == 2) xs = {0.5 * w, 1.5 * w};
      else if (in.count() > 2)
        throw invalid("preset.inserts.x", "give the x positions of " + std::to_string(in.count()) +
                                              " inserts (the paper's layouts are for 1 or 2)");
    } else if (xs.size() != in.count()) {
      throw invalid("preset.inserts.x", std::to_string(xs.size()) + " positions for count " +
                                            std::to_string(in.count()));
    }
    ch.clear_inserts();
    for (double x : xs) {
      v1::Insert* i = ch.add_inserts();
      i->set_x(x);
      i->set_height(l);
      i->set_diameter(d);
    }
  }
  return scene;
}

// The request's scene (a full scene or a preset with overrides), changed by
// `edit`, converted and validated; `prefix` says which ("scene" or "preset")
// for the messages.
template <class Request, class Edit>
Scene request_scene(const Request& request, v1::Scene& proto, std::string& prefix, Edit&& edit) {
  switch (request.scene_spec_case()) {
    case Request::kScene:
      proto = request.scene();
      prefix = "scene";
      break;
    case Request::kPreset:
      proto = preset_with_overrides(request.preset());
      prefix = "preset";
      break;
    default:
      throw invalid("scene_spec", "give a scene or a preset");
  }
  edit(proto);
  try {
    return scene_from_proto(proto);
  } catch (const SceneError& e) {
    // For a preset the path is in the scene the preset made (and overrides
    // changed): "preset: scene.channel.inserts[0].x: ...".
    const std::string path = "scene" + (e.field().empty() ? "" : "." + e.field());
    throw invalid(prefix == "scene" ? path : "preset (" + path + ")", e.message());
  }
}

// The request's scene settings (a parameter study's set), checked and put
// into the scene in order. A bad path or value names the setting and its path;
// a value out of the field's bounds is the scene validation's to name.
template <class Request>
void apply_settings(const Request& request, v1::Scene& proto) {
  const auto& settings = request.settings();
  if (settings.size() > kMaxSettings)
    throw invalid("settings", std::to_string(settings.size()) + " entries; at most " +
                                  std::to_string(kMaxSettings));
  for (int i = 0; i < settings.size(); ++i) {
    const std::string where = "settings[" + std::to_string(i) + "]";
    check_text(where + ".path", settings[i].path(), kMaxSettingPathBytes);
    check_text(where + ".value", settings[i].value(), kMaxSettingValueBytes);
    try {
      apply_setting(proto, settings[i]);
    } catch (const SceneError& e) {
      throw invalid(where + " (" + printable(settings[i].path()) + ")", e.message());
    }
  }
}

// ---- what a request may hold, checked before anything is built from it ----

void check_strings(const v1::SubmitJobRequest& request) {
  check_text("request_id", request.request_id(), kMaxRequestIdBytes);
  check_text("label", request.label(), kMaxLabelBytes);
  if (request.snapshot_fields_size() > kMaxFieldListEntries)
    throw invalid("snapshot_fields", std::to_string(request.snapshot_fields_size()) +
                                         " entries; at most " +
                                         std::to_string(kMaxFieldListEntries));
  for (int i = 0; i < request.snapshot_fields_size(); ++i)
    check_text("snapshot_fields[" + std::to_string(i) + "]", request.snapshot_fields(i),
               kMaxNameBytes);
  if (request.scene_spec_case() == v1::SubmitJobRequest::kPreset)
    check_text("preset.name", request.preset().name(), kMaxNameBytes);
  if (request.scene_spec_case() != v1::SubmitJobRequest::kScene) return;
  const v1::Scene& s = request.scene();
  check_text("scene.name", s.name(), kMaxSceneNameBytes);
  // The lists are bounded by the engine's validation (granflow/scene.hpp); the
  // names in them here, before any of them is copied.
  if (static_cast<std::size_t>(s.species_size()) <= kMaxSpecies)
    for (int i = 0; i < s.species_size(); ++i)
      check_text("scene.species[" + std::to_string(i) + "].name", s.species(i).name(),
                 kMaxNameBytes);
  if (static_cast<std::size_t>(s.walls_size()) <= kMaxWalls)
    for (int i = 0; i < s.walls_size(); ++i)
      check_text("scene.walls[" + std::to_string(i) + "].name", s.walls(i).name(), kMaxNameBytes);
}

// The grains a scene asks for, summed in floating point (uint64 counts can sum
// past 2^64), from the proto, before the scene is converted.
double requested_grains(const v1::Scene& s) {
  double n = static_cast<double>(s.grains_size());
  for (const v1::RandomFill& f : s.fills())
    for (const v1::SpeciesCount& c : f.counts()) n += static_cast<double>(c.count());
  if (s.has_channel())
    for (const v1::SpeciesCount& c : s.channel().counts()) n += static_cast<double>(c.count());
  return n;
}

ServerError over(const std::string& field, const std::string& what, double limit,
                 const char* flag) {
  return {Problem::resource_exhausted, field + ": " + what + ", over this server's limit of " +
                                           number(limit) + " (" + flag + ")"};
}

// The request's MeasureSpec put into the scene's measure section, its values
// checked here under the request's names (before the engine would check them
// under the scene's).
void apply_measure(const v1::MeasureSpec& m, v1::Scene& proto) {
  if (!m.has_bin_size() && !m.has_average_window()) return;
  if (!proto.has_channel())
    throw invalid("measure", "bin_size and average_window apply to channel scenes only");
  v1::Measure& section = explicit_measure(proto);
  if (m.has_bin_size()) {
    const double bin = m.bin_size();
    if (!(bin > 0.0) || !std::isfinite(bin))
      throw invalid("measure.bin_size", "must be a finite number > 0, got " + number(bin));
    if (!section.has_fields())
      throw invalid("measure.bin_size", "the scene's measure section has no fields to bin");
    if (section.fields().has_bin_size())
      throw invalid("measure.bin_size", "the scene sets measure.fields.bin_size too; give one");
    const v1::ChannelScene& c = proto.channel();
    const double width = c.has_width() ? c.width() : ChannelSpec{}.width;
    const double height = c.has_height() ? c.height() : ChannelSpec{}.height;
    const double bins = measure::channel_bin_count(width, height, bin);
    if (bins > kMaxBins)
      throw ServerError(Problem::resource_exhausted,
                        "measure.bin_size: " + number(bin) + " makes " + number(bins) +
                            " bins of the channel's " + number(width) + " x " + number(height) +
                            "; at most " + number(kMaxBins));
    section.mutable_fields()->set_bin_size(bin);
  }
  if (m.has_average_window()) {
    const double w = m.average_window();
    if (!(w > 0.0) || !std::isfinite(w))
      throw invalid("measure.average_window", "must be a finite number > 0, got " + number(w));
    const double interval = proto.run().has_output_interval() ? proto.run().output_interval()
                                                              : RunSpec{}.output_interval;
    if (w < interval)
      throw invalid("measure.average_window", number(w) + " is shorter than run.output_interval " +
                                                  number(interval) +
                                                  ": a window would hold no frame");
    if (!section.has_averages())
      throw invalid("measure.average_window", "the scene's measure section has no averages");
    if (section.averages().has_window())
      throw invalid("measure.average_window",
                    "the scene sets measure.averages.window too; give one");
    section.mutable_averages()->set_window(w);
  }
}

}  // namespace

v1::SuggestTimeStepResponse suggest(const v1::SuggestTimeStepRequest& request) {
  v1::Scene proto;
  std::string prefix;
  const Scene scene =
      request_scene(request, proto, prefix, [&](v1::Scene& p) { apply_settings(request, p); });
  TimeStepSuggestion s;
  try {
    s = suggest_time_step(scene, request.quantity(), request.accuracy());
  } catch (const SceneError& e) {
    // "quantity" and "accuracy" are the request's fields; any other the scene's.
    const bool own = e.field() == "quantity" || e.field() == "accuracy";
    throw invalid(own ? e.field() : prefix + "." + e.field(), e.message());
  }
  v1::SuggestTimeStepResponse out;
  out.set_time_step(s.dt);
  out.set_fraction(s.fraction);
  out.set_predicted_error(s.predicted_error);
  out.set_stability_time_scale(s.t_s);
  out.set_stiffest_pair(s.pair);
  out.set_guard_time_step_max(s.guard_dt_max);
  out.set_limited_by_guard(s.limited_by_guard);
  out.set_limited_by_range(s.limited_by_range);
  out.set_definition(std::string(error_model(s.quantity).definition));
  return out;
}

ResolvedJob resolve(const v1::SubmitJobRequest& request, const Config& config) {
  check_strings(request);
  v1::Scene proto;
  std::string prefix;
  // A preset's size is known only once it is made; a scene's grains are
  // checked before converting it (the conversion copies every count).
  if (request.scene_spec_case() == v1::SubmitJobRequest::kScene &&
      requested_grains(request.scene()) > static_cast<double>(config.max_grains))
    throw over("scene", number(requested_grains(request.scene())) + " grains",
               static_cast<double>(config.max_grains), "--max-grains");
  const Scene scene = request_scene(request, proto, prefix, [&](v1::Scene& p) {
    apply_settings(request, p);
    apply_measure(request.measure(), p);
  });

  ResolvedJob job;
  job.scene_json = scene_to_json(proto);
  job.scene_name = scene.name;

  // Sizes in floating point, against the limits, before any becomes an integer.
  const double grains = requested_grains(proto);
  if (grains > static_cast<double>(config.max_grains))
    throw over(prefix, number(grains) + " grains", static_cast<double>(config.max_grains),
               "--max-grains");
  if (!(grains >= 1.0))
    throw invalid(prefix, "the scene holds no grain: give a channel's counts, a fill or grains");
  job.grains = static_cast<std::uint64_t>(grains);
  const double dt = scene.run.time_step;
  const double flow_steps = scene.run.duration / dt;
  if (!(flow_steps >= 1.0))
    throw invalid(prefix + (prefix == "scene" ? ".run.duration" : " (scene.run.duration)"),
                  number(scene.run.duration) + " is shorter than one time step (" + number(dt) +
                      "): the job would run no step");
  const double settle = scene.channel ? scene.channel->settle_max_time / dt : 0.0;
  if (flow_steps + settle > static_cast<double>(config.max_steps))
    throw over(prefix,
               "up to " + number(flow_steps + settle) + " steps (run.duration" +
                   (scene.channel ? " + channel.settle_max_time" : "") + " over run.time_step)",
               static_cast<double>(config.max_steps), "--max-steps");
  job.steps = static_cast<std::int64_t>(std::ceil(flow_steps + settle));

  // Frames: at t = 0, every output_interval, and at the end.
  const double frames = std::floor(scene.run.duration / scene.run.output_interval) + 2.0;
  // The binned fields' bins, if the scene measures them (validate() has
  // bounded them by the engine's limit).
  double bins = 0.0;
  const MeasureSpec measure = scene.measure.value_or(MeasureSpec{});
  if (scene.channel && measure.fields) {
    const double bin = measure.fields->bin_size;
    bins = measure::channel_bin_count(scene.channel->width, scene.channel->height, bin);
    if (bins > kMaxBins)
      throw ServerError(Problem::resource_exhausted,
                        prefix + ".measure.fields.bin_size: " + number(bin) + " makes " +
                            number(bins) + " bins of the channel's " +
                            number(scene.channel->width) + " x " + number(scene.channel->height) +
                            "; at most " + number(kMaxBins));
  }
  // Per frame: positions, velocities, angular velocities (3 doubles each) and
  // the binned fields (one double per field and bin; the averages add a few windows);
  // and the file's fixed part, the first chunks of its ~130 datasets (up to
  // 64 KiB each: a 60-grain channel of 11 frames writes 7.7 MB).
  const double fields = static_cast<double>(measure::kFieldCount);
  const double bytes = frames * (grains * 72.0 + bins * fields * 8.0) +
                       4.0 * bins * fields * 8.0 * 4.0 + 8.0 * 1048576.0;
  if (bytes > static_cast<double>(config.max_output_bytes))
    throw ServerError(Problem::resource_exhausted,
                   prefix + ": the result file would be about " + number(bytes / 1048576.0) +
                       " MiB (" + number(frames) + " frames), over this server's limit of " +
                       std::to_string(config.max_output_bytes >> 20) +
                       " MiB (--max-output-bytes); raise run.output_interval");
  job.output_bytes_estimate = static_cast<std::int64_t>(bytes);
  if (request.has_ranks())
    job.ranks = bounded_count("ranks", request.ranks(), config.max_ranks_per_job,
                              "--max-ranks-per-job");
  // Memory: the grains' arrays, neighbour lists and contact history (measured:
  // ~3 kB per grain in the paper's channel, 4 kB taken), the fields' sampler
  // and averager (~6 copies of the fields per bin), and the process itself.
  // Over ranks, every rank holds the whole set (rank 0's mirror, and what each
  // settles) beside its share: twice one process's, on each.
  const double per_process =
      grains * 4096.0 * (job.ranks > 1 ? 2.0 : 1.0) + bins * fields * 8.0 * 6.0 + 256.0 * 1048576.0;
  const double memory = per_process * job.ranks;
  if (memory > static_cast<double>(config.max_memory_bytes))
    throw ServerError(Problem::resource_exhausted,
                   prefix + ": the engine would need about " + number(memory / 1048576.0) +
                       " MiB, over this server's limit of " +
                       std::to_string(config.max_memory_bytes >> 20) + " MiB (--max-memory-bytes)");
  job.memory_estimate = static_cast<std::int64_t>(memory);

  job.threads = config.threads_per_job;
  if (request.has_threads())
    job.threads = bounded_count("threads", request.threads(), config.threads_per_job,
                                "--threads-per-job");

  // The engine's own refusals, at submit rather than after the queue: the
  // time-step guard (granflow/guard.hpp) on the scene's stiffest contact.
  try {
    enforce_time_step(guard_time_scales(scene));
  } catch (const SceneError& e) {
    const std::string path = "scene" + (e.field().empty() ? "" : "." + e.field());
    throw invalid(prefix == "scene" ? path : "preset (" + path + ")", e.message());
  }

  if (request.snapshot_fields_size() > 0) {
    if (!scene.channel)
      throw invalid("snapshot_fields", "binned fields are measured in channel scenes only");
    if (!measure.fields)
      throw invalid("snapshot_fields", "the scene's measure section has no fields to send");
    const std::string list = field_list("snapshot_fields", request.snapshot_fields());
    job.engine_flags.insert(job.engine_flags.end(), {"--snapshot-fields", list});
  }
  return job;
}

std::string field_list(const std::string& field,
                       const google::protobuf::RepeatedPtrField<std::string>& names) {
  if (names.size() > kMaxFieldListEntries)
    throw invalid(field, std::to_string(names.size()) + " entries; at most " +
                             std::to_string(kMaxFieldListEntries));
  std::string known, list;
  for (measure::Field f : measure::kAllFields)
    known += (known.empty() ? "" : ", ") + std::string(measure::field_name(f));
  std::vector<std::string> seen;  // duplicates are named once
  for (int i = 0; i < names.size(); ++i) {
    const std::string where = field + "[" + std::to_string(i) + "]";
    const std::string& name = names.Get(i);
    check_text(where, name, kMaxNameBytes);
    bool ok = false;
    for (measure::Field f : measure::kAllFields) ok = ok || measure::field_name(f) == name;
    if (!ok)
      throw invalid(where, "unknown field '" + printable(name) + "'; the fields are " + known);
    if (std::find(seen.begin(), seen.end(), name) != seen.end()) continue;
    seen.push_back(name);
    list += (list.empty() ? "" : ",") + name;
  }
  return list;
}

}  // namespace granflow::server
