#include "event_log.hpp"

#include <fcntl.h>
#include <spdlog/spdlog.h>
#include <unistd.h>

#include <cerrno>
#include <cstring>

#include "varint.hpp"

namespace granflow::server {

EventLog::EventLog(std::string path, bool read_only)
    : path_(std::move(path)), read_only_(read_only) {
  if (path_.empty()) return;
  fd_ = read_only_ ? ::open(path_.c_str(), O_RDONLY | O_CLOEXEC)
                   : ::open(path_.c_str(), O_RDWR | O_CREAT | O_APPEND | O_CLOEXEC, 0644);
  if (fd_ < 0 && read_only_) return;  // no events on disk (removed, or never written)
  if (fd_ < 0) {
    // A read-only or full disk at a restart: the events so far are loaded (so
    // that the numbers go on), and the new ones kept in memory.
    spdlog::error("events: cannot open {} for writing: {}; events kept in memory only", path_,
                  std::strerror(errno));
    fd_ = ::open(path_.c_str(), O_RDONLY | O_CLOEXEC);
    read_only_ = true;
    if (fd_ >= 0) load();
    write_failed_ = true;
    return;
  }
  load();
}

EventLog::~EventLog() {
  if (fd_ >= 0) ::close(fd_);
}

void EventLog::load() {
  std::string bytes;
  char buf[1 << 16];
  for (off_t at = 0;;) {
    const ssize_t n = ::pread(fd_, buf, sizeof buf, at);
    if (n < 0 && errno == EINTR) continue;
    if (n <= 0) break;
    bytes.append(buf, static_cast<std::size_t>(n));
    at += n;
  }
  std::size_t p = 0, whole = 0;
  while (p < bytes.size()) {
    std::uint64_t length = 0;
    if (read_varint(bytes, p, &length) != VarintRead::ok || bytes.size() - p < length + 8) break;
    v1::JobEvent e;
    if (!e.ParseFromArray(bytes.data() + p, static_cast<int>(length))) break;
    p += length;
    std::uint64_t offset = 0;
    for (int k = 7; k >= 0; --k) offset = (offset << 8) | static_cast<unsigned char>(bytes[p + k]);
    p += 8;
    whole = p;
    next_ = e.sequence() + 1;
    report_offset_ = offset;
    keep(std::move(e));
  }
  file_bytes_ = whole;
  if (read_only_) {
    write_failed_ = true;  // append() keeps to memory
    return;
  }
  if (whole < bytes.size()) {
    spdlog::warn("events: {}: the last {} bytes are a record cut short; cut off", path_,
                 bytes.size() - whole);
    if (::ftruncate(fd_, static_cast<off_t>(whole)) != 0)
      spdlog::error("events: cannot cut {} back: {}", path_, std::strerror(errno));
  }
  if (file_bytes_ > kCompactBytes) compact();  // a log from before the bound
}

void EventLog::keep(v1::JobEvent event) {
  kept_bytes_ += event.ByteSizeLong();
  kept_.push_back(std::move(event));
  while (kept_.size() > kKept || (kept_.size() > 1 && kept_bytes_ > kKeptBytes)) {
    kept_bytes_ -= kept_.front().ByteSizeLong();
    kept_.pop_front();
  }
}

namespace {
void put_record(std::string& out, const v1::JobEvent& event, std::uint64_t report_offset) {
  put_varint(out, event.ByteSizeLong());
  event.AppendToString(&out);
  for (int k = 0; k < 8; ++k) out.push_back(static_cast<char>((report_offset >> (8 * k)) & 0xff));
}

bool write_all(int fd, const std::string& bytes) {
  const char* data = bytes.data();
  std::size_t left = bytes.size();
  while (left > 0) {
    const ssize_t w = ::write(fd, data, left);
    if (w < 0 && errno == EINTR) continue;
    if (w <= 0) return false;
    data += w, left -= static_cast<std::size_t>(w);
  }
  return true;
}
}  // namespace

void EventLog::compact() {
  // Every kept record with the last report offset: at a load only the last
  // record's offset is read (where the reports go on from).
  std::string bytes;
  for (const v1::JobEvent& e : kept_) put_record(bytes, e, report_offset_);
  const std::string tmp = path_ + ".tmp";
  const int fd = ::open(tmp.c_str(), O_RDWR | O_CREAT | O_TRUNC | O_CLOEXEC, 0644);
  if (fd < 0 || !write_all(fd, bytes) || ::fsync(fd) != 0 ||
      ::rename(tmp.c_str(), path_.c_str()) != 0) {
    spdlog::error("events: cannot compact {}: {}; it stays as it is", path_, std::strerror(errno));
    if (fd >= 0) ::close(fd);
    ::unlink(tmp.c_str());
    return;
  }
  ::close(fd_);
  fd_ = ::open(path_.c_str(), O_RDWR | O_APPEND | O_CLOEXEC);
  if (fd_ < 0) {
    spdlog::error("events: cannot reopen {}: {}; events kept in memory only", path_,
                  std::strerror(errno));
    write_failed_ = true;
    return;
  }
  spdlog::info("events: {}: {} bytes compacted to the {} events kept ({} bytes)", path_,
               file_bytes_, kept_.size(), bytes.size());
  file_bytes_ = bytes.size();
}

std::uint64_t EventLog::append(v1::JobEvent event, std::uint64_t report_offset) {
  event.set_sequence(next_++);
  report_offset_ = report_offset;
  if (fd_ >= 0 && !write_failed_) {
    buffer_.clear();
    put_record(buffer_, event, report_offset);
    if (!write_all(fd_, buffer_)) {
      spdlog::error("events: cannot write {}: {}; events kept in memory only", path_,
                    std::strerror(errno));
      write_failed_ = true;
    } else {
      file_bytes_ += buffer_.size();
    }
  }
  keep(std::move(event));
  if (!write_failed_ && file_bytes_ > kCompactBytes) compact();
  return next_ - 1;
}

const v1::JobEvent* EventLog::find(std::uint64_t sequence) const {
  if (kept_.empty() || sequence < kept_.front().sequence() || sequence >= next_) return nullptr;
  // Numbers are consecutive in the log.
  return &kept_[static_cast<std::size_t>(sequence - kept_.front().sequence())];
}

}  // namespace granflow::server
