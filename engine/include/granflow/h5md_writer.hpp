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
// Units are the engine's reduced units (d_p = 1, rho_p = 1, g = 1); the `unit`
// attributes spell them: length "d_p", time "sqrt(d_p/g)", velocity
// "sqrt(g d_p)", angular velocity "sqrt(g/d_p)", mass "rho_p d_p^3".
// Attribute strings are fixed-length, null-terminated ASCII (h5py reads them as
// bytes); the file uses the HDF5 1.8 format (superblock v2), which H5MD
// recommends and which, unlike 1.10's, does not mark a file as open for writing.
//
// Crash safety: step, time and value datasets are extendible along frames (the
// grain axis is fixed) and chunked: step, time and scalar values 1024 frames a
// chunk; per-grain values in equal slices of at most 32768 grains, one frame a
// chunk, or up to ~64 KiB of frames when a frame is smaller. Every write_frame
// appends to all of them and then flushes the whole file. A process killed after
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
// Not thread-safe (neither is serial HDF5): one writer, one thread at a time.
#pragma once

#include <cstdint>
#include <memory>
#include <string>
#include <utility>
#include <vector>

#include "granflow/scene.hpp"
#include "granflow/world.hpp"

namespace granflow {

// Named scalars recorded with each frame: (name, value in reduced units). A
// name becomes an HDF5 group name: non-empty, no '/', not "." and unique.
using Observables = std::vector<std::pair<std::string, double>>;

class H5mdWriter {
 public:
  // Creates (truncates) `path` and writes /h5md, the box and /parameters/scene.
  // `scene_json` is stored verbatim. Throws std::runtime_error naming `path`
  // if the file cannot be created.
  H5mdWriter(const std::string& path, const Box& box, const std::string& scene_json);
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

  // Frames written so far.
  std::int64_t frames() const;

  const std::string& path() const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace granflow
