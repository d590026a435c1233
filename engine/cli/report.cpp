// The engine's reports (report.hpp): the report stream and the observer that fills it.
#include "report.hpp"

#include <google/protobuf/io/coded_stream.h>
#include <spdlog/spdlog.h>
#include <unistd.h>

#include <fcntl.h>

#include <cerrno>
#include <cstring>
#include <span>
#include <stdexcept>

#include "granflow/health.hpp"

namespace granflow::cli {

int open_report_file(const std::string& path) {
  const int fd = ::open(path.c_str(), O_RDWR | O_CREAT | O_APPEND | O_CLOEXEC, 0644);
  if (fd < 0)
    throw std::runtime_error("--report-file: cannot open '" + path + "': " + std::strerror(errno));
  // Where the last whole report ends: from the start, read each size (a
  // varint) and step over its report.
  const off_t end = ::lseek(fd, 0, SEEK_END);
  if (end < 0)
    throw std::runtime_error("--report-file: cannot seek '" + path + "': " + std::strerror(errno));
  const auto size = static_cast<std::uint64_t>(end);
  std::uint64_t whole = 0;
  for (;;) {
    unsigned char head[10];
    ssize_t n;
    while ((n = ::pread(fd, head, sizeof head, static_cast<off_t>(whole))) < 0 && errno == EINTR) {
    }
    if (n <= 0) break;
    std::uint64_t length = 0;
    int used = 0;
    bool sized = false;
    for (int shift = 0; used < n && shift < 64; shift += 7) {
      const unsigned char b = head[used++];
      length |= static_cast<std::uint64_t>(b & 0x7f) << shift;
      if ((b & 0x80) == 0) {
        sized = true;
        break;
      }
    }
    if (!sized || size - whole - static_cast<std::uint64_t>(used) < length) break;
    whole += static_cast<std::uint64_t>(used) + length;
  }
  if (whole < size) {
    spdlog::warn("--report-file {}: the last {} bytes are a report cut short; cut off", path,
                 size - whole);
    if (::ftruncate(fd, static_cast<off_t>(whole)) != 0)
      throw std::runtime_error("--report-file: cannot cut '" + path +
                               "' back: " + std::strerror(errno));
  }
  return fd;
}

bool Reporter::send(const v1::EngineReport& report) {
  if (fd_ < 0) return false;
  const std::size_t size = report.ByteSizeLong();
  buffer_.resize(google::protobuf::io::CodedOutputStream::VarintSize64(size) + size);
  auto* p = reinterpret_cast<std::uint8_t*>(buffer_.data());
  p = google::protobuf::io::CodedOutputStream::WriteVarint64ToArray(size, p);
  report.SerializeWithCachedSizesToArray(p);
  const char* data = buffer_.data();
  std::size_t left = buffer_.size();
  while (left > 0) {
    const ssize_t w = ::write(fd_, data, left);
    if (w < 0) {
      if (errno == EINTR) continue;
      failure_ = std::string("write to fd ") + std::to_string(fd_) + ": " + std::strerror(errno);
      spdlog::warn("reports stopped ({}); the run goes on", failure_);
      fd_ = -1;
      return false;
    }
    data += w, left -= static_cast<std::size_t>(w);
  }
  return true;
}

namespace {

// The step, phase ("settling" before the slot opens, then "flow") and time
// that Progress and Checkpointed both carry.
template <class Message>
void set_clock(Message& e, std::int64_t step, bool flow, double time) {
  e.set_step(static_cast<std::uint64_t>(step));
  e.set_phase(flow ? "flow" : "settling");
  e.set_time(time);
}

}  // namespace

void ReportObserver::started(const run::Started& s) {
  v1::EngineReport r;
  v1::EngineStarted& e = *r.mutable_started();
  e.set_grains(s.grains);
  e.set_time_step(s.time_step);
  e.set_duration(s.duration);
  e.set_resumed(s.resumed);
  e.set_resumed_step(static_cast<std::uint64_t>(s.resumed_step));
  e.set_scene_name(s.scene_name);
  reporter_.send(r);
}

void ReportObserver::progress(const run::Progress& p) {
  v1::EngineReport r;
  v1::Progress& e = *r.mutable_progress();
  set_clock(e, p.step, p.flow, p.time);
  e.set_end_time(p.end_time);
  e.set_wall_seconds(p.wall_seconds);
  e.set_eta_seconds(p.eta_seconds);
  e.set_particle_steps_per_second(p.particle_steps_per_second);
  e.set_grains(p.grains);
  e.set_max_overlap_ratio(p.max_overlap_ratio);
  e.set_kinetic_energy(p.kinetic_energy);
  e.set_kinetic_per_grain(p.kinetic_per_grain);
  e.set_discharged(p.discharged);
  reporter_.send(r);
}

void ReportObserver::fields(std::uint64_t frame, double time, const measure::FieldSample& sample) {
  const measure::BinGrid& g = sample.grid;
  v1::EngineReport r;
  v1::Snapshot& s = *r.mutable_snapshot();
  s.set_frame(frame);
  s.set_time(time);
  s.set_nx(static_cast<std::uint32_t>(g.nx));
  s.set_ny(static_cast<std::uint32_t>(g.ny));
  for (int i = 0; i <= g.nx; ++i) s.add_x_edges(g.x_edge(i));
  for (int j = 0; j <= g.ny; ++j) s.add_y_edges(g.y_edge(j));
  s.set_part_index(0);
  s.set_part_count(1);
  for (const measure::Field f : snapshot_fields_) {
    v1::FieldPart& part = *s.add_fields();
    part.set_name(std::string(measure::field_name(f)));
    part.set_unit(measure::field_unit(f));
    part.set_row_begin(0);
    part.set_rows(static_cast<std::uint32_t>(g.ny));
    const std::span<const double> v = sample[f];
    part.mutable_values()->Assign(v.begin(), v.end());
  }
  reporter_.send(r);
}

void ReportObserver::checkpointed(const run::Checkpointed& c) {
  v1::EngineReport r;
  v1::Checkpointed& e = *r.mutable_checkpointed();
  set_clock(e, c.step, c.flow, c.time);
  e.set_bytes(c.bytes);
  reporter_.send(r);
}

void ReportObserver::bed(const run::BedUsed& b) {
  v1::EngineReport r;
  r.mutable_bed()->set_key(b.key);
  r.mutable_bed()->set_reused(b.reused);
  reporter_.send(r);
}

void ReportObserver::finished(const run::Finished& f) {
  v1::EngineReport r;
  v1::EngineFinished& e = *r.mutable_finished();
  e.set_ok(f.ok);
  e.set_error(f.error);
  e.set_interrupted(f.interrupted);
  if (const HealthDiagnostic* health = f.health) {
    v1::HealthFailure& h = *e.mutable_health();
    h.set_step(static_cast<std::uint64_t>(health->step));
    h.set_time(health->time);
    h.set_last_good_step(health->last_good_step);
    h.set_quantity(health_quantity_name(health->quantity));
    h.set_value(health->value);
    h.set_bound(health->bound);
    for (const std::int64_t id : health->grains) h.add_grains(id);
  }
  reporter_.send(r);
}

}  // namespace granflow::cli
