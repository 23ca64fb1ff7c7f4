// Cooperative cancellation of a long computation: a server's time budget
// for one planning job, or a shutdown while a plan is being made.
//
// The owner keeps a CancelToken and cancels it from any thread, or gives it
// a deadline; the computation polls it between bounded pieces of work (an
// extraction step, an ICP stage, a cluster of scored candidates, a block of
// lines of sight) and throws Cancelled. Functions take `const CancelToken*`
// as their last parameter; nullptr (the default) is never cancelled, so a
// caller that does not need it changes nothing. A computation that is not
// cancelled gives the same result as without a token.
#pragma once

#include <atomic>
#include <chrono>
#include <cstdint>
#include <limits>
#include <mutex>
#include <stdexcept>
#include <string>

namespace oanbv {

// Thrown by a computation whose token was cancelled; what() is the reason
// the owner gave.
class Cancelled : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

class CancelToken {
 public:
  using Clock = std::chrono::steady_clock;

  // Cancels now. The first reason given (by Cancel or a passed deadline) is
  // the one Cancelled carries.
  void Cancel(const std::string& reason) {
    std::lock_guard<std::mutex> lock(mu_);
    if (reason_.empty()) reason_ = PastDeadline() ? deadline_reason_ : reason;
    cancelled_.store(true, std::memory_order_release);
  }

  // Cancelled from `deadline` on (seen by the next poll).
  void SetDeadline(Clock::time_point deadline, const std::string& reason) {
    std::lock_guard<std::mutex> lock(mu_);
    deadline_reason_ = reason;
    deadline_ns_.store(deadline.time_since_epoch().count(), std::memory_order_release);
  }

  // Cheap enough for every bounded piece of work: an atomic load, and a
  // clock read when a deadline is set.
  bool IsCancelled() const { return cancelled_.load(std::memory_order_acquire) || PastDeadline(); }

  // Throws Cancelled with the reason when cancelled or past the deadline.
  void ThrowIfCancelled() const {
    if (IsCancelled()) throw Cancelled(Reason());
  }

  // Why it was cancelled ("" while it is not).
  std::string Reason() const {
    std::lock_guard<std::mutex> lock(mu_);
    if (cancelled_.load(std::memory_order_acquire)) return reason_;
    return PastDeadline() ? deadline_reason_ : std::string();
  }

 private:
  static constexpr Clock::rep kNoDeadline = std::numeric_limits<Clock::rep>::max();
  bool PastDeadline() const {
    const Clock::rep d = deadline_ns_.load(std::memory_order_acquire);
    return d != kNoDeadline && Clock::now().time_since_epoch().count() >= d;
  }
  mutable std::mutex mu_;  // guards the reasons
  std::atomic<bool> cancelled_{false};
  std::atomic<Clock::rep> deadline_ns_{kNoDeadline};
  std::string reason_, deadline_reason_;
};

// The polls of a computation that may have no token.
inline bool IsCancelled(const CancelToken* token) { return token && token->IsCancelled(); }
inline void ThrowIfCancelled(const CancelToken* token) {
  if (token) token->ThrowIfCancelled();
}

}  // namespace oanbv
