// Two measurements of the free surface of the channel (paper, sec. 3.1 and
// 3.1.2, figure 2c,g): the angle theta of the free surface on each side of
// the feed stream, and the horizontal velocities of the grains that escape
// the edges of the feed stream, per species, as empirical distributions.
//
// The channel (sec. 2): walls at x = 0 and x = 2W, a bottom plate at y = 0
// with an exit slot of width d_E centred at x = W, periodic in y with height
// H. Grains leaving through the slot re-enter at the top and fall as the feed
// stream, a column of width about d_E above the slot, onto a heap: the bed
// surface falls from the stream towards the walls at theta ~ 12 deg (sec.
// 3.1.2). Grains escaping the stream's traction-free edges roll or bounce
// down that surface; those faster than the critical speed sqrt(g d / 2)
// (stair::critical_speed) leave as projectiles (sec. 3.1.1).
//
// Units are the caller's; the paper's are reduced (d_p = 1, g = 1): lengths
// in d_p, velocities in sqrt(g d_p), times in sqrt(d_p / g), angles in
// degrees. The defaults below are the paper's channel in those units.
// docs/measurements.md states the same definitions for users.
#pragma once

#include <cstddef>
#include <cstdint>
#include <limits>
#include <span>
#include <vector>

#include "granflow/measure/fields.hpp"
#include "granflow/scene.hpp"
#include "granflow/world.hpp"

namespace granflow::measure {

// ---------------------------------------------------------------------------
// Least-squares straight line

// h(x) = intercept + slope (x - x_ref), fitted by ordinary least squares.
struct LineFit {
  std::size_t n = 0;  // points fitted
  double x_ref = 0.0;
  double slope = std::numeric_limits<double>::quiet_NaN();      // NaN for n < 2
  double intercept = std::numeric_limits<double>::quiet_NaN();  // h(x_ref); NaN for n < 2
  // Standard errors from the residuals, s^2 = rss / (n - 2): se_slope =
  // s / sqrt(Sxx), se_intercept = s sqrt(1/n + (xbar - x_ref)^2 / Sxx),
  // Sxx = sum (x - xbar)^2. NaN for n < 3. They assume independent residuals
  // of equal variance; for a measured surface the residuals also hold the
  // binning error, which is not random (see free_surface()).
  double se_slope = std::numeric_limits<double>::quiet_NaN();
  double se_intercept = std::numeric_limits<double>::quiet_NaN();
  double rss = std::numeric_limits<double>::quiet_NaN();  // sum of squared residuals

  double at(double x) const { return intercept + slope * (x - x_ref); }
};

// Fits (x_k, y_k), two passes (means, then centred sums). Non-finite points
// are not skipped: the caller passes only finite ones. All x equal, or fewer
// than 2 points: slope and intercept NaN. Throws std::invalid_argument when
// the sizes differ.
LineFit fit_line(std::span<const double> x, std::span<const double> y, double x_ref = 0.0);

// ---------------------------------------------------------------------------
// Obstacles in the bed

// A cylinder across the whole depth (the channel's inserts), seen in x-y as
// a disk of centre (x, y).
struct Disk {
  double x = 0.0, y = 0.0;
  double radius = 0.0;
};

// The area of the disk inside the rectangle [x0, x1] x [y0, y1], exact: the
// integral over x of the disk's chord clipped to [y0, y1], in closed form on
// the pieces between the points where the chord's ends meet y0 or y1. 0 for
// an empty rectangle or a radius <= 0.
double disk_area_in_rect(const Disk& disk, double x0, double x1, double y0, double y1);

// ---------------------------------------------------------------------------
// 1. Free-surface angle

struct FreeSurfaceOptions {
  double wall_left = 0.0;       // x of the left wall [d_p]
  double wall_right = 50.0;     // x of the right wall, 2W
  double stream_centre = 25.0;  // x of the feed stream's axis, W (the slot's centre)
  // Columns with |x - stream_centre| < stream_half_width are the feed stream
  // and are not fitted: d_E / 2 + 1 d_p, the stream plus a grain of margin for
  // its spreading edges.
  double stream_half_width = 6.0;
  // Columns within this distance of a wall are not fitted (2 d_p: wall layering
  // and the slow layer of small grains there, sec. 3.1).
  double wall_margin = 2.0;
  // Absolute solids fraction at which the bed ends: about half the paper's
  // bulk value phi_bar ~ 0.59 (sec. 3). For another bed pass half its bulk
  // value: the binning error bound below holds for the half-bulk threshold.
  double threshold = 0.3;
  // The scan starts at the first bin with centre y >= y_min, above the plate
  // (the bins on the plate hold grains cut by it) [d_p].
  double y_min = 2.0;
  // Obstacles whose room counts as bed (the channel's inserts). A bin that an
  // obstacle covers holds no grains in the covered part, so an insert inside
  // the bed would read as the bed's end. The scan reads each bin's solids
  // fraction as phi + c * 2 threshold, c the fraction of the bin the
  // obstacles cover (at most 1): covered room counts at the bulk fraction
  // that the threshold is half of. The surface found is then that of the bed
  // and the obstacles together: above a buried insert, the bed's; where an
  // insert stands out of the bed, the insert's top (the half-bulk rule puts
  // it where half a bin is covered). A drop below the threshold counts only
  // above the highest bin of the column that an obstacle covers part of and
  // that reads at or above the threshold: a cavity under an insert (the
  // flowing bed parts from its underside) or its loose wake is not the
  // surface. Without obstacles the scan reads phi and takes the first drop.
  std::vector<Disk> obstacles;

