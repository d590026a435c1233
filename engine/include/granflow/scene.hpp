// The engine's plain description of a scene: what the world is assembled from.
// Built from the protobuf schema in one converter (granflow_scenefile), or by
// hand from C++. validate() refuses what cannot run, naming the field.
#pragma once

#include <array>
#include <cstdint>
#include <optional>
#include <stdexcept>
#include <string>
#include <variant>
#include <vector>

#include "granflow/contact/laws.hpp"
#include "granflow/scene_error.hpp"
#include "granflow/vec.hpp"

namespace granflow {

struct Box {
  Vec3 lo{0, 0, 0};
  Vec3 hi{1, 1, 1};
  std::array<bool, 3> periodic{false, false, false};
  Vec3 length() const { return hi - lo; }
};

// A flat frictional wall: the half-space (x - point) . normal >= 0 is inside.
// The normal is normalised by validate().
struct PlaneWall {
  std::string name;
  Vec3 point{0, 0, 0};
  Vec3 normal{0, 0, 1};
};

struct Species {
  std::string name;
  double diameter = 1.0;
  double density = 1.0;
};


// Parameters for contacts between species a and b; "wall" names every static
// body, a static body's name that body alone (static_body_names()).
struct ContactPairSpec {
  std::string a;
  std::string b;
  ContactLawSpec law;
};

struct ContactSpec {
  ContactLawSpec default_law = LinearSpringDashpot{};
  std::vector<ContactPairSpec> pairs;  // overrides for named pairs
};

struct ExplicitGrain {
  Vec3 position{0, 0, 0};
  Vec3 velocity{0, 0, 0};
  Vec3 angular_velocity{0, 0, 0};
  double diameter = 1.0;
  double density = 1.0;
  std::string species;  // empty: the first species, or "default" if none
};

// Random non-overlapping placement of `count` grains of each species inside
// [lo, hi] (grain surfaces inside the region), reproducible from `seed`.
struct RandomFill {
  Vec3 lo{0, 0, 0};
  Vec3 hi{1, 1, 1};
  std::vector<std::pair<std::string, std::uint64_t>> counts;  // species, count
  std::uint64_t seed = 1;
};

// The run-time health check (granflow/health.hpp): every check_interval steps
// the step loop checks that the state is finite, that no overlap exceeds
// max_overlap of the pair's smaller diameter, and that the energy has not
// grown without input by more than energy_growth; a run that fails stops with
// a HealthError naming the step, the grains and the quantity.
struct HealthSpec {
  std::int64_t check_interval = 100;  // steps between checks; 0: never
  double max_overlap = 0.2;           // largest overlap / smaller diameter of the pair
  double energy_growth = 2.0;         // > 1: the factor defined in health.hpp
};

struct RunSpec {
  double time_step = 1e-4;
  double duration = 1.0;
  double output_interval = 0.1;
  // Verlet skin, in units of the largest grain diameter.
  double skin = 0.1;
  // The guard refuses time_step > time_step_fraction * shortest t_c.
  double time_step_fraction = 0.1;
  // Hertz contact duration depends on the impact speed; the guard uses this.
  double guard_impact_speed = 10.0;
  // Spatial sort of the grains every this many neighbour-list rebuilds (0: never).
  int sort_every_rebuilds = 1;
  HealthSpec health;
};

// A stationary cylindrical insert, axis along z through (x, L), spanning the
// depth; its surface is coated with fixed spheres (see ChannelSpec).
struct Insert {
  double x = 25.0;         // axis position across the channel [d_p]
  double height = 15.0;    // L: the axis height above the bottom plate [d_p]
  double diameter = 15.0;  // D, outer diameter of the coated insert [d_p]
};

// The channel of the paper (Debnath, sec. 2): width 2W between two flat
// frictional walls at x = 0 and x = 2W, periodic height H (flow along -y) and
// periodic depth B (z), a flat frictional bottom plate at y = 0 with an exit
// slot of width d_E centred at x = W. Grains leaving through the slot re-enter
// at the top (the periodic wrap in y): the feed stream.
//
// The protocol: the species are placed at random (slot closed) in a fill
// region above the plate and fall; once every grain is below H - d_p the box
// is made periodic in y with height H, so that the closed plate is also the
// roof (ChannelProtocol::settle_check); the bed settles until the mean kinetic
// energy per grain is below settle_kinetic_energy; the settled bed height is
// recorded; inserts are placed (grains whose centres lie within D/2 + 0.5 d_p
// of an axis are removed); the slot is opened, and the flow runs for
// run.duration.
//
// A scene with a channel derives its box, walls and fill from it: it may not
// give box, walls or fills itself.
struct ChannelSpec {
  double width = 50.0;       // 2W [d_p]
  double height = 60.0;      // H, periodic during the flow [d_p]
  double depth = 20.0;       // B, periodic [d_p]
  double slot_width = 10.0;  // d_E [d_p]
  std::vector<Insert> inserts;
  // Coating spheres: diameter d_p, centres on a close-packed hexagonal lattice
  // wrapped on the cylinder of radius D/2 - coating_diameter/2 (so that the
  // coated insert's outer diameter is D), seamless across the periodic depth.
  double coating_diameter = 1.0;
  // Grains removed around each insert: centres within D/2 + removal_margin.
  double removal_margin = 0.5;
  // Grain counts per species, placed at random in the fill region
  // [0, 2W] x [0, fill_height] x [0, B]; fill_height 0: chosen so the grains
  // take a solids fraction of 0.25 there (random placement stalls near 0.3).
  std::vector<std::pair<std::string, std::uint64_t>> counts;
  double fill_height = 0.0;
  std::uint64_t seed = 1;
  // Settled when the mean kinetic energy per grain is below this, in units of
  // m g d_p of a grain of the largest species [rho g d_p^4 per grain].
  double settle_kinetic_energy = 1e-4;
  double settle_max_time = 300.0;  // give up (an error) after this [sqrt(d_p/g)]
  double settle_check_interval = 0.25;  // how often the criterion is checked
};

// What the flow of a channel scene measures (granflow/measure/component.hpp,
// docs/measurements.md): one member per measurement, absent when the scene
// does not ask for it (then it is never computed). The defaults are the
// paper's choices, every measurement on.
struct MeasureSpec {
  struct Fields {
    double bin_size = 2.0;  // square bins in x-y [d_p]
  };
  struct Averages {
    double window = 125.0;  // [sqrt(d_p/g)], >= run.output_interval
  };
  // The exit region [x0, x1) x [y0, y1) [d_p]; an absent bound is that of
  // measure::default_exit_region() (the slot's width, from the plate up to d_E).
  struct Exit {
    std::optional<double> x0, x1, y0, y1;
  };
  std::optional<Fields> fields = Fields{};
  std::optional<Averages> averages = Averages{};  // needs fields
  std::optional<Exit> exit = Exit{};
  bool free_surface = true;  // needs fields
  bool escapes = true;       // needs free_surface
  bool bed = true;           // bed height and bulk solids fraction per frame
  // Contacts per grain per frame; not in the paper, so only when asked for.
  bool coordination = false;
};

struct Scene {
  std::string name = "scene";
  Box box;
  Vec3 gravity{0, -1, 0};
  std::vector<Species> species;
  std::vector<PlaneWall> walls;
  ContactSpec contacts;
  std::vector<ExplicitGrain> grains;
  std::vector<RandomFill> fills;
  RunSpec run;
  std::optional<ChannelSpec> channel;
  // Channel scenes only; absent: MeasureSpec{}, every measurement.
  std::optional<MeasureSpec> measure;
};

// Bounds on the size of a scene's description, so that validating and
// assembling one takes time and memory linear in what it holds: the contact
// tables are per species pair (kMaxSpecies^2 entries), every grain is checked
// against every wall.
inline constexpr std::size_t kMaxSpecies = 256;
inline constexpr std::size_t kMaxWalls = 64;
inline constexpr std::size_t kMaxFills = 256;
inline constexpr std::size_t kMaxInserts = 64;
// Bins of a channel's binned fields (measure.fields.bin_size): each holds a
// double per field (measure::kFieldCount) in a sample, a few times over in the
// averages.
inline constexpr double kMaxBins = 1e7;
// Time steps a run may count (run.duration / run.time_step, and a channel's
// settle_max_time / run.time_step): below 2^53, so that every step count is an
// exact integer in a double and in the int64 step counters.
inline constexpr double kMaxStepCount = 1e15;

// Checks every field and normalises wall normals; throws SceneError naming the
// first field that is wrong and what bound it breaks. Linear in the scene's
// size (names are looked up through a hash table).
void validate(Scene& scene);

// The static bodies a contact pair may name, each with a material row of its
// own (contacts.pairs {a: species, b: body}): every named wall, and for a
// channel its walls "left" and "right", its bottom "plate" and its "inserts"
// (all of them). "wall" names every static body at once; a body's own pair
// overrides it.
std::vector<std::string> static_body_names(const Scene& scene);

// Index of a species by name; empty name means species 0. Throws SceneError
// when no species has that name (never after validate() for the scene's names).
int species_index(const Scene& scene, const std::string& name);

}  // namespace granflow
