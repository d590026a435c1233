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
#include "granflow/vec.hpp"

namespace granflow {

// An error in a scene: `field` is the path in the scene schema
// ("walls[1].normal"), `what()` the whole sentence naming field and bound.
class SceneError : public std::runtime_error {
 public:
  SceneError(std::string field, const std::string& message)
      : std::runtime_error(field + ": " + message), field_(std::move(field)) {}
  const std::string& field() const { return field_; }

 private:
  std::string field_;
};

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


// Parameters for contacts between species a and b; "wall" names the walls.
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
};

// Checks every field and normalises wall normals; throws SceneError naming the
// first field that is wrong and what bound it breaks.
void validate(Scene& scene);

// Index of a species by name; empty name means species 0.
int species_index(const Scene& scene, const std::string& name);

}  // namespace granflow
