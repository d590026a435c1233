#include "journal.hpp"

#include <chrono>
#include <stdexcept>

namespace granflow::server {
namespace {

// A prepared statement that finalizes itself.
class Statement {
 public:
  Statement(sqlite3* db, const char* sql) : db_(db) {
    if (sqlite3_prepare_v2(db, sql, -1, &st_, nullptr) != SQLITE_OK)
      throw std::runtime_error(std::string("journal: ") + sqlite3_errmsg(db) + " in: " + sql);
  }
  ~Statement() { sqlite3_finalize(st_); }
  Statement(const Statement&) = delete;
  Statement& operator=(const Statement&) = delete;

  Statement& text(int i, const std::string& s) {
    check(sqlite3_bind_text(st_, i, s.data(), static_cast<int>(s.size()), SQLITE_TRANSIENT));
    return *this;
  }
  Statement& blob(int i, const std::string& s) {
    check(sqlite3_bind_blob(st_, i, s.data(), static_cast<int>(s.size()), SQLITE_TRANSIENT));
    return *this;
  }
  Statement& real(int i, double v) {
    check(sqlite3_bind_double(st_, i, v));
    return *this;
  }
  Statement& integer(int i, std::int64_t v) {
    check(sqlite3_bind_int64(st_, i, v));
    return *this;
  }
  // SQLITE_ROW: true; SQLITE_DONE: false; anything else throws.
  bool step() {
    const int rc = sqlite3_step(st_);
    if (rc == SQLITE_ROW) return true;
    if (rc == SQLITE_DONE) return false;
    throw std::runtime_error(std::string("journal: ") + sqlite3_errmsg(db_));
  }
  sqlite3_stmt* get() const { return st_; }

 private:
  void check(int rc) const {
    if (rc != SQLITE_OK) throw std::runtime_error(std::string("journal: ") + sqlite3_errmsg(db_));
  }
  sqlite3* db_;
  sqlite3_stmt* st_ = nullptr;
};

std::string column_text(sqlite3_stmt* st, int i) {
  const auto* p = reinterpret_cast<const char*>(sqlite3_column_text(st, i));
  return p ? std::string(p, static_cast<std::size_t>(sqlite3_column_bytes(st, i))) : std::string();
}

std::string column_blob(sqlite3_stmt* st, int i) {
  const auto* p = static_cast<const char*>(sqlite3_column_blob(st, i));
  return p ? std::string(p, static_cast<std::size_t>(sqlite3_column_bytes(st, i))) : std::string();
}

// A job's columns. The request and the resolved scene (megabytes for a scene
// of explicit grains) are read only where asked for (kWithRequest); the other
// reads leave them NULL, except the request of a row from before
// request_sha256, which the comparison of a retried submit needs.
#define GRANFLOW_JOB_COLUMNS(request, scene)                                             \
  "seq, id, request_id, state, label, scene_name, " request ", " scene ", created, started, " \
  "finished, error, attempts, grains, threads, result_bytes, result_sha256, progress, owner, " \
  "files_removed, slurm_job_id, request_sha256, stored_bytes, bed, ranks"
constexpr const char* kColumns =
    GRANFLOW_JOB_COLUMNS("CASE WHEN request_sha256 = '' THEN request END", "NULL");
constexpr const char* kWithRequest = GRANFLOW_JOB_COLUMNS("request", "scene_json");
#undef GRANFLOW_JOB_COLUMNS
const char* columns(bool with_request) { return with_request ? kWithRequest : kColumns; }

// BEGIN IMMEDIATE ... COMMIT, rolled back if an exception leaves the scope.
class Transaction {
 public:
  explicit Transaction(sqlite3* db) : db_(db) { run("BEGIN IMMEDIATE"); }
  ~Transaction() {
    if (!done_) sqlite3_exec(db_, "ROLLBACK", nullptr, nullptr, nullptr);
  }
  void commit() {
    run("COMMIT");
    done_ = true;
  }

