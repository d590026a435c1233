// The run driver's checkpoints (driver.hpp, "Checkpoints"): writing them and
// resuming from one.
#include <fcntl.h>
#include <omp.h>
#include <spdlog/spdlog.h>
#include <sys/file.h>
#include <unistd.h>

#include <cerrno>
#include <chrono>
#include <cstring>
#include <filesystem>

#include "driver_impl.hpp"
#include "granflow/h5_copy.hpp"

namespace granflow::run {
namespace {

std::string hex(std::uint64_t v) { return fmt::format("{:016x}", v); }

}  // namespace

// The exclusive lock on PATH.lock for the run's life (released by the kernel
// however the process ends).
void lock_checkpoint(const std::string& checkpoint) {
  const std::string path = checkpoint + ".lock";
  const int fd = ::open(path.c_str(), O_RDWR | O_CREAT | O_CLOEXEC, 0644);
  if (fd < 0)
    throw std::runtime_error("cannot open the checkpoint lock " + path + ": " +
                             std::strerror(errno));
  for (int waited = 0; ::flock(fd, LOCK_EX | LOCK_NB) != 0; ++waited) {
    if (errno != EWOULDBLOCK && errno != EINTR)
      throw std::runtime_error("cannot lock " + path + ": " + std::strerror(errno));
    if (waited == 0) spdlog::warn("{} is locked by another engine; waiting up to 60 s", path);
    if (waited >= 600)
      throw std::runtime_error("another granflow-engine holds " + path +
                               " (the same checkpoint); it did not end within 60 s");
    ::usleep(100000);
  }
  // fd stays open: the lock lives as long as the process.
}

CheckpointSections Driver::Impl::checkpoint_sections() {
  CheckpointSections sections;
  {
    StateWriter w;
    sim_->save_state(w);  // first: it rebuilds the neighbour lists (and may wrap grains)
    sections["SIM "] = w.take();
  }
  {
    StateWriter w;
    w.u32(kRunStateVersion);
    w.u64(fnv1a64(json_));
    w.str(scene().name);
    w.i64(checkpoint_every_);
    w.i64(omp_get_max_threads());
    sections["META"] = w.take();
  }
  {
    StateWriter w;
    w.u32(kRunStateVersion);
    w.i64(step_);
    w.u8(static_cast<std::uint8_t>(phase_));
    w.i64(open_step_);
    w.boolean(out_ != nullptr);
    if (out_) out_->layout().save_state(w);
    sections["RUN "] = w.take();
  }
  if (channel_) {
    StateWriter w;
    channel_->save_state(w);
    sections["CHAN"] = w.take();
  }
  if (measurements_) {
    StateWriter w;
    measurements_->save_state(w);
    sections["MEAS"] = w.take();
  }
  return sections;
}

void Driver::Impl::write_checkpoint() {
  const auto t = std::chrono::steady_clock::now();
  // Over ranks the split run is gathered into rank 0's whole set (its
  // history and its lists too), which rank 0 saves, and split again from it,
  // as a run resumed from the checkpoint on as many ranks splits it: the two
  // go on alike, bit for bit.
  const bool over_ranks = split_;
  if (over_ranks) gather(true);
  if (!lead()) {
    last_checkpoint_step_ = step_;
    // Not split (one process's settling on every rank alike), every rank's
    // whole set takes the rebuild rank 0's save_state() may make, so that they
    // stay alike.
    if (!over_ranks) {
      StateWriter w;
      sim_->save_state(w);
    }
    if (over_ranks) resplit();
    return;
  }
  const CheckpointSections sections = checkpoint_sections();
  if (over_ranks) resplit();
  const std::uint64_t bytes = write_checkpoint_file(options_.checkpoint, sections);
  last_checkpoint_step_ = step_;
  const double seconds =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - t).count();
  spdlog::info("checkpoint at step {} ({} t {:.4g}): {} bytes in {:.3f} s", step_,
               phase_ == Phase::flow ? "flow" : "settling", sim_->time(), bytes, seconds);
  observer_.checkpointed(Checkpointed{step_, phase_ == Phase::flow, sim_->time(), bytes});
  write_partial_summary();
}

