// granflow-stair: the regime map of the rolling-and-bouncing stair model
// (paper sec. 3.1.1, fig:noinsert e).
//
//   granflow-stair [--diameter D] [--theta-deg DEG] [--mu-r MU] [--restitution E]
//                  [--delta-y DY] [--g G] [--points N] [--csv]
//
// Defaults are the paper's: d = 1, theta = 12 deg, mu_r = 0.07, e_p = 0.7,
// Delta_y = sqrt(3) d / 2, g = 1 (reduced units). Prints the critical speed,
// Delta_x, the boundary between edge-rolling regimes 1 and 2, and, for N
// speeds u0 evenly spaced over (0, 1.2 x critical], (Delta u)^a, (Delta u)^d,
// ell_x and the regime. Above the critical speed the two increments are those
// of a horizontal launch from the edge top (see stair_model.hpp).
// With --csv the table is CSV and the summary lines start with '#'.
//
// Exit codes: 0 success, 2 bad command line or parameters.
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <numbers>
#include <stdexcept>
#include <string>
#include <vector>

#include "granflow/measure/stair_model.hpp"

namespace {

namespace stair = granflow::stair;

void usage(std::FILE* to) {
  std::fprintf(to,
               "usage: granflow-stair [--diameter D] [--theta-deg DEG] [--mu-r MU]\n"
               "                      [--restitution E] [--delta-y DY] [--g G]\n"
               "                      [--points N] [--csv]\n"
               "defaults: D = 1, DEG = 12, MU = 0.07, E = 0.7, DY = sqrt(3) D / 2, G = 1,\n"
               "          N = 24\n");
}

// Thrown for a malformed command line; main prints it and exits 2.
struct UsageError : std::runtime_error {
  using std::runtime_error::runtime_error;
};

double parse_number(const char* option, const char* text) {
  char* end = nullptr;
  const double v = std::strtod(text, &end);
  if (end == text || *end != '\0' || !std::isfinite(v))
    throw UsageError(std::string(option) + ": '" + text + "' is not a finite number");
  return v;
}

int parse_count(const char* option, const char* text) {
  char* end = nullptr;
  const long v = std::strtol(text, &end, 10);
  if (end == text || *end != '\0' || v < 1 || v > 1'000'000)
    throw UsageError(std::string(option) + ": '" + text +
                     "' is not an integer in [1, 1000000]");
  return static_cast<int>(v);
}

void print_summary(const stair::Model& m, const char* prefix) {
  std::printf("%sd = %g, g = %g, theta = %g deg, mu_r = %g, e_p = %g, Delta_y = %.6g\n", prefix,
              m.d(), m.g(), m.theta() * 180.0 / std::numbers::pi, m.mu_r(), m.e_p(),
              m.delta_y());
  std::printf("%scritical speed sqrt(g d / 2) = %.6g\n", prefix, m.critical_speed());
  std::printf("%sDelta_x = Delta_y / tan(theta) = %.6g (%.4g d)\n", prefix, m.delta_x(),
              m.delta_x() / m.d());
  // Continuous-bounce ranges: ell_x <= 0 between consecutive zeros of ell_x.
  const std::vector<double> zeros = m.ell_x_zeros();
  bool bouncing = m.ell_x(0.0) <= 0.0;
  double from = 0.0;
  std::string ranges;
  for (std::size_t i = 0; i <= zeros.size(); ++i) {
    const double to = i < zeros.size() ? zeros[i] : m.critical_speed();
    if (bouncing) {
      char buf[80];
      std::snprintf(buf, sizeof buf, "%s[%.6g, %.6g)", ranges.empty() ? "" : ", ", from, to);
      ranges += buf;
    }
    bouncing = !bouncing;
    from = to;
  }
  std::printf("%scontinuous bounce (ell_x <= 0) below the critical speed: %s\n", prefix,
              ranges.empty() ? "none" : ranges.c_str());
  const std::vector<double> crossings = m.regime_crossings();
  if (crossings.empty()) {
    std::printf("%sregime boundary: none ((Delta u)^d and (Delta u)^a do not cross below the "
                "critical speed)\n", prefix);
  } else {
    std::printf("%sregime boundary (edge-rolling 1 | 2): u0 = %.6g (%.4g x critical)\n", prefix,
                crossings.front(), crossings.front() / m.critical_speed());
    for (std::size_t i = 1; i < crossings.size(); ++i)
      std::printf("%sfurther crossing: u0 = %.6g\n", prefix, crossings[i]);
  }
}

}  // namespace

