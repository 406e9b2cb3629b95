// A central finite-difference check of a backward pass, for the tests of
// every network and loss: the analytic gradient against
// (loss(p + h e_k) - loss(p - h e_k)) / 2h at the chosen parameters, within
// `tolerance` * (1 + |fd|). Includes nothing of common's, so a test of any
// folder may use it.
#ifndef MLIN_COMMON_TESTING_GRADIENT_CHECK_H_
#define MLIN_COMMON_TESTING_GRADIENT_CHECK_H_

#include <cmath>
#include <vector>

#include "gtest/gtest.h"

namespace mlin::fixtures {

// Returns how many parameters were checked.
template <typename Loss>
int ExpectGradientMatches(const Loss& loss, const std::vector<double>& p,
                          const std::vector<double>& grad,
                          const std::vector<int>& indices, double tolerance) {
  const double h = 1e-6;
  int checked = 0;
  for (int k : indices) {
    std::vector<double> q = p;
    q[k] = p[k] + h;
    const double up = loss(q);
    q[k] = p[k] - h;
    const double down = loss(q);
    const double fd = (up - down) / (2 * h);
    EXPECT_NEAR(grad[k], fd, tolerance * (1.0 + std::abs(fd))) << "param " << k;
    ++checked;
  }
  return checked;
}

}  // namespace mlin::fixtures

#endif  // MLIN_COMMON_TESTING_GRADIENT_CHECK_H_
