// Small vector algebra: Eigen's fixed-size 3-vectors.
#pragma once

#include <Eigen/Core>
#include <Eigen/Geometry>  // cross products

namespace granflow {
using Vec3 = Eigen::Vector3d;
}  // namespace granflow
