// HDF5 output in the H5MD 1.1 layout (https://www.nongnu.org/h5md/h5md.html).
// N is the grain count (fixed for the file), F the number of frames written so
// far; row k of every per-grain dataset is the grain with id k.
//
//   /h5md                         attr version: int32[2] = {1, 1}
//     author                      attr name = "granflow"
//     creator                     attrs name = "granflow", version = "0.1.0"
//   /particles/all/box            attrs dimension: int32 = 3,
//                                       boundary: string[3], "periodic" or "none"
//                                         per axis x, y, z,
//                                       lo: float64[3], the lower corner
//     edges                       float64[3], box length hi - lo, attr unit
//   /particles/all/position       time-dependent element (also velocity and
//                                 angular_velocity):
//     step                        int64[F], the integrator step of each frame
//     time                        float64[F], attr unit
//     value                       float64[F][N][3], attr unit
//   /particles/all/id             int64[N]     (= k)            written at frame 0
//   /particles/all/species        int32[N]     species index    written at frame 0
//   /particles/all/diameter       float64[N]   attr unit        written at frame 0
//   /particles/all/mass           float64[N]   attr unit        written at frame 0
//   /observables/<name>           one group per named scalar, each with
//     step, time                  as above
//     value                       float64[F], attr unit = "reduced"
//   /parameters/scene             scalar variable-length UTF-8 string: the JSON
//
// Binned fields (measure/fields.hpp; written only when asked for), G frames of
// nx x ny bins, W averaging windows:
//
//   /fields                       attrs x_edges: float64[nx + 1], y_edges:
//                                   float64[ny + 1] (bin edges), bin_size:
//                                   float64[2] = {dx, dy}, depth: float64 (B, the
//                                   z extent every bin spans = the box's)
//     <field>                     one group per measure::Field, by field_name():
//       step, time                int64[G], float64[G], as above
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
//
// Units of fields: counts, fractions, solids fraction "1"; u_x, u_y, u_z, S
// "sqrt(g d_p)"; T_x, T_y, T_z, T, T_y - T_x "g d_p"; shear rate "sqrt(g/d_p)".
//
// Scalars derived from a window's average (AverageScalars; the CLI writes the
// free surface of the mean solids fraction this way), beside that average:
//
//   /fields_average/<field>/<group>   attrs as given (AverageScalars::attributes)
//     <name>                      float64[W], attr unit; row w is window w of
//                                   /fields_average/<field> (its t_first, t_last)
//
// Escapes from the feed stream (measure::EscapeTracker's records; written only
// when asked for), E rows so far, one per escape, appended by append_escapes:
//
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
// Units are the engine's reduced units (d_p = 1, rho_p = 1, g = 1); the `unit`
// attributes spell them: length "d_p", time "sqrt(d_p/g)", velocity
// "sqrt(g d_p)", angular velocity "sqrt(g/d_p)", mass "rho_p d_p^3".
// Attribute strings are fixed-length, null-terminated ASCII (h5py reads them as
// bytes); the file uses the HDF5 1.8 format (superblock v2), which H5MD
// recommends and which, unlike 1.10's, does not mark a file as open for writing.
//
// XDMF sidecar (xdmf.hpp; with H5mdOptions::xdmf): OUT.xdmf beside OUT.h5 is
// rewritten, atomically and after the HDF5 flush, whenever the frames it lists
// (particle and field frames) have doubled or 10 s of wall time have passed
// (at least 100 times what a rewrite takes), and by close(); OUT.average.xdmf
// after every write_field_average. A sidecar never names a frame that the file
// lacks, and lists at least half of those written (a run killed meanwhile
// leaves a sidecar ParaView opens; the frames after it are in the file); after
// close() it lists every frame. A rewrite costs O(frames written), about 8 KB
// of XML per frame with fields, so the schedule keeps the total O(frames). A
// sidecar that cannot be written throws after the HDF5 data is safe; the
// writer stays usable.
//
// Crash safety: step, time and value datasets are extendible along frames (the
// grain axis is fixed) and chunked: step, time and scalar values 1024 frames a
// chunk; per-grain values in equal slices of at most 32768 grains, one frame a
// chunk, or up to ~64 KiB of frames when a frame is smaller; field values one
// frame of bins a chunk, or up to ~64 KiB of frames; derived window scalars
// and escape columns 1024 rows a chunk. Every write_frame (and write_fields,
// write_field_average, create_escapes, append_escapes,
// set_observable_attributes) appends to all of its datasets and then flushes
// the whole file. A process killed after
// write_frame returns (even by SIGKILL) leaves a file that opens and holds every
// frame written. One killed inside write_frame may leave a damaged file: HDF5
// 1.10 without SWMR promises nothing about an interrupted write.
//
// Errors: every HDF5 failure throws std::runtime_error naming the file, the
// operation and the object, with HDF5's own reason; HDF5's printing of its
// error stack is switched off while the writer runs and restored after. After
// such an error the writer refuses further frames (its datasets may disagree
// in length). Arguments that cannot be written (grain count or observable
// names differing from the first frame, bad names) throw std::invalid_argument
// before anything is written, and the writer stays usable.
//
// File lock: HDF5 1.10 locks a file it writes until it is closed, so that
// another process (h5py, ParaView) can open it meanwhile only with
// HDF5_USE_FILE_LOCKING=FALSE in its environment. With H5mdOptions::lock_file
// = false (HDF5 >= 1.10.7) the writer takes no lock and other processes open
// the file as it is written, seeing every frame flushed so far; but then this
// process can open the file again only with locking off as well (HDF5 refuses
// an open whose locking differs from the writer's).
//
// Resuming (checkpoints): layout() lists the file's objects, the rows of each
// extendible dataset and every object's attribute names; a checkpoint keeps
// it. reopen() opens the file again and cuts it back to that layout: objects
// and attributes made since are deleted, extendible datasets truncated to
// their rows (the frames written after the checkpoint, which the resumed run
// recomputes), and the writer goes on appending as if it had never stopped.
// The grid of the binned fields and the observables' order are taken from the
// first write after reopening, checked against the file. HDF5 does not give
// the space of deleted or truncated data back: a file cut back and written
// again may be larger than one written straight through, with the same data,
// until rewrite_canonical (h5_copy.hpp; the engine's run does it at the end)
// writes it again object by object. No object carries a modification time
// (H5Pset_obj_track_times off), so a file is a function of what was written.
//
// Not thread-safe (neither is serial HDF5): one writer, one thread at a time.
#pragma once