  // The channel's geometry: walls at 0 and 2W, stream at W with half-width
  // d_E / 2 + 1, the inserts as obstacles (radius D / 2, the coat's outer
  // edge); the rest default.
  static FreeSurfaceOptions for_channel(const ChannelSpec& channel);
};

enum class ColumnRole : std::uint8_t {
  left,    // fitted on the left:  wall_left + margin <= x <= centre - half_width
  right,   // fitted on the right: centre + half_width <= x <= wall_right - margin
  stream,  // |x - centre| < half_width
  wall,    // within wall_margin of a wall, or beyond it
};

enum class SurfaceFound : std::uint8_t {
  found,      // height is the surface
  no_bed,     // already below the threshold at the first scanned bin (or none scanned)
  no_drop,    // at or above the threshold up to the top of the grid
  nonfinite,  // a NaN or infinite solids fraction met on the way up
};

struct SurfaceColumn {
  double x = 0.0;                                            // bin centre
  double height = std::numeric_limits<double>::quiet_NaN();  // NaN unless found
  ColumnRole role = ColumnRole::wall;
  SurfaceFound found = SurfaceFound::no_bed;
};

struct FreeSurface {
  std::vector<SurfaceColumn> columns;  // one per x bin, every role
  double threshold = 0.0;
  // Lines through the found heights of the left and right columns, with
  // x_ref = stream_centre (so intercept is the surface extrapolated to the
  // stream's axis).
  LineFit left, right;
  // theta_left = atan(left.slope), theta_right = atan(-right.slope) [deg]:
  // positive when the surface rises towards the stream (a heap under it).
  // NaN with fewer than 2 fitted columns on that side.
  double theta_left_deg = std::numeric_limits<double>::quiet_NaN();
  double theta_right_deg = std::numeric_limits<double>::quiet_NaN();
  // se_slope / (1 + slope^2) in degrees (first-order propagation through atan).
  double se_theta_left_deg = std::numeric_limits<double>::quiet_NaN();
  double se_theta_right_deg = std::numeric_limits<double>::quiet_NaN();
};

// The free surface of a solids-fraction field (grid.size() values, y outer,
// as FieldSample and FieldAverage hold them).
//
// Per column of bins i (centre x_i), scanning upward from the first bin j0
// with centre y >= y_min: the surface lies between the last bin at or above
// the threshold and the first below it, at the height where the straight line
// between their centres (y_{j-1}, phi_{j-1}) and (y_j, phi_j) crosses the
// threshold. Scanning from below finds the bed's surface, not the feed stream
// or the ballistic layer above it (with periodic y, stream material lies at
// the top of the grid); the scan does not wrap.
//
// Binning error: for a bed of uniform fraction phi_b, empty above a straight
// surface, with threshold phi_b / 2, every found height is within
// (3/2 - sqrt 2) dy ~ 0.086 dy of the surface height at the column's centre.
// It is exact when the surface crosses no bin edge within the column (the
// worst case, at 1/sqrt 2 of the cut bin); checked numerically for surfaces
// that rise at most dy across a column (up to 45 deg for square bins). The
// error is systematic, a function of where the surface cuts the bin; over
// the columns it bounds the slope error by
// (3/2 - sqrt 2) dy sum |x_i - xbar| / sum (x_i - xbar)^2
// (tests/test_free_surface.cpp checks that bound).
//
// Obstacles (options.obstacles) count as bed at twice the threshold, as
// described there; the binning bound holds for the bed's own surface.
//
// Throws std::invalid_argument for an invalid grid, a size other than
// grid.size(), or options out of range (walls not ordered around the stream
// centre, negative half-width or margin, threshold not > 0, a non-finite
// value, an obstacle's radius not > 0).
FreeSurface free_surface(const BinGrid& grid, std::span<const double> solids_fraction,
                         const FreeSurfaceOptions& options = {});
// Field::solids_fraction of one sample, or the mean of a window.
FreeSurface free_surface(const FieldSample& sample, const FreeSurfaceOptions& options = {});
FreeSurface free_surface(const FieldAverage& average, const FreeSurfaceOptions& options = {});

// ---------------------------------------------------------------------------
// 2. Grains escaping the edges of the feed stream

enum class Edge : std::uint8_t { left, right };

struct EscapeOptions {
  double stream_centre = 25.0;  // x of the stream's axis, W [d_p]
  double stream_width = 10.0;   // w: the stream is |x - centre| < w / 2 (default d_E)
  // A crossing counts when the grain's y, at the call that sees it, is above
  // the surface height of that side (use the fitted FreeSurface lines at the
  // edges, or any height). The default, -infinity, counts every crossing.
  double surface_left = -std::numeric_limits<double>::infinity();
  double surface_right = -std::numeric_limits<double>::infinity();

