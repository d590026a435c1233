// H5mdWriter: measurements' groups, their attributes and columns that grow by
// rows together (impl.hpp). The writer knows no measurement: what a group
// holds is the measurement's to say.
#include <hdf5.h>

#include "impl.hpp"

namespace granflow {
using namespace h5md;

namespace {

hid_t file_type_of(ColumnType t) {
  switch (t) {
    case ColumnType::f64:
      return H5T_IEEE_F64LE;
    case ColumnType::i64:
      return H5T_STD_I64LE;
    case ColumnType::i32:
      return H5T_STD_I32LE;
    case ColumnType::i8:
      return H5T_STD_I8LE;
  }
  return H5T_IEEE_F64LE;
}

std::vector<hsize_t> shape_of(const Column& c) {
  return std::vector<hsize_t>(c.shape.begin(), c.shape.end());
}

// "/a/b" -> ("/a", "b"); "/b" -> ("", "b").
std::pair<std::string, std::string> split(const std::string& full) {
  const std::size_t at = full.rfind('/');
  return {full.substr(0, at), full.substr(at + 1)};
}

}  // namespace

void H5mdWriter::Impl::check_path(const std::string& full, const char* what) const {
  bool ok = full.size() > 1 && full.front() == '/' && full.back() != '/';
  for (std::size_t at = 0; ok && at != std::string::npos; at = full.find('/', at + 1)) {
    const std::size_t next = full.find('/', at + 1);
    ok = hdf5_name(full.substr(at + 1, next == std::string::npos ? next : next - at - 1));
  }
  if (!ok)
    throw std::invalid_argument("H5mdWriter: " + path + ": " + what + ": '" + full +
                                "' is not an absolute HDF5 path of names (no empty part, no '.')");
  const std::string parent = split(full).first;
  if (!parent.empty() && !exists(parent))
    throw std::invalid_argument("H5mdWriter: " + path + ": " + what + ": " + full +
                                ": its parent " + parent + " does not exist");
}

const RowsElement& H5mdWriter::Impl::rows_at(std::size_t handle) const {
  if (handle >= row_groups.size())
    throw std::invalid_argument("H5mdWriter: " + path + ": no group of rows " +
                                std::to_string(handle));
  return row_groups[handle];
}

void H5mdWriter::create_group(const std::string& full, const Attributes& attributes) {
  Impl& m = *impl_;
  m.refuse_if_broken("groups");
  const QuietErrors quiet;
  m.check_path(full, "create_group");
  if (m.exists(full))
    throw std::invalid_argument("H5mdWriter: " + m.path + ": " + full + " exists");
  m.check_attribute_names(attributes);
  m.write_or_break([&] {
    const auto [parent, name] = split(full);
    const Handle p = parent.empty() ? Handle{} : m.open_group(parent);
    const Handle g = m.group(parent.empty() ? m.file.get() : p.get(), parent, name);
    m.set_attributes(g.get(), full, attributes);
  });
}

std::size_t H5mdWriter::create_rows(const std::string& full, const std::vector<Column>& columns) {
  Impl& m = *impl_;
  m.refuse_if_broken("rows");
  const QuietErrors quiet;
  m.check_path(full, "create_rows");
  const bool group_exists = m.exists(full);
  for (std::size_t c = 0; c < columns.size(); ++c) {
    if (!hdf5_name(columns[c].name))
      throw std::invalid_argument("H5mdWriter: " + m.path + ": create_rows: column name '" +
                                  columns[c].name + "' in " + full + " cannot name a dataset");
    for (std::size_t d = 0; d < c; ++d)
      if (columns[d].name == columns[c].name)
        throw std::invalid_argument("H5mdWriter: " + m.path + ": create_rows: column '" +
                                    columns[c].name + "' given twice in " + full);
    if (group_exists && m.exists(full + "/" + columns[c].name))
      throw std::invalid_argument("H5mdWriter: " + m.path + ": " + full + "/" + columns[c].name +
                                  " exists");
  }
  RowsElement e;
  e.path = full;
  e.columns = columns;
  m.write_or_break([&] {
    if (group_exists) {
      e.group = m.open_group(full);
    } else {
      const auto [parent, name] = split(full);
      const Handle p = parent.empty() ? Handle{} : m.open_group(parent);
      e.group = m.group(parent.empty() ? m.file.get() : p.get(), parent, name);
    }
    for (const Column& c : columns) {
      std::vector<hsize_t> dims{0};
      for (const hsize_t d : shape_of(c)) dims.push_back(d);
      const std::vector<hsize_t> chunk = row_chunk(shape_of(c));
      Handle ds = m.extendible(e.group.get(), full, c.name.c_str(), file_type_of(c.type),
                               static_cast<int>(dims.size()), dims.data(), chunk.data());
      if (!c.unit.empty()) m.string_attribute(ds.get(), full + "/" + c.name, "unit", c.unit);
      e.shapes.push_back(shape_of(c));
      e.datasets.push_back(std::move(ds));
    }
  });
  m.row_groups.push_back(std::move(e));
  return m.row_groups.size() - 1;
}

std::size_t H5mdWriter::open_rows(const std::string& full, const std::vector<Column>& columns) {
  Impl& m = *impl_;
  m.refuse_if_broken("rows");
  const QuietErrors quiet;
  m.check_path(full, "open_rows");
  if (!m.exists(full))
    throw std::invalid_argument("H5mdWriter: " + m.path + ": the reopened file has no " + full);
  RowsElement e;
  e.path = full;
  e.columns = columns;
  e.group = m.open_group(full);
  for (std::size_t c = 0; c < columns.size(); ++c) {
    const std::string ds_path = full + "/" + columns[c].name;
    if (!hdf5_name(columns[c].name) || !m.exists(ds_path))
      throw std::invalid_argument("H5mdWriter: " + m.path + ": the reopened file has no " +
                                  ds_path);
    Handle ds = m.open_dataset(ds_path);
    const std::vector<hsize_t> d = m.dims(ds, ds_path);
    const std::vector<hsize_t> shape = shape_of(columns[c]);
    if (d.size() != shape.size() + 1 || !std::equal(shape.begin(), shape.end(), d.begin() + 1))
      throw std::invalid_argument("H5mdWriter: " + m.path + ": " + ds_path +
                                  " has rows of another shape than asked for");
    if (c > 0 && d[0] != e.rows)
      throw std::invalid_argument("H5mdWriter: " + m.path + ": " + ds_path + " has " +
                                  std::to_string(d[0]) + " rows, " + full + "/" +
                                  columns[0].name + " " + std::to_string(e.rows));
    e.rows = d[0];
    e.shapes.push_back(shape);
    e.datasets.push_back(std::move(ds));
  }
  m.row_groups.push_back(std::move(e));
  return m.row_groups.size() - 1;
}

void H5mdWriter::append_rows(std::size_t handle, std::size_t n,
                             const std::vector<ColumnData>& data) {
  Impl& m = *impl_;
  m.refuse_if_broken("rows");
  const RowsElement& e = m.rows_at(handle);
  if (data.size() != e.columns.size())
    throw std::invalid_argument("H5mdWriter: " + m.path + ": append_rows: " +
                                std::to_string(data.size()) + " columns of data for " + e.path +
                                "'s " + std::to_string(e.columns.size()));
  for (std::size_t c = 0; c < data.size(); ++c) {
    const bool is_float = e.columns[c].type == ColumnType::f64;
    if (n > 0 && (is_float ? data[c].f64 == nullptr : data[c].i64 == nullptr))
      throw std::invalid_argument("H5mdWriter: " + m.path + ": append_rows: no " +
                                  (is_float ? "float" : "integer") + " data for " + e.path + "/" +
                                  e.columns[c].name);
  }
  m.write_or_break([&] {
    for (std::size_t c = 0; c < data.size(); ++c) {
      const bool is_float = e.columns[c].type == ColumnType::f64;
      m.append_rows(e.datasets[c], e.rows, n, e.shapes[c], e.path, "/" + e.columns[c].name,
                    is_float ? H5T_NATIVE_DOUBLE : H5T_NATIVE_INT64,
                    is_float ? static_cast<const void*>(data[c].f64) : data[c].i64);
    }
  });
  m.row_groups[handle].rows += n;
}

std::int64_t H5mdWriter::row_count(std::size_t handle) const {
  return static_cast<std::int64_t>(impl_->rows_at(handle).rows);
}

std::vector<double> H5mdWriter::read_column(std::size_t handle, const std::string& column) const {
  const Impl& m = *impl_;
  const RowsElement& e = m.rows_at(handle);
  for (std::size_t c = 0; c < e.columns.size(); ++c)
    if (e.columns[c].name == column) {
      const QuietErrors quiet;
      return m.read_doubles(e.datasets[c], e.path + "/" + column);
    }
  throw std::invalid_argument("H5mdWriter: " + m.path + ": " + e.path + " has no column '" +
                              column + "'");
}

bool H5mdWriter::exists(const std::string& full) const {
  const QuietErrors quiet;
  return impl_->exists(full);
}

void H5mdWriter::set_attributes(const std::string& full, const Attributes& attributes) {
  Impl& m = *impl_;
  m.refuse_if_broken("attributes");
  const QuietErrors quiet;
  if (!m.exists(full))
    throw std::invalid_argument("H5mdWriter: " + m.path + ": set_attributes: no " + full);
  m.check_attribute_names(attributes);
  m.write_or_break([&] {
    Handle object{m.check_id(H5Oopen(m.file.get(), full.c_str(), H5P_DEFAULT), "open", full),
                  H5Oclose};
    m.set_attributes(object.get(), full, attributes);
  });
}

void H5mdWriter::flush() {
  Impl& m = *impl_;
  m.refuse_if_broken("flushes");
  const QuietErrors quiet;
  m.write_or_break([&] { m.flush(); });
}

}  // namespace granflow
