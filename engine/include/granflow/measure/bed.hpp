// Measures of the bed as a whole: its height and the solids fraction of a
// slab, over the room the inserts leave (the bed measurement,
// engine/src/measure/components/bed.cpp, writes them per frame; the protocol
// reports the settled height).
#pragma once

#include <span>

#include "granflow/scene.hpp"
#include "granflow/simulation.hpp"

namespace granflow {

// The height of the free surface: the y at which the solids fraction of
// horizontal slabs one d_p thick (over the channel's width and depth, less the
// cross-sections of `inserts` in the slab: the room open to grains) first
// falls below half the bed's median slab fraction, interpolated in the slab.
double bed_height(const Simulation& sim, std::span<const Insert> inserts = {});

// Solids fraction of the material between heights y0 and y1: grain volume in
// the slab (exact sphere-slab parts) over the slab's volume less the
// cross-sections of `inserts` (to their outer diameter) in it.
double slab_solids_fraction(const Simulation& sim, double y0, double y1,
                            std::span<const Insert> inserts = {});

}  // namespace granflow
