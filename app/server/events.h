// The server's change counter: every stored plan, job transition or
// decision bumps it; long-polls (a robot waiting for the decision) and the
// page's /api/state read it to know that something changed.
//
// Every request that waits (a long-poll, a synchronous submit, a job wait)
// holds one of the server's worker threads while it waits, so at most
// `max_waiters` wait at once (docs/API.md, "Limits"), fewer than there are
// workers: Admit hands out the slots.
#pragma once

#include <condition_variable>
#include <cstdint>
#include <mutex>
#include <utility>

namespace oanbv::app {

class Events {
 public:
  explicit Events(int max_waiters = 8) : max_waiters_(max_waiters) {}

  // The wait a request may make: the seconds it asked for while it holds
  // one of the slots, else 0 (all taken: the request answers at once with
  // what it has, as a wait that timed out would). Frees its slot when
  // destroyed.
  class Waiter {
   public:
    Waiter(Waiter&& w) noexcept
        : events_(std::exchange(w.events_, nullptr)), seconds_(w.seconds_) {}
    Waiter& operator=(Waiter&&) = delete;
    ~Waiter() {
      if (events_) events_->Release();
    }
    double seconds() const { return seconds_; }

   private:
    friend class Events;
    Waiter(Events* events, double seconds) : events_(events), seconds_(seconds) {}
    Events* events_;  // holds a slot when set
    double seconds_;
  };

  Waiter Admit(double seconds) {
    if (!(seconds > 0)) return Waiter(nullptr, 0.0);
    std::lock_guard<std::mutex> lock(mu_);
    if (waiting_ >= max_waiters_) return Waiter(nullptr, 0.0);
    ++waiting_;
    return Waiter(this, seconds);
  }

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
  void Release() {
    std::lock_guard<std::mutex> lock(mu_);
    --waiting_;
  }

  std::mutex mu_;
  std::condition_variable cv_;
  uint64_t version_ = 0;
  bool stopped_ = false;
  const int max_waiters_;
  int waiting_ = 0;  // admitted waiters
};

}  // namespace oanbv::app