#include <cstdint>
#include <memory>
#include <span>
#include <string>
#include <utility>
#include <vector>

#include "granflow/measure/fields.hpp"
#include "granflow/measure/free_surface.hpp"
#include "granflow/scene.hpp"
#include "granflow/state_io.hpp"
#include "granflow/world.hpp"

namespace granflow {

struct H5mdOptions {
  // Keep the XDMF sidecars (xdmf::sidecar_path(path), ".xdmf" and
  // ".average.xdmf") up to date with the file.
  bool xdmf = false;
  // Lock the file while it is written (HDF5's default); see "File lock" above.
  bool lock_file = true;
};

// Attributes set on an observable's group: numbers (float64 scalars) and texts.
struct ObservableAttributes {
  std::vector<std::pair<std::string, double>> numbers;
  std::vector<std::pair<std::string, std::string>> texts;
};

// A named scalar with its unit (a `unit` attribute string).
struct UnitScalar {
  std::string name;
  double value = 0.0;
  std::string unit;
};

// Scalars computed from one window's average of a field, written beside it as
// /fields_average/<field>/<group>/<name>, one row per window.
struct AverageScalars {
  measure::Field field = measure::Field::solids_fraction;
  std::string group;                // an HDF5 name: non-empty, no '/', not "."
  std::vector<UnitScalar> values;   // names: HDF5 names, unique in the group
  ObservableAttributes attributes;  // set on the group by the first window
};

// What /escapes says beside its rows: the species table, by species index.
struct EscapeTable {
  std::vector<std::string> species_names;
  std::vector<double> species_diameters;  // [d_p]
  std::vector<double> critical_speeds;    // sqrt(g d / 2) [sqrt(g d_p)]
  ObservableAttributes attributes;        // more attributes of /escapes
};

// Named scalars recorded with each frame: (name, value in reduced units). A
// name becomes an HDF5 group name: non-empty, no '/', not "." and unique.
using Observables = std::vector<std::pair<std::string, double>>;

// The objects of a file at a moment (H5mdWriter::layout()).
struct H5mdLayout {
  struct Object {
    std::string path;        // e.g. "/particles/all/position/value"
    bool dataset = false;    // else a group
    std::int64_t rows = -1;  // an extendible dataset's length along its first axis; else -1
    std::vector<std::string> attributes;
  };
  std::vector<Object> objects;  // in visiting order (a group before its members), root excluded

