#include "report.hpp"

#include <google/protobuf/io/coded_stream.h>
#include <spdlog/spdlog.h>
#include <unistd.h>

#include <fcntl.h>

#include <cerrno>
#include <cstring>
#include <stdexcept>

namespace granflow::cli {

int open_report_file(const std::string& path) {
  const int fd = ::open(path.c_str(), O_RDWR | O_CREAT | O_APPEND | O_CLOEXEC, 0644);
  if (fd < 0) throw std::runtime_error("--report-file: cannot open '" + path + "': " + std::strerror(errno));
  // Where the last whole report ends: from the start, read each size (a
  // varint) and step over its report.
  const off_t end = ::lseek(fd, 0, SEEK_END);
  if (end < 0) throw std::runtime_error("--report-file: cannot seek '" + path + "': " + std::strerror(errno));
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
    spdlog::warn("--report-file {}: the last {} bytes are a report cut short; cut off", path, size - whole);
    if (::ftruncate(fd, static_cast<off_t>(whole)) != 0)
      throw std::runtime_error("--report-file: cannot cut '" + path + "' back: " + std::strerror(errno));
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

}  // namespace granflow::cli
