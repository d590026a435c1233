// A job's events, numbered and kept on disk as well as in memory.
//
// Every event of a job (its state changes, progress, snapshot parts) gets the
// next number (from 1) and is appended to DIR/events.bin before any watcher
// sees it, with the offset in the engine's report stream that it was made
// from. A server that restarts loads the file and goes on with the same
// numbers and, for a run that outlived it (Slurm), from the same place in the
// report file: no report is turned into events twice, none is skipped. A
// watcher that comes back (WatchJobRequest.from_sequence) gets the events it
// missed, once, if they are still kept in memory (the last kKept, at most
// kKeptBytes); one further behind gets the job's state instead.
//
// Record: varint length, the JobEvent, 8 bytes (little endian) of report
// offset. A record cut short at the end (a server killed while writing it) is
// dropped when the file is loaded, and the file cut back to the last whole one.
//
// The file is bounded: what a watcher coming back can be sent is what is kept
// (the last kKept events, at most kKeptBytes), so when the file passes
// kCompactBytes it is written again with those alone (through a temporary
// file and a rename), and a restart or a late watcher reads at most that. A
// job's events are its state changes (a few), a progress report every 2 s
// (~150 bytes: a 6-hour run makes 1.6 MB) and, if it sends snapshots, each
// frame's fields in parts (bins x fields x 8 bytes per frame): the snapshots
// are what made a log of 143 MB, and they are what the bound drops first.
// Not thread-safe: the job manager calls it with its lock held.
#pragma once

#include <cstdint>
#include <deque>
#include <string>
#include <vector>

#include "granflow/v1/service.pb.h"

namespace granflow::server {

class EventLog {
 public:
  static constexpr std::size_t kKept = 2048;
  static constexpr std::size_t kKeptBytes = 16u << 20;
  static constexpr std::uint64_t kCompactBytes = 2 * kKeptBytes + (1u << 20);

  // Opens (creating) `path` and loads what it holds. An empty path: memory only.
  // read_only: a finished job's log, loaded to be read (not created when
  // missing, a cut-short tail left as it is; append() keeps to memory).
  explicit EventLog(std::string path, bool read_only = false);
  ~EventLog();
  EventLog(const EventLog&) = delete;
  EventLog& operator=(const EventLog&) = delete;

  // Numbers `event`, writes it to the file (an error there is logged once and
  // the log goes on in memory), keeps it; returns its number.
  std::uint64_t append(v1::JobEvent event, std::uint64_t report_offset);

  std::uint64_t next() const { return next_; }  // the number the next event gets
  std::uint64_t report_offset() const { return report_offset_; }  // of the last event
  // The first number still kept (next() when none is).
  std::uint64_t first_kept() const { return kept_.empty() ? next_ : kept_.front().sequence(); }
  // The kept event numbered `sequence`, or nullptr.
  const v1::JobEvent* find(std::uint64_t sequence) const;

 private:
  void load();
  void compact();  // the file written again with the kept events alone
  void keep(v1::JobEvent event);  // into kept_, within kKept and kKeptBytes
  std::string path_;
  std::uint64_t file_bytes_ = 0;
  bool read_only_ = false;
  int fd_ = -1;
  bool write_failed_ = false;
  std::uint64_t next_ = 1;
  std::uint64_t report_offset_ = 0;
  std::deque<v1::JobEvent> kept_;
  std::size_t kept_bytes_ = 0;
  std::string buffer_;  // one record, reused
};

}  // namespace granflow::server
