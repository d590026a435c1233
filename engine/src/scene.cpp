// validate(): everything a scene can get wrong, refused with the field's path in
// the schema and the bound it breaks. Field paths use the proto's snake_case
// names, so a message points at the line of the scene file to change.
#include "granflow/scene.hpp"

#include <algorithm>
#include <array>
#include <charconv>
#include <cmath>
#include <cstdio>
#include <numbers>
#include <set>
#include <unordered_map>
#include <utility>

#include "granflow/field_checks.hpp"
#include "granflow/scene_fields.hpp"
#include "scene_measure.hpp"

namespace granflow {
namespace {

using field_checks::check;
using field_checks::finite;
using field_checks::non_negative;
using field_checks::num;
using field_checks::positive;

constexpr const char* kAxis[3] = {"x", "y", "z"};

// Random loose packing: a random sequential fill cannot place grains beyond
// about this solids fraction.
constexpr double kRandomLoosePacking = 0.58;

// Random close packing: no settled bed of spheres is much denser than this.
constexpr double kRandomClosePacking = 0.64;

// The name contact pairs use for the walls; no species may take it.
constexpr const char* kWall = "wall";

std::string num(const Vec3& v) {
  // Appended piece by piece: GCC 12 warns falsely (-Wrestrict) on "(" + std::string.
  std::string out = "(";
  out.append(num(v.x())).append(", ").append(num(v.y())).append(", ").append(num(v.z()));
  return out.append(")");
}

// Six significant digits, for derived quantities such as volumes.
std::string approx(double v) {
  char buf[32];
  std::snprintf(buf, sizeof buf, "%.6g", v);
  return buf;
}

std::string quoted(const std::string& s) {
  std::string out = "\"";
  return out.append(s).append("\"");
}

std::string at(const std::string& base, std::size_t i) {
  return base + "[" + std::to_string(i) + "]";
}

// The number helpers test before they format: validation runs over every
// grain of a scene, and formatting a message that is not thrown costs more
// than the test itself.
void finite(const Vec3& v, const std::string& field) {
  for (int k = 0; k < 3; ++k) finite(v[k], field + "." + kAxis[k]);
}

const char* law_name(const ContactLawSpec& law) {
  return std::visit([](const auto& l) { return std::decay_t<decltype(l)>::name; }, law);
}

// Each law validates its own parameters (Law::validate, in its file); `path`
// ends in the law's oneof name, which is Law::name.
void validate_law(const ContactLawSpec& law, const std::string& path) {
  std::visit(
      [&](const auto& l) { std::decay_t<decltype(l)>::validate(l, path + "." + law_name(law)); },
      law);
}

// The first few species names (a refusal stays short whatever the scene:
// 256 species of 64-byte names made a 17 kB message).
std::string species_list(const Scene& scene) {
  constexpr std::size_t kListed = 8;
  std::string out;
  for (std::size_t i = 0; i < scene.species.size() && i < kListed; ++i)
    out += (i ? ", " : "") + quoted(scene.species[i].name);
  if (scene.species.size() > kListed)
    out += " and " + std::to_string(scene.species.size() - kListed) + " more";
  return out;
}

// The species by name, built once by validate_species.
using SpeciesNames = std::unordered_map<std::string, std::size_t>;

// The species a name refers to; `field` is where the name was given.
const Species& species_named(const Scene& scene, const SpeciesNames& names,
                             const std::string& name, const std::string& field) {
  if (name.empty()) return scene.species.front();
  if (const auto it = names.find(name); it != names.end()) return scene.species[it->second];
  throw SceneError(field,
                   quoted(name) + " names no species (species are " + species_list(scene) + ")");
}

void at_most(std::size_t n, std::size_t max, const std::string& field, const char* what) {
  check(n <= max, field,
        std::to_string(n) + " " + what + "; at most " + std::to_string(max) + " are allowed");
}

// A time over the step as an exact count: below kMaxStepCount.
void step_count(double time, double dt, const std::string& field) {
  const double steps = time / dt;
  check(steps < kMaxStepCount, field,
        num(time) + " / run.time_step " + num(dt) + " = " + approx(steps) +
            " steps; at most 1e15 (a step count must be exact in a double)");
}

// Each field's bound from its table (scene_fields.hpp), then the checks across them.
void validate_run(const RunSpec& run) {
  check_fields(run, kRunFields, "run");
  check_fields(run.health, kHealthFields, "run.health");
  step_count(run.duration, run.time_step, "run.duration");
  check(run.output_interval >= run.time_step, "run.output_interval",
        num(run.output_interval) + " is shorter than run.time_step " + num(run.time_step) +
            ": frames come at most once a step");
}

void validate_box(const Box& box) {
  finite(box.lo, "box.lo");
  finite(box.hi, "box.hi");
  for (int k = 0; k < 3; ++k) {
    check(box.hi[k] > box.lo[k], std::string("box.hi.") + kAxis[k],
          num(box.hi[k]) + " must exceed box.lo." + kAxis[k] + " = " + num(box.lo[k]));
  }
}

SpeciesNames validate_species(Scene& scene) {
  if (scene.species.empty()) scene.species.push_back(Species{"default", 1.0, 1.0});
  at_most(scene.species.size(), kMaxSpecies, "species", "species");
  SpeciesNames names;
  for (std::size_t i = 0; i < scene.species.size(); ++i) {
    const Species& s = scene.species[i];
    const std::string path = at("species", i);
    check(!s.name.empty(), path + ".name", "must not be empty");
    check(s.name != kWall, path + ".name",
          "\"wall\" is reserved: contact pairs use it for the walls");
    if (const auto [it, fresh] = names.emplace(s.name, i); !fresh) {
      throw SceneError(path + ".name", quoted(s.name) + " is taken by " +
                                           at("species", it->second) + "; names must be unique");
    }
    positive(s.diameter, path + ".diameter");
    positive(s.density, path + ".density");
  }
  return names;
}

void validate_walls(Scene& scene, const SpeciesNames& species) {
  at_most(scene.walls.size(), kMaxWalls, "walls", "walls");
  std::unordered_map<std::string, std::size_t> names;
  for (std::size_t i = 0; i < scene.walls.size(); ++i) {
    PlaneWall& w = scene.walls[i];
    const std::string path = at("walls", i);
    finite(w.point, path + ".point");
    finite(w.normal, path + ".normal");
    const double length = w.normal.norm();
    check(length > 0.0 && std::isfinite(length), path + ".normal",
          num(w.normal) + " must be a non-zero vector");
    w.normal /= length;
    if (w.name.empty()) continue;
    // (A wall named "wall" is one of all the walls that "wall" names.)
    check(species.count(w.name) == 0, path + ".name",
          quoted(w.name) + " is a species' name: contact pairs name walls and species alike");
    if (const auto [it, fresh] = names.emplace(w.name, i); !fresh) {
      throw SceneError(path + ".name", quoted(w.name) + " is taken by " + at("walls", it->second) +
                                           "; names must be unique");
    }
  }
}

void validate_contacts(const Scene& scene, const SpeciesNames& names) {
  const ContactSpec& c = scene.contacts;
  // Every species pair once, and each species against "wall" and each static
  // body (the walls and a channel's four).
  at_most(c.pairs.size(), kMaxSpecies * (kMaxSpecies + 1) / 2 + kMaxSpecies * (kMaxWalls + 5),
          "contacts.pairs", "contact pairs");
  validate_law(c.default_law, "contacts.default_law");
  std::set<std::pair<std::string, std::string>> seen;
  const std::vector<std::string> bodies = static_body_names(scene);
  std::string body_list = "\"wall\": all of them";
  for (const std::string& b : bodies) body_list += ", " + quoted(b);
  for (std::size_t i = 0; i < c.pairs.size(); ++i) {
    const ContactPairSpec& pair = c.pairs[i];
    const std::string path = at("contacts.pairs", i);
    int static_sides = 0;
    for (const auto& [name, side] : {std::pair{&pair.a, ".a"}, std::pair{&pair.b, ".b"}}) {
      const bool body =
          *name == kWall || std::find(bodies.begin(), bodies.end(), *name) != bodies.end();
      static_sides += body;
      if (body) continue;
      check(!name->empty(), path + side, "must name a species, \"wall\" or a static body");
      if (names.count(*name) == 0)
        throw SceneError(path + side, quoted(*name) + " names no species (species are " +
                                          species_list(scene) + ") and no static body (" +
                                          body_list + ")");
    }
    check(static_sides < 2, path, "two static bodies never touch");
    const auto key = std::minmax(pair.a, pair.b);
    check(seen.insert({key.first, key.second}).second, path,
          "the pair (" + quoted(pair.a) + ", " + quoted(pair.b) + ") is listed twice");
    check(pair.law.index() == c.default_law.index(), path + ".law",
          std::string("is ") + law_name(pair.law) + " but contacts.default_law is " +
              law_name(c.default_law) + "; a scene uses one kind of contact law for all pairs");
    validate_law(pair.law, path + ".law");
    const auto* linear = std::get_if<LinearSpringDashpot>(&pair.law);
    const auto* fallback = std::get_if<LinearSpringDashpot>(&c.default_law);
    if (linear && fallback)
      check(linear->limit_force == fallback->limit_force, path + ".law.linear.limit_force",
            std::string(linear->limit_force ? "true" : "false") +
                " but contacts.default_law.linear.limit_force is " +
                (fallback->limit_force ? "true" : "false") +
                "; the normal force is clamped for all of a scene's contacts or for none");
  }
}

// Tolerance for "on the plane" when a point lies exactly on a wall.
double wall_tolerance(const Box& box) { return 1e-9 * box.length().cwiseAbs().maxCoeff(); }

// The position wrapped into the box on periodic axes.
Vec3 wrapped(const Box& box, Vec3 r) {
  for (int k = 0; k < 3; ++k) {
    if (!box.periodic[k]) continue;
    const double l = box.hi[k] - box.lo[k];
    r[k] = box.lo[k] + (r[k] - box.lo[k]) - l * std::floor((r[k] - box.lo[k]) / l);
  }
  return r;
}

// Throws unless r is on the inside of every wall.
void inside_walls(const Scene& scene, const Vec3& r, const std::string& field,
                  const std::string& what) {
  for (std::size_t j = 0; j < scene.walls.size(); ++j) {
    const PlaneWall& w = scene.walls[j];
    const double d = (r - w.point).dot(w.normal);
    if (d >= -wall_tolerance(scene.box)) continue;
    const std::string wall =
        w.name.empty() ? at("walls", j) : "wall " + quoted(w.name) + " (" + at("walls", j) + ")";
    throw SceneError(field, what + " " + num(r) + " is behind " + wall +
                                ": (r - point) . normal = " + num(d) + " must be >= 0");
  }
}

void validate_grains(const Scene& scene, const SpeciesNames& names) {
  const Box& box = scene.box;
  for (std::size_t i = 0; i < scene.grains.size(); ++i) {
    const ExplicitGrain& g = scene.grains[i];
    const std::string path = at("grains", i);
    finite(g.position, path + ".position");
    finite(g.velocity, path + ".velocity");
    finite(g.angular_velocity, path + ".angular_velocity");
    positive(g.diameter, path + ".diameter");
    positive(g.density, path + ".density");
    species_named(scene, names, g.species, path + ".species");
    for (int k = 0; k < 3; ++k) {
      if (box.periodic[k]) continue;  // wrapped into the box when the world is assembled
      const double x = g.position[k];
      if (x >= box.lo[k] && x <= box.hi[k]) continue;
      throw SceneError(path + ".position." + kAxis[k],
                       num(x) + " is outside the box [" + num(box.lo[k]) + ", " + num(box.hi[k]) +
                           "] on non-periodic axis " + kAxis[k]);
    }
    inside_walls(scene, wrapped(box, g.position), path + ".position", "centre");
  }
}

void validate_fills(const Scene& scene, const SpeciesNames& names) {
  const Box& box = scene.box;
  at_most(scene.fills.size(), kMaxFills, "fills", "fills");
  for (std::size_t i = 0; i < scene.fills.size(); ++i) {
    const RandomFill& f = scene.fills[i];
    const std::string path = at("fills", i);
    finite(f.lo, path + ".lo");
    finite(f.hi, path + ".hi");
    for (int k = 0; k < 3; ++k) {
      const std::string ax = std::string(".") + kAxis[k];
      check(f.hi[k] > f.lo[k], path + ".hi" + ax,
            num(f.hi[k]) + " must exceed " + path + ".lo" + ax + " = " + num(f.lo[k]) +
                " (the region must not be empty)");
      check(f.lo[k] >= box.lo[k], path + ".lo" + ax,
            num(f.lo[k]) + " is outside the box: must be >= box.lo" + ax + " = " + num(box.lo[k]));
      check(f.hi[k] <= box.hi[k], path + ".hi" + ax,
            num(f.hi[k]) + " is outside the box: must be <= box.hi" + ax + " = " + num(box.hi[k]));
    }
    double total = 0.0;  // a sum of uint64 counts can overflow one
    double grain_volume = 0.0;
    double d_max = 0.0;
    for (std::size_t j = 0; j < f.counts.size(); ++j) {
      const auto& [name, count] = f.counts[j];
      const std::string cpath = at(path + ".counts", j);
      check(!name.empty(), cpath + ".species", "must name a species");
      const Species& s = species_named(scene, names, name, cpath + ".species");
      total += static_cast<double>(count);
      if (count == 0) continue;
      grain_volume += static_cast<double>(count) * std::numbers::pi / 6.0 * std::pow(s.diameter, 3);
      d_max = std::max(d_max, s.diameter);
    }
    check(total > 0, path + ".counts", "the fill places no grains: give at least one count > 0");
    const Vec3 extent = f.hi - f.lo;
    for (int k = 0; k < 3; ++k) {
      check(extent[k] >= d_max, path + ".hi." + kAxis[k],
            "the region is " + num(extent[k]) + " wide along " + kAxis[k] +
                ", less than the largest grain diameter " + num(d_max) + " it must hold");
    }
    const double region_volume = extent.prod();
    check(grain_volume <= kRandomLoosePacking * region_volume, path + ".counts",
          "total grain volume " + approx(grain_volume) + " exceeds 0.58 x region volume " +
              approx(region_volume) + " = " + approx(kRandomLoosePacking * region_volume) +
              ", the random loose packing bound: a random fill cannot place more; enlarge the "
              "region or place fewer grains");
    // Grains placed behind a wall would start deep inside it: the whole region
    // must be on the inside of every wall.
    for (int corner = 0; corner < 8; ++corner) {
      const Vec3 r{(corner & 1) ? f.hi.x() : f.lo.x(), (corner & 2) ? f.hi.y() : f.lo.y(),
                   (corner & 4) ? f.hi.z() : f.lo.z()};
      inside_walls(scene, r, path, "region corner");
    }
  }
}

// The largest diameter of anything in the neighbour list: every species, every
// explicit grain and, in a channel with inserts, the coating spheres.
double largest_diameter(const Scene& scene) {
  double d_max = 0.0;
  for (const Species& s : scene.species) d_max = std::max(d_max, s.diameter);
  for (const ExplicitGrain& g : scene.grains) d_max = std::max(d_max, g.diameter);
  if (scene.channel && !scene.channel->inserts.empty())
    d_max = std::max(d_max, scene.channel->coating_diameter);
  return d_max;
}

// A grain must not meet its own periodic image within the neighbour cutoff:
// `what` (e.g. "periodic length 3 along z") must exceed twice the cutoff.
void periodic_length(const Scene& scene, double l, const std::string& field,
                     const std::string& what) {
  const double d_max = largest_diameter(scene);
  const double cutoff = d_max * (1.0 + scene.run.skin);
  check(l > 2.0 * cutoff, field,
        what + " must exceed 2 x (largest diameter " + num(d_max) + " x (1 + run.skin " +
            num(scene.run.skin) + ")) = " + num(2.0 * cutoff) +
            ", or a grain's periodic images would meet the grain itself");
}

void validate_periodic_lengths(const Scene& scene) {
  for (int k = 0; k < 3; ++k) {
    if (!scene.box.periodic[k]) continue;
    const double l = scene.box.hi[k] - scene.box.lo[k];
    periodic_length(scene, l, std::string("box.hi.") + kAxis[k],
                    "periodic length " + num(l) + " along " + kAxis[k]);
  }
}

// The inserts of a channel: coated, wholly inside the channel (between the
// walls, above the bottom plate, below the top of the periodic height) and
// apart from one another.
void validate_inserts(const ChannelSpec& c) {
  at_most(c.inserts.size(), kMaxInserts, "channel.inserts", "inserts");
  const double slot_lo = c.width / 2.0 - c.slot_width / 2.0;
  const double slot_hi = c.width / 2.0 + c.slot_width / 2.0;
  for (std::size_t i = 0; i < c.inserts.size(); ++i) {
    const Insert& in = c.inserts[i];
    const std::string path = at("channel.inserts", i);
    const std::string name = "insert " + std::to_string(i);
    check_fields(in, kInsertFields, path);
    check(in.diameter > c.coating_diameter, path + ".diameter",
          num(in.diameter) + " must exceed channel.coating_diameter = " + num(c.coating_diameter) +
              ": the coating spheres sit on the insert's surface, centres at radius D/2 - "
              "coating_diameter/2");
    const double r = in.diameter / 2.0;
    check(in.x - r > 0.0, path + ".x",
          num(in.x) + " puts the left side of " + name + " (x - D/2 = " + num(in.x - r) +
              ") into the wall at x = 0; x - D/2 must be > 0");
    check(in.x + r < c.width, path + ".x",
          num(in.x) + " puts the right side of " + name + " (x + D/2 = " + num(in.x + r) +
              ") into the wall at x = 2W = " + num(c.width) + "; x + D/2 must be < " +
              num(c.width));
    if (in.height - r <= 0.0) {
      const bool blocks_slot = in.x - r < slot_hi && in.x + r > slot_lo;
      throw SceneError(path + ".height",
                       num(in.height) + " puts the bottom of " + name + " (L - D/2 = " +
                           num(in.height - r) + ") through the bottom plate at y = 0" +
                           (blocks_slot ? ", where it blocks the exit slot x in [" + num(slot_lo) +
                                              ", " + num(slot_hi) + "]"
                                        : std::string()) +
                           "; L - D/2 must be > 0");
    }
    check(in.height + r < c.height, path + ".height",
          num(in.height) + " puts the top of " + name + " (L + D/2 = " + num(in.height + r) +
              ") above the channel height H = " + num(c.height));
    for (std::size_t j = 0; j < i; ++j) {
      const Insert& other = c.inserts[j];
      const double distance = std::hypot(in.x - other.x, in.height - other.height);
      const double contact = other.diameter / 2.0 + r;
      check(distance >= contact, path,
            name + " at (x, L) = (" + num(in.x) + ", " + num(in.height) + ") overlaps insert " +
                std::to_string(j) + " at (" + num(other.x) + ", " + num(other.height) +
                "): centre distance " + approx(distance) + " < D_" + std::to_string(j) + "/2 + D_" +
                std::to_string(i) + "/2 = " + num(contact));
    }
  }
}

// A channel's static bodies, as its layout (layout_of) names them and contact
// pairs name them (static_body_names).
constexpr std::array<const char*, 4> kChannelBodies = {"left", "right", "plate", "inserts"};

// No species may take the name of one of a channel's static bodies.
void validate_channel_body_names(const SpeciesNames& names) {
  for (const char* body : kChannelBodies)
    if (const auto it = names.find(body); it != names.end())
      throw SceneError(at("species", it->second) + ".name",
                       quoted(body) + " names one of the channel's static bodies (its walls "
                                      "\"left\" and \"right\", \"plate\", \"inserts\"): "
                                      "contact pairs name bodies and species alike");
}

// The channel of the paper. Its box, walls and fill are derived from it once
// (layout_of), so validate() does not refuse a channel scene that also has
// them: the proto converter does.
void validate_channel(const Scene& scene, const SpeciesNames& names) {
  const ChannelSpec& c = *scene.channel;
  check_fields(c, kChannelFields, "channel");
  check(c.slot_width < c.width, "channel.slot_width",
        num(c.slot_width) + " must be < channel.width = " + num(c.width) +
            ": the exit slot lies in the bottom plate between the walls");
  step_count(c.settle_max_time, scene.run.time_step, "channel.settle_max_time");

  bool any = false;
  double grain_volume = 0.0;
  double d_max = 0.0;
  for (std::size_t j = 0; j < c.counts.size(); ++j) {
    const auto& [name, count] = c.counts[j];
    const std::string cpath = at("channel.counts", j);
    check(!name.empty(), cpath + ".species", "must name a species");
    const Species& s = species_named(scene, names, name, cpath + ".species");
    if (count == 0) continue;
    any = true;
    grain_volume += static_cast<double>(count) * std::numbers::pi / 6.0 * std::pow(s.diameter, 3);
    d_max = std::max(d_max, s.diameter);
  }
  check(any, "channel.counts", "the channel holds no grains: give at least one count > 0");
  check(c.width >= d_max, "channel.width",
        num(c.width) + " is less than the largest grain diameter " + num(d_max) +
            ": the grains cannot fit between the walls");

  validate_inserts(c);

  if (c.fill_height > 0.0) {
    check(c.fill_height >= d_max, "channel.fill_height",
          num(c.fill_height) + " is less than the largest grain diameter " + num(d_max) +
              " the fill region must hold (0: chosen for a solids fraction of 0.25)");
    const double region_volume = c.width * c.fill_height * c.depth;
    check(grain_volume <= kRandomLoosePacking * region_volume, "channel.fill_height",
          "total grain volume " + approx(grain_volume) +
              " exceeds 0.58 x fill region volume (2W x fill_height x B = " + num(c.width) + " x " +
              num(c.fill_height) + " x " + num(c.depth) + " = " + approx(region_volume) +
              ") = " + approx(kRandomLoosePacking * region_volume) +
              ", the random loose packing bound: a random fill cannot place more; raise "
              "channel.fill_height (0: chosen for a solids fraction of 0.25) or place fewer "
              "grains");
  }
  // The settled bed must lie below the top of the periodic height H.
  const double channel_volume = c.width * c.height * c.depth;
  check(grain_volume <= kRandomClosePacking * channel_volume, "channel.counts",
        "total grain volume " + approx(grain_volume) +
            " exceeds 0.64 x channel volume (2W x H x B = " + num(c.width) + " x " + num(c.height) +
            " x " + num(c.depth) + " = " + approx(channel_volume) +
            ") = " + approx(kRandomClosePacking * channel_volume) +
            ", the random close packing bound: the settled bed would not fit below H; raise "
            "channel.height or place fewer grains");

  // Both y (during the flow) and z are periodic.
  periodic_length(scene, c.depth, "channel.depth", "periodic depth B = " + num(c.depth));
  periodic_length(scene, c.height, "channel.height", "periodic height H = " + num(c.height));
}

}  // namespace

void validate(Scene& scene) {
  validate_run(scene.run);
  validate_box(scene.box);
  finite(scene.gravity, "gravity");
  const SpeciesNames names = validate_species(scene);
  validate_walls(scene, names);
  if (scene.channel) validate_channel_body_names(names);
  validate_contacts(scene, names);
  if (scene.channel) validate_channel(scene, names);
  validate_grains(scene, names);
  validate_fills(scene, names);
  validate_periodic_lengths(scene);
  validate_measure(scene);
}

std::vector<std::string> static_body_names(const Scene& scene) {
  std::vector<std::string> out;
  for (const PlaneWall& w : scene.walls)
    if (!w.name.empty()) out.push_back(w.name);
  if (scene.channel)  // its layout's (layout_of), not in scene.walls
    for (const char* name : kChannelBodies)
      if (std::find(out.begin(), out.end(), name) == out.end()) out.push_back(name);
  return out;
}

int species_index(const Scene& scene, const std::string& name) {
  if (name.empty() && !scene.species.empty()) return 0;
  for (std::size_t i = 0; i < scene.species.size(); ++i)
    if (scene.species[i].name == name) return static_cast<int>(i);
  throw SceneError("species",
                   quoted(name) + " names no species (species are " + species_list(scene) + ")");
}

}  // namespace granflow
