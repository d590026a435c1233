// XDMF 2 sidecars for the H5MD output file, so that ParaView opens the
// particles and the binned fields without a plugin. The XDMF only describes
// datasets of the HDF5 file (h5md_writer.hpp); it holds no data itself.
//
// The dialect is XDMF 2 (Version="2.0"), for ParaView's legacy reader ("XDMF
// Reader"; XDMFReader in paraview.simple), checked with Debian's ParaView 5.11.
// Every frame is a Uniform grid in a Temporal collection whose DataItems are
// HyperSlabs selecting that frame's row of a frames x ... dataset; ParaView's
// XDMF 3 readers refuse such frame selection, the legacy one accepts it.
//
// The document written for OUT.h5 (F particle frames, G field frames, N
// grains, nx x ny bins):
//
//   <Domain>
//     <Grid Name="particles" GridType="Collection" CollectionType="Temporal">
//       F x <Grid GridType="Uniform">   <Time Value="t_f"/>
//             Topology Polyvertex, N elements of 1 node (one vertex cell per grain)
//             Geometry XYZ = row f of /particles/all/position/value
//             Attribute velocity, angular_velocity (Vector, Node) = row f of .../value
//             Attribute id, species (Scalar, Node) = /particles/all/{id,species}
//             Attribute radius (Scalar, Node) = 0.5 * /particles/all/diameter
//                        (a Function DataItem: the file stores diameters)
//     <Grid Name="fields" GridType="Collection" CollectionType="Temporal">
//       G x <Grid GridType="Uniform">   <Time Value="t_g"/>
//             Topology 3DCoRectMesh, nodes 2 x (ny + 1) x (nx + 1) (z y x): one
//               cell per bin, one cell deep in z since every bin spans the depth
//             Geometry ORIGIN_DXDYDZ, origin (z0, y0, x0), spacing (B, dy, dx)
//             Attribute <field> (Scalar, Cell) = row g of /fields/<field>/value
//
// A second document, OUT.average.xdmf, holds the window averages alone: a
// collection "fields_average" of the same grids, one per window at the
// window's mid time (t_first + t_last) / 2, with the mean of every field (and
// the derived shear_rate_of_mean, fraction_{large,small}_of_counts) as cell
// attributes. It is separate so that the two collections' times do not merge
// into one time axis in ParaView.
//
// The HDF5 file is named relative to the XDMF's folder (the two lie side by
// side), so the pair can be moved together.
#pragma once

#include <cstdint>
#include <string>
#include <utility>
#include <vector>


namespace granflow::xdmf {

// Per-grain data of the particle collection. All datasets have
// particle_times.size() rows (frames) of `grains` rows.
struct ParticleSeries {
  std::int64_t grains = 0;
  std::vector<double> times;  // one per frame [sqrt(d_p/g)]
};

// A uniform grid of nx x ny cells from (x0, y0), cells dx x dy.
struct CellGrid {
  double x0 = 0.0, y0 = 0.0, dx = 1.0, dy = 1.0;
  int nx = 0, ny = 0;
};

// One collection of binned fields: arrays of times.size() frames x ny x nx.
struct FieldSeries {
  std::string name;  // the collection's grid name: "fields", "fields_average"
  CellGrid grid;
  double z0 = 0.0;     // lower z of the bins
  double depth = 1.0;  // B, the bins' extent in z
  // (attribute name, HDF5 dataset path), e.g. ("ux", "/fields/ux/value").
  std::vector<std::pair<std::string, std::string>> arrays;
  std::vector<double> times;  // one per frame
};

struct Content {
  std::string h5_file;       // the HDF5 file as the XDMF names it (relative to the XDMF's folder)
  ParticleSeries particles;  // no particle collection when it has no frame or no grain
  std::vector<FieldSeries> fields;  // collections without frames are left out
};

// The XML text of the document.
std::string document(const Content& content);

// Writes `text` to `path` atomically: into `path`.tmp in the same folder, then
// rename(2) over `path`, so a reader (or a run killed meanwhile) sees the old
// document or the new one, never a torn one. Not synced to disk: atomic
// against a killed process, not against a power cut. Throws
// std::runtime_error naming the path and the OS's reason.
void write_atomically(const std::string& path, const std::string& text);

// The sidecar of an HDF5 path: "run.h5" -> "run" + suffix ("run.xdmf"), a
// path not ending in ".h5" gets the suffix appended.
std::string sidecar_path(const std::string& h5_path, const std::string& suffix = ".xdmf");

// The last component of a path ("out/run.h5" -> "run.h5").
std::string file_name(const std::string& path);

}  // namespace granflow::xdmf
