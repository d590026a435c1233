// The channel's geometry (channel_geometry.hpp).
#include "granflow/channel_geometry.hpp"

#include <algorithm>
#include <cmath>
#include <numbers>

namespace granflow {

double largest_species_diameter(const Scene& s) {
  double d = 0.0;
  for (const Species& sp : s.species) d = std::max(d, sp.diameter);
  return d;
}

std::vector<Vec3> coat_cylinder(const Insert& insert, double depth, double d) {
  const double rc = 0.5 * insert.diameter - 0.5 * d;
  const int nz = std::max(1, static_cast<int>(std::floor(depth / d + 1e-9)));
  const double a = depth / nz;
  // Adjacent rows are a/2 apart in z, so their chord must be >= sqrt(d^2 - a^2/4).
  const double chord = std::sqrt(std::max(0.0, d * d - 0.25 * a * a));
  int rows = 2 * static_cast<int>(std::floor(std::numbers::pi /
                                             (2.0 * std::asin(std::min(1.0, chord / (2.0 * rc))))));
  rows = std::max(rows, 2);
  while (rows > 2 && 2.0 * rc * std::sin(std::numbers::pi / rows) < chord - 1e-12) rows -= 2;
  std::vector<Vec3> out;
  out.reserve(static_cast<std::size_t>(rows) * nz);
  for (int j = 0; j < rows; ++j) {
    const double phi = 2.0 * std::numbers::pi * j / rows;
    const double z0 = (j % 2) ? 0.5 * a : 0.0;
    for (int k = 0; k < nz; ++k)
      out.emplace_back(insert.x + rc * std::cos(phi), insert.height + rc * std::sin(phi),
                       z0 + k * a);
  }
  return out;
}

double disk_area_in_slab(double r, double yc, double y0, double y1) {
  // Integral of the chord 2 sqrt(r^2 - u^2) over u in [y0 - yc, y1 - yc] within [-r, r].
  auto F = [r](double u) {
    u = std::clamp(u, -r, r);
    return u * std::sqrt(std::max(r * r - u * u, 0.0)) + r * r * std::asin(u / r);
  };
  return y1 > y0 ? std::max(F(y1 - yc) - F(y0 - yc), 0.0) : 0.0;
}

}  // namespace granflow
