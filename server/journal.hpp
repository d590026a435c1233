// The job journal: every job, its request and its state changes, in an
// embedded SQLite database (WAL mode, synchronous=FULL: a change is on disk
// when the call returns, so a server killed at any moment loses nothing it
// acknowledged).
//
// Tables:
//   jobs(seq, id, request_id, state, label, scene_name, request, scene_json,
//        created, started, finished, error, attempts, grains, threads,
//        result_bytes, result_sha256, progress, owner, files_removed)
// Request ids are unique per owner (an index on (owner, request_id)); a
// journal from before owners gains the column (empty) and the index on open.
//   transitions(job_id, state, time, message)   one row per state change
// `request` is the SubmitJobRequest as sent (binary protobuf), `scene_json`
// the resolved scene the engine runs, `progress` the latest Progress (binary),
// saved at most every few seconds.
//
// Thread-safe: one connection behind a mutex. Every write throws
// std::runtime_error with SQLite's reason when it fails ("database or disk is
// full"); what was committed before stays.
#pragma once

#include <sqlite3.h>

#include <cstdint>
#include <mutex>
#include <optional>
#include <string>
#include <vector>

#include "granflow/v1/service.pb.h"

namespace granflow::server {

// A job as journaled: the public Job plus what only the server needs.
struct JobRecord {
  v1::Job job;
  // The serialized v1::SubmitJobRequest and the resolved scene: read only
  // where asked for (with_request), empty once the job's files are removed.
  // (A row from before request_sha256 has its request in every read.)
  std::string request;
  std::string scene_json;  // empty for the jobs since the scene lives in JOB/scene.json
  std::string request_sha256;  // of the request as the server serializes it
  std::int64_t stored_bytes = -1;  // its directory's bytes when it ended; -1: not yet
  std::int64_t seq = 0;            // insertion order (paging)
};

class Journal {
 public:
  // Opens (creating if absent) the database at `path` and checks it (SQLite's
  // quick_check). Throws std::runtime_error, saying what is damaged.
  explicit Journal(const std::string& path);
  ~Journal();
  Journal(const Journal&) = delete;
  Journal& operator=(const Journal&) = delete;

  // Inserts a new job (state QUEUED) unless its owner's request id is already
  // taken, atomically. Returns the record stored under that request id: the new one,
  // or the existing one (`inserted` tells which).
  JobRecord insert(const JobRecord& record, bool* inserted);

  std::optional<JobRecord> find(const std::string& id, bool with_request = false) const;
  std::optional<JobRecord> find_by_request(const std::string& owner,
                                           const std::string& request_id) const;

  // Moves a job to `state` unless it is terminal already; records the
  // transition with `message`. Returns false (and changes nothing) when the
  // job is terminal or unknown. `job` carries the fields to store with it
  // (started, finished, error, attempts, threads, result_*).
  bool transition(const v1::Job& job, const std::string& message);

  // A write that changes nothing of the jobs (a heartbeat row): throws when the
  // journal cannot be written (a full disk, an I/O error).
  void probe();

  // The latest progress of a job (not a state change).
  void save_progress(const std::string& id, const v1::Progress& progress);

  // Jobs in the given states (all when empty) whose request id starts with
  // `request_id_prefix` (all when empty), of `owner` (everyone's when absent),
  // newest first, `limit` of them below `before_seq` (0: from the newest).
  std::vector<JobRecord> list(const std::vector<v1::JobState>& states, std::int64_t before_seq,
                              int limit, const std::string& request_id_prefix = {},
                              const std::optional<std::string>& owner = std::nullopt,
                              bool with_request = false) const;

  // Counts jobs in the given state.
  int count(v1::JobState state) const;

  // The bytes an owner's jobs keep: each ended job's files until they are
  // removed, and every job's request and scene in the journal.
  std::int64_t stored_bytes(const std::string& owner) const;
  // What a job's directory holds now that it has ended.
  void set_stored_bytes(const std::string& id, std::int64_t bytes);

  // Of `ids`, those with no row: job directories the journal does not know.
  std::vector<std::string> unknown(const std::vector<std::string>& ids) const;
  // Finished jobs (terminal) that ended before `finished_before` [unix s] and
  // still have their files, oldest first.
  std::vector<std::string> expired(double finished_before) const;
  // The job's files are gone (DeleteJob, retention) since `when`; its row stays.
  void set_files_removed(const std::string& id, double when);

  // One row per state change of a job, oldest first: (state, time, message).
  struct Transition {
    v1::JobState state;
    double time;
    std::string message;
  };
  std::vector<Transition> transitions(const std::string& id) const;

 private:
  void exec(const char* sql) const;
  void add_column(const char* name, const char* declaration);  // unless the table has it
  JobRecord read_row(sqlite3_stmt* st) const;

  sqlite3* db_ = nullptr;
  mutable std::mutex mutex_;
};

bool is_terminal(v1::JobState s);
const char* state_name(v1::JobState s);  // "queued", "running", ...
double unix_now();

}  // namespace granflow::server
