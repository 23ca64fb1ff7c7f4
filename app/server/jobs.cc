#include "app/server/jobs.h"

#include <algorithm>
#include <chrono>
#include <filesystem>
#include <iostream>
#include <memory>
#include <utility>

#include "app/pipeline/operator.h"
#include "app/server/http_util.h"
#include "core/geometry/error.h"
#include "datasets/capture.h"

namespace oanbv::app {

namespace fs = std::filesystem;
using nlohmann::json;

namespace {

constexpr size_t kMaxJobs = 500;  // jobs remembered (finished ones are forgotten first)

double Now() {
  return std::chrono::duration<double>(std::chrono::system_clock::now().time_since_epoch()).count();
}

bool Finished(const Job& job) { return job.state == "done" || job.state == "failed"; }

}  // namespace

json Job::ToJson() const {
  json j = {{"job", id},
            {"kind", kind},
            {"state", state},
            {"session", session},
            {"capture_dir", capture_dir},
            {"created", created}};
  j["plan"] = plan > 0 ? json(plan) : json(nullptr);
  j["error"] = error.empty() ? json(nullptr) : json(error);
  if (plan > 0) j["url"] = "/api/plans/" + std::to_string(plan);
  return j;
}

PipelineOptions OptionsFromJson(const json& j, PipelineOptions o) {
  const std::string where = "options";
  if (j.is_null()) return o;
  if (!j.is_object()) throw InputError(where, "", "must be a JSON object");
  for (const auto& [key, value] : j.items()) {
    if (key == "weights") {
      const Weights w = WeightsFromJson(value, where);
      o.plan.evaluator.w_v = w.w_v, o.plan.evaluator.w_a = w.w_a, o.plan.evaluator.w_o = w.w_o;
    } else if (key == "seed") {
      if (!value.is_number_unsigned())
        throw InputError(where, key, "must be a non-negative integer");
      o.plan.generator.seed = value.get<uint32_t>();
    } else if (key == "positions" || key == "pitches" || key == "top_k") {
      if (!value.is_number_integer()) throw InputError(where, key, "must be an integer");
      const int v = static_cast<int>(std::clamp<int64_t>(value.get<int64_t>(), -1, 1000000));
      if (key == "positions") o.plan.generator.elevation.num_positions = v;
      if (key == "pitches") o.plan.generator.elevation.num_pitches = v;
      if (key == "top_k") o.plan.top_k = v;
    } else if (key == "max_unmapped") {
      if (!value.is_number()) throw InputError(where, key, "must be a number in [0, 1]");
      o.plan.max_unmapped = value.get<double>();
    } else if (key == "min_in_frame") {
      if (!value.is_number()) throw InputError(where, key, "must be a number in [0, 1]");
      o.plan.evaluator.min_in_frame = value.get<double>();
    } else if (key == "map_occluders") {
      if (!value.is_boolean()) throw InputError(where, key, "must be true or false");
      o.plan.map_occluders = value.get<bool>();
    } else if (key == "generator") {
      if (!value.is_string() || !FromString(value.get<std::string>(), &o.plan.generator.kind))
        throw InputError(where, key, "must be \"elevation\" or \"shell\"");
    } else {
      throw InputError(where, key,
                       "unknown option (known: weights, seed, positions, pitches, top_k, "
                       "generator, map_occluders, "
                       "min_in_frame, max_unmapped)");
    }
  }
  std::string err;
  if (!o.IsValid(&err)) throw InputError(where, "", err);
  return o;
}

JobQueue::JobQueue(SessionStore& store, const BodyModel& model, PlanCache& plans, Events& events)
    : store_(store), model_(model), plans_(plans), events_(events) {}

JobQueue::~JobQueue() {
  RequestStop();
  Join();
}

void JobQueue::Start() {
  worker_ = std::thread([this] { WorkerLoop(); });
}

void JobQueue::RequestStop() {
  {
    std::lock_guard<std::mutex> lock(mu_);
    stopping_ = true;
  }
  cv_.notify_all();
}

void JobQueue::Join() {
  if (worker_.joinable()) worker_.join();
}

int64_t JobQueue::Enqueue(Job job) {
  int64_t id;
  {
    std::lock_guard<std::mutex> lock(mu_);
    id = next_id_++;
    job.id = id;
    job.created = Now();
    jobs_[id] = std::move(job);
    queue_.push_back(id);
    while (jobs_.size() > kMaxJobs) {
      auto it = std::find_if(jobs_.begin(), jobs_.end(),
                             [](const auto& kv) { return Finished(kv.second); });
      if (it == jobs_.end()) break;
      jobs_.erase(it);
    }
  }
  cv_.notify_all();
  return id;
}

Job JobQueue::Wait(int64_t id, double seconds) {
  std::unique_lock<std::mutex> lock(mu_);
  const auto deadline = std::chrono::steady_clock::now() + std::chrono::duration<double>(seconds);
  cv_.wait_until(lock, deadline, [&] {
    const auto it = jobs_.find(id);
    return stopping_ || it == jobs_.end() || Finished(it->second);
  });
  const auto it = jobs_.find(id);
  if (it == jobs_.end()) throw HttpError(404, "unknown job " + std::to_string(id));
  return it->second;
}

std::vector<Job> JobQueue::Active() {
  std::lock_guard<std::mutex> lock(mu_);
  std::vector<Job> out;
  for (const auto& [id, job] : jobs_)
    if (!Finished(job)) out.push_back(job);
  return out;
}

void JobQueue::WorkerLoop() {
  for (;;) {
    int64_t id;
    Job job;
    {
      std::unique_lock<std::mutex> lock(mu_);
      cv_.wait(lock, [&] { return stopping_ || !queue_.empty(); });
      if (stopping_) return;
      id = queue_.front();
      queue_.pop_front();
      jobs_[id].state = "running";
      job = jobs_[id];
    }
    cv_.notify_all();
    events_.Bump();
    std::string error;
    int status = 0;
    int64_t plan_row = 0;
    try {
      Capture capture = ReadCapture(job.capture_dir);
      PlanRun run = PlanCapture(capture, CaptureHash(job.capture_dir), model_, job.options);
      const PlanRecord rec = store_.AddPlan(job.session, PlanRecordFor(run.plan));
      plan_row = rec.id;
      plans_.Put(rec.id, std::make_shared<PlanContext>(std::move(capture), std::move(run)));
      std::cerr << "serve: plan " << rec.id << " (" << rec.plan_id << ") for " << job.capture_dir
                << " in session " << job.session << "\n";
    } catch (const InputError& e) {
      error = std::string("cannot plan this capture: ") + e.what();
      status = 422;
    } catch (const std::exception& e) {
      error = std::string("planning failed: ") + e.what();
      status = 500;
    }
    if (!error.empty()) {
      std::cerr << "serve: job " << id << ": " << error << "\n";
      if (job.remove_dir_on_failure) {
        std::error_code ec;
        fs::remove_all(job.capture_dir, ec);
      }
    }
    {
      std::lock_guard<std::mutex> lock(mu_);
      Job& j = jobs_[id];
      j.state = error.empty() ? "done" : "failed";
      j.error = error;
      j.error_status = status;
      j.plan = plan_row;
      j.finished = Now();
    }
    cv_.notify_all();
    events_.Bump();
  }
}

}  // namespace oanbv::app
