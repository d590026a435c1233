#include "resolve.hpp"

#include <cmath>
#include <sstream>

#include "granflow/accuracy.hpp"
#include "granflow/measure/fields.hpp"
#include "granflow/scenefile.hpp"

namespace granflow::server {
namespace {

std::string number(double x) {
  std::ostringstream s;
  s << x;
  return s.str();
}

ApiError invalid(const std::string& field, const std::string& message) {
  return {grpc::StatusCode::INVALID_ARGUMENT, field + ": " + message};
}

// The preset with its overrides, as a proto scene.
v1::Scene preset_with_overrides(const v1::PresetSpec& p) {
  if (p.name().empty()) throw invalid("preset.name", "is empty; give one of granflow-engine presets");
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
    const double l = in.has_height() ? in.height() : ch.inserts_size() ? ch.inserts(0).height() : 15.0;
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

// The request's scene (a full scene or a preset with overrides), converted and
// validated; `prefix` says which ("scene" or "preset") for the messages.
template <class Request>
Scene request_scene(const Request& request, v1::Scene& proto, std::string& prefix) {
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
  try {
    return scene_from_proto(proto);
  } catch (const SceneError& e) {
    // For a preset the path is in the scene the preset made (and overrides
    // changed): "preset: scene.channel.inserts[0].x: ...".
    const std::string path = "scene" + (e.field().empty() ? "" : "." + e.field());
    throw invalid(prefix == "scene" ? path : "preset (" + path + ")", e.message());
  }
}

}  // namespace

v1::SuggestTimeStepResponse suggest(const v1::SuggestTimeStepRequest& request) {
  v1::Scene proto;
  std::string prefix;
  const Scene scene = request_scene(request, proto, prefix);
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
  v1::Scene proto;
  std::string prefix;
  const Scene scene = request_scene(request, proto, prefix);

  ResolvedJob job;
  job.scene_json = scene_to_json(proto);
  job.scene_name = scene.name;
  for (const ExplicitGrain& g : scene.grains) (void)g, ++job.grains;
  for (const RandomFill& f : scene.fills)
    for (const auto& [name, n] : f.counts) job.grains += n;
  if (scene.channel)
    for (const auto& [name, n] : scene.channel->counts) job.grains += n;
  const double dt = scene.run.time_step;
  double time = scene.run.duration;
  if (scene.channel) time += scene.channel->settle_max_time;
  job.steps = static_cast<std::int64_t>(std::ceil(time / dt));
  // Per frame: positions, velocities (3 doubles each), species (int), plus the
  // binned fields (about 20 doubles per bin, twice with the averages).
  const double frames = std::floor(scene.run.duration / scene.run.output_interval) + 1.0;
  const double bin = request.measure().has_bin_size() ? request.measure().bin_size() : 2.0;
  const Vec3 len = scene.box.length();
  const double bins = std::ceil(len.x() / bin) * std::ceil(len.y() / bin);
  job.output_bytes_estimate =
      static_cast<std::int64_t>(frames * (static_cast<double>(job.grains) * 52.0 + bins * 320.0));

  if (static_cast<std::int64_t>(job.grains) > config.max_grains)
    throw ApiError(grpc::StatusCode::RESOURCE_EXHAUSTED,
                   prefix + ": " + std::to_string(job.grains) +
                       " grains exceed this server's limit of " + std::to_string(config.max_grains) +
                       " (--max-grains)");
  if (job.steps > config.max_steps)
    throw ApiError(grpc::StatusCode::RESOURCE_EXHAUSTED,
                   prefix + ": up to " + std::to_string(job.steps) +
                       " steps (run.duration" + (scene.channel ? " + channel.settle_max_time" : "") +
                       " over run.time_step) exceed this server's limit of " +
                       std::to_string(config.max_steps) + " (--max-steps)");
  if (job.output_bytes_estimate > config.max_output_bytes)
    throw ApiError(grpc::StatusCode::RESOURCE_EXHAUSTED,
                   prefix + ": the result file would be about " +
                       std::to_string(job.output_bytes_estimate >> 20) + " MiB (" +
                       number(frames) + " frames), over this server's limit of " +
                       std::to_string(config.max_output_bytes >> 20) +
                       " MiB (--max-output-bytes); raise run.output_interval");

  job.threads = config.threads_per_job;
  if (request.has_threads()) {
    if (request.threads() < 1 || static_cast<int>(request.threads()) > config.threads_per_job)
      throw invalid("threads", "must be between 1 and this server's --threads-per-job " +
                                   std::to_string(config.threads_per_job) + ", got " +
                                   std::to_string(request.threads()));
    job.threads = static_cast<int>(request.threads());
  }

  const v1::MeasureSpec& m = request.measure();
  if (m.has_bin_size() || m.has_average_window()) {
    if (!scene.channel)
      throw invalid("measure", "bin_size and average_window apply to channel scenes only");
  }
  if (m.has_bin_size()) {
    if (!(m.bin_size() > 0.0) || !std::isfinite(m.bin_size()))
      throw invalid("measure.bin_size", "must be a finite number > 0, got " + number(m.bin_size()));
    job.engine_flags.insert(job.engine_flags.end(), {"--bin-size", number(m.bin_size())});
  }
  if (m.has_average_window()) {
    if (!(m.average_window() > 0.0) || !std::isfinite(m.average_window()))
      throw invalid("measure.average_window",
                    "must be a finite number > 0, got " + number(m.average_window()));
    job.engine_flags.insert(job.engine_flags.end(),
                            {"--average-window", number(m.average_window())});
  }
  if (request.snapshot_fields_size() > 0) {
    if (!scene.channel) throw invalid("snapshot_fields", "binned fields are measured in channel scenes only");
    std::string known, list;
    for (measure::Field f : measure::kAllFields)
      known += (known.empty() ? "" : ", ") + std::string(measure::field_name(f));
    for (int i = 0; i < request.snapshot_fields_size(); ++i) {
      const std::string& name = request.snapshot_fields(i);
      bool ok = false;
      for (measure::Field f : measure::kAllFields) ok = ok || measure::field_name(f) == name;
      if (!ok)
        throw invalid("snapshot_fields[" + std::to_string(i) + "]",
                      "unknown field '" + name + "'; the fields are " + known);
      list += (list.empty() ? "" : ",") + name;
    }
    job.engine_flags.insert(job.engine_flags.end(), {"--snapshot-fields", list});
  }
  return job;
}

}  // namespace granflow::server
