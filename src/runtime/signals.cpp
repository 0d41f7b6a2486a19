#include "fdpe/runtime/signals.hpp"

#include <pthread.h>
#include <signal.h>

#include <thread>

namespace fdpe::runtime {

struct StopSignals::Impl {
  sigset_t set{};
  std::thread thread;
};

StopSignals::StopSignals(std::function<void(int)> on_signal) : impl_(std::make_unique<Impl>()) {
  sigemptyset(&impl_->set);
  sigaddset(&impl_->set, SIGINT);
  sigaddset(&impl_->set, SIGTERM);
  sigaddset(&impl_->set, SIGUSR2);  // private wake-up used by the destructor
  pthread_sigmask(SIG_BLOCK, &impl_->set, nullptr);
  impl_->thread = std::thread([set = impl_->set, cb = std::move(on_signal)]() {
    for (;;) {
      int sig = 0;
      if (sigwait(&set, &sig) != 0) continue;
      if (sig == SIGUSR2) return;
      cb(sig);
    }
  });
}

StopSignals::~StopSignals() {
  pthread_kill(impl_->thread.native_handle(), SIGUSR2);
  impl_->thread.join();
}

}  // namespace fdpe::runtime
