// The channel's geometry (Debnath, sec. 2; scene.hpp's ChannelSpec): the
// inserts' coating and the cross-sections they take from a slab.
#pragma once

#include <vector>

#include "granflow/scene.hpp"

namespace granflow {

// Centres of the coating spheres of one insert: a close-packed hexagonal
// lattice of spheres of diameter d wrapped on the cylinder of radius
// D/2 - d/2 about the axis (x, L), rows along z. The lattice closes without a
// seam both ways: n_z spheres per row with n_z = floor(B / d) (spacing
// a = B / n_z >= d), and an even number of rows around, the largest for which
// neighbours in adjacent rows are at least d apart.
std::vector<Vec3> coat_cylinder(const Insert& insert, double depth, double d);

// The area of a disk of radius r centred at height yc between heights y0 and y1.
double disk_area_in_slab(double r, double yc, double y0, double y1);

// The largest diameter of the scene's species (0 without species).
double largest_species_diameter(const Scene& scene);

}  // namespace granflow
