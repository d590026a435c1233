#include "report.hpp"

#include <google/protobuf/io/coded_stream.h>
#include <spdlog/spdlog.h>
#include <unistd.h>

#include <fcntl.h>

#include <cerrno>
#include <cstring>
#include <stdexcept>
#include <vector>

namespace granflow::cli {

int open_report_file(const std::string& path) {
  const int fd = ::open(path.c_str(), O_RDWR | O_CREAT | O_APPEND | O_CLOEXEC, 0644);
  if (fd < 0) throw std::runtime_error("--report-file: cannot open '" + path + "': " + std::strerror(errno));
  // Where the last whole report ends: walk the sizes (varints) from the start.
  std::vector<char> bytes;
  {
    char buf[1 << 16];
    for (off_t at = 0;;) {
      const ssize_t n = ::pread(fd, buf, sizeof buf, at);
      if (n < 0 && errno == EINTR) continue;
      if (n <= 0) break;
      bytes.insert(bytes.end(), buf, buf + n);
      at += n;
    }
  }
  std::size_t whole = 0;
  for (std::size_t p = 0; p < bytes.size();) {
    std::uint64_t length = 0;
    int shift = 0;
    bool sized = false;
    while (p < bytes.size() && shift < 35) {
      const auto b = static_cast<unsigned char>(bytes[p++]);
      length |= static_cast<std::uint64_t>(b & 0x7f) << shift;
      shift += 7;
      if ((b & 0x80) == 0) {
        sized = true;
        break;
      }
    }
    if (!sized || bytes.size() - p < length) break;
    p += length;
    whole = p;
  }
  if (whole < bytes.size()) {
    spdlog::warn("--report-file {}: the last {} bytes are a report cut short; cut off",
                 path, bytes.size() - whole);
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