// The summary of the output as far as it is written, read through this
// process's own handle on the file (HDF5 shares one open file between the
// writer and this read-only open, so nothing needs flushing and no other
// process ever reads a file being written). A failure costs the summary, never
// the run.
void Driver::Impl::write_partial_summary() {
  if (options_.partial_summary.empty() || !out_) return;
  const auto t = std::chrono::steady_clock::now();
  try {
    write_summary(options_.out_path, options_.partial_summary);
  } catch (const std::exception& e) {
    spdlog::warn("partial summary {} not written: {}", options_.partial_summary, e.what());
    return;
  }
  spdlog::info("partial summary {} at flow t {:.4g} in {:.3f} s", options_.partial_summary,
               sim_->time(),
               std::chrono::duration<double>(std::chrono::steady_clock::now() - t).count());
}

CheckpointSections Driver::Impl::from_lead(const CheckpointSections& sections,
                                           std::initializer_list<const char*> tags) const {
  if (!ranks_) return sections;
  std::string bytes;
  if (lead()) {
    StateWriter w;
    for (const char* tag : tags)
      if (const auto at = sections.find(tag); at != sections.end()) w.str(tag), w.str(at->second);
    bytes = w.take();
  }
  bytes = ranks_->broadcast_bytes(std::move(bytes));
  if (lead()) return sections;
  CheckpointSections out;
  StateReader r(bytes, "the sections rank 0 read");
  while (r.remaining() > 0) {
    std::string tag = r.str();
    out[tag] = r.str();
  }
  return out;
}

void Driver::Impl::resume() {
  const std::string& path = options_.checkpoint;
  // Over ranks rank 0 reads the file, and the others take the sections they
  // need from it: the whole set (SIM) and the measurements (MEAS) are rank
  // 0's alone.
  const CheckpointSections sections =
      from_lead(lead() ? read_checkpoint_file(path) : CheckpointSections(),
                {"META", "RUN ", "CHAN"});
  const std::string where = "checkpoint " + path;
  {
    StateReader r(section(sections, "META", path), where + ", META");
    if (const std::uint32_t v = r.u32(); v != kRunStateVersion)
      r.fail("run state version " + std::to_string(v) + ", this engine writes " +
             std::to_string(kRunStateVersion) +
             " (a checkpoint of another granflow version: run the scene afresh)");
    const std::uint64_t hash = r.u64();
    const std::string name = r.str();
    if (hash != fnv1a64(json_))
      throw UsageError(where + " is of another scene: its scene '" + name + "' has hash " +
                       hex(hash) + ", this run's scene '" + scene().name + "' has hash " +
                       hex(fnv1a64(json_)) + " (the hash of the scene JSON text)");
    const std::int64_t every = r.i64(), threads = r.i64();
    if (every != checkpoint_every_)
      spdlog::warn(
          "{} was written every {} steps, this run checkpoints every {}: the resumed run will "
          "not repeat an uninterrupted run of either schedule bit for bit",
          where, every, checkpoint_every_);
    if (threads != omp_get_max_threads())
      spdlog::warn(
          "{} was written with {} threads, this run has {}: the sums of forces go in another "
          "order, so the resumed run matches an uninterrupted one only to round-off",
          where, threads, omp_get_max_threads());
    r.expect_end();
  }
  bool has_file = false;
  H5mdLayout layout;
  {
    StateReader r(section(sections, "RUN ", path), where + ", RUN");
    if (const std::uint32_t v = r.u32(); v != kRunStateVersion)
      r.fail("run state version " + std::to_string(v));
    step_ = r.i64();
    const std::uint8_t phase = r.u8();
    if (phase > 1) r.fail("phase " + std::to_string(phase));
    phase_ = static_cast<Phase>(phase);
    open_step_ = r.i64();
    has_file = r.boolean();
    if (has_file) layout = H5mdLayout::restore_state(r);
    r.expect_end();
    if (phase_ == Phase::flow && !has_file) r.fail("a flow without an output file");
    if (scene().channel.has_value() == (sections.count("CHAN") == 0))
      r.fail("a channel section that does not fit the scene");
  }
  // Over ranks the whole set is rank 0's (the split that follows sends the
  // others their share).
  if (lead()) {
    StateReader r(section(sections, "SIM ", path), where + ", SIM");
    sim_->restore_state(r);
  }
  if (scene().channel) {
    channel_ = std::make_unique<ChannelProtocol>(*sim_);
    StateReader r(section(sections, "CHAN", path), where + ", CHAN");
    channel_->restore_state(r);
    if ((channel_->phase() == ChannelPhase::flowing) != (phase_ == Phase::flow))
      r.fail("the channel's phase differs from the run's");
  }
  if (phase_ == Phase::flow && lead()) {
    if (channel_) {
      measurements_ = std::make_unique<measure::Measurements>(scene(), sim_->box());
      StateReader r(section(sections, "MEAS", path), where + ", MEAS");
      measurements_->restore_state(r);
    }
    if (!std::filesystem::exists(options_.out_path))
      throw std::runtime_error("cannot resume: the output file " + options_.out_path +
                               " of the checkpoint's run is missing");
    out_ = H5mdWriter::reopen(options_.out_path, layout, writer_options());
    if (measurements_) measurements_->open(*out_);
  }
  last_checkpoint_step_ = step_;
  spdlog::info(
      "resuming from {} at step {} ({}, t {:.4g}){}", path, step_,
      phase_ == Phase::flow ? "flow" : "settling", sim_->time(),
      out_ ? fmt::format(": {} frames kept in {}", out_->frames(), options_.out_path)
           : std::string());
}

