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
// Measurements write their own groups beside these (/fields, /fields_average,
// /escapes: docs/measurements.md has their layout, each measurement's file in
// engine/src/measure/components/ the code) through the narrow interface below:
// groups with attributes, groups of columns that grow by rows together (a
// series' step, time and value; a window's statistics; a table of events),
// and XDMF collections of cell data over a grid. The writer knows no
// measurement.
//
// Units are the engine's reduced units (d_p = 1, rho_p = 1, g = 1); the `unit`
// attributes spell them: length "d_p", time "sqrt(d_p/g)", velocity
// "sqrt(g d_p)", angular velocity "sqrt(g/d_p)", mass "rho_p d_p^3".
// Attribute strings are fixed-length, null-terminated ASCII (h5py reads them as
// bytes); the file uses the HDF5 1.8 format (superblock v2), which H5MD
// recommends and which, unlike 1.10's, does not mark a file as open for writing.
//
// XDMF sidecars (xdmf.hpp; with H5mdOptions::xdmf): OUT.xdmf beside OUT.h5
// lists the particle frames and the frames of every grid collection of the
// main document; it is rewritten, atomically and after the HDF5 flush,
// whenever the frames it lists have doubled or 10 s of wall time have passed
// (at least 100 times what a rewrite takes), and by close(). A collection of
// another document (OUT<suffix>.xdmf, e.g. the window averages' ".average")
// is rewritten with each of its frames. A sidecar never names a frame that
// the file lacks, and lists at least half of those written (a run killed
// meanwhile leaves a sidecar ParaView opens; the frames after it are in the
// file); after close() it lists every frame. A rewrite costs O(frames
// written), about 8 KB of XML per frame with fields, so the schedule keeps
// the total O(frames). A sidecar that cannot be written throws after the HDF5
// data is safe; the writer stays usable.
//
// Crash safety: step, time and value datasets are extendible along frames (the
// grain axis is fixed) and chunked: step, time and scalar values 1024 frames a
// chunk; per-grain values in equal slices of at most 32768 grains, one frame a
// chunk, or up to ~64 KiB of frames when a frame is smaller; a column's rows
// up to ~64 KiB a chunk (1024 rows of one value), or one row when a row is
// larger, split along its first axis beyond 768 KiB. write_frame and the
// observables' attribute setters append or set and then flush the whole file;
// a measurement's appends and attributes are flushed by flush(), which the
// run driver calls after each measurement's writes. A process killed after a
// flush returns (even by SIGKILL) leaves a file that opens and holds every
// row flushed. One killed inside a write may leave a damaged file: HDF5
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
// The observables' order is taken from the first frame after reopening,
// checked against the file; a measurement opens its groups again with
// open_rows() and adds its grid collections and their frames again (read
// back with read_column()). HDF5 does not give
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
#include <string>
#include <utility>
#include <vector>

#include "granflow/scene.hpp"
#include "granflow/state_io.hpp"
#include "granflow/world.hpp"

