// What one message and one reduction cost between two ranks of this machine
// (shared memory), for the scaling model of a run over ranks (bench/scaling.py):
//
//   mpiexec -n 2 bench_pingpong [--repeats 7]
//
// Prints, on rank 0, one line per message size (a round trip halved: the
// one-way time), then the time of an MPI_Allreduce of one double (the
// neighbour-list test every step of a run over ranks makes):
//   RESULT bytes=B one_way_us=T  (medians of the repeats, with min and max)
//   RESULT allreduce_us=T
#include <mpi.h>

#include <algorithm>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <vector>

namespace {

double median(std::vector<double> v) {
  std::sort(v.begin(), v.end());
  return v[v.size() / 2];
}

}  // namespace

int main(int argc, char** argv) {
  MPI_Init(&argc, &argv);
  int rank = 0, size = 1;
  MPI_Comm_rank(MPI_COMM_WORLD, &rank);
  MPI_Comm_size(MPI_COMM_WORLD, &size);
  int repeats = 7;
  for (int a = 1; a + 1 < argc; a += 2)
    if (!std::strcmp(argv[a], "--repeats")) repeats = std::atoi(argv[a + 1]);
  if (size != 2) {
    if (rank == 0) std::fprintf(stderr, "bench_pingpong: run it on 2 ranks\n");
    MPI_Finalize();
    return 2;
  }
  const int other = 1 - rank;
  for (std::size_t bytes : {8ul, 1024ul, 16384ul, 131072ul, 524288ul, 2097152ul}) {
    std::vector<char> buf(bytes, 1);
    const int trips = bytes <= 16384 ? 2000 : 200;
    std::vector<double> t;
    for (int r = 0; r < repeats; ++r) {
      MPI_Barrier(MPI_COMM_WORLD);
      const double t0 = MPI_Wtime();
      for (int k = 0; k < trips; ++k) {
        if (rank == 0) {
          MPI_Send(buf.data(), static_cast<int>(bytes), MPI_CHAR, other, 0, MPI_COMM_WORLD);
          MPI_Recv(buf.data(), static_cast<int>(bytes), MPI_CHAR, other, 0, MPI_COMM_WORLD,
                   MPI_STATUS_IGNORE);
        } else {
          MPI_Recv(buf.data(), static_cast<int>(bytes), MPI_CHAR, other, 0, MPI_COMM_WORLD,
                   MPI_STATUS_IGNORE);
          MPI_Send(buf.data(), static_cast<int>(bytes), MPI_CHAR, other, 0, MPI_COMM_WORLD);
        }
      }
      t.push_back((MPI_Wtime() - t0) / trips / 2 * 1e6);
    }
    if (rank == 0)
      std::printf("RESULT bytes=%zu one_way_us=%.3f min=%.3f max=%.3f\n", bytes, median(t),
                  *std::min_element(t.begin(), t.end()), *std::max_element(t.begin(), t.end()));
  }
  std::vector<double> t;
  for (int r = 0; r < repeats; ++r) {
    MPI_Barrier(MPI_COMM_WORLD);
    const double t0 = MPI_Wtime();
    double v = rank, out = 0;
    for (int k = 0; k < 5000; ++k) MPI_Allreduce(&v, &out, 1, MPI_DOUBLE, MPI_MAX, MPI_COMM_WORLD);
    t.push_back((MPI_Wtime() - t0) / 5000 * 1e6);
  }
  if (rank == 0)
    std::printf("RESULT allreduce_us=%.3f min=%.3f max=%.3f\n", median(t),
                *std::min_element(t.begin(), t.end()), *std::max_element(t.begin(), t.end()));
  MPI_Finalize();
  return 0;
}
