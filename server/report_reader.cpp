#include "report_reader.hpp"

namespace granflow::server {

bool ReportReader::feed(const char* data, std::size_t size,
                        const std::function<void(const v1::EngineReport&, std::uint64_t)>& on_report) {
  if (broken_) return false;
  buffer_.append(data, size);
  std::size_t at = 0;  // the start of the next report in buffer_
  while (!broken_) {
    // The size: a varint, 7 bits a byte, least significant first, at most 5 bytes.
    std::uint64_t length = 0;
    std::size_t p = at;
    int shift = 0;
    bool sized = false;
    while (p < buffer_.size() && shift < 35) {
      const auto b = static_cast<unsigned char>(buffer_[p++]);
      length |= static_cast<std::uint64_t>(b & 0x7f) << shift;
      shift += 7;
      if ((b & 0x80) == 0) {
        sized = true;
        break;
      }
    }
    if (!sized) {
      broken_ = shift >= 35;  // more than 5 bytes: not a 32-bit size
      break;
    }
    if (length > kMaxReportBytes) {
      broken_ = true;
      break;
    }
    if (buffer_.size() - p < length) break;  // the rest of it has not come yet
    v1::EngineReport report;
    if (!report.ParseFromArray(buffer_.data() + p, static_cast<int>(length))) {
      broken_ = true;
      break;
    }
    consumed_ += (p - at) + length;
    at = p + length;
    on_report(report, consumed_);
  }
  buffer_.erase(0, at);
  return !broken_;
}

}  // namespace granflow::server
