// How the measurements that write groups of their own lay them out in the
// H5MD file, through the writer's narrow interface (h5md_writer.hpp: groups,
// attributes, columns that grow by rows, grid collections of the sidecars).
// Each lives in its measurement's file (engine/src/measure/components/).
// Layouts (docs/measurements.md), G frames of nx x ny bins, W windows, E escapes:
//
//   /fields                       attrs x_edges: float64[nx + 1], y_edges:
//                                   float64[ny + 1] (bin edges), bin_size:
//                                   float64[2] = {dx, dy}, depth: float64 (B, the
//                                   z extent every bin spans = the box's)
//     <field>                     one group per measure::Field, by field_name():
//       step, time                int64[G], float64[G] (attr unit)
//       value                     float64[G][ny][nx], attr unit; bin (i, j) is
//                                   value[g][j][i] (y outer, as in FieldSample)
//   /fields_average               attrs x_edges, y_edges, bin_size, depth as
//                                   /fields; confidence: float64 (of half_width)
//     <field>                     one group per measure::Field:
//       t_first, t_last           float64[W], times of a window's first and last
//                                   sample, attr unit
//       samples                   int64[W], samples added in the window
//       mean, sem, half_width     float64[W][ny][nx], attr unit (FieldAverage)
//       count                     int64[W][ny][nx], samples with a finite value
//     shear_rate_of_mean,         t_first, t_last, samples and mean only: the
//     fraction_large_of_counts,   FieldAverage members of those names
//     fraction_small_of_counts
//     <field>/<group>/<name>      AverageScalars: float64[W], attr unit; row w
//                                   is window w; the group's attributes as given
//   /escapes                      attrs species_names: string[S], species_diameters:
//                                   float64[S], critical_speeds: float64[S] (by
//                                   species index), edge_names: string[2] =
//                                   {"left", "right"}, and those of EscapeTable
//     time                        float64[E], attr unit (the tracker call that saw it)
//     id                          int64[E], the grain's id (its row in /particles/all)
//     species                     int32[E], species index
//     edge                        int8[E], 0 left, 1 right
//     x, y                        float64[E], position at that call, attr unit
//     vx                          float64[E], signed horizontal velocity, attr unit
//     surface                     float64[E], the surface height y was compared
//                                   with (-inf: every crossing counted), attr unit
//
// Units of fields: counts, fractions, solids fraction "1"; u_x, u_y, u_z, S
// "sqrt(g d_p)"; T_x, T_y, T_z, T, T_y - T_x "g d_p"; shear rate "sqrt(g/d_p)".
// /fields is the collection "fields" of the main sidecar, /fields_average
// (its means) the collection "fields_average" of OUT.average.xdmf, a
// document of its own so that the two collections' times do not merge into
// one time axis in ParaView.
//
// Each write appends to every dataset of its record and flushes the file. The
// grid is the output's (given when it is made); a sample or an average of
// another grid, or of arrays that do not fit it, throws std::invalid_argument
// before anything is written, and the output stays usable; so do scalars
// beside an average that differ from the first window's. After the writer is reopened (a resumed
// run), open() finds the groups written before the checkpoint and goes on after their last row.
#pragma once

#include <cstdint>
#include <optional>
#include <span>
#include <string>
#include <vector>

#include "granflow/h5md_writer.hpp"
#include "granflow/measure/fields.hpp"
#include "granflow/measure/free_surface.hpp"

namespace granflow::measure {

// /fields, one frame of every Field per write.
class FieldsOutput {
 public:
  // box: the box the bins span (its z extent is every bin's depth).
  FieldsOutput(const Box& box, const BinGrid& grid) : box_(box), grid_(grid) {}
  void open(H5mdWriter& out);
  // `time` in sqrt(d_p/g) (sample.time is not used).
  void write(H5mdWriter& out, std::int64_t step, double time, const FieldSample& sample);
  std::int64_t frames() const { return frames_; }

 private:
  Box box_;
  BinGrid grid_;
  std::vector<std::size_t> rows_;  // per field, in kAllFields order; empty before the first
  std::optional<std::size_t> series_;
  std::int64_t frames_ = 0;
};

// Scalars computed from one window's average of a field, written beside it as
// /fields_average/<field>/<group>/<name>, one row per window.
struct AverageScalars {
  Field field = Field::solids_fraction;
  std::string group;               // an HDF5 name: non-empty, no '/', not "."
  std::vector<UnitScalar> values;  // names: HDF5 names, unique in the group
  Attributes attributes;           // set on the group by the first window
};

// /fields_average, one window per write.
class AveragesOutput {
 public:
  AveragesOutput(const Box& box, const BinGrid& grid) : box_(box), grid_(grid) {}
  // beside: the scalars the run writes beside each window (their groups and
  // names; the values are not used), so that a reopened file's are found.
  void open(H5mdWriter& out, const std::vector<AverageScalars>& beside = {});
  // `beside`: the first window fixes their fields, groups and names (in
  // order); every later window must give the same.
  void write(H5mdWriter& out, const FieldAverage& average,
             const std::vector<AverageScalars>& beside = {});
  std::int64_t windows() const { return windows_; }

 private:
  void create(H5mdWriter& out, const FieldAverage& a, const std::vector<AverageScalars>& beside);
  void check_beside(const std::vector<AverageScalars>& beside) const;

  Box box_;
  BinGrid grid_;
  std::vector<std::size_t> rows_;    // per field (kAllFields), then the three derived
  std::vector<std::size_t> beside_;  // per group of scalars
  std::vector<std::string> beside_names_;  // "<path>/<name>", fixed by the first window
  std::optional<std::size_t> series_;
  std::int64_t windows_ = 0;
};

// What /escapes says beside its rows: the species table, by species index.
struct EscapeTable {
  std::vector<std::string> species_names;
  std::vector<double> species_diameters;  // [d_p]
  std::vector<double> critical_speeds;    // sqrt(g d / 2) [sqrt(g d_p)]
  Attributes attributes;                  // more attributes of /escapes
};

// /escapes, rows appended with each frame.
class EscapesOutput {
 public:
  void open(H5mdWriter& out);
  // The empty group with its attributes, once (a second call throws
  // std::logic_error); the three species vectors must have one length.
  void create(H5mdWriter& out, const EscapeTable& table);
  bool created() const { return rows_.has_value(); }
  // Appends rows and flushes (no rows: nothing is written); std::logic_error
  // before create().
  void append(H5mdWriter& out, std::span<const Escape> escapes);
  std::int64_t rows() const { return count_; }

 private:
  std::optional<std::size_t> rows_;
  std::int64_t count_ = 0;
  std::vector<double> doubles_[5];  // time, x, y, vx, surface of a batch, reused
  std::vector<std::int64_t> ints_[3];  // id, species, edge
};

}  // namespace granflow::measure
