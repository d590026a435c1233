// Free-surface angle and feed-stream escapes (paper, sec. 3.1, 3.1.2); see
// granflow/measure/free_surface.hpp for the definitions.
#include "granflow/measure/free_surface.hpp"

#include <algorithm>
#include <cmath>
#include <numbers>
#include <stdexcept>
#include <string>
#include <utility>

namespace granflow::measure {
namespace {

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();
constexpr double kDegPerRad = 180.0 / std::numbers::pi;

void require(bool ok, const std::string& what) {
  if (!ok) throw std::invalid_argument(what);
}

void validate(const FreeSurfaceOptions& o) {
  const bool finite = std::isfinite(o.wall_left) && std::isfinite(o.wall_right) &&
                      std::isfinite(o.stream_centre) && std::isfinite(o.stream_half_width) &&
                      std::isfinite(o.wall_margin) && std::isfinite(o.threshold) &&
                      std::isfinite(o.y_min);
  require(finite, "free_surface: every option must be finite");
  require(o.wall_left < o.stream_centre && o.stream_centre < o.wall_right,
          "free_surface: need wall_left < stream_centre < wall_right");
  require(o.stream_half_width >= 0.0, "free_surface: stream_half_width must be >= 0");
  require(o.wall_margin >= 0.0, "free_surface: wall_margin must be >= 0");
  require(o.threshold > 0.0, "free_surface: threshold must be > 0");
  for (const Disk& d : o.obstacles) {
    require(std::isfinite(d.x) && std::isfinite(d.y) && std::isfinite(d.radius),
            "free_surface: every obstacle's centre and radius must be finite");
    require(d.radius > 0.0, "free_surface: every obstacle's radius must be > 0");
  }
}

// The solids fraction the scan reads: phi, or with obstacles phi + c 2
// threshold per bin (FreeSurfaceOptions::obstacles). Returns phi itself
// without obstacles; otherwise fills `read` and returns it. `top_covered`
// gets per column the highest bin that an obstacle covers part of and that
// reads at or above the threshold (-1: none): the obstacle with bed around
// it, above which the bed's surface must lie.
std::span<const double> fraction_read(const BinGrid& grid, std::span<const double> phi,
                                      const FreeSurfaceOptions& o, std::vector<double>& read,
                                      std::vector<int>& top_covered) {
  top_covered.assign(static_cast<std::size_t>(grid.nx), -1);
  if (o.obstacles.empty()) return phi;
  read.assign(phi.begin(), phi.end());
  const double bin_area = grid.dx() * grid.dy();
  for (int j = 0; j < grid.ny; ++j) {
    for (int i = 0; i < grid.nx; ++i) {
      double covered = 0.0;
      for (const Disk& d : o.obstacles)
        covered += disk_area_in_rect(d, grid.x_edge(i), grid.x_edge(i + 1), grid.y_edge(j),
                                     grid.y_edge(j + 1));
      double& r = read[grid.index(i, j)];
      r += std::min(covered / bin_area, 1.0) * 2.0 * o.threshold;
      if (covered > 0.0 && r >= o.threshold) top_covered[static_cast<std::size_t>(i)] = j;
    }
  }
  return read;
}

ColumnRole role_of(double x, const FreeSurfaceOptions& o) {
  if (std::abs(x - o.stream_centre) < o.stream_half_width) return ColumnRole::stream;
  if (x < o.stream_centre) {
    return x >= o.wall_left + o.wall_margin ? ColumnRole::left : ColumnRole::wall;
  }
  return x <= o.wall_right - o.wall_margin ? ColumnRole::right : ColumnRole::wall;
}

// Scans column i upward from bin j0; see free_surface(). A drop below the
// threshold at bin j counts only above the bins where an obstacle stands in
// bed (j > top_covered): below them it is a cavity under an obstacle or its
// loose wake, not the surface.
void scan_column(const BinGrid& grid, std::span<const double> phi, int i, int j0, double threshold,
                 int top_covered, SurfaceColumn& col) {
  col.height = kNaN;
  if (j0 >= grid.ny) {
    col.found = SurfaceFound::no_bed;
    return;
  }
  double below = phi[grid.index(i, j0)];
  if (!std::isfinite(below)) {
    col.found = SurfaceFound::nonfinite;
    return;
  }
  if (below < threshold) {
    col.found = SurfaceFound::no_bed;
    return;
  }
  for (int j = j0 + 1; j < grid.ny; ++j) {
    const double here = phi[grid.index(i, j)];
    if (!std::isfinite(here)) {
      col.found = SurfaceFound::nonfinite;
      return;
    }
    if (here < threshold && below >= threshold && j > top_covered) {
      // below >= threshold > here, so the denominator is > 0 and the fraction
      // in [0, 1).
      const double f = (below - threshold) / (below - here);
      col.height = grid.y_centre(j - 1) + f * (grid.y_centre(j) - grid.y_centre(j - 1));
      col.found = SurfaceFound::found;
      return;
    }
    below = here;
  }
  col.found = SurfaceFound::no_drop;
}

double atan_deg(double slope) { return std::atan(slope) * kDegPerRad; }
double se_atan_deg(double slope, double se) { return se / (1.0 + slope * slope) * kDegPerRad; }

}  // namespace

// ---------------------------------------------------------------------------

double disk_area_in_rect(const Disk& disk, double x0, double x1, double y0, double y1) {
  const double r = disk.radius;
  if (!(r > 0.0) || !(x1 > x0) || !(y1 > y0)) return 0.0;
  // In the disk's frame: u across, the chord [-h(u), h(u)], h = sqrt(r^2 - u^2).
  const double u0 = std::max(x0 - disk.x, -r), u1 = std::min(x1 - disk.x, r);
  if (!(u1 > u0)) return 0.0;
  const double b0 = y0 - disk.y, b1 = y1 - disk.y;
  auto h = [r](double u) { return std::sqrt(std::max(r * r - u * u, 0.0)); };
  // Integral of h from 0 to u.
  auto H = [&](double u) {
    return 0.5 * (u * h(u) + r * r * std::asin(std::clamp(u / r, -1.0, 1.0)));
  };
  // Between these cuts the chord's ends stay on one side of b0 and of b1.
  double cuts[6] = {u0, u1};
  int n = 2;
  for (double b : {b0, b1}) {
    if (std::abs(b) >= r) continue;
    const double c = h(b);
    for (double u : {-c, c})
      if (u > u0 && u < u1) cuts[n++] = u;
  }
  // Insertion sort of at most 6 (std::sort on the array trips GCC 12's
  // -Warray-bounds: it cannot see n <= 6).
  for (int k = 1; k < n; ++k)
    for (int m = k; m > 0 && cuts[m - 1] > cuts[m]; --m) std::swap(cuts[m - 1], cuts[m]);
  double area = 0.0;
  for (int k = 0; k + 1 < n; ++k) {
    const double p = cuts[k], q = cuts[k + 1];
    if (!(q > p)) continue;
    const double hm = h(0.5 * (p + q));
    const double top = std::min(hm, b1), bottom = std::max(-hm, b0);
    if (!(top > bottom)) continue;  // the rectangle misses the chord on this piece
    const double arc = H(q) - H(p);
    area += (b1 < hm ? b1 * (q - p) : arc) - (b0 > -hm ? b0 * (q - p) : -arc);
  }
  return area;
}

LineFit fit_line(std::span<const double> x, std::span<const double> y, double x_ref) {
  require(x.size() == y.size(), "fit_line: x and y differ in size");
  LineFit fit;
  fit.n = x.size();
  fit.x_ref = x_ref;
  if (fit.n < 2) return fit;
  const double n = static_cast<double>(fit.n);
  double xbar = 0.0, ybar = 0.0;
  for (std::size_t k = 0; k < fit.n; ++k) {
    xbar += x[k];
    ybar += y[k];
  }
  xbar /= n;
  ybar /= n;
  double sxx = 0.0, sxy = 0.0;
  for (std::size_t k = 0; k < fit.n; ++k) {
    sxx += (x[k] - xbar) * (x[k] - xbar);
    sxy += (x[k] - xbar) * (y[k] - ybar);
  }
  if (!(sxx > 0.0)) return fit;  // all x equal: the slope is undetermined
  fit.slope = sxy / sxx;
  fit.intercept = ybar + fit.slope * (x_ref - xbar);
  double rss = 0.0;
  for (std::size_t k = 0; k < fit.n; ++k) {
    const double r = y[k] - (ybar + fit.slope * (x[k] - xbar));
    rss += r * r;
  }
  fit.rss = rss;
  if (fit.n >= 3) {
    const double s2 = rss / (n - 2.0);
    fit.se_slope = std::sqrt(s2 / sxx);
    fit.se_intercept = std::sqrt(s2 * (1.0 / n + (xbar - x_ref) * (xbar - x_ref) / sxx));
  }
  return fit;
}

FreeSurfaceOptions FreeSurfaceOptions::for_channel(const ChannelSpec& channel) {
  FreeSurfaceOptions o;
  o.wall_left = 0.0;
  o.wall_right = channel.width;
  o.stream_centre = 0.5 * channel.width;
  o.stream_half_width = 0.5 * channel.slot_width + 1.0;
  for (const Insert& in : channel.inserts)
    o.obstacles.push_back({in.x, in.height, 0.5 * in.diameter});
  return o;
}

FreeSurface free_surface(const BinGrid& grid, std::span<const double> solids_fraction,
                         const FreeSurfaceOptions& options) {
  grid.validate();
  require(solids_fraction.size() == grid.size(),
          "free_surface: solids fraction has " + std::to_string(solids_fraction.size()) +
              " values, the grid " + std::to_string(grid.size()) + " bins");
  validate(options);

  // First bin whose centre is at or above y_min.
  int j0 = 0;
  while (j0 < grid.ny && grid.y_centre(j0) < options.y_min) ++j0;

  std::vector<double> read;
  std::vector<int> top_covered;
  const std::span<const double> phi =
      fraction_read(grid, solids_fraction, options, read, top_covered);

  FreeSurface out;
  out.threshold = options.threshold;
  out.columns.resize(static_cast<std::size_t>(grid.nx));
  std::vector<double> xl, hl, xr, hr;
  for (int i = 0; i < grid.nx; ++i) {
    SurfaceColumn& col = out.columns[static_cast<std::size_t>(i)];
    col.x = grid.x_centre(i);
    col.role = role_of(col.x, options);
    scan_column(grid, phi, i, j0, options.threshold, top_covered[static_cast<std::size_t>(i)],
                col);
    if (col.found != SurfaceFound::found) continue;
    if (col.role == ColumnRole::left) {
      xl.push_back(col.x);
      hl.push_back(col.height);
    } else if (col.role == ColumnRole::right) {
      xr.push_back(col.x);
      hr.push_back(col.height);
    }
  }
  out.left = fit_line(xl, hl, options.stream_centre);
  out.right = fit_line(xr, hr, options.stream_centre);
  // Positive theta: the surface rises towards the stream on both sides.
  out.theta_left_deg = atan_deg(out.left.slope);
  out.theta_right_deg = atan_deg(-out.right.slope);
  out.se_theta_left_deg = se_atan_deg(out.left.slope, out.left.se_slope);
  out.se_theta_right_deg = se_atan_deg(out.right.slope, out.right.se_slope);
  return out;
}

FreeSurface free_surface(const FieldSample& sample, const FreeSurfaceOptions& options) {
  return free_surface(sample.grid, sample[Field::solids_fraction], options);
}

FreeSurface free_surface(const FieldAverage& average, const FreeSurfaceOptions& options) {
  return free_surface(average.grid, average[Field::solids_fraction], options);
}

// ---------------------------------------------------------------------------

EscapeOptions EscapeOptions::for_channel(const ChannelSpec& channel, double surface_left,
                                         double surface_right) {
  EscapeOptions o;
  o.stream_centre = 0.5 * channel.width;
  o.stream_width = channel.slot_width;
  o.surface_left = surface_left;
  o.surface_right = surface_right;
  return o;
}

EmpiricalCdf::EmpiricalCdf(std::vector<double> v) : values(std::move(v)) {
  std::sort(values.begin(), values.end());
}

double EmpiricalCdf::cdf(double v) const {
  if (values.empty()) return kNaN;
  const auto k = std::upper_bound(values.begin(), values.end(), v) - values.begin();
  return static_cast<double>(k) / static_cast<double>(values.size());
}

double EmpiricalCdf::fraction_below(double v) const {
  if (values.empty()) return kNaN;
  const auto k = std::lower_bound(values.begin(), values.end(), v) - values.begin();
  return static_cast<double>(k) / static_cast<double>(values.size());
}

double EmpiricalCdf::fraction_above(double v) const {
  if (values.empty()) return kNaN;
  return 1.0 - cdf(v);
}

EscapeTracker::EscapeTracker(const EscapeOptions& options) : options_(options) {
  require(std::isfinite(options.stream_centre) && std::isfinite(options.stream_width),
          "EscapeTracker: stream centre and width must be finite");
  require(options.stream_width > 0.0, "EscapeTracker: stream_width must be > 0");
  set_surface(options.surface_left, options.surface_right);
  x_left_ = options.left_edge();
  x_right_ = options.right_edge();
}

void EscapeTracker::set_surface(double surface_left, double surface_right) {
  require(!std::isnan(surface_left) && !std::isnan(surface_right),
          "EscapeTracker: surface heights must not be NaN");
  options_.surface_left = surface_left;
  options_.surface_right = surface_right;
}

void EscapeTracker::reset() {
  escapes_.clear();
  std::fill(prev_x_.begin(), prev_x_.end(), kNaN);
  primed_ = false;
}

std::size_t EscapeTracker::observe(const Grains& grains, double time) {
  const std::size_t n = grains.size();
  // A changed count may mean renumbered ids (Grains::remove): forget.
  const bool compare = primed_ && n == prev_n_;
  if (!compare) std::fill(prev_x_.begin(), prev_x_.end(), kNaN);
  std::int64_t max_id = -1;
  for (std::size_t i = 0; i < n; ++i) max_id = std::max(max_id, grains.id[i]);
  if (static_cast<std::int64_t>(prev_x_.size()) < max_id + 1)
    prev_x_.resize(static_cast<std::size_t>(max_id + 1), kNaN);

  std::size_t recorded = 0;
  for (std::size_t i = 0; i < n; ++i) {
    const std::int64_t id = grains.id[i];
    if (id < 0) continue;  // not a tracked grain
    double& prev = prev_x_[static_cast<std::size_t>(id)];
    const double x = grains.x[i];
    if (!std::isfinite(x)) {
      prev = kNaN;
      continue;
    }
    // NaN prev (unknown) fails both comparisons.
    const double y = grains.y[i];
    bool escaped = false;
    Edge edge = Edge::left;
    double surface = options_.surface_left;
    if (prev >= x_left_ && x < x_left_ && y > options_.surface_left) {
      escaped = true;
      edge = Edge::left;
    } else if (prev <= x_right_ && x > x_right_ && y > options_.surface_right) {
      escaped = true;
      edge = Edge::right;
      surface = options_.surface_right;
    }
    if (escaped) {
      escapes_.push_back({edge, id, grains.species[i], time, x, y, grains.vx[i], surface});
      ++recorded;
    }
    prev = x;
  }
  prev_n_ = n;
  primed_ = true;
  return recorded;
}

std::size_t EscapeTracker::count(Edge edge, std::int32_t species) const {
  return static_cast<std::size_t>(
      std::count_if(escapes_.begin(), escapes_.end(),
                    [&](const Escape& e) { return e.edge == edge && e.species == species; }));
}

EmpiricalCdf EscapeTracker::cdf(Edge edge, std::int32_t species) const {
  std::vector<double> v;
  for (const Escape& e : escapes_)
    if (e.edge == edge && e.species == species) v.push_back(e.vx);
  return EmpiricalCdf(std::move(v));
}

double EscapeTracker::fraction_outward_faster(Edge edge, std::int32_t species, double speed) const {
  const EmpiricalCdf c = cdf(edge, species);
  return edge == Edge::left ? c.fraction_below(-speed) : c.fraction_above(speed);
}

// f64 left and right edges (checked), f64 surface left and right, u64 prev_n,
// bool primed, f64[] prev_x, u64 escapes, each: u8 edge, i64 id, i32 species,
// f64 time, x, y, vx, surface.
void EscapeTracker::save_state(StateWriter& out) const {
  out.f64(x_left_), out.f64(x_right_);
  out.f64(options_.surface_left), out.f64(options_.surface_right);
  out.u64(prev_n_);
  out.boolean(primed_);
  out.array(prev_x_);
  out.u64(escapes_.size());
  for (const Escape& e : escapes_) {
    out.u8(static_cast<std::uint8_t>(e.edge));
    out.i64(e.id);
    out.put(e.species);
    out.f64(e.time), out.f64(e.x), out.f64(e.y), out.f64(e.vx), out.f64(e.surface);
  }
}

void EscapeTracker::restore_state(StateReader& in) {
  const double left = in.f64(), right = in.f64();
  if (left != x_left_ || right != x_right_)
    in.fail("the escape tracker's edges " + std::to_string(left) + ", " + std::to_string(right) +
            " differ from this run's " + std::to_string(x_left_) + ", " + std::to_string(x_right_));
  const double surface_left = in.f64(), surface_right = in.f64();
  set_surface(surface_left, surface_right);
  prev_n_ = in.u64();
  primed_ = in.boolean();
  prev_x_ = in.array<double>();
  const std::uint64_t n = in.u64();
  escapes_.clear();
  for (std::uint64_t k = 0; k < n; ++k) {
    Escape e;
    const std::uint8_t edge = in.u8();
    if (edge > 1) in.fail("an escape's edge is " + std::to_string(edge));
    e.edge = edge == 0 ? Edge::left : Edge::right;
    e.id = in.i64();
    e.species = in.get<std::int32_t>();
    e.time = in.f64(), e.x = in.f64(), e.y = in.f64(), e.vx = in.f64(), e.surface = in.f64();
    escapes_.push_back(e);
  }
}

}  // namespace granflow::measure