// ---------------------------------------------------------------- settled beds

namespace {
constexpr std::uint32_t kBedVersion = 1;
}  // namespace

bool Driver::Impl::take_bed() {
  std::error_code ec;
  std::filesystem::create_directories(options_.bed_cache, ec);
  const std::string lock = options_.bed_cache + "/" + options_.bed_key + ".lock";
  bed_lock_fd_ = ::open(lock.c_str(), O_RDWR | O_CREAT | O_CLOEXEC, 0644);
  if (bed_lock_fd_ < 0) {
    spdlog::warn("bed cache: cannot open {}: {}; settling without the cache", lock,
                 std::strerror(errno));
    return false;
  }
  // Another run settling this bed holds the lock: wait for its bed (or for it
  // to end without one), unless this run is asked to stop meanwhile.
  for (bool said = false; ::flock(bed_lock_fd_, LOCK_EX | LOCK_NB) != 0;) {
    if (errno != EWOULDBLOCK && errno != EINTR) {
      spdlog::warn("bed cache: cannot lock {}: {}; settling without the cache", lock,
                   std::strerror(errno));
      ::close(bed_lock_fd_);
      bed_lock_fd_ = -1;
      return false;
    }
    if (observer_.stop_signal() != 0) {
      ::close(bed_lock_fd_);
      bed_lock_fd_ = -1;
      return false;
    }
    if (!said)
      spdlog::info("bed cache: another run settles bed {}; waiting for it", options_.bed_key);
    said = true;
    ::usleep(200000);
  }
  const std::string path = bed_path();
  if (!std::filesystem::exists(path)) {
    bed_wanted_ = true;  // this run settles it, and stores it once settled
    spdlog::info("bed cache: no bed {} yet: settling it here", options_.bed_key);
    return false;
  }
  try {
    const CheckpointSections sections = read_checkpoint_file(path);
    read_bed(sections, path);
    // Over ranks the others take what they need of the bed from this rank.
    if (ranks_)
      for (const char* tag : {"BED ", "RUN ", "CHAN"}) bed_sections_[tag] = sections.at(tag);
  } catch (const std::exception& e) {
    // A bed that does not read is settled again (and stored anew) rather
    // than trusted; the run starts from its own fill.
    spdlog::warn("bed cache: {} cannot be used ({}); settling here", path, e.what());
    sim_.emplace(Scene(sim_->scene()));
    channel_.reset();
    step_ = 0;
    bed_wanted_ = true;
    return false;
  }
  ::close(bed_lock_fd_);  // nothing to store: the lock is for the run that settles
  bed_lock_fd_ = -1;
  std::filesystem::last_write_time(path, std::filesystem::file_time_type::clock::now(),
                                   ec);  // in use
  spdlog::info("bed cache: reusing bed {} (settling from step {}, t {:.4g})", options_.bed_key,
               step_, sim_->time());
  observer_.bed(BedUsed{options_.bed_key, true});
  return true;
}