int main(int argc, char** argv) {
  stair::Params p;
  int points = 24;
  bool csv = false;
  try {
    for (int a = 1; a < argc; ++a) {
      const char* opt = argv[a];
      if (!std::strcmp(opt, "--help") || !std::strcmp(opt, "-h")) {
        usage(stdout);
        return 0;
      }
      if (!std::strcmp(opt, "--csv")) {
        csv = true;
        continue;
      }
      static const char* const valued[] = {"--diameter", "--theta-deg", "--mu-r", "--restitution",
                                           "--delta-y", "--g", "--points"};
      bool known = false;
      for (const char* v : valued) known = known || !std::strcmp(opt, v);
      if (!known) throw UsageError(std::string("unknown argument '") + opt + "'");
      if (a + 1 >= argc) throw UsageError(std::string(opt) + ": needs a value");
      const char* val = argv[a + 1];
      if (!std::strcmp(opt, "--diameter")) {
        p.d = parse_number(opt, val);
      } else if (!std::strcmp(opt, "--theta-deg")) {
        const double deg = parse_number(opt, val);
        if (!(deg > 0.0 && deg < 90.0))
          throw UsageError(std::string(opt) + ": " + val + " must be in (0, 90) degrees");
        p.theta = deg * std::numbers::pi / 180.0;
      } else if (!std::strcmp(opt, "--mu-r")) {
        p.mu_r = parse_number(opt, val);
      } else if (!std::strcmp(opt, "--restitution")) {
        p.e_p = parse_number(opt, val);
      } else if (!std::strcmp(opt, "--delta-y")) {
        p.delta_y = parse_number(opt, val);
      } else if (!std::strcmp(opt, "--g")) {
        p.g = parse_number(opt, val);
      } else {  // --points
        points = parse_count(opt, val);
      }
      ++a;
    }
  } catch (const UsageError& e) {
    std::fprintf(stderr, "granflow-stair: %s\n", e.what());
    usage(stderr);
    return 2;
  }

  try {
    const stair::Model m(p);
    if (csv) {
      print_summary(m, "# ");
      std::printf("u0,u0_over_critical,du_accel,du_decel,ell_x,regime\n");
    } else {
      print_summary(m, "");
      std::printf("\n%10s %8s %12s %12s %10s  %s\n", "u0", "u0/u_c", "(du)^a", "(du)^d", "ell_x",
                  "regime");
    }
    for (int i = 1; i <= points; ++i) {
      // u0 / critical = 1.2 i / points, formed from integers so that the row
      // at exactly the critical speed is exact (and reads "projectile").
      const double u0 = m.critical_speed() * (12.0 * i) / (10.0 * points);
      const stair::EdgeState s = m.evaluate(u0);
      const double rel = u0 / m.critical_speed();
      const std::string name(stair::to_string(s.regime));
      if (csv) {
        std::printf("%.10g,%.10g,%.10g,%.10g,%.10g,%s\n", u0, rel, s.du_accel, s.du_decel,
                    s.ell_x, name.c_str());
      } else {
        std::printf("%10.5f %8.4f %12.6f %12.6f %10.5f  %s\n", u0, rel, s.du_accel, s.du_decel,
                    s.ell_x, name.c_str());
      }
    }
  } catch (const std::invalid_argument& e) {
    std::fprintf(stderr, "granflow-stair: %s\n", e.what());
    return 2;
  }
  return 0;
}
