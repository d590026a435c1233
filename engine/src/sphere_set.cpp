// The sphere set's cell grid (granflow/contact/bodies/sphere_set.hpp).
#include "granflow/contact/bodies/sphere_set.hpp"

#include <algorithm>
#include <cmath>

namespace granflow {

FixedSpheres::FixedSpheres(std::vector<Vec3> centres, double radius, const Box& box,
                           double max_grain_radius)
    : centres_(std::move(centres)),
      radius_(radius),
      box_(box),
      max_grain_radius_(max_grain_radius) {
  build_grid();
}

void FixedSpheres::reconfigure(const Box& box, const BoundaryState&) {
  box_ = box;
  build_grid();
}

// Cells of at least the largest reach (grain radius + sphere radius + a skin
// allowance) over the box extended by that reach; images of the spheres that
// fall within the extended box on periodic axes.
void FixedSpheres::build_grid() {
  const double reach = max_grain_radius_ + radius_ + 0.5 * max_grain_radius_;
  const Vec3 len = box_.length();
  image_.clear(), owner_.clear();
  for (std::size_t k = 0; k < centres_.size(); ++k) {
    std::array<int, 3> smin{0, 0, 0}, smax{0, 0, 0};
    for (int a = 0; a < 3; ++a)
      if (box_.periodic[a]) smin[a] = -1, smax[a] = 1;
    for (int sz = smin[2]; sz <= smax[2]; ++sz)
      for (int sy = smin[1]; sy <= smax[1]; ++sy)
        for (int sx = smin[0]; sx <= smax[0]; ++sx) {
          const Vec3 p = centres_[k] + Vec3(sx * len.x(), sy * len.y(), sz * len.z());
          bool near = true;
          for (int a = 0; a < 3; ++a)
            near = near && p[a] > box_.lo[a] - reach && p[a] < box_.hi[a] + reach;
          if (!near) continue;
          image_.push_back(p);
          owner_.push_back(static_cast<std::int32_t>(k));
        }
  }
  cell_ = reach;
  origin_ = box_.lo - Vec3::Constant(reach);
  for (int a = 0; a < 3; ++a)
    n_[a] = std::max(1, static_cast<int>(std::floor((len[a] + 2.0 * reach) / cell_)));
  const std::size_t ncells = static_cast<std::size_t>(n_[0]) * n_[1] * n_[2];
  auto cell_of = [&](const Vec3& p) {
    std::array<int, 3> c;
    for (int a = 0; a < 3; ++a)
      c[a] = std::clamp(static_cast<int>(std::floor((p[a] - origin_[a]) / cell_)), 0, n_[a] - 1);
    return c[0] + n_[0] * (c[1] + n_[1] * c[2]);
  };
  std::vector<std::int32_t> start(ncells + 1, 0);
  for (const Vec3& p : image_) ++start[cell_of(p) + 1];
  for (std::size_t c = 0; c < ncells; ++c) start[c + 1] += start[c];
  std::vector<std::int32_t> cursor(start.begin(), start.end() - 1);
  std::vector<std::int32_t> items(image_.size());
  for (std::size_t f = 0; f < image_.size(); ++f)
    items[cursor[cell_of(image_[f])]++] = static_cast<std::int32_t>(f);

  // Each cell's neighbourhood (its 27 cells) gathered once, for the cells
  // and a layer around the grid: candidates() then reads one short list per
  // grain, and nothing for the many grains far from every insert (scanning
  // the 27 cells for each of them was most of the plate's and inserts'
  // rebuild time on the two-insert channel).
  const int px = n_[0] + 2, py = n_[1] + 2, pz = n_[2] + 2;
  near_start_.assign(static_cast<std::size_t>(px) * py * pz + 1, 0);
  near_items_.clear();
  for (int cz = -1; cz <= n_[2]; ++cz)
    for (int cy = -1; cy <= n_[1]; ++cy)
      for (int cx = -1; cx <= n_[0]; ++cx) {
        for (int dz = -1; dz <= 1; ++dz)
          for (int dy = -1; dy <= 1; ++dy)
            for (int dx = -1; dx <= 1; ++dx) {
              const int kx = cx + dx, ky = cy + dy, kz = cz + dz;
              if (kx < 0 || ky < 0 || kz < 0 || kx >= n_[0] || ky >= n_[1] || kz >= n_[2]) continue;
              const int cell = kx + n_[0] * (ky + n_[1] * kz);
              near_items_.insert(near_items_.end(), items.begin() + start[cell],
                                 items.begin() + start[cell + 1]);
            }
        near_start_[(cx + 1) + px * ((cy + 1) + py * (cz + 1)) + 1] =
            static_cast<std::int32_t>(near_items_.size());
      }
}

void FixedSpheres::candidates(const Grains& g, std::size_t begin, std::size_t end, double skin,
                              std::vector<std::int32_t>& grain,
                              std::vector<std::int32_t>& feature) const {
  const int px = n_[0] + 2, py = n_[1] + 2;
  for (std::size_t i = begin; i < end; ++i) {
    const Vec3 p = g.position(i);
    std::array<int, 3> c;
    bool outside = false;
    for (int a = 0; a < 3; ++a) {
      const int k = static_cast<int>(std::floor((p[a] - origin_[a]) / cell_));
      outside = outside || k < -1 || k > n_[a];
      c[a] = k;
    }
    if (outside) continue;
    const double reach = g.radius[i] + radius_ + skin;
    const std::size_t cell =
        static_cast<std::size_t>((c[0] + 1) + px * ((c[1] + 1) + py * (c[2] + 1)));
    for (std::int32_t s = near_start_[cell]; s < near_start_[cell + 1]; ++s) {
      const std::int32_t f = near_items_[s];
      if ((p - image_[f]).squaredNorm() < reach * reach) {
        grain.push_back(static_cast<std::int32_t>(i));
        feature.push_back(f);
      }
    }
  }
}

}  // namespace granflow
