// The output's cost per frame against the number of frames: H5mdWriter with
// its XDMF sidecar, a frame of a few grains and a frame of binned fields per
// step, for 10 to 10,000 frames. The sidecar is rewritten on a doubling
// schedule (h5md_writer.hpp), so the cost per frame should stay flat; with
// --every-frame the sidecar is also brought up to date after every frame
// (close() after each, the schedule before issue 21), whose cost per frame
// grows with the frames written. Prints one row per frame count: the total
// and the microseconds per frame (median of --repeats runs), and the ratio to
// the first row.
//
//   bench_output [--grains 2] [--max-frames 10000] [--repeats 3] [--every-frame]
//                [--dir /tmp]
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <string>
#include <vector>

#include "granflow/h5md_writer.hpp"
#include "granflow/measure/fields.hpp"
#include "granflow/measure/output.hpp"

using namespace granflow;

namespace {

double median(std::vector<double> v) {
  std::sort(v.begin(), v.end());
  return v[v.size() / 2];
}

// Seconds to write `frames` frames of `grains` grains and a field frame each.
double run(const std::string& path, int grains, int frames, bool every_frame) {
  Box box;
  box.lo = {0.0, 0.0, 0.0};
  box.hi = {40.0, 60.0, 5.0};
  box.periodic = {false, true, true};
  Grains g;
  for (int k = 0; k < grains; ++k)
    g.add(Vec3(1.0 + k, 2.0, 2.5), Vec3(0.0, -1.0, 0.0), Vec3(0.0, 0.0, 0.1), k % 2 ? 0.5 : 1.0,
          1.0, k % 2);
  measure::FieldSample sample;
  sample.grid.x0 = 0.0, sample.grid.x1 = 40.0, sample.grid.y0 = 0.0, sample.grid.y1 = 60.0;
  sample.grid.nx = 20, sample.grid.ny = 30;
  for (auto& v : sample.values) v.assign(sample.grid.size(), 0.25);
  const auto t0 = std::chrono::steady_clock::now();
  {
    H5mdWriter w(path, box, "{}", H5mdOptions{.xdmf = true, .lock_file = false});
    measure::FieldsOutput fields(box, sample.grid);
    for (int f = 0; f < frames; ++f) {
      for (std::size_t i = 0; i < g.size(); ++i)
        g.set_position(i, Vec3(1.0 + i, 2.0 + 0.01 * f, 2.5));
      w.write_frame(f, 0.01 * f, g, {});
      fields.write(w, f, 0.01 * f, sample);
      if (every_frame) w.close();
    }
    w.close();
  }
  const double s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  std::error_code ec;
  std::filesystem::remove(path, ec);
  std::filesystem::remove(path.substr(0, path.size() - 3) + ".xdmf", ec);
  return s;
}

}  // namespace

int main(int argc, char** argv) {
  int grains = 2, max_frames = 10000, repeats = 3;
  bool every_frame = false;
  std::string dir = std::filesystem::temp_directory_path().string();
  for (int a = 1; a < argc; ++a) {
    const bool v = a + 1 < argc;
    if (!std::strcmp(argv[a], "--grains") && v) grains = std::atoi(argv[++a]);
    else if (!std::strcmp(argv[a], "--max-frames") && v) max_frames = std::atoi(argv[++a]);
    else if (!std::strcmp(argv[a], "--repeats") && v) repeats = std::atoi(argv[++a]);
    else if (!std::strcmp(argv[a], "--dir") && v) dir = argv[++a];
    else if (!std::strcmp(argv[a], "--every-frame")) every_frame = true;
    else {
      std::fprintf(stderr,
                   "usage: bench_output [--grains N] [--max-frames F] [--repeats R] "
                   "[--every-frame] [--dir D]\n");
      return 2;
    }
  }
  if (grains < 1 || max_frames < 10 || repeats < 1) {
    std::fprintf(stderr, "bench_output: --grains >= 1, --max-frames >= 10, --repeats >= 1\n");
    return 2;
  }
  const std::string path = dir + "/bench_output_" + std::to_string(::getpid()) + ".h5";
  std::printf(
      "H5mdWriter + XDMF sidecar, %d grains and a 20 x 30 field grid per frame, sidecar %s\n",
      grains, every_frame ? "after every frame (close() each frame)" : "on its doubling schedule");
  std::printf("%8s %10s %12s %8s\n", "frames", "total_s", "us_per_frame", "ratio");
  double first = 0.0;
  for (int frames = 10; frames <= max_frames; frames *= 10) {
    std::vector<double> t;
    for (int r = 0; r < repeats; ++r) t.push_back(run(path, grains, frames, every_frame));
    const double m = median(t);
    const double per = 1e6 * m / frames;
    if (first == 0.0) first = per;
    std::printf("%8d %10.3f %12.1f %8.2f\n", frames, m, per, per / first);
    std::fflush(stdout);
  }
  return 0;
}
