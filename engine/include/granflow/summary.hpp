// A result file's summary: everything a study's report reads (the binned
// fields of every frame and their window averages, the observables with the
// exit-region series and its fit, the free surface, the escapes, the scene),
// without the particle frames, which are nearly all of a result's size: a
// 25,000-grain channel run to t = 600 keeps 121 frames of positions and
// velocities, ~150 MB, against ~15 MB of binned data before compression.
//
// The summary has the result's layout (h5md_writer.hpp) without the grains'
// data: of /particles/all only the simulation box (/particles/all/box and its
// edges) stays; every other group, dataset and attribute is there with the
// same names, types, shapes and values. Chunked datasets are written again
// with HDF5's shuffle and deflate filters (h5py and ParaView read them without
// being told); others are copied as they are. Objects carry no modification
// times, so the summary of a file is the same bytes each time it is made. The
// root gets the attribute `summary_of` = "result file without the grains'
// data (/particles/all but its box)".
//
// Reading the summary is reading the result: a script that uses only what is
// listed above opens either.
#pragma once

#include <string>

namespace granflow {

// Writes the summary of the HDF5 file `result` to `summary`: first to
// `summary` + ".tmp", then renamed over `summary`, so that a reader never sees
// a half-written summary and one interrupted leaves `summary` as it was.
// Throws std::runtime_error naming the file, the object and HDF5's reason.
void write_summary(const std::string& result, const std::string& summary);

}  // namespace granflow
