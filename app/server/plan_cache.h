// The plan contexts the server renders and decides with (PlanContext:
// capture, extraction, plan, cached previews), kept for the most recently
// used stored plans. A plan planned by this server is put in as made; any
// other (an older plan, one evicted, one stored before a restart) is
// rebuilt from its store record by LoadPlanContext, once: concurrent
// requests for the same plan wait for the one load.
#pragma once

#include <cstddef>
#include <cstdint>
#include <future>
#include <list>
#include <map>
#include <memory>
#include <mutex>

#include "app/pipeline/operator.h"
#include "app/server/http_util.h"
#include "core/geometry/cancel.h"
#include "sessions/session_store.h"

namespace oanbv::app {

class PlanCache {
 public:
  // Keeps at most `capacity` (>= 1) contexts; captures are re-read with
  // `read` (the server's limits), and a failed reload's message names the
  // captures root as "captures", not by its path on the server.
  PlanCache(SessionStore& store, const BodyModel& model, size_t capacity,
            CaptureReadOptions read = CaptureReadOptions(), const std::string& captures_root = "");

  // The context of store row `row`. Throws HttpError 404 for an unknown
  // plan and InputError when its capture is gone or changed; a failed load
  // is not cached, so the next request tries again.
  std::shared_ptr<PlanContext> Get(int64_t row);
  // Adds the context of a plan just made (no reload).
  void Put(int64_t row, std::shared_ptr<PlanContext> context);
  // Cancels the reloads in progress and every later one (they throw
  // HttpError 503), so a server that is stopping does not wait for a
  // reload that takes as long as the plan did.
  void Stop();

 private:
  using ContextFuture = std::shared_future<std::shared_ptr<PlanContext>>;
  void Touch(int64_t row);  // mu_ held: marks `row` most recent, evicts the oldest

  SessionStore& store_;
  const BodyModel& model_;
  const size_t capacity_;
  const CaptureReadOptions read_;
  PublicNames public_names_;
  CancelToken stopping_;
  std::mutex mu_;
  std::map<int64_t, ContextFuture> contexts_;
  std::list<int64_t> lru_;  // most recent first
};

}  // namespace oanbv::app
