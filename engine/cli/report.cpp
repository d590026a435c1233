#include "report.hpp"

#include <google/protobuf/io/coded_stream.h>
#include <spdlog/spdlog.h>
#include <unistd.h>

#include <cerrno>
#include <cstring>

namespace granflow::cli {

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
