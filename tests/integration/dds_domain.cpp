// fdpe_test_domain(): the DDS tests' name for fdpe::test::unique_domain() (tests/support/process.hpp),
// the host-wide lock that keeps parallel ctest processes on distinct domains.
#include "../support/process.hpp"

int fdpe_test_domain() { return fdpe::test::unique_domain(); }
