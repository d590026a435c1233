// How a fit of (n_l - n_s)(t) = b (1 - e^{-a t}) is stored as HDF5 attributes
// of /observables/exit_difference: one mapping, used by the CLI and by the
// test's sample files.
#pragma once

#include "granflow/h5md_writer.hpp"
#include "granflow/measure/exponential_fit.hpp"

namespace granflow {

inline Attributes fit_attributes(const fit::ExponentialFit& f) {
  Attributes a;
  a.texts = {{"fit_model", "b (1 - exp(-a t))"}};
  a.numbers = {{"fit_a", f.a},
               {"fit_b", f.b},
               {"fit_a_lo", f.a_lo},
               {"fit_a_hi", f.a_hi},
               {"fit_b_lo", f.b_lo},
               {"fit_b_hi", f.b_hi},
               {"fit_se_a", f.se_a},
               {"fit_se_b", f.se_b},
               {"fit_rss", f.rss},
               {"fit_confidence", 0.95},
               {"fit_samples", static_cast<double>(f.n)},
               {"fit_converged", f.converged ? 1.0 : 0.0}};
  if (!f.converged) a.texts.emplace_back("fit_reason", f.reason);
  return a;
}

}  // namespace granflow
