// Binned fields: see granflow/measure/fields.hpp for the definitions.
#include "granflow/measure/fields.hpp"

#include <algorithm>
#include <cmath>
#include <numbers>
#include <stdexcept>
#include <string>


namespace granflow::measure {
namespace {

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();
constexpr double kPi = std::numbers::pi;

std::size_t slot(Field f) { return static_cast<std::size_t>(f); }

// Volume of the ball of radius r at the origin with coordinate > h (a cap).
double cap_volume(double r, double h) {
  if (h >= r) return 0.0;
  if (h <= -r) return 4.0 / 3.0 * kPi * r * r * r;
  return kPi * (r - h) * (r - h) * (2.0 * r + h) / 3.0;
}

// sphere_corner_volume for 0 <= a, b < r. With c^2 = r^2 - b^2, rho^2 = r^2 - x^2
// and s = sqrt(r^2 - a^2 - b^2),
//   W = int_a^c [rho^2 acos(b / rho) - b sqrt(rho^2 - b^2)] dx
// (the integrand is the area of the disc slice of radius rho above y = b);
// integrating the acos term by parts and the rest in elementary functions,
//   W = (2 r^3 / 3) atan2(r s, a b) - (a / 3)(3 r^2 - a^2) acos(b / sqrt(r^2 - a^2))
//       - (b / 3)(3 r^2 - b^2) acos(a / sqrt(r^2 - b^2)) + (2 / 3) a b s,
// symmetric in a and b, pi r^3 / 3 at a = b = 0, half a cap at b = 0, and 0 on
// the circle a^2 + b^2 = r^2.
double corner_volume_positive(double r, double a, double b) {
  const double r2 = r * r;
  const double s2 = r2 - a * a - b * b;
  if (s2 <= 0.0) return 0.0;
  const double s = std::sqrt(s2);
  const double acos_b = std::acos(std::min(1.0, b / std::sqrt(r2 - a * a)));
  const double acos_a = std::acos(std::min(1.0, a / std::sqrt(r2 - b * b)));
  const double w = (2.0 / 3.0) * r2 * r * std::atan2(r * s, a * b) -
                   (a / 3.0) * (3.0 * r2 - a * a) * acos_b -
                   (b / 3.0) * (3.0 * r2 - b * b) * acos_a + (2.0 / 3.0) * a * b * s;
  return std::max(0.0, w);
}

// Maps index k into [0, n) on a periodic axis; returns -1 outside otherwise.
long wrap_index(long k, int n, bool periodic) {
  if (periodic) {
    k %= n;
    return k < 0 ? k + n : k;
  }
  return (k < 0 || k >= n) ? -1 : k;
}

// Bin of a coordinate on one axis, -1 outside (non-periodic).
long centre_bin(double x, double origin, double end, double width, int n, bool periodic) {
  if (periodic) {
    const double period = end - origin;
    x -= period * std::floor((x - origin) / period);  // now in [origin, end] (end by rounding)
    const long k = static_cast<long>(std::floor((x - origin) / width));
    return wrap_index(std::clamp(k, 0L, static_cast<long>(n)), n, true);
  }
  if (!(x >= origin && x < end)) return -1;
  const long k = static_cast<long>(std::floor((x - origin) / width));
  return std::clamp(k, 0L, static_cast<long>(n - 1));  // rounding at the last edge
}

// Unwrapped index range [k_lo, k_hi] of the bins that [lo, hi] overlaps; on a
// non-periodic axis clipped to the grid. False when it overlaps none. On a
// periodic axis the caller has wrapped the centre, so the indices stay small.
bool bin_range(double lo, double hi, double origin, double width, int n, bool periodic,
               long& k_lo, long& k_hi) {
  double f_lo = std::floor((lo - origin) / width);
  double f_hi = std::floor((hi - origin) / width);
  if (!periodic) {
    if (f_hi < 0.0 || f_lo > n - 1) return false;
    f_lo = std::max(f_lo, 0.0);
    f_hi = std::min(f_hi, static_cast<double>(n - 1));
  }
  k_lo = static_cast<long>(f_lo);
  k_hi = static_cast<long>(f_hi);
  return k_lo <= k_hi;
}

// Derivative of the binned field u along one axis at bin k of n (stride
// between neighbours `stride` in the array), h the bin size; see shear_rate().
double derivative(std::span<const double> u, std::size_t at, int k, int n, std::size_t stride,
                  bool periodic, double h) {
  const int lo_steps = (k > 0 || periodic) ? 1 : 0;
  const int hi_steps = (k < n - 1 || periodic) ? 1 : 0;
  if (lo_steps + hi_steps == 0) return kNaN;
  // Neighbour array indices, wrapped on a periodic axis.
  const std::size_t row = at - static_cast<std::size_t>(k) * stride;
  const int k_lo = lo_steps ? (k == 0 ? n - 1 : k - 1) : k;
  const int k_hi = hi_steps ? (k == n - 1 ? 0 : k + 1) : k;
  const double u_lo = u[row + static_cast<std::size_t>(k_lo) * stride];
  const double u_hi = u[row + static_cast<std::size_t>(k_hi) * stride];
  return (u_hi - u_lo) / ((lo_steps + hi_steps) * h);  // NaN if either is NaN
}

}  // namespace

// ---------------------------------------------------------------------------
// Grid

void BinGrid::validate() const {
  if (nx < 1 || ny < 1)
    throw std::invalid_argument("BinGrid: nx = " + std::to_string(nx) + ", ny = " +
                                std::to_string(ny) + "; both must be >= 1");
  if (!(std::isfinite(x0) && std::isfinite(x1) && x1 > x0))
    throw std::invalid_argument("BinGrid: x extent must be finite with x1 > x0");
  if (!(std::isfinite(y0) && std::isfinite(y1) && y1 > y0))
    throw std::invalid_argument("BinGrid: y extent must be finite with y1 > y0");
}

bool operator==(const BinGrid& a, const BinGrid& b) {
  return a.x0 == b.x0 && a.x1 == b.x1 && a.y0 == b.y0 && a.y1 == b.y1 && a.nx == b.nx &&
         a.ny == b.ny && a.periodic_x == b.periodic_x && a.periodic_y == b.periodic_y;
}

namespace {
int bins_along(double extent, double size, BinFit fit, const char* axis) {
  if (!(size > 0.0 && std::isfinite(size)))
    throw std::invalid_argument(std::string("make_bin_grid: bin size in ") + axis +
                                " must be > 0");
  if (!(extent > 0.0))
    throw std::invalid_argument(std::string("make_bin_grid: box extent in ") + axis +
                                " must be > 0");
  const double ratio = extent / size;
  const double n = std::max(1.0, std::round(ratio));
  if (fit == BinFit::exact && std::abs(ratio - n) > 1e-9 * n)
    throw std::invalid_argument(std::string("make_bin_grid: box extent in ") + axis + " (" +
                                std::to_string(extent) + ") is not a multiple of the bin size " +
                                std::to_string(size) + "; use BinFit::stretch to round");
  if (n > 1e8) throw std::invalid_argument("make_bin_grid: more than 1e8 bins along an axis");
  return static_cast<int>(n);
}
}  // namespace

BinGrid make_bin_grid(const Box& box, double bin_size_x, double bin_size_y, BinFit fit) {
  BinGrid g;
  g.x0 = box.lo.x();
  g.x1 = box.hi.x();
  g.y0 = box.lo.y();
  g.y1 = box.hi.y();
  g.nx = bins_along(g.x1 - g.x0, bin_size_x, fit, "x");
  g.ny = bins_along(g.y1 - g.y0, bin_size_y, fit, "y");
  g.periodic_x = box.periodic[0];
  g.periodic_y = box.periodic[1];
  return g;
}

// ---------------------------------------------------------------------------
// Classes

SpeciesClasses SpeciesClasses::large_and_small(int n_species, int large, int small) {
  if (large < 0 || large >= n_species || small < 0 || small >= n_species || large == small)
    throw std::invalid_argument("SpeciesClasses: large = " + std::to_string(large) +
                                " and small = " + std::to_string(small) +
                                " must be distinct species in [0, " +
                                std::to_string(n_species) + ")");
  SpeciesClasses c;
  c.of_species.assign(static_cast<std::size_t>(n_species), SizeClass::other);
  c.of_species[static_cast<std::size_t>(large)] = SizeClass::large;
  c.of_species[static_cast<std::size_t>(small)] = SizeClass::small;
  return c;
}

SpeciesClasses SpeciesClasses::by_diameter(std::span<const Species> species) {
  if (species.empty()) throw std::invalid_argument("SpeciesClasses: no species");
  double d_min = species[0].diameter, d_max = species[0].diameter;
  for (const Species& s : species) {
    d_min = std::min(d_min, s.diameter);
    d_max = std::max(d_max, s.diameter);
  }
  if (!(d_max > d_min))
    throw std::invalid_argument("SpeciesClasses: all species have the same diameter; "
                                "name the large and small species instead");
  SpeciesClasses c;
  c.of_species.reserve(species.size());
  for (const Species& s : species)
    c.of_species.push_back(s.diameter == d_max   ? SizeClass::large
                           : s.diameter == d_min ? SizeClass::small
                                                 : SizeClass::other);
  return c;
}

SizeClass SpeciesClasses::of(std::int32_t species) const {
  if (species < 0 || static_cast<std::size_t>(species) >= of_species.size())
    throw std::out_of_range("SpeciesClasses: species " + std::to_string(species) +
                            " has no size class (" + std::to_string(of_species.size()) +
                            " classified)");
  return of_species[static_cast<std::size_t>(species)];
}

// ---------------------------------------------------------------------------
// Fields

// ---------------------------------------------------------------------------
// Geometry

double sphere_corner_volume(double r, double a, double b) {
  if (!(r > 0.0) || a >= r || b >= r) return 0.0;
  if (a <= -r) return cap_volume(r, b);
  if (b <= -r) return cap_volume(r, a);
  // Reflections: {x > a, y > b} = {y > b} minus {x < a, y > b}, and the latter
  // is {x > -a, y > b} mirrored.
  if (a < 0.0) return cap_volume(r, b) - sphere_corner_volume(r, -a, b);
  if (b < 0.0) return cap_volume(r, a) - sphere_corner_volume(r, a, -b);
  return corner_volume_positive(r, a, b);
}

double sphere_rectangle_volume(double r, double xa, double xb, double ya, double yb) {
  if (!(xb > xa && yb > ya && r > 0.0)) return 0.0;
  xa = std::clamp(xa, -r, r), xb = std::clamp(xb, -r, r);
  ya = std::clamp(ya, -r, r), yb = std::clamp(yb, -r, r);
  if (!(xb > xa && yb > ya)) return 0.0;
  const double v = sphere_corner_volume(r, xa, ya) - sphere_corner_volume(r, xb, ya) -
                   sphere_corner_volume(r, xa, yb) + sphere_corner_volume(r, xb, yb);
  return std::max(0.0, v);
}

// ---------------------------------------------------------------------------
// Sampler

FieldSampler::FieldSampler(const BinGrid& grid, SpeciesClasses classes, double depth)
    : grid_(grid), classes_(std::move(classes)), depth_(depth) {
  grid_.validate();
  if (!(depth > 0.0 && std::isfinite(depth)))
    throw std::invalid_argument("FieldSampler: depth B must be > 0");
  const std::size_t n = grid_.size();
  out_.grid = grid_;
  for (auto& v : out_.values) v.assign(n, 0.0);
  for (auto* v : {&mass_, &px_, &py_, &pz_, &spin_z_, &fxx_, &fyy_, &fzz_, &volume_})
    v->assign(n, 0.0);
}

void FieldSampler::deposit_volume(double xc, double yc, double r) {
  const BinGrid& g = grid_;
  const double dx = g.dx(), dy = g.dy();
  // On a periodic axis, bring the centre into the grid so that the unwrapped
  // bin indices below stay within one period of it.
  if (g.periodic_x) xc -= (g.x1 - g.x0) * std::floor((xc - g.x0) / (g.x1 - g.x0));
  if (g.periodic_y) yc -= (g.y1 - g.y0) * std::floor((yc - g.y0) / (g.y1 - g.y0));
  long kx_lo, kx_hi, ky_lo, ky_hi;
  if (!bin_range(xc - r, xc + r, g.x0, dx, g.nx, g.periodic_x, kx_lo, kx_hi)) return;
  if (!bin_range(yc - r, yc + r, g.y0, dy, g.ny, g.periodic_y, ky_lo, ky_hi)) return;
  const double full = 4.0 / 3.0 * kPi * r * r * r;
  // Cut positions relative to the centre, clamped to the ball's extent: a
  // clamped cut at -r or r is a face the ball does not reach.
  const auto cut_x = [&](long k) { return std::clamp(g.x0 + k * dx - xc, -r, r); };
  const auto cut_y = [&](long k) { return std::clamp(g.y0 + k * dy - yc, -r, r); };
  if (kx_lo == kx_hi && ky_lo == ky_hi) {
    const long i = wrap_index(kx_lo, g.nx, g.periodic_x);
    const long j = wrap_index(ky_lo, g.ny, g.periodic_y);
    // Wholly inside one bin unless the grid's outer face cuts it (non-periodic).
    const bool whole = cut_x(kx_lo) == -r && cut_x(kx_lo + 1) == r && cut_y(ky_lo) == -r &&
                       cut_y(ky_lo + 1) == r;
    const double v = whole ? full
                           : sphere_rectangle_volume(r, cut_x(kx_lo), cut_x(kx_lo + 1),
                                                     cut_y(ky_lo), cut_y(ky_lo + 1));
    volume_[g.index(static_cast<int>(i), static_cast<int>(j))] += v;
    return;
  }
  // Cut along one axis only (the common case): the pieces are differences of
  // caps, cap(h) = volume with coordinate > h.
  const bool y_whole = ky_lo == ky_hi && cut_y(ky_lo) == -r && cut_y(ky_lo + 1) == r;
  const bool x_whole = kx_lo == kx_hi && cut_x(kx_lo) == -r && cut_x(kx_lo + 1) == r;
  if (y_whole || x_whole) {
    const long j_or_i = y_whole ? wrap_index(ky_lo, g.ny, g.periodic_y)
                                : wrap_index(kx_lo, g.nx, g.periodic_x);
    const long k_lo = y_whole ? kx_lo : ky_lo, k_hi = y_whole ? kx_hi : ky_hi;
    double above = cap_volume(r, y_whole ? cut_x(k_lo) : cut_y(k_lo));
    for (long k = k_lo; k <= k_hi; ++k) {
      const double next = cap_volume(r, y_whole ? cut_x(k + 1) : cut_y(k + 1));
      const long i = y_whole ? wrap_index(k, g.nx, g.periodic_x) : j_or_i;
      const long j = y_whole ? j_or_i : wrap_index(k, g.ny, g.periodic_y);
      volume_[g.index(static_cast<int>(i), static_cast<int>(j))] += std::max(0.0, above - next);
      above = next;
    }
    return;
  }
  // Corner volumes W(cut_x[p], cut_y[q]) = volume with x > cut_x[p], y > cut_y[q];
  // the piece in bin (p, q) is W[p][q] - W[p+1][q] - W[p][q+1] + W[p+1][q+1].
  const std::size_t mx = static_cast<std::size_t>(kx_hi - kx_lo) + 2;
  const std::size_t my = static_cast<std::size_t>(ky_hi - ky_lo) + 2;
  cut_x_.resize(mx);  // grows once to the largest span, then reuses its capacity
  cut_y_.resize(my);
  corner_.resize(mx * my);
  for (std::size_t p = 0; p < mx; ++p) cut_x_[p] = cut_x(kx_lo + static_cast<long>(p));
  for (std::size_t q = 0; q < my; ++q) cut_y_[q] = cut_y(ky_lo + static_cast<long>(q));
  for (std::size_t p = 0; p < mx; ++p)
    for (std::size_t q = 0; q < my; ++q)
      corner_[p * my + q] = sphere_corner_volume(r, cut_x_[p], cut_y_[q]);
  for (std::size_t p = 0; p + 1 < mx; ++p) {
    const long i = wrap_index(kx_lo + static_cast<long>(p), g.nx, g.periodic_x);
    for (std::size_t q = 0; q + 1 < my; ++q) {
      const long j = wrap_index(ky_lo + static_cast<long>(q), g.ny, g.periodic_y);
      const double v = corner_[p * my + q] - corner_[(p + 1) * my + q] -
                       corner_[p * my + q + 1] + corner_[(p + 1) * my + q + 1];
      volume_[g.index(static_cast<int>(i), static_cast<int>(j))] += std::max(0.0, v);
    }
  }
}

const FieldSample& FieldSampler::sample(const Grains& grains, double time) {
  const BinGrid& g = grid_;
  const std::size_t nb = g.size();
  const std::size_t n = grains.size();
  for (auto* v : {&mass_, &px_, &py_, &pz_, &spin_z_, &fxx_, &fyy_, &fzz_, &volume_})
    std::fill(v->begin(), v->end(), 0.0);
  auto& count_large = out_.values[slot(Field::count_large)];
  auto& count_small = out_.values[slot(Field::count_small)];
  auto& count_all = out_.values[slot(Field::count_all)];
  std::fill(count_large.begin(), count_large.end(), 0.0);
  std::fill(count_small.begin(), count_small.end(), 0.0);
  std::fill(count_all.begin(), count_all.end(), 0.0);
  bin_of_grain_.resize(n);
  out_.time = time;
  out_.nonfinite_grains = 0;

  // Pass 1: centre bins, counts, mass and momentum by centre; volume by parts.
  const double dx = g.dx(), dy = g.dy();
  for (std::size_t k = 0; k < n; ++k) {
    bin_of_grain_[k] = -1;
    const double x = grains.x[k], y = grains.y[k];
    if (!(std::isfinite(x) && std::isfinite(y))) {
      ++out_.nonfinite_grains;
      continue;
    }
    const SizeClass cls = classes_.of(grains.species[k]);
    deposit_volume(x, y, grains.radius[k]);
    const long i = centre_bin(x, g.x0, g.x1, dx, g.nx, g.periodic_x);
    const long j = centre_bin(y, g.y0, g.y1, dy, g.ny, g.periodic_y);
    if (i < 0 || j < 0) continue;
    const std::size_t b = g.index(static_cast<int>(i), static_cast<int>(j));
    bin_of_grain_[k] = static_cast<std::int32_t>(b);
    count_all[b] += 1.0;
    if (cls == SizeClass::large) count_large[b] += 1.0;
    if (cls == SizeClass::small) count_small[b] += 1.0;
    const double m = grains.mass[k];
    mass_[b] += m;
    px_[b] += m * grains.vx[k];
    py_[b] += m * grains.vy[k];
    pz_[b] += m * grains.vz[k];
    spin_z_[b] += m * grains.wz[k];
  }

  auto& ux = out_.values[slot(Field::ux)];
  auto& uy = out_.values[slot(Field::uy)];
  auto& uz = out_.values[slot(Field::uz)];
  for (std::size_t b = 0; b < nb; ++b) {
    const bool empty = !(mass_[b] > 0.0);
    ux[b] = empty ? kNaN : px_[b] / mass_[b];
    uy[b] = empty ? kNaN : py_[b] / mass_[b];
    uz[b] = empty ? kNaN : pz_[b] / mass_[b];
  }

  // Pass 2: squared fluctuations about the bin's mean velocity (two passes,
  // not <v^2> - u^2, so that small T in a fast bin keeps its digits).
  for (std::size_t k = 0; k < n; ++k) {
    const std::int32_t b = bin_of_grain_[k];
    if (b < 0) continue;
    const std::size_t bb = static_cast<std::size_t>(b);
    const double m = grains.mass[k];
    const double ex = grains.vx[k] - ux[bb], ey = grains.vy[k] - uy[bb],
                 ez = grains.vz[k] - uz[bb];
    fxx_[bb] += m * ex * ex;
    fyy_[bb] += m * ey * ey;
    fzz_[bb] += m * ez * ez;
  }

  const double bin_volume = dx * dy * depth_;
  auto& v = out_.values;
  for (std::size_t b = 0; b < nb; ++b) {
    const double classified = count_large[b] + count_small[b];
    v[slot(Field::fraction_large)][b] = classified > 0.0 ? count_large[b] / classified : kNaN;
    v[slot(Field::fraction_small)][b] = classified > 0.0 ? count_small[b] / classified : kNaN;
    v[slot(Field::solids_fraction)][b] = volume_[b] / bin_volume;
    v[slot(Field::speed)][b] = std::sqrt(ux[b] * ux[b] + uy[b] * uy[b]);  // NaN if empty
    const bool empty = !(mass_[b] > 0.0);
    const double tx = empty ? kNaN : fxx_[b] / (3.0 * mass_[b]);
    const double ty = empty ? kNaN : fyy_[b] / (3.0 * mass_[b]);
    const double tz = empty ? kNaN : fzz_[b] / (3.0 * mass_[b]);
    v[slot(Field::Tx)][b] = tx;
    v[slot(Field::Ty)][b] = ty;
    v[slot(Field::Tz)][b] = tz;
    v[slot(Field::T)][b] = tx + ty + tz;
    v[slot(Field::Ty_minus_Tx)][b] = ty - tx;
    v[slot(Field::wz)][b] = empty ? kNaN : spin_z_[b] / mass_[b];
  }
  shear_rate(g, ux, uy, v[slot(Field::shear_rate)]);
  return out_;
}

void shear_rate(const BinGrid& grid, std::span<const double> ux, std::span<const double> uy,
                std::span<double> out) {
  const std::size_t nb = grid.size();
  if (ux.size() != nb || uy.size() != nb || out.size() != nb)
    throw std::invalid_argument("shear_rate: arrays must have grid.size() entries");
  const double dx = grid.dx(), dy = grid.dy();
  const std::size_t row = static_cast<std::size_t>(grid.nx);
  for (int j = 0; j < grid.ny; ++j) {
    for (int i = 0; i < grid.nx; ++i) {
      const std::size_t b = grid.index(i, j);
      if (std::isnan(ux[b]) || std::isnan(uy[b])) {
        out[b] = kNaN;
        continue;
      }
      const double dux_dx = derivative(ux, b, i, grid.nx, 1, grid.periodic_x, dx);
      const double duy_dx = derivative(uy, b, i, grid.nx, 1, grid.periodic_x, dx);
      const double dux_dy = derivative(ux, b, j, grid.ny, row, grid.periodic_y, dy);
      const double duy_dy = derivative(uy, b, j, grid.ny, row, grid.periodic_y, dy);
      const double a = dux_dx - duy_dy, c = dux_dy + duy_dx;
      out[b] = std::sqrt(a * a + c * c);  // NaN propagates
    }
  }
}

// ---------------------------------------------------------------------------
// Region

Region default_exit_region(const ChannelSpec& c) {
  const double w = 0.5 * c.width, half = 0.5 * c.slot_width;
  return {w - half, w + half, 0.0, c.slot_width};
}

Region exit_region(const Scene& scene) {
  Region r = default_exit_region(*scene.channel);
  if (!scene.measure || !scene.measure->exit) return r;
  const MeasureSpec::Exit& e = *scene.measure->exit;
  r.x0 = e.x0.value_or(r.x0), r.x1 = e.x1.value_or(r.x1);
  r.y0 = e.y0.value_or(r.y0), r.y1 = e.y1.value_or(r.y1);
  return r;
}

RegionComposition region_composition(const Grains& grains, const SpeciesClasses& classes,
                                     const Region& region) {
  RegionComposition out;
  for (std::size_t k = 0; k < grains.size(); ++k) {
    const SizeClass cls = classes.of(grains.species[k]);
    const double x = grains.x[k], y = grains.y[k];
    if (!(x >= region.x0 && x < region.x1 && y >= region.y0 && y < region.y1)) continue;
    if (cls == SizeClass::large) ++out.n_large;
    if (cls == SizeClass::small) ++out.n_small;
  }
  const std::int64_t total = out.n_large + out.n_small;
  if (total > 0) {
    out.fraction_large = static_cast<double>(out.n_large) / static_cast<double>(total);
    out.fraction_small = static_cast<double>(out.n_small) / static_cast<double>(total);
    out.difference = out.fraction_large - out.fraction_small;
  }
  return out;
}

}  // namespace granflow::measure
