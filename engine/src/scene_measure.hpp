// validate()'s check of a scene's measure section (scene.cpp calls it).
#pragma once

#include "granflow/scene.hpp"

namespace granflow {

// Channel scenes only; each setting in its range; each measurement's inputs
// measured too (averages and free_surface need fields, escapes free_surface).
void validate_measure(const Scene& scene);

}  // namespace granflow
