#pragma once
// The HDF5 reader's request (src/problem/hdf5_log.cpp; problem/dataset.hpp documents the layout).
#include <string>
#include <vector>

#include "fdpe/problem/dataset.hpp"

namespace fdpe::problem {

struct Hdf5Request {
  std::string path;
  int agent = 0;
  int state_dim = 0;
  int action_dim = 0;              ///< > 0: actions are required and must have this many columns
  std::vector<std::string> infos;  ///< datasets under infos/ to read, one value per step
  std::vector<std::string> info_keys;  ///< the LoggedData column each feeds: behaviour_prob, target_prob, log_ratio, xi
};

/// Reads the file in a child process (see dataset.hpp). Throws DatasetError.
AgentLog read_hdf5_log(const Hdf5Request& rq);

}  // namespace fdpe::problem
