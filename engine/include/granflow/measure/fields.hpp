// Binned fields of the paper (sec. 2, last paragraph, and sec. 3): the box is
// cut into bins of 2 d_p x 2 d_p in x-y that span the whole depth B in z; per
// bin one instantaneous sample gives the counts and number fractions of large
// and small grains, the solids fraction, the mean velocity and flow magnitude,
// the granular temperature and its parts, the shear rate and the grains' spin. FieldAverager
// averages samples over a window (the paper: 125 time units) with standard
// errors and confidence half-widths; region_composition() gives the
// (n_l - n_s)(t) of the exit region. docs/measurements.md states the same
// definitions for users.
//
// Units are the caller's; the paper's are reduced (d_p = 1, rho_p = 1, g = 1):
// lengths in d_p, velocities in sqrt(g d_p), temperatures (per unit mass) in
// g d_p, shear rates in sqrt(g / d_p).
//
// Conventions used throughout:
// - A bin is the half-open cell [x_edge(i), x_edge(i + 1)) x [y_edge(j),
//   y_edge(j + 1)) x (all z). Field arrays have ny x nx entries, row-major with
//   y outer: bin (i, j) is entry j * nx + i.
// - "In the bin" means "centre in the bin" for counts, fractions, velocities
//   and temperatures. Only the solids fraction splits a grain: a grain that
//   straddles bin edges puts the exact part of its volume that lies inside
//   each bin into that bin (closed form, sphere_rectangle_volume()).
// - An empty bin has NaN for every field that divides by its content: the
//   fractions, velocities, temperatures and the shear rate. Counts are 0 and
//   the solids fraction is whatever volume reaches in from neighbours (>= 0).
// - Periodic axes: a grid that is periodic in an axis must span the box's
//   period in that axis. Positions may be wrapped or not; a centre is mapped
//   into the grid modulo the period, and a grain that straddles the periodic
//   face puts its volume into the bins on both sides. On a non-periodic axis,
//   grains (and the parts of grains) outside the grid contribute nothing.
#pragma once

#include <array>
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <limits>
#include <span>
#include <string_view>
#include <vector>

#include "granflow/scene.hpp"
#include "granflow/state_io.hpp"
#include "granflow/units.hpp"
#include "granflow/world.hpp"

namespace granflow::measure {

// The paper's bin size, 2 d_p, and averaging window, 125 sqrt(d_p / g).
inline constexpr double kPaperBinSize = MeasureSpec::Fields{}.bin_size;
inline constexpr double kPaperWindow = MeasureSpec::Averages{}.window;

// Bins of side `bin_size` over a channel of width x height, whole bins
// (make_bin_grid stretches them to fit): ceil(width / b) ceil(height / b).
inline double channel_bin_count(double width, double height, double bin_size) {
  return std::ceil(width / bin_size) * std::ceil(height / bin_size);
}

// ---------------------------------------------------------------------------
// The grid

struct BinGrid {
  double x0 = 0.0, x1 = 1.0;  // extent in x: [x0, x1)
  double y0 = 0.0, y1 = 1.0;  // extent in y: [y0, y1)
  int nx = 1, ny = 1;         // bins per axis; every bin has the same size
  bool periodic_x = false;    // the grid spans the box's period in x
  bool periodic_y = false;    // ... in y

  double dx() const { return (x1 - x0) / nx; }
  double dy() const { return (y1 - y0) / ny; }
  std::size_t size() const { return static_cast<std::size_t>(nx) * static_cast<std::size_t>(ny); }
  std::size_t index(int i, int j) const {
    return static_cast<std::size_t>(j) * static_cast<std::size_t>(nx) + static_cast<std::size_t>(i);
  }
  // Bin edges, i in [0, nx], j in [0, ny]; edge nx is x1 exactly.
  double x_edge(int i) const { return i == nx ? x1 : x0 + i * dx(); }
  double y_edge(int j) const { return j == ny ? y1 : y0 + j * dy(); }
  double x_centre(int i) const { return x0 + (i + 0.5) * dx(); }
  double y_centre(int j) const { return y0 + (j + 0.5) * dy(); }

