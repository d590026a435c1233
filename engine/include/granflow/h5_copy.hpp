// Whole-file copies of a result (h5md_writer.hpp's layout), object by object
// through fresh HDF5 object headers:
//
// - The summary: everything a study's report reads (the binned fields of
//   every frame and their window averages, the observables with the
//   exit-region series and its fit, the free surface, the escapes, the scene)
//   without the particle frames, which are nearly all of a result's size: a
//   25,000-grain channel run to t = 600 keeps 121 frames of positions and
//   velocities, ~150 MB, against ~15 MB of binned data before compression. Of
//   /particles/all only the simulation box (/particles/all/box and its edges)
//   stays; every other group, dataset and attribute is there with the same
//   names, types, shapes and values. Chunked datasets are written again with
//   HDF5's shuffle and deflate filters (h5py and ParaView read them without
//   being told). The root gets the attribute `summary_of` = "result file
//   without the grains' data (/particles/all but its box)". Reading the
//   summary is reading the result: a script that uses only what is listed
//   above opens either. A summary can keep fewer of the per-frame binned
//   fields (SummaryOptions::frame_fields): each per-frame field of a 25,000-
//   grain run to t = 600 is ~0.6 MB deflated, all of them ~8 MB, while a
//   study's report reads per frame only the grain counts; the window averages
//   of every field stay whatever is asked.
//
// - The canonical rewrite: the whole file again, every object with its own
//   creation properties (chunks, filters, maximum shape), so that the file is a
//   function of its content alone. HDF5 lays a file out by the history of its
//   writes: a run resumed from a checkpoint cuts its file back (frames after
//   the checkpoint deleted, datasets truncated) and writes on, which leaves the
//   same data at other offsets. Rewritten, a resumed run's result is the same
//   bytes as that of the run never stopped (the server's kill -9 test compares
//   their SHA-256). The engine does it when a run ends; the rewritten file is
//   still a file a resumed run can reopen (the same objects, rows and chunks).
//
// Both copy groups in name order, attributes in name order, and datasets in
// slabs of at most 64 MiB along their first axis, without object times; so a
// copy of a file is the same bytes each time it is made.
#pragma once

#include <stdexcept>
#include <string>
#include <vector>

namespace granflow {

struct SummaryOptions {
  // The per-frame binned fields (/fields/<name>) the summary keeps, by name;
  // empty keeps every one. /fields_average keeps all its fields either way.
  std::vector<std::string> frame_fields;
};

// A SummaryOptions the result cannot satisfy (a field it does not have); the
// message starts with "frame_fields: ".
class SummaryRequestError : public std::invalid_argument {
 public:
  using std::invalid_argument::invalid_argument;
};

// Writes the summary of the HDF5 file `result` to `summary`: first to
// `summary` + ".tmp", then renamed over `summary`, so that a reader never sees
// a half-written summary and one interrupted leaves `summary` as it was.
// With options.frame_fields, of /fields only the groups named there are
// copied, and the root's `summary_of` lists them. Throws SummaryRequestError
// for a name that is not a per-frame field of the result (the message lists
// those it has), std::runtime_error naming the file, the object and HDF5's
// reason for anything else.
void write_summary(const std::string& result, const std::string& summary,
                   const SummaryOptions& options = {});

// Rewrites the HDF5 file at `path` canonically (above), through `path` +
// ".tmp" and a rename: an interrupted rewrite leaves the file as it was.
// The file must not be open for writing. Throws std::runtime_error.
void rewrite_canonical(const std::string& path);

// Tells HDF5 not to close its open files at exit (H5dont_atexit). A program
// calls it first thing: a file whose writes failed (a full disk) stays open
// when the program ends with the error, and HDF5 1.10's exit handler,
// closing it, flushes again and crashes (SIGSEGV in H5F__close_cb) instead
// of letting the program exit with its message.
void hdf5_no_close_at_exit();

}  // namespace granflow
