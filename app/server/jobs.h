// The planning job queue: a submitted capture (or a replan) becomes a job;
// one worker thread plans the jobs in order, stores each plan in the
// session and puts its context in the plan cache. Requests are served by
// other threads, so a long plan never blocks the page; a request that wants
// the result waits on the job, bounded by the caller's timeout.
#pragma once

#include <condition_variable>
#include <cstdint>
#include <deque>
#include <map>
#include <mutex>
#include <string>
#include <thread>
#include <vector>

#include <nlohmann/json.hpp>

#include "app/pipeline/plan_path.h"
#include "app/server/events.h"
#include "app/server/plan_cache.h"
#include "sessions/session_store.h"

namespace oanbv::app {

struct Job {
  int64_t id = 0;
  std::string kind = "plan";     // "plan" | "replan"
  std::string state = "queued";  // queued | running | done | failed
  std::string error;
  int error_status = 0;  // 422: the capture cannot be planned; 500: planning failed
  int64_t session = 0;
  int64_t plan = 0;  // store row when done
  std::string capture_dir;
  bool remove_dir_on_failure = false;  // an uploaded capture nobody else refers to
  PipelineOptions options;
  double created = 0, finished = 0;  // UNIX time, s
  // {"job", "kind", "state", "session", "capture_dir", "created", "plan", "error", "url"?}
  nlohmann::json ToJson() const;
};

// Pipeline options from a request's "options" object (docs/API.md, POST
// /api/captures) on top of `defaults`. Throws InputError naming the key.
PipelineOptions OptionsFromJson(const nlohmann::json& j, PipelineOptions defaults);

class JobQueue {
 public:
  JobQueue(SessionStore& store, const BodyModel& model, PlanCache& plans, Events& events);
  ~JobQueue();  // RequestStop() and Join()

  void Start();  // the worker thread
  // Wakes every waiter and lets the worker end after its current job.
  void RequestStop();
  void Join();

  int64_t Enqueue(Job job);  // returns the job id
  // The job once done or failed, or as it stands after `seconds` (or at
  // stop). Throws HttpError 404 for an unknown (or forgotten) job.
  Job Wait(int64_t id, double seconds);
  std::vector<Job> Active();  // queued or running, by id

 private:
  void WorkerLoop();

  SessionStore& store_;
  const BodyModel& model_;
  PlanCache& plans_;
  Events& events_;
  std::thread worker_;
  std::mutex mu_;
  std::condition_variable cv_;
  bool stopping_ = false;
  std::deque<int64_t> queue_;
  std::map<int64_t, Job> jobs_;  // bounded: the oldest finished jobs are forgotten
  int64_t next_id_ = 1;
};

}  // namespace oanbv::app
