// XDMF 2 documents for the H5MD file; the structure is in the header.
#include "granflow/xdmf.hpp"

#include <fmt/format.h>

#include <cerrno>
#include <cstdio>
#include <cstring>
#include <iterator>
#include <stdexcept>

namespace granflow::xdmf {

namespace {

using Buffer = fmt::memory_buffer;

// Text content and attribute values: the five XML specials escaped.
std::string escape(const std::string& s) {
  std::string out;
  out.reserve(s.size());
  for (const char c : s) {
    switch (c) {
      case '&':
        out += "&amp;";
        break;
      case '<':
        out += "&lt;";
        break;
      case '>':
        out += "&gt;";
        break;
      case '"':
        out += "&quot;";
        break;
      case '\'':
        out += "&apos;";
        break;
      default:
        out += c;
    }
  }
  return out;
}

// Dimensions as XDMF writes them, slowest first: "F N 3".
std::string dims(std::initializer_list<std::int64_t> d) {
  fmt::memory_buffer b;
  for (const std::int64_t v : d)
    fmt::format_to(std::back_inserter(b), "{}{}", b.size() ? " " : "", v);
  return fmt::to_string(b);
}

// A float64 dataset of the HDF5 file.
void hdf_item(Buffer& b, const std::string& indent, const std::string& file,
              const std::string& dataset, const std::string& dimensions,
              const char* number_type = "Float", int precision = 8) {
  fmt::format_to(std::back_inserter(b),
                 "{}<DataItem Dimensions=\"{}\" NumberType=\"{}\" Precision=\"{}\" "
                 "Format=\"HDF\">{}:{}</DataItem>\n",
                 indent, dimensions, number_type, precision, file, dataset);
}

// Row `row` of a dataset of `rows` x shape: a HyperSlab DataItem whose first
// child gives start, stride and count per axis, the second the whole dataset.
// `selected` are the Dimensions of the result as the consumer expects them.
void row_slab(Buffer& b, const std::string& indent, const std::string& file,
              const std::string& dataset, std::int64_t row, std::int64_t rows, std::int64_t n1,
              std::int64_t n2, const std::string& selected) {
  fmt::format_to(std::back_inserter(b), "{}<DataItem ItemType=\"HyperSlab\" Dimensions=\"{}\">\n",
                 indent, selected);
  fmt::format_to(std::back_inserter(b),
                 "{}  <DataItem Dimensions=\"3 3\" NumberType=\"Int\" Format=\"XML\">"
                 "{} 0 0 1 1 1 1 {} {}</DataItem>\n",
                 indent, row, n1, n2);
  hdf_item(b, indent + "  ", file, dataset, dims({rows, n1, n2}));
  fmt::format_to(std::back_inserter(b), "{}</DataItem>\n", indent);
}

void particle_grid(Buffer& b, const std::string& file, const ParticleSeries& p, std::size_t f) {
  const std::int64_t n = p.grains;
  const auto frames = static_cast<std::int64_t>(p.times.size());
  const auto row = static_cast<std::int64_t>(f);
  const std::string in = "        ";
  const std::string vec = dims({n, 3});
  fmt::format_to(std::back_inserter(b),
                 "    <Grid Name=\"particles\" GridType=\"Uniform\">\n"
                 "      <Time Value=\"{:.17g}\"/>\n"
                 "      <Topology TopologyType=\"Polyvertex\" NumberOfElements=\"{}\" "
                 "NodesPerElement=\"1\"/>\n"
                 "      <Geometry GeometryType=\"XYZ\">\n",
                 p.times[f], n);
  row_slab(b, in, file, "/particles/all/position/value", row, frames, n, 3, vec);
  b.append(std::string_view("      </Geometry>\n"));
  for (const char* name : {"velocity", "angular_velocity"}) {
    fmt::format_to(std::back_inserter(b),
                   "      <Attribute Name=\"{}\" AttributeType=\"Vector\" Center=\"Node\">\n",
                   name);
    row_slab(b, in, file, fmt::format("/particles/all/{}/value", name), row, frames, n, 3, vec);
    b.append(std::string_view("      </Attribute>\n"));
  }
  b.append(
      std::string_view("      <Attribute Name=\"id\" AttributeType=\"Scalar\" Center=\"Node\">\n"));
  hdf_item(b, in, file, "/particles/all/id", dims({n}), "Int", 8);
  b.append(std::string_view(
      "      </Attribute>\n"
      "      <Attribute Name=\"species\" AttributeType=\"Scalar\" Center=\"Node\">\n"));
  hdf_item(b, in, file, "/particles/all/species", dims({n}), "Int", 4);
  fmt::format_to(std::back_inserter(b),
                 "      </Attribute>\n"
                 "      <Attribute Name=\"radius\" AttributeType=\"Scalar\" Center=\"Node\">\n"
                 "        <DataItem ItemType=\"Function\" Function=\"0.5 * $0\" "
                 "Dimensions=\"{}\">\n",
                 n);
  hdf_item(b, in + "  ", file, "/particles/all/diameter", dims({n}));
  b.append(
      std::string_view("        </DataItem>\n"
                       "      </Attribute>\n"
                       "    </Grid>\n"));
}

void field_grid(Buffer& b, const std::string& file, const FieldSeries& s, std::size_t f) {
  const CellGrid& g = s.grid;
  const auto frames = static_cast<std::int64_t>(s.times.size());
  const auto row = static_cast<std::int64_t>(f);
  // XDMF orders axes z, y, x (slowest first), in the topology, origin and spacing.
  fmt::format_to(std::back_inserter(b),
                 "    <Grid Name=\"{}\" GridType=\"Uniform\">\n"
                 "      <Time Value=\"{:.17g}\"/>\n"
                 "      <Topology TopologyType=\"3DCoRectMesh\" Dimensions=\"2 {} {}\"/>\n"
                 "      <Geometry GeometryType=\"ORIGIN_DXDYDZ\">\n"
                 "        <DataItem Dimensions=\"3\" NumberType=\"Float\" Precision=\"8\" "
                 "Format=\"XML\">{:.17g} {:.17g} {:.17g}</DataItem>\n"
                 "        <DataItem Dimensions=\"3\" NumberType=\"Float\" Precision=\"8\" "
                 "Format=\"XML\">{:.17g} {:.17g} {:.17g}</DataItem>\n"
                 "      </Geometry>\n",
                 s.name, s.times[f], g.ny + 1, g.nx + 1, s.z0, g.y0, g.x0, s.depth, g.dy, g.dx);
  const std::string cells = dims({1, g.ny, g.nx});
  for (const auto& [name, dataset] : s.arrays) {
    fmt::format_to(std::back_inserter(b),
                   "      <Attribute Name=\"{}\" AttributeType=\"Scalar\" Center=\"Cell\">\n",
                   escape(name));
    row_slab(b, "        ", file, escape(dataset), row, frames, g.ny, g.nx, cells);
    b.append(std::string_view("      </Attribute>\n"));
  }
  b.append(std::string_view("    </Grid>\n"));
}

}  // namespace

std::string document(const Content& c) {
  const std::string file = escape(c.h5_file);
  Buffer b;
  b.append(std::string_view(
      "<?xml version=\"1.0\" ?>\n"
      "<!DOCTYPE Xdmf SYSTEM \"Xdmf.dtd\" []>\n"
      "<!-- Written by granflow: views of the HDF5 file beside it (h5md_writer.hpp). -->\n"
      "<Xdmf Version=\"2.0\">\n"
      "  <Domain>\n"));
  const ParticleSeries& p = c.particles;
  if (p.grains > 0 && !p.times.empty()) {
    b.append(std::string_view(
        "  <Grid Name=\"particles\" GridType=\"Collection\" CollectionType=\"Temporal\">\n"));
    for (std::size_t f = 0; f < p.times.size(); ++f) particle_grid(b, file, p, f);
    b.append(std::string_view("  </Grid>\n"));
  }
  for (const FieldSeries& s : c.fields) {
    if (s.times.empty()) continue;
    fmt::format_to(std::back_inserter(b),
                   "  <Grid Name=\"{}\" GridType=\"Collection\" CollectionType=\"Temporal\">\n",
                   escape(s.name));
    for (std::size_t f = 0; f < s.times.size(); ++f) field_grid(b, file, s, f);
    b.append(std::string_view("  </Grid>\n"));
  }
  b.append(std::string_view("  </Domain>\n</Xdmf>\n"));
  return fmt::to_string(b);
}

void write_atomically(const std::string& path, const std::string& text) {
  const std::string tmp = path + ".tmp";
  auto fail = [&](const std::string& what, const std::string& object) {
    const std::string reason = std::strerror(errno);
    std::remove(tmp.c_str());
    throw std::runtime_error("xdmf: cannot " + what + " " + object + ": " + reason);
  };
  std::FILE* f = std::fopen(tmp.c_str(), "wb");
  if (f == nullptr) fail("create", tmp);
  const bool written = std::fwrite(text.data(), 1, text.size(), f) == text.size();
  if (std::fclose(f) != 0 || !written) fail("write", tmp);
  if (std::rename(tmp.c_str(), path.c_str()) != 0) fail("rename " + tmp + " to", path);
}

std::string sidecar_path(const std::string& h5_path, const std::string& suffix) {
  const std::string ext = ".h5";
  const std::string base =
      h5_path.size() > ext.size() &&
              h5_path.compare(h5_path.size() - ext.size(), ext.size(), ext) == 0
          ? h5_path.substr(0, h5_path.size() - ext.size())
          : h5_path;
  return base + suffix;
}

std::string file_name(const std::string& path) {
  const std::size_t slash = path.rfind('/');
  return slash == std::string::npos ? path : path.substr(slash + 1);
}

}  // namespace granflow::xdmf