  // Throws std::invalid_argument unless nx, ny >= 1 and x1 > x0, y1 > y0 (finite).
  void validate() const;
};

bool operator==(const BinGrid& a, const BinGrid& b);

// How make_bin_grid fits bins into an extent that is not a multiple of the
// bin size (so that the last bin is never cut short).
enum class BinFit {
  exact,    // the extent must be a multiple of the bin size (to 1e-9 relative), else throw
  stretch,  // n = round(extent / size) (at least 1) bins, each of extent / n: the
            // bins come out slightly larger or smaller than asked
};

// The grid over the whole x-y extent of `box`, periodic where the box is.
// Throws std::invalid_argument for a bin size <= 0 or, with BinFit::exact,
// an extent that is not a multiple of it.
BinGrid make_bin_grid(const Box& box, double bin_size_x, double bin_size_y,
                      BinFit fit = BinFit::exact);
inline BinGrid make_bin_grid(const Box& box, double bin_size = kPaperBinSize,
                             BinFit fit = BinFit::exact) {
  return make_bin_grid(box, bin_size, bin_size, fit);
}

// ---------------------------------------------------------------------------
// Which grains are "large" and which "small"

enum class SizeClass : std::uint8_t {
  other,  // neither: counted in count_all, phi, velocities, temperatures; not in fractions
  large,
  small,
};

// A size class per species index (Grains::species).
struct SpeciesClasses {
  std::vector<SizeClass> of_species;

  // Species `large` is large, `small` is small, the rest of n_species are other.
  // Throws std::invalid_argument for indices out of [0, n_species) or equal.
  static SpeciesClasses large_and_small(int n_species, int large, int small);
  // The species with the largest diameter are large, those with the smallest
  // small, any in between other. Throws std::invalid_argument when all
  // diameters are equal (or there are no species).
  static SpeciesClasses by_diameter(std::span<const Species> species);

  // Throws std::out_of_range for a species index without a class.
  SizeClass of(std::int32_t species) const;
};

// ---------------------------------------------------------------------------
// One sample

enum class Field : int {
  count_large,      // N_l: large grains with centre in the bin [1]
  count_small,      // N_s [1]
  count_all,        // all grains with centre in the bin, classes other included [1]
  fraction_large,   // n_l = N_l / (N_l + N_s); NaN when N_l + N_s = 0 [1]
  fraction_small,   // n_s = N_s / (N_l + N_s); NaN likewise [1]
  solids_fraction,  // phi = (grain volume inside the bin) / (dx dy B) [1]
  ux,               // u = sum m v / sum m over grains with centre in the bin [velocity]
  uy,
  uz,
  speed,            // S = sqrt(u_x^2 + u_y^2) [velocity]
  Tx,               // T_x = sum m (v_x - u_x)^2 / (3 sum m) [velocity^2]
  Ty,
  Tz,
  T,                // T = T_x + T_y + T_z
  Ty_minus_Tx,      // T_y - T_x
  shear_rate,       // gamma_dot, see shear_rate() [1 / time]
  wz,               // w_z = sum m omega_z / sum m: the grains' mean spin about z [1 / time]
};
// One row per field, in enum order: its name (snake_case, for files and logs)
// and its unit in the reduced units as the output file spells it. A row must
// give all three (FieldRow has no default), so raising kFieldCount without a
// row, or a row without a unit, does not compile; the static_asserts below
// keep the rows in enum order with units that are not empty.
struct FieldRow {
  Field field;
  std::string_view name;
  std::string_view unit;
  constexpr FieldRow(Field f, std::string_view n, std::string_view u)
      : field(f), name(n), unit(u) {}
};
inline constexpr std::size_t kFieldCount = 17;
inline constexpr std::array<FieldRow, kFieldCount> kFieldRows{{
    {Field::count_large, "count_large", units::kOne},
    {Field::count_small, "count_small", units::kOne},
    {Field::count_all, "count_all", units::kOne},
    {Field::fraction_large, "fraction_large", units::kOne},
    {Field::fraction_small, "fraction_small", units::kOne},
    {Field::solids_fraction, "solids_fraction", units::kOne},
    {Field::ux, "ux", units::kVelocity},
    {Field::uy, "uy", units::kVelocity},
    {Field::uz, "uz", units::kVelocity},
    {Field::speed, "speed", units::kVelocity},
    {Field::Tx, "Tx", units::kEnergy},
    {Field::Ty, "Ty", units::kEnergy},
    {Field::Tz, "Tz", units::kEnergy},
    {Field::T, "T", units::kEnergy},
    {Field::Ty_minus_Tx, "Ty_minus_Tx", units::kEnergy},
    {Field::shear_rate, "shear_rate", units::kRate},
    {Field::wz, "wz", units::kAngularVelocity},
}};
static_assert(Field::wz == kFieldRows.back().field, "a Field after wz needs its row");
static_assert(
    [] {
      for (std::size_t k = 0; k < kFieldCount; ++k)
        if (static_cast<std::size_t>(kFieldRows[k].field) != k || kFieldRows[k].name.empty() ||
            kFieldRows[k].unit.empty())
          return false;
      return true;
    }(),
    "kFieldRows: row k is Field k, with a name and a unit");

inline constexpr std::array<Field, kFieldCount> kAllFields = [] {
  std::array<Field, kFieldCount> out{};
  for (std::size_t k = 0; k < kFieldCount; ++k) out[k] = kFieldRows[k].field;
  return out;
}();

// Short snake_case name ("solids_fraction", "Ty_minus_Tx"): for files and logs.
constexpr std::string_view field_name(Field f) {
  return kFieldRows[static_cast<std::size_t>(f)].name;
}
// Its unit: "1" (counts, fractions, solids fraction), "sqrt(g d_p)" (u_x,
// u_y, u_z, S), "g d_p" (temperatures), "sqrt(g/d_p)" (shear rate, spin);
// null-terminated (the rows are string literals).
constexpr const char* field_unit(Field f) {
  return kFieldRows[static_cast<std::size_t>(f)].unit.data();
}

struct FieldSample {
  BinGrid grid;
  double time = std::numeric_limits<double>::quiet_NaN();  // as given to sample()
  std::size_t nonfinite_grains = 0;  // grains skipped for a NaN or infinite position
  std::array<std::vector<double>, kFieldCount> values;  // each grid.size(), y outer

