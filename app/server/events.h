// The server's change counter: every stored plan, job transition or
// decision bumps it; long-polls (a robot waiting for the decision) and the
// page's /api/state read it to know that something changed.
#pragma once

#include <condition_variable>
#include <cstdint>
#include <mutex>

namespace oanbv::app {

class Events {
 public:
  void Bump() {
    {
      std::lock_guard<std::mutex> lock(mu_);
      ++version_;
    }
    cv_.notify_all();
  }

  uint64_t Version() {
    std::lock_guard<std::mutex> lock(mu_);
    return version_;
  }

  // Waits until the version differs from `seen`, `deadline` passes or
  // Stop() was called.
  template <class TimePoint>
  void WaitChange(uint64_t seen, TimePoint deadline) {
    std::unique_lock<std::mutex> lock(mu_);
    cv_.wait_until(lock, deadline, [&] { return version_ != seen || stopped_; });
  }

  bool Stopped() {
    std::lock_guard<std::mutex> lock(mu_);
    return stopped_;
  }

  // Wakes every waiter for good (the server is stopping).
  void Stop() {
    {
      std::lock_guard<std::mutex> lock(mu_);
      stopped_ = true;
    }
    cv_.notify_all();
  }

 private:
  std::mutex mu_;
  std::condition_variable cv_;
  uint64_t version_ = 0;
  bool stopped_ = false;
};

}  // namespace oanbv::app
