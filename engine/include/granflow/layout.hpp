// The world a scene describes, expanded once from the validated scene before
// the world is built (Simulation's constructor): the box the run starts in,
// the static bodies as a list of kinds (granflow/bodies.hpp), and the grains
// to place. A plain scene's layout is its box, its walls and its grains and
// fills. A channel's (ChannelSpec) is its fill box (periodic in z, tall
// enough for the fill), the walls "left" and "right", the plate with its slot
// and the random fill; and what its protocol changes later: the box with the
// roof closed, and the inserts' coating, placed once the bed has settled
// (ChannelProtocol). The scene itself is never changed.
#pragma once

#include <optional>
#include <vector>

#include "granflow/bodies.hpp"
#include "granflow/scene.hpp"

namespace granflow {

struct Layout {
  Box box;                         // the box at the start
  std::vector<StaticBody> bodies;  // present from the start, in term order
  std::vector<ExplicitGrain> grains;
  std::vector<RandomFill> fills;
  // A channel's protocol: the box with the roof closed (height H, periodic),
  // and the inserts' coating spheres (absent without inserts).
  std::optional<Box> covered_box;
  std::optional<SphereSetBody> inserts;
};

// The layout of a validated scene (validate()).
Layout layout_of(const Scene& scene);

}  // namespace granflow