  std::span<const double> operator[](Field f) const { return values[static_cast<std::size_t>(f)]; }
  double at(Field f, int i, int j) const { return (*this)[f][grid.index(i, j)]; }
};

// Computes instantaneous samples. Keeps its buffers between calls: sample()
// allocates only when the number of grains (or the most bins one grain
// spans) exceeds every earlier call's. Single-threaded, two passes over the
// grains (counts, velocity sums and volumes; then the fluctuations),
// O(N + bins) (docs/engine.md, "What the parts cost").
// Not safe to share between threads.
class FieldSampler {
 public:
  // depth: B, the extent in z that every bin spans (bin volume dx dy B).
  // Throws std::invalid_argument for a bad grid or depth <= 0.
  FieldSampler(const BinGrid& grid, SpeciesClasses classes, double depth);

  // One sample of the grains' current state. The result lives in the sampler
  // and stays valid until the next call. Throws std::out_of_range for a grain
  // whose species has no class. A grain with a non-finite position is
  // skipped and counted in nonfinite_grains.
  const FieldSample& sample(const Grains& grains,
                            double time = std::numeric_limits<double>::quiet_NaN());

  const BinGrid& grid() const { return grid_; }
  double depth() const { return depth_; }

 private:
  // Adds the parts of the volume of a sphere (centre xc, yc, radius r) to the
  // bins it overlaps.
  void deposit_volume(double xc, double yc, double r);

  BinGrid grid_;
  SpeciesClasses classes_;
  double depth_;
  FieldSample out_;
  // Per bin: mass, momentum, mass-weighted spin, squared fluctuations, grain volume.
  std::vector<double> mass_, px_, py_, pz_, spin_z_, fxx_, fyy_, fzz_, volume_;
  std::vector<std::int32_t> bin_of_grain_;  // centre bin per grain, -1 outside
  std::vector<double> cut_x_, cut_y_, corner_;  // scratch for straddling grains
};

// gamma_dot = sqrt((du_x/dx - du_y/dy)^2 + (du_x/dy + du_y/dx)^2) per bin from
// the binned u_x, u_y (arrays of grid.size(), y outer) into out. Derivatives
// are central differences between the two neighbouring bins, wrapping across
// a periodic face; one-sided (the bin and its one neighbour) at a
// non-periodic edge of the grid. NaN where the bin or a neighbour it needs is
// NaN (empty), and along an axis with a single, non-periodic bin. A linear
// field u_x = G y gives |G| exactly (to rounding).
void shear_rate(const BinGrid& grid, std::span<const double> ux, std::span<const double> uy,
                std::span<double> out);

// ---------------------------------------------------------------------------
// Time averages over a window

struct FieldAverage {
  BinGrid grid;
  std::size_t samples = 0;  // add() calls in the window
  double t_first = std::numeric_limits<double>::quiet_NaN();  // times of the first and
  double t_last = std::numeric_limits<double>::quiet_NaN();   // last sample added
  double confidence = 0.95;
  // Per field, per bin: samples with a finite value, their mean, the standard
  // error of the mean s / sqrt(n) (s the sample standard deviation, n - 1 in
  // its denominator), and the confidence half-width t_{(1+c)/2, n-1} s / sqrt(n).
  // mean is NaN for n = 0; sem and half_width NaN for n < 2.
  std::array<std::vector<std::int64_t>, kFieldCount> count;
  std::array<std::vector<double>, kFieldCount> mean, sem, half_width;
  // shear_rate() of the time-averaged u_x, u_y: the shear rate of the mean
  // flow, which the mean of instantaneous shear rates (mean[shear_rate])
  // exceeds by the contribution of the bins' velocity fluctuations.
  std::vector<double> shear_rate_of_mean;
  // mean N_l / (mean N_l + mean N_s): the window's number fraction counted
  // over all its grains, where mean[fraction_large] weights each sample in
  // which the bin held classified grains equally. NaN where both means are 0.
  std::vector<double> fraction_large_of_counts, fraction_small_of_counts;