  // The stream's edges, centre -+ width / 2.
  double left_edge() const { return stream_centre - 0.5 * stream_width; }
  double right_edge() const { return stream_centre + 0.5 * stream_width; }

  // Stream at x = W with width d_E; surfaces as given.
  static EscapeOptions for_channel(const ChannelSpec& channel, double surface_left,
                                   double surface_right);
};

struct Escape {
  Edge edge = Edge::left;
  std::int64_t id = 0;
  std::int32_t species = 0;
  double time = 0.0;        // of the call that saw the crossing
  double x = 0.0, y = 0.0;  // position at that call
  double vx = 0.0;          // horizontal velocity at that call, signed (< 0 leaving left)
  // The surface height of that side y was compared with (EscapeOptions,
  // set_surface()); -infinity when every crossing counted.
  double surface = -std::numeric_limits<double>::infinity();
};

// Empirical distribution of a set of values.
struct EmpiricalCdf {
  std::vector<double> values;  // ascending

  explicit EmpiricalCdf(std::vector<double> v = {});  // sorts
  std::size_t size() const { return values.size(); }
  // F(v) = fraction of values <= v; the fractions < v and > v. NaN when empty.
  double cdf(double v) const;
  double fraction_below(double v) const;
  double fraction_above(double v) const;
};

// Records the grains that leave the feed stream through its edges.
//
// Call observe() every few steps (say every 10) with the grains and the time.
// It keeps each grain's x from the previous call, by id (grains are reordered
// for locality; the id stays). A grain leaves the left edge, x_L = centre -
// w / 2, when x_prev >= x_L > x, i.e. its x crosses x_L going left between two
// calls, and its y (now) is above surface_left; the right edge, x_R = centre +
// w / 2, when x_prev <= x_R < x and y > surface_right. Then its vx (now), time,
// position, species and id are recorded, with the surface height of its side.
// Crossings back into the stream are not escapes and are ignored.
//
// Sampling: only the positions at the calls are seen, so a grain that crosses
// an edge and comes back between two calls is missed, and vx is the velocity
// at the call after the crossing. Call at intervals short against the time a
// grain spends near the edge, dt_call << w / |vx| (with d_p = 1, dt = 1e-4
// and 10 steps, dt_call = 1e-3: a grain at 1 sqrt(g d_p) moves 1e-3 d_p).
//
// When the number of grains changes between calls (Grains::remove renumbers
// ids), the previous positions are forgotten and that call only primes the
// tracker. A grain with a non-finite x is skipped. Not safe to share between
// threads; O(N) per call, no allocation once the ids are known.
class EscapeTracker {
 public:
  // Throws std::invalid_argument for a width <= 0 or a non-finite centre or
  // width, or a NaN surface.
  explicit EscapeTracker(const EscapeOptions& options = {});

  // Compares positions with the previous call and records the escapes.
  // Returns how many this call recorded.
  std::size_t observe(const Grains& grains, double time);

  // New surface heights for the calls that follow (the bed evolves).
  void set_surface(double surface_left, double surface_right);

  // Every escape recorded since construction or the last reset, in order.
  const std::vector<Escape>& escapes() const { return escapes_; }
  std::size_t count(Edge edge, std::int32_t species) const;
  // The distribution of vx (signed) of the escapes of one species at one edge.
  EmpiricalCdf cdf(Edge edge, std::int32_t species) const;
  // Fraction of those escapes faster than `speed` outwards: vx < -speed at
  // the left edge, vx > speed at the right. NaN when there are none. The
  // paper's figure 2g: about half of the small grains (d = 1/2) exceed
  // sqrt(g d / 2) = 0.5, a negligible part of the large ones 0.71.
  double fraction_outward_faster(Edge edge, std::int32_t species, double speed) const;

  // Drops the records; keeps the positions (a new window that goes on
  // tracking).
  void clear_escapes() { escapes_.clear(); }
  // Drops the records and the positions: the next call only primes.
  void reset();

  double left_edge() const { return x_left_; }
  double right_edge() const { return x_right_; }
  const EscapeOptions& options() const { return options_; }

  // Checkpoints: the surface heights, the previous positions by id, whether
  // primed, and the records not yet cleared, bit for bit. restore_state()
  // throws StateError when the saved edges differ from this tracker's.
  void save_state(StateWriter& out) const;
  void restore_state(StateReader& in);

 private:
  EscapeOptions options_;
  double x_left_, x_right_;
  std::vector<double> prev_x_;  // by id; NaN where unknown
  std::size_t prev_n_ = 0;
  bool primed_ = false;
  std::vector<Escape> escapes_;
};

}  // namespace granflow::measure
