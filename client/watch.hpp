// What `granflow watch` makes of a WatchJob stream: the --events lines, the
// progress line and bar, and snapshots put back together from their parts and
// written as JSON. No gRPC calls here; main.cpp reads the stream.
#pragma once

#include <cstdint>
#include <filesystem>
#include <map>
#include <optional>
#include <stdexcept>
#include <string>
#include <vector>

#include "granflow/v1/service.pb.h"

namespace granflow::client {

// One line per event, without the newline, for comparing the streams of two
// watchers (the same event has the same line for every watcher):
//   seq=<sequence> kind=job state=<JobState name>
//   seq=<sequence> kind=progress phase=<phase> step=<step> time=<time>
//   seq=<sequence> kind=snapshot frame=<frame> part=<part_index>/<part_count>
//       fields=<name>,<name>,... rows=<begin>:<end>,<begin>:<end>,...
// (one line). rows are the half-open row range [begin, end) of each field in
// this part, in the order of fields; time is the shortest decimal that reads
// back as the same double. Whitespace inside a value becomes '_'. An event of
// a kind this client does not know gives "seq=<sequence> kind=unknown".
std::string event_line(const v1::JobEvent& event);

// Wall-clock seconds as "1h02m", "3m05s", "42s"; "?" when negative (unknown).
std::string format_duration(double seconds);

// The fraction of the flow done, time / end_time in [0, 1]; nullopt while
// settling (end_time 0: the end is not known).
std::optional<double> flow_fraction(const v1::Progress& p);

// Plain progress, one line per event (watch with stdout not a terminal).
std::string progress_line(const v1::Progress& p);

// The progress bar of a terminal, at most `columns` - 1 characters (so that
// it never wraps). Settling shows time and kinetic energy per grain instead
// of a percentage.
std::string progress_bar(const v1::Progress& p, int columns);

// A malformed snapshot part: rows outside the grid, a value count that is not
// rows x nx, parts that disagree about the grid or their count.
class SnapshotError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

struct AssembledField {
  std::string name;
  std::string unit;
  std::vector<double> values;  // ny x nx, row-major (y outer): bin (i, j) at j nx + i
};

struct AssembledSnapshot {
  std::uint64_t frame = 0;
  double time = 0.0;
  std::uint32_t nx = 0, ny = 0;
  std::vector<double> x_edges, y_edges;  // nx + 1 and ny + 1
  std::vector<AssembledField> fields;    // in the order of the parts, part 0's first
};

// Puts snapshots back together from their parts (Snapshot.part_index of
// part_count, each field's rows in FieldParts), in whatever order they come.
class SnapshotAssembler {
 public:
  // Adds one part; returns the whole snapshot when this part completes it.
  // Throws SnapshotError when the parts cannot make one snapshot (the frame's
  // parts are then dropped).
  std::optional<AssembledSnapshot> add(const v1::Snapshot& part);

  // The frames that have some parts but not all, each as "frame 7 (1 of 3
  // parts)": a watcher that joined while a snapshot was being sent has its
  // later parts only.
  std::vector<std::string> incomplete() const;

 private:
  std::map<std::uint64_t, std::vector<v1::Snapshot>> pending_;  // by frame
};

// The snapshot as JSON (docs/client.md), which Python reads with json.load:
//   {"frame": 7, "time": 35, "nx": 25, "ny": 30,
//    "x_edges": [0, 2, ...], "y_edges": [0, 2, ...],
//    "fields": {"u_x": {"unit": "sqrt(g d_p)", "values": [[row y0], [row y1], ...]}}}
// values[j][i] is bin (i, j); numbers are the shortest decimals that read back
// as the same doubles; NaN and infinities are null.
std::string snapshot_json(const AssembledSnapshot& s);

// Writes snapshot_json to DIR/snapshot-<frame>.json (through a temporary file
// and a rename, so a reader never sees half a file), creating DIR if needed.
// Returns the path; throws std::runtime_error when it cannot write.
std::filesystem::path write_snapshot(const std::filesystem::path& dir, const AssembledSnapshot& s);

}  // namespace granflow::client
