#pragma once
// The references an agent measures its error against: theta_o (the true value function's
// parameters) and theta_emp (the network's empirical solution), as fdpe-datagen publishes them.
#include <vector>

namespace fdpe::agent {

struct References {
  std::vector<double> theta_o;
  std::vector<double> theta_emp;
};

}  // namespace fdpe::agent
