// This core's ceilings for the pair loop's roofline (docs/engine.md, "The
// roofline"): one thread, no dependencies beyond the standard library, built
// with the engine's flags (-O3 -march=native -fno-math-errno: without the
// last the sqrt lines of (b) are scalar).
//
//   taskset -c 0 build/bench/roofline_peak   (under 20 s; on an idle machine, pinned)
//
// Measures, each as the median [min, max] of 7 repeats:
//   (a) peak double-precision FMA throughput: kAcc independent chains
//       a = fma(a, m, c) (enough to cover the FMA latency times the FMA pipes
//       on any x86 core of the last decade), vectorised by the compiler at the
//       widest width -march=native allows; 2 flops per FMA. GFLOP/s.
//   (b) sqrt and division throughput over L1-resident arrays (8 kB each): x / y,
//       sqrt(y), and x / sqrt(y) (the pair loop's pattern), vectorised;
//       G results/s. (The division is 1 op, the sqrt 1 op: not flops.)
//   (c) STREAM triad a = b + s c over a 256 MB footprint (three arrays of
//       85 MB), GB/s counted as STREAM does (24 bytes per element, no
//       write-allocate).
//   (d) the same triad over footprints that stay in L1 (24 kB), in a 64 kB
//       and a 512 kB footprint (L2 on current cores), and 8 MB (L3 on most
//       server cores), repeated many times.
//   (e) indexed gathers: out[k] = x[i] + y[i] + z[i] + w[i] with i = idx[k]
//       (four gathers per index, as the pair loop's passes 1-2 gather grain
//       arrays by list index), indices random within a window of 1,024
//       grains (the four arrays 32 kB together: L1) and of 16,384 (512 kB:
//       L2). G gathered doubles/s. GCC 12 with -march=native emits vgatherdpd
//       here, as in the engine's passes 1-2 (which force vectorisation with
//       omp simd); another compiler may emit scalar loads (check objdump).
//
// The figures depend on the clock the core runs at (turbo, thermal, the
// host's load); the median of 7 over a few hundred ms each is meant for an
// idle machine.
#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <cstdio>
#include <vector>

