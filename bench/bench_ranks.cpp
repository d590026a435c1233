// One run over MPI ranks against one process, on the peer benchmark's
// channel state (bench_peer_state prepare): the same timed run as
// bench_peer_state run, through DistributedRun (domain/distributed.hpp).
//
//   mpiexec -n R bench_ranks --data DIR/<variant>.data [--steps 2000] [--threads 1]
//
// Prints, on rank 0, one line
//   RESULT ranks=R threads=T grains=N steps=S seconds=W discharged=D ghosts=G
//          ghosts_max=GM imbalance=I migrated=M exchange_bytes=B
// W: the steps only (the slowest rank's wall time), D: the grains through the
// slot over every rank (wrapped, and below the plate at the end), G and GM: the ghosts over the
// ranks and on the rank with most at the end, I: the most grains on a rank over the mean at the
// end, M: the grains that changed rank, B: the bytes one step's ghost refresh
// sends from every rank together (9 doubles a ghost).
#include <mpi.h>
#include <omp.h>

#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <map>
#include <string>

#include "granflow/domain/distributed.hpp"
#include "peer_state.hpp"

using namespace granflow;

int main(int argc, char** argv) {
  MPI_Init(&argc, &argv);
  int code = 0;
  try {
    std::map<std::string, std::string> opt = {
        {"--steps", "2000"}, {"--threads", "1"}, {"--skin", "0.1"}};
    for (int a = 1; a + 1 < argc; a += 2) opt[argv[a]] = argv[a + 1];
    if (!opt.count("--data")) throw std::runtime_error("bench_ranks needs --data FILE");
    const long steps = std::atol(opt.at("--steps").c_str());
    const int threads = std::atoi(opt.at("--threads").c_str());
    omp_set_num_threads(threads);
    const peer::Data data = peer::read_data(opt.at("--data"));
    domain::DistributedRun run(peer::restart_scene(data, std::atof(opt.at("--skin").c_str())),
                               MPI_COMM_WORLD, [&](Simulation& sim) { peer::restart(data, sim); });
    const long wraps0 = run.simulation().neighbor_search().wrap_counts()[1][0];
    MPI_Barrier(MPI_COMM_WORLD);
    const auto t0 = std::chrono::steady_clock::now();
    run.advance(steps);
    double secs = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    double slowest = 0.0;
    MPI_Allreduce(&secs, &slowest, 1, MPI_DOUBLE, MPI_MAX, MPI_COMM_WORLD);
    long mine[4] = {run.simulation().neighbor_search().wrap_counts()[1][0] - wraps0,
                    static_cast<long>(run.ghost_count()), run.migrations(),
                    static_cast<long>(run.owned())};
    long sum[4] = {0, 0, 0, 0}, most[4] = {0, 0, 0, 0};
    MPI_Allreduce(mine, sum, 4, MPI_LONG, MPI_SUM, MPI_COMM_WORLD);
    MPI_Allreduce(mine, most, 4, MPI_LONG, MPI_MAX, MPI_COMM_WORLD);
    // And the grains below the plate that no rebuild has wrapped yet, as
    // bench_peer_state's closing rebuild counts them.
    const Grains all = run.gather();
    for (std::size_t i = 0; i < all.size(); ++i) sum[0] += all.y[i] < run.simulation().box().lo.y();
    if (run.rank() == 0)
      std::printf(
          "RESULT ranks=%d threads=%d grains=%ld steps=%ld seconds=%.6f discharged=%ld "
          "ghosts=%ld ghosts_max=%ld imbalance=%.4f migrated=%ld exchange_bytes=%ld\n",
          run.ranks(), threads, sum[3], steps, slowest, sum[0], sum[1], most[1],
          static_cast<double>(most[3]) * run.ranks() / static_cast<double>(sum[3]), sum[2],
          sum[1] * 9 * static_cast<long>(sizeof(double)));
  } catch (const std::exception& e) {
    std::fprintf(stderr, "bench_ranks: %s\n", e.what());
    code = 1;
  }
  MPI_Finalize();
  return code;
}
