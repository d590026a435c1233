#include "granflow/neighbor.hpp"

#include <algorithm>
#include <array>
#include <cmath>
#include <limits>

#include "granflow/parallel.hpp"

namespace granflow {

NeighborSearch::NeighborSearch(const Box& box, double range, double skin, int sort_every)
    : range_(range), skin_(skin), sort_every_(sort_every) {
  set_box(box);
  cell_size_ = range_ + skin_;
}

void NeighborSearch::set_box(const Box& box) {
  box_ = box;
  const Vec3 len = box.length();
  for (int sz = -1; sz <= 1; ++sz)
    for (int sy = -1; sy <= 1; ++sy)
      for (int sx = -1; sx <= 1; ++sx)
        shifts_[(sx + 1) + 3 * (sy + 1) + 9 * (sz + 1)] =
            Vec3(sx * len.x(), sy * len.y(), sz * len.z());
  x0_.clear();  // forces the next rebuild
}

bool NeighborSearch::needs_rebuild(const Grains& g) const {
  const std::size_t n = g.size();
  if (x0_.size() != n) return true;
  const double limit2 = 0.25 * skin_ * skin_;
  const double *x = g.x.data(), *y = g.y.data(), *z = g.z.data();
  const double *x0 = x0_.data(), *y0 = y0_.data(), *z0 = z0_.data();
  double worst = 0.0;
#pragma omp parallel for simd reduction(max : worst) schedule(static) num_threads(threads_for(n))
  for (std::size_t i = 0; i < n; ++i) {
    const double dx = x[i] - x0[i], dy = y[i] - y0[i], dz = z[i] - z0[i];
    worst = std::max(worst, dx * dx + dy * dy + dz * dz);
  }
  return worst > limit2;
}

int NeighborSearch::cell_coord(double v, int axis) const {
  const double c = std::floor((v - origin_[axis]) / cell_size_);
  // Clamped as a double, so that a coordinate far outside (or NaN, in a run
  // gone bad that the health check is about to stop) never overflows the cast.
  if (!(c > 0.0)) return 0;
  return c < ncell_[axis] - 1 ? static_cast<int>(c) : ncell_[axis] - 1;
}

void NeighborSearch::rebuild(Grains& g, bool allow_sort) {
  const std::size_t n = g.size();
  const Vec3 len = box_.length();
  const double reach = range_ + skin_;

  // Wrap into the box on periodic axes.
  for (int a = 0; a < 3; ++a) {
    if (!box_.periodic[a]) continue;
    std::vector<double>& c = a == 0 ? g.x : a == 1 ? g.y : g.z;
    const double lo = box_.lo[a], l = len[a];
    for (std::size_t i = 0; i < n; ++i) {
      if (c[i] < lo || c[i] >= lo + l) {
        const int side = c[i] < lo ? 0 : 1;
        ++wraps_[a][side];
        wrap_mass_[a][side] += g.mass[i];
        c[i] = wrapped_into(c[i], lo, l);
      }
    }
  }

  // Grid over the box extended by the reach on periodic axes, and over the
  // grains' extent on open ones; cells no smaller than the reach.
  Vec3 lo, hi;
  for (int a = 0; a < 3; ++a) {
    if (box_.periodic[a]) {
      lo[a] = box_.lo[a] - reach, hi[a] = box_.hi[a] + reach;
    } else {
      const std::vector<double>& c = a == 0 ? g.x : a == 1 ? g.y : g.z;
      double cmin = box_.lo[a], cmax = box_.hi[a];
      // Only finite coordinates: one grain at infinity (a run gone bad) would
      // leave no finite grid to stop at.
      for (std::size_t i = 0; i < n; ++i)
        if (std::isfinite(c[i])) cmin = std::min(cmin, c[i]), cmax = std::max(cmax, c[i]);
      lo[a] = cmin - reach, hi[a] = cmax + reach;
    }
  }
  cell_size_ = reach;
  for (;;) {
    double cells = 1.0;
    for (int a = 0; a < 3; ++a) cells *= std::max(1.0, std::floor((hi[a] - lo[a]) / cell_size_));
    // A grain far outside the box must not blow up the grid.
    if (cells <= 8.0 * static_cast<double>(n) + 4096.0) break;
    cell_size_ *= 1.5;
  }
  origin_ = lo;
  for (int a = 0; a < 3; ++a)
    ncell_[a] = std::max(1, static_cast<int>(std::floor((hi[a] - lo[a]) / cell_size_)));
  // Make the cells exactly cover [lo, hi] so every cell is at least reach wide.
  // (cell_coord clamps, so the last cell absorbs the remainder.)

  // Sort grains by cell for locality, the axis with the most cells slowest
  // (the first such in x, y, z order) and the other two in x, y, z order: a
  // range of grain indices is then a slab across the longest extent, so the
  // grains a thread takes (contiguous ranges, PairTerm) have few neighbours
  // in another thread's range (docs/engine.md, "What the parts cost", has
  // what the other orders cost).
  if (allow_sort && sort_every_ > 0 && rebuilds_ % sort_every_ == 0 && n > 0) {
    const std::size_t ncells = static_cast<std::size_t>(ncell_[0]) * ncell_[1] * ncell_[2];
    int slow = 0;
    for (int a = 1; a < 3; ++a)
      if (ncell_[a] > ncell_[slow]) slow = a;
    std::array<int, 3> axes{};  // fastest first
    for (int a = 0, k = 0; a < 3; ++a)
      if (a != slow) axes[k++] = a;
    axes[2] = slow;
    const std::vector<double>* coord[3] = {&g.x, &g.y, &g.z};
    const int n_fast = ncell_[axes[0]], n_mid = ncell_[axes[1]];
    item_cell_.resize(n);
#pragma omp parallel for schedule(static) num_threads(threads_for(n))
    for (std::size_t i = 0; i < n; ++i)
      item_cell_[i] = cell_coord((*coord[axes[0]])[i], axes[0]) +
                      n_fast * (cell_coord((*coord[axes[1]])[i], axes[1]) +
                                n_mid * cell_coord((*coord[axes[2]])[i], axes[2]));
    cursor_.assign(ncells + 1, 0);
    for (std::size_t i = 0; i < n; ++i) ++cursor_[item_cell_[i] + 1];
    for (std::size_t c = 0; c < ncells; ++c) cursor_[c + 1] += cursor_[c];
    order_.resize(n);
    for (std::size_t i = 0; i < n; ++i)
      order_[cursor_[item_cell_[i]]++] = static_cast<std::int32_t>(i);
    g.permute(order_);
  }

  // Halo images of grains within reach of a periodic face, in grain order:
  // each thread counts its range's, then writes them after the ranges before.
  const int threads = threads_for(n);
  std::vector<std::size_t> start(threads + 1, 0);
  auto images_of = [&](std::size_t i, std::array<int, 3>& smin, std::array<int, 3>& smax) {
    smin = {0, 0, 0}, smax = {0, 0, 0};
    int count = 1;
    for (int a = 0; a < 3; ++a) {
      if (!box_.periodic[a]) continue;
      const double p = a == 0 ? g.x[i] : a == 1 ? g.y[i] : g.z[i];
      if (p < box_.lo[a] + reach) smax[a] = 1;   // image at p + L lies within hi + reach
      if (p >= box_.hi[a] - reach) smin[a] = -1;  // image at p - L lies within lo - reach
      count *= 1 + smax[a] - smin[a];
    }
    return count - 1;
  };
#pragma omp parallel num_threads(threads)
  {
    const int t = omp_get_thread_num();
    const std::size_t begin = n * t / threads, end = n * (t + 1) / threads;
    std::array<int, 3> smin, smax;
    std::size_t count = 0;
    for (std::size_t i = begin; i < end; ++i)
      count += static_cast<std::size_t>(images_of(i, smin, smax));
    start[t + 1] = count;
#pragma omp barrier
#pragma omp single
    {
      for (int s = 0; s < threads; ++s) start[s + 1] += start[s];
      const std::size_t m = start[threads];
      image_owner_.resize(m), image_code_.resize(m);
      image_x_.resize(m), image_y_.resize(m), image_z_.resize(m);
    }  // (its closing barrier)
    std::size_t e = start[t];
    for (std::size_t i = begin; i < end; ++i) {
      if (images_of(i, smin, smax) == 0) continue;
      const Vec3 p = g.position(i);
      for (int sz = smin[2]; sz <= smax[2]; ++sz)
        for (int sy = smin[1]; sy <= smax[1]; ++sy)
          for (int sx = smin[0]; sx <= smax[0]; ++sx) {
            if (sx == 0 && sy == 0 && sz == 0) continue;
            const std::uint8_t code =
                static_cast<std::uint8_t>((sx + 1) + 3 * (sy + 1) + 9 * (sz + 1));
            const Vec3 q = p + shifts_[code];
            image_owner_[e] = static_cast<std::int32_t>(i), image_code_[e] = code;
            image_x_[e] = q.x(), image_y_[e] = q.y(), image_z_[e] = q.z();
            ++e;
          }
    }
  }

  bin(g);
  x0_.resize(n), y0_.resize(n), z0_.resize(n);
#pragma omp parallel for simd schedule(static) num_threads(threads)
  for (std::size_t i = 0; i < n; ++i) x0_[i] = g.x[i], y0_[i] = g.y[i], z0_[i] = g.z[i];
  ++rebuilds_;
}

void NeighborSearch::gather_near(const Grains& g, std::size_t i, Near& near) const {
  const int cx = cell_coord(g.x[i], 0), cy = cell_coord(g.y[i], 1), cz = cell_coord(g.z[i], 2);
  const int cell = cx + ncell_[0] * (cy + ncell_[1] * cz);
  if (cell == near.cell) return;
  near.cell = cell;
  // The cells' item ranges, then the arrays sized once and filled in place.
  std::array<std::int32_t, 27> from, to;
  int ranges = 0;
  std::size_t total = 0;
  for (int dz = -1; dz <= 1; ++dz) {
    const int kz = cz + dz;
    if (kz < 0 || kz >= ncell_[2]) continue;
    for (int dy = -1; dy <= 1; ++dy) {
      const int ky = cy + dy;
      if (ky < 0 || ky >= ncell_[1]) continue;
      for (int dx = -1; dx <= 1; ++dx) {
        const int kx = cx + dx;
        if (kx < 0 || kx >= ncell_[0]) continue;
        const int c = kx + ncell_[0] * (ky + ncell_[1] * kz);
        from[ranges] = cell_start_[c], to[ranges] = cell_start_[c + 1];
        total += static_cast<std::size_t>(to[ranges] - from[ranges]);
        ++ranges;
      }
    }
  }
  near.owner.resize(total), near.code.resize(total);
  near.x.resize(total), near.y.resize(total), near.z.resize(total), near.radius.resize(total);
  const std::int32_t n = static_cast<std::int32_t>(g.size());
  std::size_t q = 0;
  for (int r = 0; r < ranges; ++r)
    for (std::int32_t s = from[r]; s < to[r]; ++s, ++q) {
      const std::int32_t p = cell_items_[s];
      if (p < n) {
        near.owner[q] = p, near.code[q] = kNoShift;
        near.x[q] = g.x[p], near.y[q] = g.y[p], near.z[q] = g.z[p];
        near.radius[q] = g.radius[p];
      } else {
        const std::int32_t m = p - n, j = image_owner_[m];
        near.owner[q] = j, near.code[q] = image_code_[m];
        near.x[q] = image_x_[m], near.y[q] = image_y_[m], near.z[q] = image_z_[m];
        near.radius[q] = g.radius[j];
      }
    }
}

void NeighborSearch::bin(const Grains& g) {
  const std::size_t n = g.size();
  const std::size_t m = image_owner_.size();
  const std::size_t ncells = static_cast<std::size_t>(ncell_[0]) * ncell_[1] * ncell_[2];
  item_cell_.resize(n + m);
#pragma omp parallel for schedule(static) num_threads(threads_for(n + m))
  for (std::size_t p = 0; p < n + m; ++p) {
    const double px = p < n ? g.x[p] : image_x_[p - n];
    const double py = p < n ? g.y[p] : image_y_[p - n];
    const double pz = p < n ? g.z[p] : image_z_[p - n];
    item_cell_[p] =
        cell_coord(px, 0) + ncell_[0] * (cell_coord(py, 1) + ncell_[1] * cell_coord(pz, 2));
  }
  cell_start_.assign(ncells + 1, 0);
  for (std::size_t p = 0; p < n + m; ++p) ++cell_start_[item_cell_[p] + 1];
  for (std::size_t c = 0; c < ncells; ++c) cell_start_[c + 1] += cell_start_[c];
  cursor_.assign(cell_start_.begin(), cell_start_.end() - 1);
  cell_items_.resize(n + m);
  for (std::size_t p = 0; p < n + m; ++p)
    cell_items_[cursor_[item_cell_[p]]++] = static_cast<std::int32_t>(p);
}

}  // namespace granflow
