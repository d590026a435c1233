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
    spdlog::error("events: cannot open {}: {}; events kept in memory only", path_, std::strerror(errno));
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
    kept_bytes_ += e.ByteSizeLong();
    kept_.push_back(std::move(e));
    while (kept_.size() > kKept || (kept_.size() > 1 && kept_bytes_ > kKeptBytes)) {
      kept_bytes_ -= kept_.front().ByteSizeLong();
      kept_.pop_front();
    }
  }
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
}

std::uint64_t EventLog::append(v1::JobEvent event, std::uint64_t report_offset) {
  event.set_sequence(next_++);
  report_offset_ = report_offset;
  if (fd_ >= 0 && !write_failed_) {
    buffer_.clear();
    put_varint(buffer_, event.ByteSizeLong());
    event.AppendToString(&buffer_);
    for (int k = 0; k < 8; ++k) buffer_.push_back(static_cast<char>((report_offset >> (8 * k)) & 0xff));
    const char* data = buffer_.data();
    std::size_t left = buffer_.size();
    while (left > 0) {
      const ssize_t w = ::write(fd_, data, left);
      if (w < 0 && errno == EINTR) continue;
      if (w <= 0) {
        spdlog::error("events: cannot write {}: {}; events kept in memory only", path_,
                      std::strerror(errno));
        write_failed_ = true;
        break;
      }
      data += w, left -= static_cast<std::size_t>(w);
    }
  }
  kept_bytes_ += event.ByteSizeLong();
  kept_.push_back(std::move(event));
  while (kept_.size() > kKept || (kept_.size() > 1 && kept_bytes_ > kKeptBytes)) {
    kept_bytes_ -= kept_.front().ByteSizeLong();
    kept_.pop_front();
  }
  return next_ - 1;
}

const v1::JobEvent* EventLog::find(std::uint64_t sequence) const {
  if (kept_.empty() || sequence < kept_.front().sequence() || sequence >= next_) return nullptr;
  // Numbers are consecutive in the log.
  return &kept_[static_cast<std::size_t>(sequence - kept_.front().sequence())];
}

}  // namespace granflow::server
