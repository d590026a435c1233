// The one place a scene is expanded into the world it describes
// (granflow/layout.hpp).
#include "granflow/layout.hpp"

#include <algorithm>
#include <numbers>

#include "granflow/channel_geometry.hpp"

namespace granflow {
namespace {

Layout channel_layout(const Scene& scene) {
  const ChannelSpec& c = *scene.channel;
  Layout out;
  double volume = 0.0;
  for (const auto& [name, count] : c.counts) {
    const double d = scene.species[species_index(scene, name)].diameter;
    volume += static_cast<double>(count) * std::numbers::pi / 6.0 * d * d * d;
  }
  // Random placement stalls near a solids fraction of 0.3: fill at 0.25.
  // (At least one largest grain high, for scenes of a few grains.)
  const double fill_height = c.fill_height > 0.0 ? c.fill_height
                                                 : std::max(volume / (0.25 * c.width * c.depth),
                                                            largest_species_diameter(scene));
  out.box.lo = Vec3(0, 0, 0);
  out.box.hi = Vec3(c.width, std::max(c.height, fill_height), c.depth);
  out.box.periodic = {false, false, true};
  out.bodies.emplace_back(PlaneWallsBody{{{"left", Vec3(0, 0, 0), Vec3(1, 0, 0)},
                                          {"right", Vec3(c.width, 0, 0), Vec3(-1, 0, 0)}}});
  out.bodies.emplace_back(SlotPlateBody{0.0, 0.0, c.width, 0.5 * c.width, c.slot_width});
  RandomFill fill;
  fill.lo = Vec3(0, 0, 0);
  fill.hi = Vec3(c.width, fill_height, c.depth);
  fill.counts = c.counts;
  fill.seed = c.seed;
  out.fills = {fill};

  Box covered = out.box;
  covered.hi.y() = covered.lo.y() + c.height;
  covered.periodic[1] = true;
  out.covered_box = covered;
  if (!c.inserts.empty()) {
    SphereSetBody coating;
    coating.radius = 0.5 * c.coating_diameter;
    for (const Insert& ins : c.inserts) {
      const std::vector<Vec3> centres = coat_cylinder(ins, c.depth, c.coating_diameter);
      coating.centres.insert(coating.centres.end(), centres.begin(), centres.end());
    }
    out.inserts = std::move(coating);
  }
  return out;
}

}  // namespace

Layout layout_of(const Scene& scene) {
  if (scene.channel) return channel_layout(scene);
  Layout out;
  out.box = scene.box;
  if (!scene.walls.empty()) out.bodies.emplace_back(PlaneWallsBody{scene.walls});
  out.grains = scene.grains;
  out.fills = scene.fills;
  return out;
}

}  // namespace granflow