void Driver::Impl::read_bed(const CheckpointSections& sections, const std::string& path) {
  const std::string where = "bed " + path;
  {
    StateReader r(section(sections, "BED ", path), where + ", BED");
    if (const std::uint32_t v = r.u32(); v != kBedVersion)
      r.fail("bed version " + std::to_string(v));
    if (r.str() != options_.bed_key) r.fail("a bed of another key");
  }
  {
    StateReader r(section(sections, "RUN ", path), where + ", RUN");
    if (const std::uint32_t v = r.u32(); v != kRunStateVersion)
      r.fail("run state version " + std::to_string(v));
    step_ = r.i64();
    if (r.u8() != static_cast<std::uint8_t>(Phase::settling)) r.fail("not a settling state");
    open_step_ = r.i64();
    if (r.boolean()) r.fail("a settling state with an output file");
    r.expect_end();
  }
  if (lead()) {  // over ranks, rank 0's alone (as at a resume)
    StateReader r(section(sections, "SIM ", path), where + ", SIM");
    sim_->restore_state(r);
  }
  channel_ = std::make_unique<ChannelProtocol>(*sim_);
  StateReader r(section(sections, "CHAN", path), where + ", CHAN");
  channel_->restore_state(r);
  phase_ = Phase::settling;
  last_checkpoint_step_ = step_;
}

bool Driver::Impl::take_bed_over_ranks() {
  // Rank 0 takes the bed (or the lock to settle it) as one process does; the
  // others take the bed's run and channel state from it (they read no file),
  // or settle alike when it took none.
  const bool taken = lead() && take_bed();
  if (ranks_->broadcast({taken ? 1 : 0})[0] == 0) return false;
  const CheckpointSections sections = from_lead(bed_sections_, {"BED ", "RUN ", "CHAN"});
  bed_sections_.clear();
  if (!lead()) read_bed(sections, bed_path());
  return true;
}

void Driver::Impl::snapshot_bed() {
  bed_snapshot_due_ = false;
  // Over ranks the split run is gathered into rank 0's whole set and split
  // again from the very state the bed holds, as a run that reuses the bed
  // splits it: the two go on alike, bit for bit.
  const bool over_ranks = split_;
  if (over_ranks) gather(true);
  if (over_ranks && !lead()) {
    resplit();
    return;
  }
  bed_snapshot_ = checkpoint_sections();  // lists fresh: no rebuild, the trajectory untouched
  StateWriter w;
  w.u32(kBedVersion);
  w.str(options_.bed_key);
  w.i64(step_);
  bed_snapshot_["BED "] = w.take();
  bed_snapshot_step_ = step_;
  if (over_ranks) resplit();
}

void Driver::Impl::store_bed() {
  if (!bed_wanted_) return;
  bed_wanted_ = false;
  if (bed_snapshot_.empty()) {
    spdlog::info("bed cache: settled before a snapshot was due; no bed stored");
  } else {
    try {
      const std::uint64_t bytes = write_checkpoint_file(bed_path(), bed_snapshot_);
      spdlog::info("bed cache: stored bed {} ({} bytes, from step {})", options_.bed_key, bytes,
                   bed_snapshot_step_);
      observer_.bed(BedUsed{options_.bed_key, false});
    } catch (const std::exception& e) {
      spdlog::warn("bed cache: the bed was not stored ({}); the run goes on", e.what());
    }
  }
  bed_snapshot_.clear();
  if (bed_lock_fd_ >= 0) ::close(bed_lock_fd_);
  bed_lock_fd_ = -1;
}

}  // namespace granflow::run