  std::span<const double> operator[](Field f) const { return mean[static_cast<std::size_t>(f)]; }
};

// Accumulates samples per bin and field (Welford's running mean and sum of
// squared deviations, the rounding-safe form of sums and sums of squares).
// A non-finite value (an empty bin) is not a sample of that bin and field,
// so each bin and field keeps its own count. The standard errors assume
// independent samples: sample at intervals longer than the fields'
// correlation time, or the errors come out too small.
class FieldAverager {
 public:
  explicit FieldAverager(const BinGrid& grid);

  // Throws std::invalid_argument when the sample's grid differs.
  void add(const FieldSample& sample);
  // Starts a new window.
  void reset();

  std::size_t samples() const { return samples_; }
  const BinGrid& grid() const { return grid_; }

  // The window's statistics; confidence in (0, 1), two-sided (Student's t).
  FieldAverage average(double confidence = 0.95) const;

  // Checkpoints: the partial window (sample count, first and last times, and
  // per field and bin the Welford count, mean and M2), bit for bit.
  // restore_state() throws StateError when the saved grid differs.
  void save_state(StateWriter& out) const;
  void restore_state(StateReader& in);

 private:
  BinGrid grid_;
  std::size_t samples_ = 0;
  double t_first_, t_last_;
  std::array<std::vector<std::int64_t>, kFieldCount> n_;
  std::array<std::vector<double>, kFieldCount> mean_, m2_;
};

// ---------------------------------------------------------------------------
// Composition of a region (the exit region of the paper, for (n_l - n_s)(t))

struct Region {
  double x0 = 0.0, x1 = 0.0;  // [x0, x1)
  double y0 = 0.0, y1 = 0.0;  // [y0, y1)
};

struct RegionComposition {
  std::int64_t n_large = 0;  // large grains with centre in the region
  std::int64_t n_small = 0;
  double fraction_large = std::numeric_limits<double>::quiet_NaN();  // N_l / (N_l + N_s)
  double fraction_small = std::numeric_limits<double>::quiet_NaN();  // N_s / (N_l + N_s)
  double difference = std::numeric_limits<double>::quiet_NaN();      // n_l - n_s
};

// The paper's exit region (its fig. 8e, green): the exit stream just above the
// slot, x in [W - d_E/2, W + d_E/2), y in [0, d_E), all z.
Region default_exit_region(const ChannelSpec& channel);

// A channel scene's exit region: measure.exit's bounds, each absent one the
// default region's.
Region exit_region(const Scene& scene);

// Counts by centre (positions as given, no wrapping); all z. Grains of class
// other are not counted. Fractions NaN when the region holds no classified
// grain. Throws std::out_of_range for a species without a class.
RegionComposition region_composition(const Grains& grains, const SpeciesClasses& classes,
                                     const Region& region);

// ---------------------------------------------------------------------------
// Geometry (exact, closed form; public for tests and other measurements)

// Volume of the ball of radius r centred at the origin with x > a and y > b
// (any a, b; the ball's full extent in z).
double sphere_corner_volume(double r, double a, double b);

// Volume of the ball of radius r centred at the origin inside the prism
// [xa, xb] x [ya, yb] x (all z); 0 for an empty interval.
double sphere_rectangle_volume(double r, double xa, double xb, double ya, double yb);

}  // namespace granflow::measure
