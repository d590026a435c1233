// The engine's reports as they arrive: delimited granflow.v1.EngineReport
// messages (each preceded by its size as a varint, engine_report.proto) in a
// byte stream that comes in pieces, from a pipe (the local executor) or from a
// file the engine appends to while the server follows it (Slurm).
#pragma once

#include <cstddef>
#include <cstdint>
#include <functional>
#include <string>

#include "granflow/v1/engine_report.pb.h"

namespace granflow::server {

class ReportReader {
 public:
  // A report larger than this is taken for garbage (a snapshot of the paper's
  // grid is ~100 kB).
  static constexpr std::uint32_t kMaxReportBytes = 64u << 20;

  // Takes the next bytes of the stream and calls `on_report` for every report
  // they complete, in order, with consumed() just past it. Returns false when
  // the stream is not reports (a size over kMaxReportBytes, a message that
  // does not parse); the reader then takes nothing more.
  bool feed(const char* data, std::size_t size,
            const std::function<void(const v1::EngineReport&, std::uint64_t consumed)>& on_report);

  // Bytes of the stream in whole reports handled so far: where a follower
  // that restarts goes on reading.
  std::uint64_t consumed() const { return consumed_; }
  // Bytes of an incomplete report held back.
  std::size_t held() const { return buffer_.size(); }
  bool broken() const { return broken_; }

 private:
  std::string buffer_;
  std::uint64_t consumed_ = 0;
  bool broken_ = false;
};

}  // namespace granflow::server
