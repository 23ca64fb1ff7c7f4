#include "app/server/plan_cache.h"

#include <exception>
#include <string>
#include <utility>

#include "app/server/http_util.h"
#include "core/geometry/error.h"

namespace oanbv::app {

PlanCache::PlanCache(SessionStore& store, const BodyModel& model, size_t capacity,
                     CaptureReadOptions read, const std::string& captures_root)
    : store_(store), model_(model), capacity_(capacity < 1 ? 1 : capacity), read_(std::move(read)) {
  if (!captures_root.empty()) public_names_.Add(captures_root, "captures");
}

std::shared_ptr<PlanContext> PlanCache::Get(int64_t row) {
  std::promise<std::shared_ptr<PlanContext>> promise;
  ContextFuture future;
  bool load = false;
  {
    std::lock_guard<std::mutex> lock(mu_);
    auto it = contexts_.find(row);
    if (it != contexts_.end()) {
      future = it->second;
    } else {
      future = promise.get_future().share();
      contexts_[row] = future;
      load = true;
    }
    Touch(row);
  }
  if (load) {
    // Loaded outside the lock: requests for other plans are not held up.
    try {
      const auto record = store_.GetPlan(row);
      if (!record) throw HttpError(404, "unknown plan " + std::to_string(row));
      try {
        promise.set_value(LoadPlanContext(*record, model_, read_, &stopping_));
      } catch (const InputError& e) {
        throw InputError("", "", public_names_.Apply(e.what()));
      } catch (const Cancelled& e) {
        throw HttpError(
            503, std::string("plan ") + std::to_string(row) + " was not reloaded: " + e.what());
      }
    } catch (...) {
      promise.set_exception(std::current_exception());
      std::lock_guard<std::mutex> lock(mu_);
      contexts_.erase(row);
      lru_.remove(row);
    }
  }
  return future.get();
}

void PlanCache::Put(int64_t row, std::shared_ptr<PlanContext> context) {
  std::promise<std::shared_ptr<PlanContext>> p;
  p.set_value(std::move(context));
  std::lock_guard<std::mutex> lock(mu_);
  contexts_[row] = p.get_future().share();
  Touch(row);
}

void PlanCache::Stop() { stopping_.Cancel("the server is stopping"); }

void PlanCache::Touch(int64_t row) {
  lru_.remove(row);
  lru_.push_front(row);
  while (lru_.size() > capacity_) {
    contexts_.erase(lru_.back());
    lru_.pop_back();
  }
}

}  // namespace oanbv::app