 private:
  void run(const char* sql) {
    char* err = nullptr;
    if (sqlite3_exec(db_, sql, nullptr, nullptr, &err) != SQLITE_OK) {
      const std::string msg = err ? err : "unknown error";
      sqlite3_free(err);
      throw std::runtime_error("journal: " + msg);
    }
  }
  sqlite3* db_;
  bool done_ = false;
};

}  // namespace

bool is_terminal(v1::JobState s) {
  return s == v1::SUCCEEDED || s == v1::FAILED || s == v1::CANCELLED;
}

const char* state_name(v1::JobState s) {
  switch (s) {
    case v1::QUEUED: return "queued";
    case v1::RUNNING: return "running";
    case v1::SUCCEEDED: return "succeeded";
    case v1::FAILED: return "failed";
    case v1::CANCELLED: return "cancelled";
    default: return "unspecified";
  }
}

double unix_now() {
  return std::chrono::duration<double>(std::chrono::system_clock::now().time_since_epoch())
      .count();
}

Journal::Journal(const std::string& path) {
  if (sqlite3_open_v2(path.c_str(), &db_, SQLITE_OPEN_READWRITE | SQLITE_OPEN_CREATE, nullptr) !=
      SQLITE_OK) {
    const std::string msg = db_ ? sqlite3_errmsg(db_) : "out of memory";
    sqlite3_close(db_);
    throw std::runtime_error("journal: cannot open '" + path + "': " + msg);
  }
  sqlite3_busy_timeout(db_, 5000);
  // One server per data directory: the journal is this connection's alone.
  // Exclusive locking also keeps WAL mode's index in memory (no -shm file), so
  // a journal on a full disk still opens and serves reads.
  exec("PRAGMA locking_mode=EXCLUSIVE");
  exec("PRAGMA journal_mode=WAL");
  {
    Statement q(db_, "PRAGMA quick_check");
    std::string problems;
    while (q.step()) {
      const std::string line = column_text(q.get(), 0);
      if (line != "ok") problems += (problems.empty() ? "" : "; ") + line;
    }
    if (!problems.empty())
      throw std::runtime_error("journal: '" + path + "' is damaged (SQLite's quick_check: " +
                               problems.substr(0, 500) + ")");
  }
  exec("PRAGMA synchronous=FULL");
  exec(
      "CREATE TABLE IF NOT EXISTS jobs ("
      " seq INTEGER PRIMARY KEY AUTOINCREMENT,"
      " id TEXT NOT NULL UNIQUE,"
      " request_id TEXT NOT NULL DEFAULT '',"
      " state INTEGER NOT NULL,"
      " label TEXT NOT NULL DEFAULT '',"
      " scene_name TEXT NOT NULL DEFAULT '',"
      " request BLOB NOT NULL,"
      " scene_json TEXT NOT NULL,"
      " created REAL NOT NULL, started REAL NOT NULL DEFAULT 0, finished REAL NOT NULL DEFAULT 0,"
      " error TEXT NOT NULL DEFAULT '',"
      " attempts INTEGER NOT NULL DEFAULT 0, grains INTEGER NOT NULL DEFAULT 0,"
      " threads INTEGER NOT NULL DEFAULT 0, result_bytes INTEGER NOT NULL DEFAULT 0,"
      " result_sha256 TEXT NOT NULL DEFAULT '', progress BLOB)");
  // Columns added since the first journals, each empty in the rows before it.
  add_column("owner", "TEXT NOT NULL DEFAULT ''");
  add_column("files_removed", "REAL NOT NULL DEFAULT 0");
  add_column("slurm_job_id", "TEXT NOT NULL DEFAULT ''");
  add_column("request_sha256", "TEXT NOT NULL DEFAULT ''");
  add_column("stored_bytes", "INTEGER NOT NULL DEFAULT -1");
  add_column("bed", "TEXT NOT NULL DEFAULT ''");
  add_column("ranks", "INTEGER NOT NULL DEFAULT 1");
  // Request ids unique per owner (they were unique on the server).
  exec("DROP INDEX IF EXISTS jobs_request_id");
  exec(
      "CREATE UNIQUE INDEX IF NOT EXISTS jobs_owner_request_id ON jobs(owner, request_id) "
      "WHERE request_id <> ''");
  exec("CREATE INDEX IF NOT EXISTS jobs_owner ON jobs(owner, seq)");
  exec("CREATE INDEX IF NOT EXISTS jobs_state ON jobs(state)");
  exec("CREATE TABLE IF NOT EXISTS heartbeat (id INTEGER PRIMARY KEY, time REAL NOT NULL)");
  exec(
      "CREATE TABLE IF NOT EXISTS transitions ("
      " job_id TEXT NOT NULL, state INTEGER NOT NULL, time REAL NOT NULL,"
      " message TEXT NOT NULL DEFAULT '')");
}

Journal::~Journal() { sqlite3_close(db_); }

void Journal::add_column(const char* name, const char* declaration) {
  {
    Statement q(db_, "SELECT name FROM pragma_table_info('jobs')");
    while (q.step())
      if (column_text(q.get(), 0) == name) return;
  }
  exec((std::string("ALTER TABLE jobs ADD COLUMN ") + name + " " + declaration).c_str());
}

void Journal::exec(const char* sql) const {
  char* err = nullptr;
  if (sqlite3_exec(db_, sql, nullptr, nullptr, &err) != SQLITE_OK) {
    const std::string msg = err ? err : "unknown error";
    sqlite3_free(err);
    throw std::runtime_error("journal: " + msg + " in: " + sql);
  }
}

JobRecord Journal::read_row(sqlite3_stmt* st) const {
  JobRecord r;
  r.seq = sqlite3_column_int64(st, 0);
  v1::Job& j = r.job;
  j.set_id(column_text(st, 1));
  j.set_request_id(column_text(st, 2));
  j.set_state(static_cast<v1::JobState>(sqlite3_column_int(st, 3)));
  j.set_label(column_text(st, 4));
  j.set_scene_name(column_text(st, 5));
  r.request = column_blob(st, 6);
  r.scene_json = column_text(st, 7);
  j.set_created(sqlite3_column_double(st, 8));
  j.set_started(sqlite3_column_double(st, 9));
  j.set_finished(sqlite3_column_double(st, 10));
  j.set_error(column_text(st, 11));
  j.set_attempts(static_cast<std::uint32_t>(sqlite3_column_int(st, 12)));
  j.set_grains(static_cast<std::uint64_t>(sqlite3_column_int64(st, 13)));
  j.set_threads(static_cast<std::uint32_t>(sqlite3_column_int(st, 14)));
  j.set_result_bytes(static_cast<std::uint64_t>(sqlite3_column_int64(st, 15)));
  j.set_result_sha256(column_text(st, 16));
  const std::string progress = column_blob(st, 17);
  if (!progress.empty()) j.mutable_progress()->ParseFromString(progress);
  j.set_owner(column_text(st, 18));
  j.set_files_removed(sqlite3_column_double(st, 19));
  j.set_slurm_job_id(column_text(st, 20));
  r.request_sha256 = column_text(st, 21);
  r.stored_bytes = sqlite3_column_int64(st, 22);
  j.set_bed(column_text(st, 23));
  j.set_ranks(static_cast<std::uint32_t>(sqlite3_column_int(st, 24)));
  return r;
}

JobRecord Journal::insert(const JobRecord& record, bool* inserted) {
  std::lock_guard lock(mutex_);
  Transaction tx(db_);
  const v1::Job& j = record.job;
  if (!j.request_id().empty()) {
    Statement q(db_, (std::string("SELECT ") + kColumns +
                      " FROM jobs WHERE owner = ? AND request_id = ?").c_str());
    q.text(1, j.owner()).text(2, j.request_id());
    if (q.step()) {
      *inserted = false;
      return read_row(q.get());
    }
  }
  Statement ins(db_,
                "INSERT INTO jobs (id, request_id, state, label, scene_name, request, scene_json,"
                " created, grains, threads, owner, request_sha256, ranks)"
                " VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)");
  ins.text(1, j.id())
      .text(2, j.request_id())
      .integer(3, j.state())
      .text(4, j.label())
      .text(5, j.scene_name())
      .blob(6, record.request)
      .text(7, record.scene_json)
      .real(8, j.created())
      .integer(9, static_cast<std::int64_t>(j.grains()))
      .integer(10, j.threads())
      .text(11, j.owner())
      .text(12, record.request_sha256)
      .integer(13, j.ranks());
  ins.step();
  const std::int64_t seq = sqlite3_last_insert_rowid(db_);
  Statement tr(db_, "INSERT INTO transitions (job_id, state, time, message) VALUES (?, ?, ?, ?)");
  tr.text(1, j.id()).integer(2, j.state()).real(3, j.created()).text(4, "submitted");
  tr.step();
  tx.commit();
  *inserted = true;
  JobRecord out = record;
  out.seq = seq;
  return out;
}

std::optional<JobRecord> Journal::find(const std::string& id, bool with_request) const {
  std::lock_guard lock(mutex_);
  Statement q(db_,
              (std::string("SELECT ") + columns(with_request) + " FROM jobs WHERE id = ?").c_str());
  q.text(1, id);
  if (!q.step()) return std::nullopt;
  return read_row(q.get());
}

std::optional<JobRecord> Journal::find_by_request(const std::string& owner,
                                                  const std::string& request_id) const {
  std::lock_guard lock(mutex_);
  Statement q(db_, (std::string("SELECT ") + kColumns +
                    " FROM jobs WHERE owner = ? AND request_id = ?").c_str());
  q.text(1, owner).text(2, request_id);
  if (!q.step()) return std::nullopt;
  return read_row(q.get());
}

bool Journal::transition(const v1::Job& j, const std::string& message) {
  std::lock_guard lock(mutex_);
  Transaction tx(db_);
  Statement up(db_,
               "UPDATE jobs SET state = ?, started = ?, finished = ?, error = ?, attempts = ?,"
               " threads = ?, result_bytes = ?, result_sha256 = ?, progress = ?, slurm_job_id = ?,"
               " bed = ? WHERE id = ? AND state NOT IN (3, 4, 5)");
  static_assert(v1::SUCCEEDED == 3 && v1::FAILED == 4 && v1::CANCELLED == 5);
  up.integer(1, j.state())
      .real(2, j.started())
      .real(3, j.finished())
      .text(4, j.error())
      .integer(5, j.attempts())
      .integer(6, j.threads())
      .integer(7, static_cast<std::int64_t>(j.result_bytes()))
      .text(8, j.result_sha256())
      .blob(9, j.progress().SerializeAsString())
      .text(10, j.slurm_job_id())
      .text(11, j.bed())
      .text(12, j.id());
  up.step();
  if (sqlite3_changes(db_) == 0) return false;
  Statement tr(db_, "INSERT INTO transitions (job_id, state, time, message) VALUES (?, ?, ?, ?)");
  tr.text(1, j.id()).integer(2, j.state()).real(3, unix_now()).text(4, message);
  tr.step();
  tx.commit();
  return true;
}

void Journal::probe() {
  std::lock_guard lock(mutex_);
  Transaction tx(db_);
  Statement up(db_, "INSERT OR REPLACE INTO heartbeat (id, time) VALUES (1, ?)");
  up.real(1, unix_now());
  up.step();
  tx.commit();
}

void Journal::save_progress(const std::string& id, const v1::Progress& progress) {
  std::lock_guard lock(mutex_);
  Statement up(db_, "UPDATE jobs SET progress = ? WHERE id = ? AND state = 2");
  up.blob(1, progress.SerializeAsString()).text(2, id);
  up.step();
}

std::vector<JobRecord> Journal::list(const std::vector<v1::JobState>& states,
                                     std::int64_t before_seq, int limit,
                                     const std::string& request_id_prefix,
                                     const std::optional<std::string>& owner,
                                     bool with_request) const {
  std::lock_guard lock(mutex_);
  std::string sql = std::string("SELECT ") + columns(with_request) + " FROM jobs WHERE seq < ?";
  if (!states.empty()) {
    sql += " AND state IN (";
    for (std::size_t i = 0; i < states.size(); ++i) sql += i ? ", ?" : "?";
    sql += ")";
  }
  // substr and length both count characters, so the comparison is exact.
  if (!request_id_prefix.empty()) sql += " AND substr(request_id, 1, length(?)) = ?";
  if (owner) sql += " AND owner = ?";
  sql += " ORDER BY seq DESC LIMIT ?";
  Statement q(db_, sql.c_str());
  int k = 1;
  q.integer(k++, before_seq > 0 ? before_seq : INT64_MAX);
  for (v1::JobState s : states) q.integer(k++, s);
  if (!request_id_prefix.empty()) q.text(k++, request_id_prefix), q.text(k++, request_id_prefix);
  if (owner) q.text(k++, *owner);
  q.integer(k, limit);
  std::vector<JobRecord> out;
  while (q.step()) out.push_back(read_row(q.get()));
  return out;
}

int Journal::count(v1::JobState state) const {
  std::lock_guard lock(mutex_);
  Statement q(db_, "SELECT COUNT(*) FROM jobs WHERE state = ?");
  q.integer(1, state);
  q.step();
  return sqlite3_column_int(q.get(), 0);
}

std::vector<std::string> Journal::unknown(const std::vector<std::string>& ids) const {
  std::lock_guard lock(mutex_);
  Statement q(db_, "SELECT 1 FROM jobs WHERE id = ?");
  std::vector<std::string> out;
  for (const std::string& id : ids) {
    sqlite3_reset(q.get());
    q.text(1, id);
    if (!q.step()) out.push_back(id);
  }
  return out;
}

std::vector<std::string> Journal::expired(double finished_before) const {
  std::lock_guard lock(mutex_);
  Statement q(db_, "SELECT id FROM jobs WHERE state IN (3, 4, 5) AND finished > 0 AND finished < ? "
                   "AND files_removed = 0 ORDER BY seq");
  q.real(1, finished_before);
  std::vector<std::string> out;
  while (q.step()) out.push_back(column_text(q.get(), 0));
  return out;
}

void Journal::set_files_removed(const std::string& id, double when) {
  std::lock_guard lock(mutex_);
  // The request and the scene go with the files: the row keeps the request's
  // SHA-256, which a retried submit is compared with.
  Statement up(db_,
               "UPDATE jobs SET files_removed = ?, request = X'', scene_json = '' WHERE id = ?");
  up.real(1, when).text(2, id);
  up.step();
}

std::int64_t Journal::stored_bytes(const std::string& owner) const {
  std::lock_guard lock(mutex_);
  // A job's files (what it left in its directory when it ended; its result
  // for a row from before stored_bytes) until they are removed, and its rows
  // here whatever its state.
  Statement q(db_,
              "SELECT COALESCE(SUM(CASE WHEN files_removed = 0 THEN"
              " (CASE WHEN stored_bytes >= 0 THEN stored_bytes ELSE result_bytes END) ELSE 0 END"
              " + length(request) + length(scene_json)), 0) FROM jobs WHERE owner = ?");
  q.text(1, owner);
  q.step();
  return sqlite3_column_int64(q.get(), 0);
}

void Journal::set_stored_bytes(const std::string& id, std::int64_t bytes) {
  std::lock_guard lock(mutex_);
  Statement up(db_, "UPDATE jobs SET stored_bytes = ? WHERE id = ?");
  up.integer(1, bytes).text(2, id);
  up.step();
}

std::vector<Journal::Transition> Journal::transitions(const std::string& id) const {
  std::lock_guard lock(mutex_);
  Statement q(db_, "SELECT state, time, message FROM transitions WHERE job_id = ? ORDER BY rowid");
  q.text(1, id);
  std::vector<Transition> out;
  while (q.step())
    out.push_back({static_cast<v1::JobState>(sqlite3_column_int(q.get(), 0)),
                   sqlite3_column_double(q.get(), 1), column_text(q.get(), 2)});
  return out;
}

}  // namespace granflow::server
