// The one converter from the proto schema to the engine scene. Absent fields
// keep the defaults of the engine structs (scene.hpp and the law specs), so those
// defaults live in one place; the proto only says what was given.
#include "granflow/scenefile.hpp"

#include <google/protobuf/util/json_util.h>

#include <algorithm>
#include <cerrno>
#include <charconv>
#include <cmath>
#include <cstring>
#include <fstream>
#include <sstream>
#include <stdexcept>
#include <type_traits>
#include <utility>
#include <variant>

#include "granflow/measure/component.hpp"
#include "granflow/scene_fields.hpp"
#include "granflow/v1/scene.pb.h"

namespace granflow {
namespace {

Vec3 to_vec(const v1::Vec3& v) { return {v.x(), v.y(), v.z()}; }

// A message field: absent keeps `fallback`.
Vec3 vec_or(bool has, const v1::Vec3& v, const Vec3& fallback) {
  return has ? to_vec(v) : fallback;
}

std::string at(const std::string& base, int i) { return base + "[" + std::to_string(i) + "]"; }

// A law's spec from its message, through the law's field table
// (contact/law_fields.hpp): an absent field keeps the spec's default.
template <class Spec>
Spec law_from_message(const google::protobuf::Message& m) {
  Spec spec;
  const google::protobuf::Descriptor* d = m.GetDescriptor();
  const google::protobuf::Reflection* r = m.GetReflection();
  for (const LawField<Spec>& f : Spec::fields()) {
    const google::protobuf::FieldDescriptor* fd = d->FindFieldByName(f.name);
    if (!fd)
      throw std::logic_error(std::string(Spec::name) + ": no field " + f.name + " in " +
                             d->full_name());
    if (fd->has_presence() && !r->HasField(m, fd)) continue;
    std::visit(
        [&](auto member) {
          using T = std::remove_reference_t<decltype(spec.*member)>;
          if constexpr (std::is_same_v<T, bool>)
            spec.*member = r->GetBool(m, fd);
          else
            spec.*member = r->GetDouble(m, fd);
        },
        f.member);
  }
  return spec;
}

// "linear, hertz_mindlin": the registered laws' names.
template <std::size_t... I>
std::string law_names(std::index_sequence<I...>) {
  std::string out;
  ((out += std::string(I ? ", " : "") + std::variant_alternative_t<I, ContactLawSpec>::name), ...);
  return out;
}

// The oneof member named by a registered law's name (contact/laws.hpp):
// every row of the registry, none written out here.
template <std::size_t I = 0>
ContactLawSpec to_law(const v1::ContactLaw& p, const std::string& field) {
  if constexpr (I == std::variant_size_v<ContactLawSpec>) {
    throw SceneError(
        field, "no contact law given: set one of " +
                   law_names(std::make_index_sequence<std::variant_size_v<ContactLawSpec>>{}));
  } else {
    using Spec = std::variant_alternative_t<I, ContactLawSpec>;
    const google::protobuf::FieldDescriptor* fd = p.GetDescriptor()->FindFieldByName(Spec::name);
    if (!fd) throw std::logic_error(std::string("ContactLaw has no member ") + Spec::name);
    if (p.GetReflection()->HasField(p, fd))
      return law_from_message<Spec>(p.GetReflection()->GetMessage(p, fd));
    return to_law<I + 1>(p, field);
  }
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

// A section's number fields from its message, through its field table
// (scene_fields.hpp): an absent field keeps the struct's default.
template <class Spec, std::size_t N>
void fill(Spec& spec, const google::protobuf::Message& m,
          const std::array<SceneField<Spec>, N>& fields) {
  const google::protobuf::Descriptor* d = m.GetDescriptor();
  const google::protobuf::Reflection* r = m.GetReflection();
  for (const SceneField<Spec>& f : fields) {
    const google::protobuf::FieldDescriptor* fd = d->FindFieldByName(f.name);
    if (!fd) throw std::logic_error(std::string("no field ") + f.name + " in " + d->full_name());
    if (fd->has_presence() && !r->HasField(m, fd)) continue;
    std::visit(
        [&](auto member) {
          using T = std::remove_reference_t<decltype(spec.*member)>;
          if constexpr (std::is_same_v<T, std::int64_t>)
            spec.*member = r->GetInt64(m, fd);
          else if constexpr (std::is_same_v<T, int>)
            spec.*member = r->GetInt32(m, fd);
          else if constexpr (std::is_same_v<T, std::uint64_t>)
            spec.*member = r->GetUInt64(m, fd);
          else
            spec.*member = r->GetDouble(m, fd);
        },
        f.member);
  }
}

RunSpec to_run(const v1::Scene& p) {
  RunSpec run;
  fill(run, p.run(), kRunFields);
  fill(run.health, p.run().health(), kHealthFields);
  return run;
}

ChannelSpec to_channel(const v1::ChannelScene& c) {
  ChannelSpec out;
  fill(out, c, kChannelFields);
  for (const v1::Insert& i : c.inserts()) {
    Insert insert;
    fill(insert, i, kInsertFields);
    out.inserts.push_back(insert);
  }
  for (const v1::SpeciesCount& n : c.counts()) out.counts.emplace_back(n.species(), n.count());
  return out;
}

// Only the measurements given (every member of Measure is one, by the
// registry's name), each with its given settings.
MeasureSpec to_measure(const v1::Measure& m) {
  MeasureSpec out;
  if (!m.has_fields()) out.fields.reset();
  else fill(*out.fields, m.fields(), kMeasureFieldsFields);
  if (!m.has_averages()) out.averages.reset();
  else fill(*out.averages, m.averages(), kMeasureAveragesFields);
  if (!m.has_exit()) out.exit.reset();
  else fill(*out.exit, m.exit(), kMeasureExitFields);
  out.free_surface = m.has_free_surface();
  out.escapes = m.has_escapes();
  out.bed = m.has_bed();
  out.coordination = m.has_coordination();
  return out;
}

// A channel scene derives these from its channel; giving them as well is refused.
void refuse_beside_channel(const v1::Scene& p) {
  const auto refuse = [](bool given, const std::string& field, const std::string& what) {
    if (given) {
      throw SceneError(field,
                       "a channel scene derives its " + what + " from channel; remove " + field);
    }
  };
  refuse(p.has_box(), "box", "box");
  refuse(p.walls_size() > 0, "walls", "walls");
  refuse(p.fills_size() > 0, "fills", "fill");
  refuse(p.grains_size() > 0, "grains", "grains");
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
  if (p.has_channel()) refuse_beside_channel(p);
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
  if (p.has_channel()) scene.channel = to_channel(p.channel());
  if (p.has_measure()) scene.measure = to_measure(p.measure());
  validate(scene);
  return scene;
}

namespace {

// Each absent field of the table set to the struct's default. (GCC 12 warns
// of members read through pointers of alternatives the constant table never
// holds: scene_fields.cpp says the same.)
#pragma GCC diagnostic push
#pragma GCC diagnostic ignored "-Warray-bounds"
#pragma GCC diagnostic ignored "-Wmaybe-uninitialized"
template <class Spec, std::size_t N>
void give_defaults(google::protobuf::Message& m, const std::array<SceneField<Spec>, N>& fields) {
  const Spec defaults{};
  const google::protobuf::Descriptor* d = m.GetDescriptor();
  const google::protobuf::Reflection* r = m.GetReflection();
  for (const SceneField<Spec>& f : fields) {
    const google::protobuf::FieldDescriptor* fd = d->FindFieldByName(f.name);
    if (!fd) throw std::logic_error(std::string("no field ") + f.name + " in " + d->full_name());
    if (!fd->has_presence() || r->HasField(m, fd)) continue;
    if (const auto* p = std::get_if<double Spec::*>(&f.member)) {
      r->SetDouble(&m, fd, defaults.**p);
    } else if (const auto* i = std::get_if<std::int64_t Spec::*>(&f.member)) {
      r->SetInt64(&m, fd, defaults.**i);
    } else if (const auto* n = std::get_if<int Spec::*>(&f.member)) {
      r->SetInt32(&m, fd, defaults.**n);
    } else if (const auto* u = std::get_if<std::uint64_t Spec::*>(&f.member)) {
      r->SetUInt64(&m, fd, defaults.**u);
    }
    // an absent optional<double> stays absent: its absence has a meaning
  }
}
#pragma GCC diagnostic pop

}  // namespace

void fill_defaults(v1::Scene& p) {
  give_defaults(*p.mutable_run(), kRunFields);
  give_defaults(*p.mutable_run()->mutable_health(), kHealthFields);
  if (p.has_channel()) {
    give_defaults(*p.mutable_channel(), kChannelFields);
    for (v1::Insert& i : *p.mutable_channel()->mutable_inserts()) give_defaults(i, kInsertFields);
  }
  if (p.has_measure()) {
    v1::Measure& m = *p.mutable_measure();
    if (m.has_fields()) give_defaults(*m.mutable_fields(), kMeasureFieldsFields);
    if (m.has_averages()) give_defaults(*m.mutable_averages(), kMeasureAveragesFields);
  }
}

v1::Measure& explicit_measure(v1::Scene& proto) {
  if (proto.has_measure()) return *proto.mutable_measure();
  v1::Measure& m = *proto.mutable_measure();
  // The measurements an absent section means (those a default MeasureSpec
  // asks for), each its message in Measure.
  for (const std::string& name : measure::asked(MeasureSpec{})) {
    const google::protobuf::FieldDescriptor* fd = m.GetDescriptor()->FindFieldByName(name);
    if (!fd) throw std::logic_error("Measure has no member " + name);
    m.GetReflection()->MutableMessage(&m, fd);
  }
  return m;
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

std::string settling_scene_json(const std::string& scene_json) {
  v1::Scene p = parse_scene_json(scene_json);
  p.clear_name();
  p.mutable_run()->clear_duration();
  p.mutable_run()->clear_output_interval();
  p.mutable_channel()->clear_inserts();
  p.mutable_channel()->clear_removal_margin();
  p.clear_measure();
  return scene_to_json(p);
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

namespace {

struct Preset {
  const char* name;
  std::vector<double> insert_x;  // axis positions across the channel
  double insert_height;          // L
};

// The paper's channel: 2W = 50, H = 60, d_E = 10, D = 15.
constexpr double kPaperWidth = 50.0;
constexpr double kPaperHeight = 60.0;
constexpr double kPaperDepth = 20.0;
constexpr double kPaperSlotWidth = 10.0;
constexpr double kPaperInsertDiameter = 15.0;
constexpr double kPaperGrains = 1e5;  // at depth kPaperDepth
constexpr double kMaxPresetDepth = 1e6;

const std::vector<Preset>& presets() {
  constexpr double w = kPaperWidth / 2.0;
  static const std::vector<Preset> all = {
      {"no-insert", {}, 0.0},
      {"one-insert-L15", {w}, 15.0},
      {"one-insert-L30", {w}, 30.0},
      {"one-insert-L45", {w}, 45.0},
      {"two-inserts-L15", {w / 2.0, 3.0 * w / 2.0}, 15.0},
      {"two-inserts-L30", {w / 2.0, 3.0 * w / 2.0}, 30.0},
      {"two-inserts-L45", {w / 2.0, 3.0 * w / 2.0}, 45.0},
  };
  return all;
}

// Shortest text that reads back as the same double: 20 -> "20", 2.5 -> "2.5".
std::string shortest(double v) {
  char buf[64];
  const auto res = std::to_chars(buf, buf + sizeof buf, v);
  return std::string(buf, res.ptr);
}

}  // namespace

std::vector<std::string> preset_names() {
  std::vector<std::string> names;
  for (const Preset& p : presets()) names.emplace_back(p.name);
  return names;
}

v1::Scene preset_scene(const std::string& name, const PresetOptions& options) {
  const Preset* preset = nullptr;
  for (const Preset& p : presets())
    if (name == p.name) preset = &p;
  if (!preset) {
    std::string known;
    for (const Preset& p : presets()) known.append(known.empty() ? "" : ", ").append(p.name);
    throw SceneError("preset", "\"" + name + "\" is not a preset; the presets are " + known);
  }
  const double depth = options.depth.value_or(kPaperDepth);
  if (!std::isfinite(depth) || depth <= 0.0) {
    throw SceneError("depth", shortest(depth) + " must be a finite number > 0");
  }
  // The grain count scales with the depth (5,000 per d_p): the bound keeps it
  // an exact integer (5e9 grains, beyond any server's limit).
  if (depth > kMaxPresetDepth) {
    throw SceneError("depth",
                     shortest(depth) + " is deeper than " + shortest(kMaxPresetDepth) + " d_p (" +
                         shortest(kPaperGrains * kMaxPresetDepth / kPaperDepth) + " grains)");
  }

  v1::Scene scene;
  scene.set_name(std::string(preset->name) + "-B" + shortest(depth));
  auto* gravity = scene.mutable_gravity();
  gravity->set_y(-1.0);

  auto* large = scene.add_species();
  large->set_name("large");
  large->set_diameter(1.0);
  large->set_density(1.0);
  auto* small = scene.add_species();
  small->set_name("small");
  small->set_diameter(0.5);
  small->set_density(1.0);

  // Silbert et al. (2001), the same law for grain, wall and insert contacts.
  auto* law = scene.mutable_contacts()->mutable_default_law()->mutable_linear();
  law->set_k_n(2e5);
  law->set_k_t(2.0 / 7.0 * 2e5);
  law->set_gamma_n(50.0);
  law->set_gamma_t(0.0);
  law->set_mu(0.5);

  auto* channel = scene.mutable_channel();
  channel->set_width(kPaperWidth);
  channel->set_height(kPaperHeight);
  channel->set_depth(depth);
  channel->set_slot_width(kPaperSlotWidth);
  for (double x : preset->insert_x) {
    auto* insert = channel->add_inserts();
    insert->set_x(x);
    insert->set_height(preset->insert_height);
    insert->set_diameter(kPaperInsertDiameter);
  }
  // 1:1 by number, the total scaled with the depth; at least one of each.
  const double each = std::max(1.0, std::round(kPaperGrains * depth / kPaperDepth / 2.0));
  for (const char* species : {"large", "small"}) {
    auto* count = channel->add_counts();
    count->set_species(species);
    count->set_count(static_cast<std::uint64_t>(each));
  }
  channel->set_seed(options.seed.value_or(1));

  auto* run = scene.mutable_run();
  run->set_time_step(1e-4);
  run->set_duration(options.duration.value_or(600.0));
  run->set_output_interval(options.output_interval.value_or(5.0));
  return scene;
}

}  // namespace granflow
