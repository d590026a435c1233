#include "watch.hpp"

#include <unistd.h>

#include <algorithm>
#include <cctype>
#include <charconv>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <system_error>

namespace granflow::client {

namespace {

// Shortest text that reads back as the same double: 20 -> "20", 0.1 -> "0.1".
std::string shortest(double v) {
  char buf[64];
  const auto res = std::to_chars(buf, buf + sizeof buf, v);
  return std::string(buf, res.ptr);
}

std::string printf_string(const char* format, double v) {
  char buf[64];
  std::snprintf(buf, sizeof buf, format, v);
  return buf;
}

// A value of an --events line: no whitespace, so that lines split on spaces.
std::string token(const std::string& text) {
  std::string out = text;
  std::replace_if(
      out.begin(), out.end(), [](unsigned char c) { return std::isspace(c) != 0; }, '_');
  return out;
}

std::string json_string(const std::string& text) {
  std::string out = "\"";
  for (const char ch : text) {
    const auto c = static_cast<unsigned char>(ch);
    if (c == '"' || c == '\\') {
      out.push_back('\\');
      out.push_back(ch);
    } else if (c < 0x20) {
      char buf[8];
      std::snprintf(buf, sizeof buf, "\\u%04x", c);
      out.append(buf);
    } else {
      out.push_back(ch);  // UTF-8 passes through
    }
  }
  out.push_back('"');
  return out;
}

std::string json_number(double v) { return std::isfinite(v) ? shortest(v) : "null"; }

template <typename Range>
std::string json_numbers(const Range& values) {
  std::string out = "[";
  bool first = true;
  for (const double v : values) {
    if (!first) out.append(", ");
    first = false;
    out.append(json_number(v));
  }
  out.push_back(']');
  return out;
}

std::string percent(double fraction) { return printf_string("%5.1f%%", 100.0 * fraction); }

std::string rate(double particle_steps_per_second) {
  return printf_string("%.3g", particle_steps_per_second);
}

std::string overlap(double ratio) { return printf_string("%.2f%%", 100.0 * ratio); }

// Checks one part against the frame's grid and copies its fields in.
void add_fields(const v1::Snapshot& part, std::uint32_t nx, std::uint32_t ny,
                std::vector<AssembledField>& fields, std::vector<std::vector<bool>>& covered) {
  const std::string where = "snapshot frame " + std::to_string(part.frame()) + " part " +
                            std::to_string(part.part_index());
  for (const v1::FieldPart& f : part.fields()) {
    const std::uint64_t end = std::uint64_t{f.row_begin()} + f.rows();
    if (end > ny) {
      throw SnapshotError(where + ": field " + f.name() + " rows " + std::to_string(f.row_begin()) +
                          ":" + std::to_string(end) + " outside the " + std::to_string(ny) +
                          " rows");
    }
    if (static_cast<std::uint64_t>(f.values_size()) != std::uint64_t{f.rows()} * nx) {
      throw SnapshotError(where + ": field " + f.name() + " has " +
                          std::to_string(f.values_size()) + " values for " +
                          std::to_string(f.rows()) + " rows of " + std::to_string(nx));
    }
    auto it = std::find_if(fields.begin(), fields.end(),
                           [&](const AssembledField& a) { return a.name == f.name(); });
    if (it == fields.end()) {
      fields.push_back({f.name(), f.unit(), std::vector<double>(std::size_t{nx} * ny, NAN)});
      covered.emplace_back(ny, false);
      it = fields.end() - 1;
    }
    if (it->unit.empty()) it->unit = f.unit();
    std::vector<bool>& rows = covered[static_cast<std::size_t>(it - fields.begin())];
    for (std::uint32_t r = f.row_begin(); r < end; ++r) {
      if (rows[r]) {
        throw SnapshotError(where + ": field " + f.name() + " row " + std::to_string(r) +
                            " sent twice");
      }
      rows[r] = true;
    }
    std::copy(f.values().begin(), f.values().end(),
              it->values.begin() + static_cast<std::ptrdiff_t>(std::size_t{f.row_begin()} * nx));
  }
}

// `parts`: every part of one frame, sorted by part_index.
AssembledSnapshot assemble(const std::vector<v1::Snapshot>& parts) {
  const v1::Snapshot& head = parts.front();  // part 0: parts are sorted, and all came
  const std::string where = "snapshot frame " + std::to_string(head.frame());
  AssembledSnapshot out;
  out.frame = head.frame();
  out.time = head.time();
  out.nx = head.nx();
  out.ny = head.ny();
  for (const v1::Snapshot& p : parts) {
    if ((p.nx() != 0 || p.ny() != 0) && (p.nx() != out.nx || p.ny() != out.ny)) {
      throw SnapshotError(where + ": part " + std::to_string(p.part_index()) + " says " +
                          std::to_string(p.nx()) + " x " + std::to_string(p.ny()) +
                          " bins, part 0 " + std::to_string(out.nx) + " x " +
                          std::to_string(out.ny));
    }
  }
  if (out.nx == 0 || out.ny == 0) throw SnapshotError(where + ": no bins (nx or ny is 0)");
  out.x_edges.assign(head.x_edges().begin(), head.x_edges().end());
  out.y_edges.assign(head.y_edges().begin(), head.y_edges().end());
  if (out.x_edges.size() != out.nx + 1u || out.y_edges.size() != out.ny + 1u) {
    throw SnapshotError(where + ": " + std::to_string(out.x_edges.size()) + " x edges and " +
                        std::to_string(out.y_edges.size()) + " y edges for " +
                        std::to_string(out.nx) + " x " + std::to_string(out.ny) + " bins");
  }
  std::vector<std::vector<bool>> covered;
  for (const v1::Snapshot& p : parts) add_fields(p, out.nx, out.ny, out.fields, covered);
  for (std::size_t k = 0; k < out.fields.size(); ++k) {
    const auto missing = std::count(covered[k].begin(), covered[k].end(), false);
    if (missing > 0) {
      throw SnapshotError(where + ": field " + out.fields[k].name + " lacks " +
                          std::to_string(missing) + " of its " + std::to_string(out.ny) + " rows");
    }
  }
  return out;
}

}  // namespace

std::string event_line(const v1::JobEvent& event) {
  std::string line = "seq=" + std::to_string(event.sequence());
  switch (event.event_case()) {
    case v1::JobEvent::kJob:
      line += " kind=job state=" + v1::JobState_Name(event.job().state());
      break;
    case v1::JobEvent::kProgress: {
      const v1::Progress& p = event.progress();
      line += " kind=progress phase=" + token(p.phase()) + " step=" + std::to_string(p.step()) +
              " time=" + shortest(p.time());
      break;
    }
    case v1::JobEvent::kSnapshot: {
      const v1::Snapshot& s = event.snapshot();
      std::string names, rows;
      for (const v1::FieldPart& f : s.fields()) {
        names += (names.empty() ? "" : ",") + token(f.name());
        rows += (rows.empty() ? "" : ",") + std::to_string(f.row_begin()) + ":" +
                std::to_string(std::uint64_t{f.row_begin()} + f.rows());
      }
      line += " kind=snapshot frame=" + std::to_string(s.frame()) +
              " part=" + std::to_string(s.part_index()) + "/" + std::to_string(s.part_count()) +
              " fields=" + names + " rows=" + rows;
      break;
    }
    default:
      line += " kind=unknown";
      break;
  }
  return line;
}

std::string format_duration(double seconds) {
  if (!(seconds >= 0.0) || !std::isfinite(seconds)) return "?";
  const auto s = static_cast<long long>(std::llround(seconds));
  char buf[64];
  if (s >= 3600) {
    std::snprintf(buf, sizeof buf, "%lldh%02lldm", s / 3600, (s / 60) % 60);
  } else if (s >= 60) {
    std::snprintf(buf, sizeof buf, "%lldm%02llds", s / 60, s % 60);
  } else {
    std::snprintf(buf, sizeof buf, "%llds", s);
  }
  return buf;
}

std::optional<double> flow_fraction(const v1::Progress& p) {
  if (!(p.end_time() > 0.0)) return std::nullopt;
  return std::clamp(p.time() / p.end_time(), 0.0, 1.0);
}

std::string progress_line(const v1::Progress& p) {
  std::string line = p.phase().empty() ? std::string("progress") : p.phase();
  line += "  step " + std::to_string(p.step());
  if (const auto f = flow_fraction(p)) {
    line += "  t " + printf_string("%.6g", p.time()) + "/" + printf_string("%.6g", p.end_time()) +
            " (" + printf_string("%.1f%%", 100.0 * *f) + ")";
  } else {
    line += "  t " + printf_string("%.6g", p.time()) + "  KE/grain " +
            printf_string("%.3g", p.kinetic_per_grain());
  }
  line += "  eta " + format_duration(p.eta_seconds());
  line += "  " + rate(p.particle_steps_per_second()) + " particle-steps/s";
  line += "  max overlap " + overlap(p.max_overlap_ratio());
  return line;
}

std::string progress_bar(const v1::Progress& p, int columns) {
  constexpr int kBarWidth = 24;
  std::string line = p.phase().empty() ? std::string("progress") : p.phase();
  if (const auto f = flow_fraction(p)) {
    const int filled = static_cast<int>(std::floor(*f * kBarWidth));
    line += " [" + std::string(static_cast<std::size_t>(filled), '#') +
            std::string(static_cast<std::size_t>(kBarWidth - filled), '.') + "] " + percent(*f) +
            "  t " + printf_string("%.1f", p.time()) + "/" + printf_string("%.6g", p.end_time());
  } else {
    line += "  t " + printf_string("%.2f", p.time()) + "  KE/grain " +
            printf_string("%.3g", p.kinetic_per_grain());
  }
  line += "  ETA " + format_duration(p.eta_seconds());
  line += "  " + rate(p.particle_steps_per_second()) + " p-steps/s";
  line += "  overlap " + overlap(p.max_overlap_ratio());
  const auto limit = static_cast<std::size_t>(std::max(columns - 1, 1));
  if (line.size() > limit) line.resize(limit);
  return line;
}

std::optional<AssembledSnapshot> SnapshotAssembler::add(const v1::Snapshot& part) {
  const std::uint32_t count = std::max<std::uint32_t>(part.part_count(), 1);
  const std::string where = "snapshot frame " + std::to_string(part.frame());
  std::vector<v1::Snapshot>& parts = pending_[part.frame()];
  auto refuse = [&](const std::string& what) {
    pending_.erase(part.frame());
    throw SnapshotError(where + ": " + what);
  };
  if (part.part_index() >= count) {
    refuse("part " + std::to_string(part.part_index()) + " of " + std::to_string(count));
  }
  for (const v1::Snapshot& p : parts) {
    if (std::max<std::uint32_t>(p.part_count(), 1) != count) {
      refuse("parts disagree on their count (" + std::to_string(p.part_count()) + " and " +
             std::to_string(count) + ")");
    }
    if (p.part_index() == part.part_index()) {
      refuse("part " + std::to_string(part.part_index()) + " came twice");
    }
  }
  parts.push_back(part);
  if (parts.size() < count) return std::nullopt;
  std::vector<v1::Snapshot> all = std::move(parts);
  pending_.erase(part.frame());
  std::sort(all.begin(), all.end(), [](const v1::Snapshot& a, const v1::Snapshot& b) {
    return a.part_index() < b.part_index();
  });
  return assemble(all);
}

std::vector<std::string> SnapshotAssembler::incomplete() const {
  std::vector<std::string> out;
  for (const auto& [frame, parts] : pending_) {
    const std::uint32_t count = std::max<std::uint32_t>(parts.front().part_count(), 1);
    out.push_back("frame " + std::to_string(frame) + " (" + std::to_string(parts.size()) + " of " +
                  std::to_string(count) + " parts)");
  }
  return out;
}

std::string snapshot_json(const AssembledSnapshot& s) {
  std::string out = "{\"frame\": " + std::to_string(s.frame) +
                    ", \"time\": " + json_number(s.time) + ", \"nx\": " + std::to_string(s.nx) +
                    ", \"ny\": " + std::to_string(s.ny) +
                    ",\n \"x_edges\": " + json_numbers(s.x_edges) +
                    ",\n \"y_edges\": " + json_numbers(s.y_edges) + ",\n \"fields\": {";
  for (std::size_t k = 0; k < s.fields.size(); ++k) {
    const AssembledField& f = s.fields[k];
    out += (k == 0 ? "\n  " : ",\n  ") + json_string(f.name) +
           ": {\"unit\": " + json_string(f.unit) + ", \"values\": [";
    for (std::uint32_t j = 0; j < s.ny; ++j) {
      const auto row = f.values.begin() + static_cast<std::ptrdiff_t>(std::size_t{j} * s.nx);
      out += (j == 0 ? "\n   " : ",\n   ") + json_numbers(std::vector<double>(row, row + s.nx));
    }
    out += "]}";
  }
  out += "}}\n";
  return out;
}

std::filesystem::path write_snapshot(const std::filesystem::path& dir, const AssembledSnapshot& s) {
  std::error_code ec;
  std::filesystem::create_directories(dir, ec);
  if (ec) throw std::runtime_error("cannot create " + dir.string() + ": " + ec.message());
  const std::filesystem::path path = dir / ("snapshot-" + std::to_string(s.frame) + ".json");
  std::filesystem::path tmp = path;
  tmp += ".tmp" + std::to_string(::getpid());
  {
    std::ofstream out(tmp, std::ios::binary | std::ios::trunc);
    out << snapshot_json(s);
    out.close();
    if (!out) {
      std::filesystem::remove(tmp, ec);
      throw std::runtime_error("cannot write " + tmp.string());
    }
  }
  std::filesystem::rename(tmp, path, ec);
  if (ec) {
    std::error_code ignored;
    std::filesystem::remove(tmp, ignored);
    throw std::runtime_error("cannot rename " + tmp.string() + " to " + path.string() + ": " +
                             ec.message());
  }
  return path;
}

}  // namespace granflow::client
