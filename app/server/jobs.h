// The planning job queue: a submitted capture (or a replan) becomes a job;
// one worker thread plans the jobs, stores each plan in the session and
// puts its context in the plan cache. Requests are served by other threads,
// so a long plan never blocks the page; a request that wants the result
// waits on the job, bounded by the caller's timeout.
//
// So that no job can hold the queue (docs/API.md, "Limits"):
//   * the queue plans by priority, then in order: captures asking for at
//     most the server's default number of candidates first, then replans,
//     then captures asking for more. A capture of the first kind preempts
//     a running one of the last: that job goes back to the queue and
//     starts again (with a new budget) after it;
//   * a job has a time budget from its start (--job-budget): past it the
//     plan path is cancelled (core/geometry/cancel.h) and the job fails
//     with a message naming the budget (422);
//   * RequestStop cancels the running job the same way (503), so the
//     server stops within a fraction of a second while it plans.
// Job ids are unique across restarts: the next id is kept in a file next
// to the session database and reserved in blocks, so a crash may skip ids
// but never repeats one.
#pragma once

#include <condition_variable>
#include <cstdint>
#include <map>
#include <mutex>
#include <set>
#include <string>
#include <thread>
#include <utility>
#include <vector>

#include <nlohmann/json.hpp>

#include "app/pipeline/plan_path.h"
#include "app/server/events.h"
#include "app/server/http_util.h"
#include "app/server/plan_cache.h"
#include "core/geometry/cancel.h"
#include "sessions/session_store.h"

namespace oanbv::app {

struct Job {
  int64_t id = 0;
  std::string kind = "plan";     // "plan" | "replan"
  std::string state = "queued";  // queued | running | done | failed
  std::string error;
  // 422: the capture cannot be planned (or not within the job budget);
  // 503: the server stopped; 500: planning failed.
  int error_status = 0;
  int64_t session = 0;
  int64_t plan = 0;  // store row when done
  std::string capture_dir;
  bool remove_dir_on_failure = false;  // an uploaded capture nobody else refers to
  PipelineOptions options;
  double created = 0, started = 0, finished = 0;  // UNIX time, s; 0 = not yet
  // {"job", "kind", "state", "session", "capture_dir", "created", "started",
  //  "finished", "plan", "error", "url"?}
  nlohmann::json ToJson() const;
};

// The most candidates `generator` can make: positions x pitches (elevation),
// shells x per_shell (shell).
int64_t CandidateCount(const GeneratorOptions& generator);

// Pipeline options from a request's "options" object (docs/API.md, POST
// /api/captures) on top of `defaults`. Every value is range-checked, and
// the request may ask for at most `max_candidates` candidates. Throws
// InputError naming the key.
PipelineOptions OptionsFromJson(const nlohmann::json& j, PipelineOptions defaults,
                                int64_t max_candidates);

struct JobQueueOptions {
  double budget_seconds = 120;  // a job's longest run, from its start
  // Captures asking for more candidates than this wait behind replans.
  int64_t normal_candidates = 1000;
  // Where the next job id is kept ("" = ids from 1, not kept).
  std::string id_file;
  CaptureReadOptions read;  // the server's reader limits (--max-points, ...)
  // The captures root as clients may name it: a job's error says
  // "captures/capture-1f2e/..." rather than where the server keeps it.
  std::string captures_root;
};

class JobQueue {
 public:
  // Reads the id file (creating it); throws InputError when it holds no
  // id, RuntimeError when it cannot be read or written.
  JobQueue(SessionStore& store, const BodyModel& model, PlanCache& plans, Events& events,
           JobQueueOptions options);
  ~JobQueue();  // RequestStop() and Join()

  void Start();  // the worker thread
  // Wakes every waiter and cancels the running job; the worker then ends.
  void RequestStop();
  void Join();

  int64_t Enqueue(Job job);  // returns the job id
  // The job once done or failed, or as it stands after `seconds` (or at
  // stop). Throws HttpError 404 for an unknown (or forgotten) job.
  Job Wait(int64_t id, double seconds);
  std::vector<Job> Active();  // queued or running, by id

 private:
  void WorkerLoop();
  int Priority(const Job& job) const;
  int64_t NextId();  // mu_ held

  SessionStore& store_;
  const BodyModel& model_;
  PlanCache& plans_;
  Events& events_;
  const JobQueueOptions options_;
  PublicNames public_names_;  // options_.captures_root as "captures"
  std::thread worker_;
  std::mutex mu_;
  std::condition_variable cv_;
  bool stopping_ = false;
  std::set<std::pair<int, int64_t>> queue_;  // (priority, id): the next job first
  std::map<int64_t, Job> jobs_;              // bounded: the oldest finished jobs are forgotten
  CancelToken* running_ = nullptr;           // the running job's token (mu_)
  int running_priority_ = 0;
  bool preempt_ = false;  // the running job was cancelled to go back to the queue
  int64_t next_id_ = 1;
  int64_t reserved_ = 0;  // ids below this are reserved in the id file
};

}  // namespace oanbv::app
