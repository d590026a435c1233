// H5mdWriter: the /escapes table (impl.hpp).
#include <hdf5.h>

#include "impl.hpp"

namespace granflow {
using namespace h5md;

void H5mdWriter::create_escapes(const EscapeTable& table) {
  Impl& m = *impl_;
  m.refuse_if_broken("escapes");
  if (m.escapes) throw std::logic_error("H5mdWriter: " + m.path + ": /escapes exists already");
  const std::size_t n = table.species_names.size();
  if (table.species_diameters.size() != n || table.critical_speeds.size() != n)
    throw std::invalid_argument("H5mdWriter: " + m.path +
                                ": create_escapes: species names, diameters and critical speeds "
                                "differ in number");
  m.check_attribute_names(table.attributes);
  m.write_or_break([&] {
    const std::string p = "/escapes";
    EscapeElement e;
    e.group = m.group(m.file.get(), "", "escapes");
    const hid_t g = e.group.get();
    const hsize_t species = n;
    m.string_array_attribute(g, p, "species_names", table.species_names);
    m.attribute(g, p, "species_diameters", H5T_IEEE_F64LE, H5T_NATIVE_DOUBLE, 1, &species,
                table.species_diameters.data());
    m.attribute(g, p, "critical_speeds", H5T_IEEE_F64LE, H5T_NATIVE_DOUBLE, 1, &species,
                table.critical_speeds.data());
    m.string_array_attribute(g, p, "edge_names", {"left", "right"});
    m.set_attributes(g, p, table.attributes);
    e.time = m.scalar_series(g, p, "time", H5T_IEEE_F64LE, kTime);
    e.id = m.scalar_series(g, p, "id", H5T_STD_I64LE, nullptr);
    e.species = m.scalar_series(g, p, "species", H5T_STD_I32LE, nullptr);
    e.edge = m.scalar_series(g, p, "edge", H5T_STD_I8LE, nullptr);
    e.x = m.scalar_series(g, p, "x", H5T_IEEE_F64LE, kLength);
    e.y = m.scalar_series(g, p, "y", H5T_IEEE_F64LE, kLength);
    e.vx = m.scalar_series(g, p, "vx", H5T_IEEE_F64LE, kVelocity);
    e.surface = m.scalar_series(g, p, "surface", H5T_IEEE_F64LE, kLength);
    m.escapes = std::move(e);
    m.flush();
  });
}

void H5mdWriter::append_escapes(std::span<const measure::Escape> rows) {
  Impl& m = *impl_;
  m.refuse_if_broken("escapes");
  if (!m.escapes)
    throw std::logic_error("H5mdWriter: " + m.path + ": append_escapes before create_escapes");
  if (rows.empty()) return;
  const EscapeElement& e = *m.escapes;
  const hsize_t first = m.escape_rows, n = rows.size();
  std::vector<double>& d = m.escape_doubles;
  std::vector<std::int64_t>& ints = m.escape_ints;
  d.resize(rows.size());
  ints.resize(rows.size());
  // One column at a time through the reused buffers; int32 and int8 columns
  // are converted by HDF5 from int64 in memory.
  auto doubles = [&](const Handle& ds, const char* leaf, auto member) {
    for (std::size_t k = 0; k < rows.size(); ++k) d[k] = rows[k].*member;
    m.append_rows(ds, first, n, "/escapes/", leaf, H5T_NATIVE_DOUBLE, d.data());
  };
  auto integers = [&](const Handle& ds, const char* leaf, auto value_of) {
    for (std::size_t k = 0; k < rows.size(); ++k) ints[k] = value_of(rows[k]);
    m.append_rows(ds, first, n, "/escapes/", leaf, H5T_NATIVE_INT64, ints.data());
  };
  using measure::Escape;
  m.write_or_break([&] {
    doubles(e.time, "time", &Escape::time);
    integers(e.id, "id", [](const Escape& r) { return r.id; });
    integers(e.species, "species", [](const Escape& r) { return std::int64_t{r.species}; });
    integers(e.edge, "edge",
             [](const Escape& r) { return std::int64_t{r.edge == measure::Edge::left ? 0 : 1}; });
    doubles(e.x, "x", &Escape::x);
    doubles(e.y, "y", &Escape::y);
    doubles(e.vx, "vx", &Escape::vx);
    doubles(e.surface, "surface", &Escape::surface);
    m.flush();
  });
  m.escape_rows += n;
}

std::int64_t H5mdWriter::escape_rows() const {
  return static_cast<std::int64_t>(impl_->escape_rows);
}

}  // namespace granflow
