// Many watchers of one job from one process (gRPC's callback client API: no
// thread per stream here either), for the server tests and bench/watchers.py.
//
//   watch_swarm HOST:PORT JOB_ID N
//
// Opens N WatchJob streams at once and waits until every one has ended.
// Prints one line: how many ended OK, the events each got (min and max), and
// how many different last events they ended on. Exit 0 when all N ended OK on
// the same last event, and that event is the job's end.
#include <grpcpp/grpcpp.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <condition_variable>
#include <cstdio>
#include <cstdlib>
#include <memory>
#include <mutex>
#include <set>
#include <string>
#include <vector>

#include "granflow/v1/service.grpc.pb.h"

namespace v1 = granflow::v1;

namespace {

struct Tally {
  std::mutex mu;
  std::condition_variable cv;
  int done = 0, ok = 0;
  std::vector<long> counts;
  std::set<std::uint64_t> last_sequences;
  bool all_ended_terminal = true;
};

class Watcher final : public grpc::ClientReadReactor<v1::JobEvent> {
 public:
  Watcher(v1::Granflow::Stub* stub, const std::string& id, Tally& tally) : tally_(tally) {
    request_.set_id(id);
    stub->async()->WatchJob(&context_, &request_, this);
    StartRead(&event_);
    StartCall();
  }
  void OnReadDone(bool ok) override {
    if (!ok) return;  // OnDone follows
    ++count_;
    last_ = event_.sequence();
    terminal_ = event_.has_job() && (event_.job().state() == v1::SUCCEEDED ||
                                     event_.job().state() == v1::FAILED ||
                                     event_.job().state() == v1::CANCELLED);
    StartRead(&event_);
  }
  void OnDone(const grpc::Status& s) override {
    {
      std::lock_guard lock(tally_.mu);
      ++tally_.done;
      if (s.ok()) ++tally_.ok;
      tally_.counts.push_back(count_);
      tally_.last_sequences.insert(last_);
      tally_.all_ended_terminal = tally_.all_ended_terminal && terminal_;
    }
    tally_.cv.notify_all();
  }

 private:
  Tally& tally_;
  grpc::ClientContext context_;
  v1::WatchJobRequest request_;
  v1::JobEvent event_;
  long count_ = 0;
  std::uint64_t last_ = 0;
  bool terminal_ = false;
};

}  // namespace

int main(int argc, char** argv) {
  if (argc != 4) {
    std::fprintf(stderr, "usage: watch_swarm HOST:PORT JOB_ID N\n");
    return 2;
  }
  const int n = std::atoi(argv[3]);
  grpc::ChannelArguments args;
  // One connection for all: gRPC multiplexes the streams on it.
  args.SetInt(GRPC_ARG_MAX_CONCURRENT_STREAMS, n + 16);
  auto channel = grpc::CreateCustomChannel(argv[1], grpc::InsecureChannelCredentials(), args);
  auto stub = v1::Granflow::NewStub(channel);
  Tally tally;
  std::vector<std::unique_ptr<Watcher>> watchers;
  watchers.reserve(static_cast<std::size_t>(n));
  const auto t0 = std::chrono::steady_clock::now();
  for (int i = 0; i < n; ++i)
    watchers.push_back(std::make_unique<Watcher>(stub.get(), argv[2], tally));
  std::unique_lock lock(tally.mu);
  tally.cv.wait_for(lock, std::chrono::minutes(10), [&] { return tally.done == n; });
  const double seconds =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  const auto [lo, hi] =
      tally.counts.empty()
          ? std::pair<long, long>{0, 0}
          : std::pair<long, long>{*std::min_element(tally.counts.begin(), tally.counts.end()),
                                  *std::max_element(tally.counts.begin(), tally.counts.end())};
  std::printf(
      "watchers %d, ended %d, ok %d, events %ld..%ld, last events %zu, at the end %s, %.2f s\n", n,
      tally.done, tally.ok, lo, hi, tally.last_sequences.size(),
      tally.all_ended_terminal ? "yes" : "no", seconds);
  const bool good = tally.done == n && tally.ok == n && tally.last_sequences.size() == 1 &&
                    tally.all_ended_terminal;
  lock.unlock();
  if (tally.done != n) std::_Exit(1);  // streams still open: do not wait for them
  return good ? 0 : 1;
}