namespace {

using Clock = std::chrono::steady_clock;

double seconds_since(Clock::time_point t0) {
  return std::chrono::duration<double>(Clock::now() - t0).count();
}

// Keeps results alive: every kernel adds something into it, printed at the end.
volatile double g_sink = 0.0;

struct Summary {
  double median, min, max;
};

Summary summarise(std::vector<double> v) {
  std::sort(v.begin(), v.end());
  return {v[v.size() / 2], v.front(), v.back()};
}

constexpr int kRepeats = 7;

// Runs `body(reps)` (which does `reps` units of work) with reps grown until a
// run takes at least `min_seconds`, then times kRepeats runs and returns the
// rate units_per_rep * reps / seconds for each.
template <class Body>
Summary measure(Body body, double units_per_rep, double min_seconds) {
  long reps = 1;
  for (;;) {
    const auto t0 = Clock::now();
    body(reps);
    const double s = seconds_since(t0);
    if (s >= min_seconds) break;
    reps = s > 1e-4 ? static_cast<long>(reps * 1.2 * min_seconds / s) + 1 : reps * 10;
  }
  std::vector<double> rates;
  for (int r = 0; r < kRepeats; ++r) {
    const auto t0 = Clock::now();
    body(reps);
    rates.push_back(units_per_rep * static_cast<double>(reps) / seconds_since(t0));
  }
  return summarise(rates);
}

void print(const char* what, const char* unit, Summary s) {
  std::printf("%-46s %9.2f %-9s [%.2f, %.2f]\n", what, s.median, unit, s.min, s.max);
}

// Each kernel is a function of its own (its loop not merged into main's), and
// The sqrt loops vectorise only without errno: build with -fno-math-errno, as
// the engine is (without it GCC emits a scalar sqrt and a guarded call, and
// the lines say "scalar").
#if defined(__GNUC__)
#define ROOFLINE_KERNEL __attribute__((noinline))
#else
#define ROOFLINE_KERNEL
#endif
#if defined(__NO_MATH_ERRNO__)
#define ROOFLINE_SQRT_NOTE ""
#else
#define ROOFLINE_SQRT_NOTE " [scalar]"
#endif

// (a) kAcc independent FMA chains, in registers: 16 zmm with AVX-512 (32
// registers), 12 ymm with AVX2 (16 registers), leaving room for m and c.
// Latency 4 x 2 FMA pipes needs 8 vectors in flight; 12-16 cover a latency
// of 5-6 or a third pipe. The inner loop has a constant trip count, so the
// compiler vectorises it and keeps the accumulators in registers across `it`.
#if defined(__AVX512F__)
constexpr int kAcc = 128;
#else
constexpr int kAcc = 48;
#endif
constexpr long kFmaInner = 1 << 12;  // FMAs per chain per rep

ROOFLINE_KERNEL void fma_chains(long reps, double m, double c) {
  alignas(64) double a[kAcc];
  for (int k = 0; k < kAcc; ++k) a[k] = 1.0 + 1e-3 * k;
  for (long r = 0; r < reps; ++r)
    for (long it = 0; it < kFmaInner; ++it)
      for (int k = 0; k < kAcc; ++k) a[k] = std::fma(a[k], m, c);
  double s = 0.0;
  for (int k = 0; k < kAcc; ++k) s += a[k];
  g_sink = g_sink + s;
}

// (b) over n doubles in L1.
constexpr std::size_t kDivN = 1024;  // 8 kB per array, three arrays


ROOFLINE_KERNEL void divide(long reps, const double* __restrict x, const double* __restrict y,
            double* __restrict out) {
  for (long r = 0; r < reps; ++r) {
    for (std::size_t k = 0; k < kDivN; ++k) out[k] = x[k] / y[k];
    g_sink = g_sink + out[r & (kDivN - 1)];
  }
}

ROOFLINE_KERNEL void square_root(long reps, const double* __restrict y, double* __restrict out) {
  for (long r = 0; r < reps; ++r) {
    for (std::size_t k = 0; k < kDivN; ++k) out[k] = std::sqrt(y[k]);
    g_sink = g_sink + out[r & (kDivN - 1)];
  }
}

ROOFLINE_KERNEL void divide_by_root(long reps, const double* __restrict x,
                                      const double* __restrict y, double* __restrict out) {
  for (long r = 0; r < reps; ++r) {
    for (std::size_t k = 0; k < kDivN; ++k) out[k] = x[k] / std::sqrt(y[k]);
    g_sink = g_sink + out[r & (kDivN - 1)];
  }
}

// (c), (d) STREAM triad over n elements per array.
ROOFLINE_KERNEL void triad(long reps, double* __restrict a, const double* __restrict b,
                           const double* __restrict c, std::size_t n) {
  const double s = 1.0000001;
  for (long r = 0; r < reps; ++r) {
    for (std::size_t i = 0; i < n; ++i) a[i] = b[i] + s * c[i];
    g_sink = g_sink + a[static_cast<std::size_t>(r) % n];
  }
}

// (e) four gathers per index, written back to a fifth array.
ROOFLINE_KERNEL void gather4(long reps, const double* __restrict x, const double* __restrict y,
             const double* __restrict z, const double* __restrict w,
             const std::int32_t* __restrict idx, double* __restrict out, std::size_t n) {
  for (long r = 0; r < reps; ++r) {
    for (std::size_t k = 0; k < n; ++k) {
      const std::int32_t i = idx[k];
      out[k] = x[i] + y[i] + z[i] + w[i];
    }
    g_sink = g_sink + out[static_cast<std::size_t>(r) % n];
  }
}

}  // namespace

