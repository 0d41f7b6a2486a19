// Test helper for test_checkpoint: locks <dir>, then saves the bytes of <payload1> and <payload2>
// as two checkpoints. Run with FDPE_TEST_KILL_IN_CHECKPOINT="2:<point>" it dies of SIGKILL in the
// middle of the second save. Exit codes: 0 both saved, 1 other error, 3 std::invalid_argument
// (the message goes to stderr), 64 usage.
#include <cstdio>
#include <exception>
#include <stdexcept>

#include "fdpe/runtime/checkpoint_store.hpp"
#include "fdpe/runtime/durable_file.hpp"
#include "fdpe/runtime/state_dir.hpp"

int main(int argc, char** argv) {
  if (argc != 4) {
    std::fprintf(stderr, "usage: %s <state-dir> <payload1-file> <payload2-file>\n", argv[0]);
    return 64;
  }
  try {
    const fdpe::runtime::StateDirLock lock(argv[1]);
    fdpe::runtime::CheckpointStore store(argv[1]);
    store.save(fdpe::runtime::read_file(argv[2]));
    store.save(fdpe::runtime::read_file(argv[3]));
    return 0;
  } catch (const std::invalid_argument& e) {
    std::fprintf(stderr, "%s\n", e.what());
    return 3;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "%s\n", e.what());
    return 1;
  }
}
