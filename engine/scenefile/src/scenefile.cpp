// The one converter from the proto schema to the engine scene. Absent fields
// keep the defaults of the engine structs (scene.hpp and the law specs), so those
// defaults live in one place; the proto only says what was given.
#include "granflow/scenefile.hpp"

#include <google/protobuf/util/json_util.h>

#include <cerrno>
#include <cstring>
#include <fstream>
#include <sstream>

#include "granflow/v1/scene.pb.h"

namespace granflow {
namespace {

Vec3 to_vec(const v1::Vec3& v) { return {v.x(), v.y(), v.z()}; }

// A message field: absent keeps `fallback`.
Vec3 vec_or(bool has, const v1::Vec3& v, const Vec3& fallback) {
  return has ? to_vec(v) : fallback;
}

std::string at(const std::string& base, int i) { return base + "[" + std::to_string(i) + "]"; }

LinearSpringDashpot to_law(const v1::LinearSpringDashpot& p) {
  LinearSpringDashpot s;
  if (p.has_k_n()) s.k_n = p.k_n();
  if (p.has_k_t()) s.k_t = p.k_t();
  if (p.has_gamma_n()) s.gamma_n = p.gamma_n();
  s.gamma_t = p.gamma_t();
  if (p.has_mu()) s.mu = p.mu();
  if (p.has_restitution()) s.restitution = p.restitution();
  if (p.has_contact_time()) s.contact_time = p.contact_time();
  if (p.has_tangential_stiffness_ratio())
    s.tangential_stiffness_ratio = p.tangential_stiffness_ratio();
  return s;
}

HertzMindlin to_law(const v1::HertzMindlin& p) {
  HertzMindlin s;
  if (p.has_youngs_modulus()) s.youngs_modulus = p.youngs_modulus();
  if (p.has_poisson_ratio()) s.poisson_ratio = p.poisson_ratio();
  if (p.has_restitution()) s.restitution = p.restitution();
  if (p.has_mu()) s.mu = p.mu();
  return s;
}

// One case per oneof member; the member's name is the law's Law::name.
ContactLawSpec to_law(const v1::ContactLaw& p, const std::string& field) {
  switch (p.law_case()) {
    case v1::ContactLaw::kLinear:
      return to_law(p.linear());
    case v1::ContactLaw::kHertzMindlin:
      return to_law(p.hertz_mindlin());
    case v1::ContactLaw::LAW_NOT_SET:
      break;
  }
  throw SceneError(field, "no contact law given: set one of linear, hertz_mindlin");
}

// The proto species a grain names (empty: the first), or null when there is none;
// validate() reports an unknown name.
const v1::Species* proto_species(const v1::Scene& p, const std::string& name) {
  for (const v1::Species& s : p.species())
    if (name.empty() || s.name() == name) return &s;
  return nullptr;
}

Box to_box(const v1::Scene& p) {
  Box box;
  if (!p.has_box()) return box;
  const v1::Box& b = p.box();
  box.lo = vec_or(b.has_lo(), b.lo(), box.lo);
  box.hi = vec_or(b.has_hi(), b.hi(), box.hi);
  if (b.periodic_size() == 3) {
    for (int k = 0; k < 3; ++k) box.periodic[static_cast<std::size_t>(k)] = b.periodic(k);
  } else if (b.periodic_size() != 0) {
    throw SceneError("box.periodic", "has " + std::to_string(b.periodic_size()) +
                                         " entries: give three (x, y, z) or none");
  }
  return box;
}

RunSpec to_run(const v1::Scene& p) {
  RunSpec run;
  const v1::Run& r = p.run();
  if (r.has_time_step()) run.time_step = r.time_step();
  if (r.has_duration()) run.duration = r.duration();
  if (r.has_output_interval()) run.output_interval = r.output_interval();
  if (r.has_skin()) run.skin = r.skin();
  if (r.has_time_step_fraction()) run.time_step_fraction = r.time_step_fraction();
  if (r.has_guard_impact_speed()) run.guard_impact_speed = r.guard_impact_speed();
  if (r.has_sort_every_rebuilds()) run.sort_every_rebuilds = r.sort_every_rebuilds();
  return run;
}

// The schema path protobuf's JSON parser names in its message, or "" when it
// names none (a syntax error). protobuf 3.21 writes "(path): what" for a bad
// value and "(parent) key: what" or "key: what" for an unknown key.
std::string field_from_parse_error(const std::string& message) {
  std::string path;
  std::size_t rest = 0;
  if (!message.empty() && message.front() == '(') {
    const auto close = message.find(')');
    if (close == std::string::npos) return "";
    path = message.substr(1, close - 1);
    rest = close + 1;
  }
  const auto colon = message.find(':', rest);
  if (colon == std::string::npos) return path;
  std::string key = message.substr(rest, colon - rest);
  key.erase(0, key.find_first_not_of(' '));
  if (key.empty() || key.find(' ') != std::string::npos) return path;
  return path.empty() ? key : path + "." + key;
}

}  // namespace

Scene scene_from_proto(const v1::Scene& p) {
  Scene scene;
  if (p.has_name()) scene.name = p.name();
  scene.box = to_box(p);
  scene.gravity = vec_or(p.has_gravity(), p.gravity(), scene.gravity);

  for (const v1::Species& s : p.species()) {
    Species out;
    out.name = s.name();
    if (s.has_diameter()) out.diameter = s.diameter();
    if (s.has_density()) out.density = s.density();
    scene.species.push_back(std::move(out));
  }

  for (const v1::PlaneWall& w : p.walls()) {
    PlaneWall out;
    out.name = w.name();
    out.point = vec_or(w.has_point(), w.point(), out.point);
    out.normal = vec_or(w.has_normal(), w.normal(), out.normal);
    scene.walls.push_back(std::move(out));
  }

  const v1::Contacts& c = p.contacts();
  if (c.has_default_law())
    scene.contacts.default_law = to_law(c.default_law(), "contacts.default_law");
  for (int i = 0; i < c.pairs_size(); ++i) {
    const v1::ContactPair& pair = c.pairs(i);
    const std::string path = at("contacts.pairs", i);
    if (!pair.has_law()) throw SceneError(path + ".law", "missing: every pair needs its law");
    scene.contacts.pairs.push_back({pair.a(), pair.b(), to_law(pair.law(), path + ".law")});
  }

  for (const v1::ExplicitGrain& g : p.grains()) {
    ExplicitGrain out;
    out.position = to_vec(g.position());
    out.velocity = to_vec(g.velocity());
    out.angular_velocity = to_vec(g.angular_velocity());
    out.species = g.species();
    const v1::Species* s = proto_species(p, g.species());
    if (g.has_diameter()) {
      out.diameter = g.diameter();
    } else if (s && s->has_diameter()) {
      out.diameter = s->diameter();
    }
    if (g.has_density()) {
      out.density = g.density();
    } else if (s && s->has_density()) {
      out.density = s->density();
    }
    scene.grains.push_back(std::move(out));
  }

  for (const v1::RandomFill& f : p.fills()) {
    RandomFill out;
    out.lo = vec_or(f.has_lo(), f.lo(), scene.box.lo);
    out.hi = vec_or(f.has_hi(), f.hi(), scene.box.hi);
    for (const v1::SpeciesCount& n : f.counts()) out.counts.emplace_back(n.species(), n.count());
    if (f.has_seed()) out.seed = f.seed();
    scene.fills.push_back(std::move(out));
  }

  scene.run = to_run(p);
  validate(scene);
  return scene;
}

v1::Scene parse_scene_json(const std::string& json) {
  v1::Scene proto;
  google::protobuf::util::JsonParseOptions options;
  options.ignore_unknown_fields = false;  // a misspelt field is an error, not a default
  const auto status = google::protobuf::util::JsonStringToMessage(json, &proto, options);
  if (!status.ok()) {
    const std::string message(status.message());
    throw SceneError(field_from_parse_error(message), "invalid scene JSON: " + message);
  }
  return proto;
}

Scene scene_from_json(const std::string& json) { return scene_from_proto(parse_scene_json(json)); }

Scene load_scene_file(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) {
    throw SceneError("", "cannot read scene file \"" + path + "\": " + std::strerror(errno));
  }
  std::ostringstream text;
  text << in.rdbuf();
  if (in.bad()) throw SceneError("", "cannot read scene file \"" + path + "\"");
  return scene_from_json(text.str());
}

std::string scene_to_json(const v1::Scene& proto) {
  google::protobuf::util::JsonPrintOptions options;
  options.add_whitespace = true;
  options.preserve_proto_field_names = true;
  std::string out;
  const auto status = google::protobuf::util::MessageToJsonString(proto, &out, options);
  if (!status.ok())
    throw SceneError("", "cannot write scene JSON: " + std::string(status.message()));
  return out;
}

}  // namespace granflow