int main() {
  const auto start = Clock::now();
  std::printf("roofline_peak: one thread, median [min, max] of %d repeats\n", kRepeats);
#if defined(__AVX512F__)
  std::printf("compiled with AVX-512F (8 doubles per vector)\n");
#elif defined(__AVX2__)
  std::printf("compiled with AVX2 (4 doubles per vector)\n");
#else
  std::printf("compiled without AVX2 or AVX-512\n");
#endif
#if defined(__FMA__)
  std::printf("compiled with FMA\n");
#endif

  // (a) m slightly below 1, c small: the chains converge to c / (1 - m),
  // never overflow, never go subnormal.
  const double m = 0.999999, c = 1e-6;
  const Summary fma = measure([&](long reps) { fma_chains(reps, m, c); },
                              2.0 * kAcc * static_cast<double>(kFmaInner) * 1e-9, 0.1);
  print("(a) peak FP64 FMA", "GFLOP/s", fma);

  // (b)
  {
    std::vector<double> x(kDivN), y(kDivN), out(kDivN);
    for (std::size_t k = 0; k < kDivN; ++k) x[k] = 1.0 + 1e-3 * k, y[k] = 2.0 + 1e-3 * k;
    const double per = static_cast<double>(kDivN) * 1e-9;
    print("(b) division x / y", "G/s",
          measure([&](long reps) { divide(reps, x.data(), y.data(), out.data()); }, per, 0.1));
    print("(b) sqrt(y)" ROOFLINE_SQRT_NOTE, "G/s",
          measure([&](long reps) { square_root(reps, y.data(), out.data()); }, per, 0.1));
    print("(b) x / sqrt(y), one sqrt + one div" ROOFLINE_SQRT_NOTE, "G/s",
          measure([&](long reps) { divide_by_root(reps, x.data(), y.data(), out.data()); }, per,
                  0.1));
  }

  // (c), (d): footprint in bytes (three arrays together).
  struct Level {
    const char* name;
    std::size_t footprint;
    double min_seconds;
  };
  const Level levels[] = {{"(d) triad, 24 kB footprint (L1)", 24u << 10, 0.05},
                          {"(d) triad, 64 kB footprint", 64u << 10, 0.05},
                          {"(d) triad, 512 kB footprint (L2)", 512u << 10, 0.05},
                          {"(d) triad, 8 MB footprint (L3)", 8u << 20, 0.08},
                          {"(c) triad, 256 MB footprint (DRAM)", 256u << 20, 0.2}};
  for (const Level& l : levels) {
    const std::size_t n = l.footprint / (3 * sizeof(double));
    std::vector<double> a(n, 0.0), b(n, 1.0), cc(n, 2.0);  // touched: pages mapped
    const double bytes = 3.0 * sizeof(double) * static_cast<double>(n) * 1e-9;
    triad(1, a.data(), b.data(), cc.data(), n);  // warm
    print(l.name, "GB/s",
          measure([&](long reps) { triad(reps, a.data(), b.data(), cc.data(), n); }, bytes,
                  l.min_seconds));
  }

  // (e)
  {
    constexpr std::size_t n = 1 << 12;  // indices per rep (16 kB of int32)
    const std::size_t windows[] = {1024, 16384};
    for (const std::size_t window : windows) {
      std::vector<double> x(window), y(window), z(window), w(window), out(n);
      for (std::size_t k = 0; k < window; ++k)
        x[k] = 1.0 * k, y[k] = 2.0 * k, z[k] = 3.0 * k, w[k] = 4.0 * k;
      std::vector<std::int32_t> idx(n);
      std::uint64_t s = 88172645463325252ull;  // xorshift64
      for (std::size_t k = 0; k < n; ++k) {
        s ^= s << 13, s ^= s >> 7, s ^= s << 17;
        idx[k] = static_cast<std::int32_t>(s % window);
      }
      const double per = 4.0 * static_cast<double>(n) * 1e-9;
      char what[64];
      std::snprintf(what, sizeof what, "(e) gathers, window %zu grains", window);
      print(what, "G dbl/s", measure([&](long reps) {
              gather4(reps, x.data(), y.data(), z.data(), w.data(), idx.data(), out.data(), n);
            }, per, 0.05));
    }
  }

  std::printf("total %.1f s (checksum %g)\n", seconds_since(start), static_cast<double>(g_sink));
  return 0;
}
