// The bed's height and solids fraction (measure/bed.hpp).
#include "granflow/measure/bed.hpp"

#include <algorithm>
#include <cmath>
#include <numbers>
#include <vector>

#include "granflow/channel_geometry.hpp"

namespace granflow {
namespace {

// Volume of the sphere (centre yc, radius r) between the planes y0 < y1:
// pi * integral of (r^2 - u^2) du over the overlap, u = y - yc.
double sphere_slab_volume(double yc, double r, double y0, double y1) {
  const double a = std::max(y0, yc - r) - yc, b = std::min(y1, yc + r) - yc;
  if (b <= a) return 0.0;
  return std::numbers::pi * (r * r * (b - a) - (b * b * b - a * a * a) / 3.0);
}

// The inserts' cross-sections between heights y0 and y1, times the depth.
double blocked_volume(std::span<const Insert> inserts, double depth, double y0, double y1) {
  double area = 0.0;
  for (const Insert& in : inserts) area += disk_area_in_slab(0.5 * in.diameter, in.height, y0, y1);
  return area * depth;
}

}  // namespace

double slab_solids_fraction(const Simulation& sim, double y0, double y1,
                            std::span<const Insert> inserts) {
  const Grains& g = sim.grains();
  const Vec3 len = sim.box().length();
  double v = 0.0;
  for (std::size_t i = 0; i < g.size(); ++i) v += sphere_slab_volume(g.y[i], g.radius[i], y0, y1);
  return v / (len.x() * len.z() * (y1 - y0) - blocked_volume(inserts, len.z(), y0, y1));
}

double bed_height(const Simulation& sim, std::span<const Insert> inserts) {
  const Grains& g = sim.grains();
  if (g.size() == 0) return 0.0;
  const double top = *std::max_element(g.y.begin(), g.y.end()) + 1.0;
  const int n = std::max(1, static_cast<int>(std::ceil(top)));
  const Vec3 len = sim.box().length();
  std::vector<double> phi(n, 0.0);
  for (std::size_t i = 0; i < g.size(); ++i) {
    const double r = g.radius[i];
    for (int k = std::max(0, static_cast<int>(std::floor(g.y[i] - r)));
         k <= std::min(n - 1, static_cast<int>(std::floor(g.y[i] + r))); ++k)
      phi[k] += sphere_slab_volume(g.y[i], r, k, k + 1.0);
  }
  for (int k = 0; k < n; ++k)
    phi[k] /= len.x() * len.z() - blocked_volume(inserts, len.z(), k, k + 1.0);
  std::vector<double> filled;
  for (double p : phi)
    if (p > 0.05) filled.push_back(p);
  if (filled.empty()) return 0.0;
  std::nth_element(filled.begin(), filled.begin() + filled.size() / 2, filled.end());
  const double half = 0.5 * filled[filled.size() / 2];
  for (int k = 1; k < n; ++k)
    if (phi[k] < half && phi[k - 1] >= half)
      return (k - 0.5) + (phi[k - 1] - half) / (phi[k - 1] - phi[k]);
  return n;
}

}  // namespace granflow
