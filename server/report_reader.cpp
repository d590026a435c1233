#include "report_reader.hpp"

#include "varint.hpp"

namespace granflow::server {

bool ReportReader::feed(
    const char* data, std::size_t size,
    const std::function<void(const v1::EngineReport&, std::uint64_t)>& on_report) {
  if (broken_) return false;
  buffer_.append(data, size);
  std::size_t at = 0;  // the start of the next report in buffer_
  while (!broken_) {
    std::uint64_t length = 0;
    std::size_t p = at;
    const VarintRead read = read_varint(buffer_, p, &length);
    if (read != VarintRead::ok) {
      broken_ = read == VarintRead::too_long;  // more than 5 bytes: not a 32-bit size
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