namespace granflow {

struct H5mdOptions {
  // Keep the XDMF sidecars (xdmf::sidecar_path(path), OUT.xdmf and those of
  // the grid collections' documents) up to date with the file.
  bool xdmf = false;
  // Lock the file while it is written (HDF5's default); see "File lock" above.
  bool lock_file = true;
};

// Attributes of a group or a dataset, written in this order: float64 arrays,
// string arrays, float64 scalars, strings (an attribute of the same name is
// replaced, whatever its type was).
struct Attributes {
  std::vector<std::pair<std::string, double>> numbers;
  std::vector<std::pair<std::string, std::string>> texts;
  std::vector<std::pair<std::string, std::vector<double>>> arrays = {};
  std::vector<std::pair<std::string, std::vector<std::string>>> text_arrays = {};
};

// A named scalar with its unit (a `unit` attribute string).
struct UnitScalar {
  std::string name;
  double value = 0.0;
  std::string unit;
};

// A column of a group of rows (H5mdWriter::create_rows): an extendible
// dataset `name` whose rows have `shape` ({} one value per row, {ny, nx} a
// frame of bins). Integer columns take int64 from memory (HDF5 converts).
enum class ColumnType { f64, i64, i32, i8 };
struct Column {
  std::string name;
  ColumnType type = ColumnType::f64;
  std::vector<std::size_t> shape;
  std::string unit;  // the dataset's `unit` attribute; empty: none
};

// One column's rows in memory: f64 for a float column, i64 for an integer one.
struct ColumnData {
  const double* f64 = nullptr;
  const std::int64_t* i64 = nullptr;
};

// The frames of a group of rows as an XDMF collection of cell data over a
// grid of nx x ny cells one cell deep in z (xdmf.hpp's FieldSeries).
struct GridSeries {
  std::string document;  // "" the main sidecar; else a suffix, ".average": OUT.average.xdmf
  std::string name;      // the collection's name
  double x0 = 0.0, y0 = 0.0, dx = 1.0, dy = 1.0;
  int nx = 0, ny = 0;
  double z0 = 0.0, depth = 1.0;
  // (attribute name, HDF5 dataset path): datasets of frames x ny x nx.
  std::vector<std::pair<std::string, std::string>> arrays;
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

  // Measurements' groups. A path is absolute ("/fields/ux"); its parent
  // must exist. Each throws std::invalid_argument for a name HDF5 cannot take
  // or an object that exists (create) or is missing (open), before anything
  // is written, and std::runtime_error for an HDF5 failure.
  //
  // A group with attributes.
  void create_group(const std::string& path, const Attributes& attributes = {});
  // A group of columns (the group at `path` is made unless it exists), empty;
  // returns its handle for append_rows.
  std::size_t create_rows(const std::string& path, const std::vector<Column>& columns);
  // After reopen(): the group of columns at `path` as create_rows made it (the
  // columns exist, of these types and shapes, with equal rows).
  std::size_t open_rows(const std::string& path, const std::vector<Column>& columns);
  // Appends n rows to every column of `rows` (data[c] holds n rows of column
  // c). Not flushed until flush().
  void append_rows(std::size_t rows, std::size_t n, const std::vector<ColumnData>& data);
  std::int64_t row_count(std::size_t rows) const;
  // A float column's rows, read back (a resumed measurement's times).
  std::vector<double> read_column(std::size_t rows, const std::string& column) const;
  bool exists(const std::string& path) const;
  // Sets (or replaces) attributes of the group or dataset at `path`.
  void set_attributes(const std::string& path, const Attributes& attributes);
  // Flushes the file.
  void flush();

  // A collection of the XDMF sidecars (with H5mdOptions::xdmf; otherwise
  // nothing is written), and its frames: grid_frame() after the frame's rows
  // are appended and flushed.
  std::size_t add_grid_series(const GridSeries& series);
  void grid_frame(std::size_t series, double time);

  // Sets (or replaces) attributes of /observables/<name>, e.g. a fit of its
  // series, and flushes. Throws std::invalid_argument for an observable that
  // no frame has written or an attribute name that is empty.
  void set_observable_attributes(const std::string& name, const Attributes& attributes);
  // Replaces the `unit` attribute of /observables/<name>/value ("reduced" by
  // default), e.g. with "deg" for an angle, and flushes. Throws
  // std::invalid_argument as set_observable_attributes, or for an empty unit.
  void set_observable_unit(const std::string& name, const std::string& unit);

  // Particle frames written so far.
  std::int64_t frames() const;

  // The file's objects now (after a flush every write does).
  H5mdLayout layout() const;

  // Flushes the file and brings the sidecar up to date with every frame
  // (the destructor does it too, but cannot say that it failed). Throws.
  void close();

  const std::string& path() const;
  // The sidecars' paths: the main one and those of collections with frames;
  // none without H5mdOptions::xdmf.
  std::vector<std::string> sidecar_paths() const;

 private:
  H5mdWriter();
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace granflow