  void save_state(StateWriter& out) const;
  static H5mdLayout restore_state(StateReader& in);
};

class H5mdWriter {
 public:
  // Creates (truncates) `path` and writes /h5md, the box and /parameters/scene.
  // `scene_json` is stored verbatim. Throws std::runtime_error naming `path`
  // if the file cannot be created.
  H5mdWriter(const std::string& path, const Box& box, const std::string& scene_json,
             const H5mdOptions& options = {});
  // Opens `path`, a file an H5mdWriter wrote and flushed, and cuts it back to
  // `layout` (an earlier layout() of it): see "Resuming" above. Throws
  // std::runtime_error when the file cannot be opened or does not hold what
  // the layout lists (fewer rows than it says, a missing object).
  static std::unique_ptr<H5mdWriter> reopen(const std::string& path, const H5mdLayout& layout,
                                            const H5mdOptions& options = {});

  // Closes the file (which flushes it); never throws.
  ~H5mdWriter();
  H5mdWriter(const H5mdWriter&) = delete;
  H5mdWriter& operator=(const H5mdWriter&) = delete;

  // Appends one frame and flushes the file. The first frame fixes the grain
  // count N and the observable names; later frames must have the same count
  // and the same names in the same order. `time` in sqrt(d_p/g). Grains may be
  // in any order (index_of_id must be consistent with id); rows are written by
  // id. Allocates nothing per grain beyond one buffer reused across frames.
  void write_frame(std::int64_t step, double time, const Grains& grains,
                   const Observables& observables);

  // Appends one frame of binned fields (every measure::Field) to /fields and
  // flushes. The first call fixes the grid; later samples must have the same
  // grid, else std::invalid_argument before anything is written. `time` in
  // sqrt(d_p/g) (sample.time is not used). Independent of write_frame: fields
  // may be sampled at other steps than particle frames.
  void write_fields(std::int64_t step, double time, const measure::FieldSample& sample);

  // Appends one averaging window to /fields_average and flushes. The grid is
  // fixed as for write_fields (and must equal its grid if both are written).
  // `beside`: scalars derived from this window's average (see the layout);
  // the first window fixes their fields, groups and names (in order), and
  // every later window must give the same, else std::invalid_argument before
  // anything is written.
  void write_field_average(const measure::FieldAverage& average,
                           const std::vector<AverageScalars>& beside = {});

  // Creates the empty /escapes group with its attributes and flushes. Once
  // per file (a second call throws std::logic_error); the three species
  // vectors must have one length (else std::invalid_argument).
  void create_escapes(const EscapeTable& table);
  // Appends rows to every /escapes dataset and flushes (no rows: nothing is
  // written). Throws std::logic_error before create_escapes.
  void append_escapes(std::span<const measure::Escape> escapes);

  // Sets (or replaces) attributes of /observables/<name>, e.g. a fit of its
  // series, and flushes. Throws std::invalid_argument for an observable that
  // no frame has written or an attribute name that is empty.
  void set_observable_attributes(const std::string& name, const ObservableAttributes& attributes);
  // Replaces the `unit` attribute of /observables/<name>/value ("reduced" by
  // default), e.g. with "deg" for an angle, and flushes. Throws
  // std::invalid_argument as set_observable_attributes, or for an empty unit.
  void set_observable_unit(const std::string& name, const std::string& unit);

  // Frames written so far (particle frames; field frames, windows).
  std::int64_t frames() const;
  std::int64_t field_frames() const;
  std::int64_t average_windows() const;
  std::int64_t escape_rows() const;  // rows of /escapes so far

  // The file's objects now (after a flush every write does).
  H5mdLayout layout() const;

  // Flushes the file and brings the sidecar up to date with every frame
  // (the destructor does it too, but cannot say that it failed). Throws.
  void close();

  const std::string& path() const;
  // The sidecars' paths; empty without H5mdOptions::xdmf.
  const std::string& xdmf_path() const;
  const std::string& xdmf_average_path() const;

 private:
  H5mdWriter();
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace granflow
