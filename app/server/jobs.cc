#include "app/server/jobs.h"

#include <fcntl.h>
#include <sys/file.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <chrono>
#include <cmath>
#include <cstring>
#include <filesystem>
#include <iostream>
#include <limits>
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
constexpr int64_t kIdBlock = 64;  // ids reserved in the id file at a time
// The queue's priorities, first first (jobs.h).
constexpr int kCapture = 0, kReplan = 1, kLargeCapture = 2;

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
  j["started"] = started > 0 ? json(started) : json(nullptr);
  j["finished"] = finished > 0 ? json(finished) : json(nullptr);
  j["plan"] = plan > 0 ? json(plan) : json(nullptr);
  j["error"] = error.empty() ? json(nullptr) : json(error);
  if (plan > 0) j["url"] = "/api/plans/" + std::to_string(plan);
  return j;
}

int64_t CandidateCount(const GeneratorOptions& g) {
  if (g.kind == GeneratorKind::kElevation)
    return int64_t{g.elevation.num_positions} * int64_t{g.elevation.num_pitches};
  const ShellGeneratorOptions& s = g.shell;
  const double span = (s.radius_max - s.radius_min) / s.radius_step;
  const int64_t shells =
      std::isfinite(span) && span >= 0 ? int64_t(std::floor(span + 1e-9)) + 1 : 1;
  return shells * int64_t{s.per_shell};
}

namespace {

// An integer option in [lo, hi]; else InputError naming the key and the range.
int64_t IntegerOption(const json& v, const std::string& key, int64_t lo, int64_t hi) {
  const std::string range = std::to_string(lo) + ".." + std::to_string(hi);
  if (!v.is_number_integer()) throw InputError("options", key, "must be an integer in " + range);
  // Compared in the type the value was parsed as: 2^64 - 1 is no -1.
  const bool in = v.is_number_unsigned()
                      ? v.get<uint64_t>() <= static_cast<uint64_t>(hi) &&
                            (lo <= 0 || v.get<uint64_t>() >= static_cast<uint64_t>(lo))
                      : v.get<int64_t>() >= lo && v.get<int64_t>() <= hi;
  if (!in) throw InputError("options", key, "must be in " + range + " (got " + v.dump() + ")");
  return v.get<int64_t>();
}

double ShareOption(const json& v, const std::string& key) {
  if (!v.is_number() || !(v.get<double>() >= 0 && v.get<double>() <= 1))
    throw InputError("options", key, "must be a number in [0, 1]");
  return v.get<double>();
}

}  // namespace

PipelineOptions OptionsFromJson(const json& j, PipelineOptions o, int64_t max_candidates) {
  const std::string where = "options";
  if (j.is_null()) return o;
  if (!j.is_object()) throw InputError(where, "", "must be a JSON object");
  for (const auto& [key, value] : j.items()) {
    if (key == "weights") {
      const Weights w = WeightsFromJson(value, where);
      o.plan.evaluator.w_v = w.w_v, o.plan.evaluator.w_a = w.w_a, o.plan.evaluator.w_o = w.w_o;
    } else if (key == "seed") {
      o.plan.generator.seed = static_cast<uint32_t>(IntegerOption(value, key, 0, 0xFFFFFFFFll));
    } else if (key == "positions") {
      o.plan.generator.elevation.num_positions =
          static_cast<int>(IntegerOption(value, key, 1, 100000));
    } else if (key == "pitches") {
      o.plan.generator.elevation.num_pitches = static_cast<int>(IntegerOption(value, key, 1, 1000));
    } else if (key == "top_k") {
      o.plan.top_k = static_cast<int>(IntegerOption(value, key, 1, 100));
    } else if (key == "max_unmapped") {
      o.plan.max_unmapped = ShareOption(value, key);
    } else if (key == "travel_weight") {
      o.plan.travel_weight = ShareOption(value, key);
    } else if (key == "min_in_frame") {
      o.plan.evaluator.min_in_frame = ShareOption(value, key);
    } else if (key == "map_occluders") {
      if (!value.is_boolean()) throw InputError(where, key, "must be true or false");
      o.plan.map_occluders = value.get<bool>();
    } else if (key == "generator") {
      if (!value.is_string() || !FromString(value.get<std::string>(), &o.plan.generator.kind))
        throw InputError(where, key, "must be \"elevation\" or \"shell\"");
    } else if (key == "person") {
      // Where the operator marked the person, for a capture without a
      // mesh estimate (app/pipeline/person_finder.h).
      o.person = PersonHint::FromJson(value, "options.person");
    } else {
      throw InputError(where, key,
                       "unknown option (known: weights, seed, positions, pitches, top_k, "
                       "generator, map_occluders, "
                       "min_in_frame, max_unmapped, travel_weight, person)");
    }
  }
  // One planning job must not take the server's memory and time: the
  // candidates (and the plan, ~1 KB of JSON each) grow with M x P.
  const int64_t n = CandidateCount(o.plan.generator);
  if (n > max_candidates) {
    const GeneratorOptions& g = o.plan.generator;
    const std::string asked =
        g.kind == GeneratorKind::kElevation
            ? "positions x pitches = " + std::to_string(g.elevation.num_positions) + " x " +
                  std::to_string(g.elevation.num_pitches) + " = " + std::to_string(n)
            : "the shell generator's " + std::to_string(n);
    throw InputError(where,
                     j.contains("positions") || !j.contains("pitches") ? "positions" : "pitches",
                     asked + " candidates exceed this server's limit of " +
                         std::to_string(max_candidates) + " (--max-candidates)");
  }
  std::string err;
  if (!o.IsValid(&err)) throw InputError(where, "", err);
  return o;
}

namespace {

// The id file: one decimal number, the first id not yet reserved. Read
// and rewritten under an exclusive lock, so two servers on one database
// reserve different blocks; always 19 digits, so it is rewritten in place
// by one small write and never left empty by a crash.
int64_t ReserveIds(const std::string& path, int64_t at_least, int64_t block) {
  const int fd = ::open(path.c_str(), O_RDWR | O_CREAT | O_CLOEXEC, 0644);
  if (fd < 0)
    throw RuntimeError("cannot open the job id file " + path + ": " + std::strerror(errno));
  struct Closer {
    int fd;
    ~Closer() { ::close(fd); }
  } closer{fd};
  if (::flock(fd, LOCK_EX) != 0)
    throw RuntimeError("cannot lock the job id file " + path + ": " + std::strerror(errno));
  char buf[32] = {0};
  const ssize_t n = ::pread(fd, buf, sizeof buf - 1, 0);
  int64_t next = 1;
  if (n > 0) {
    char* stop = nullptr;
    const long long v = std::strtoll(buf, &stop, 10);
    if (v < 1 || (*stop != '\n' && *stop != '\0'))
      throw InputError(path, "",
                       "the job id file holds no positive id; it keeps job ids unique "
                       "across restarts (write a number above the last job id to reuse it)");
    next = v;
  }
  next = std::max(next, at_least);
  char text[24];
  const int len =
      std::snprintf(text, sizeof text, "%019lld\n", static_cast<long long>(next + block));
  if (::pwrite(fd, text, static_cast<size_t>(len), 0) != len || ::fsync(fd) != 0)
    throw RuntimeError("cannot write the job id file " + path + ": " + std::strerror(errno));
  return next;
}

std::string BudgetMessage(double seconds) {
  char line[240];
  std::snprintf(line, sizeof line,
                "planning took longer than the job budget of %g s (--job-budget); ask for fewer "
                "candidates (positions x pitches) or give the server a larger --job-budget",
                seconds);
  return line;
}

}  // namespace

JobQueue::JobQueue(SessionStore& store, const BodyModel& model, PlanCache& plans, Events& events,
                   JobQueueOptions options)
    : store_(store), model_(model), plans_(plans), events_(events), options_(std::move(options)) {
  if (!options_.captures_root.empty()) public_names_.Add(options_.captures_root, "captures");
  if (!options_.id_file.empty()) {
    next_id_ = ReserveIds(options_.id_file, 1, kIdBlock);
    reserved_ = next_id_ + kIdBlock;
  }
}

int64_t JobQueue::NextId() {
  if (!options_.id_file.empty() && next_id_ >= reserved_) {
    next_id_ = ReserveIds(options_.id_file, next_id_, kIdBlock);
    reserved_ = next_id_ + kIdBlock;
  }
  return next_id_++;
}

int JobQueue::Priority(const Job& job) const {
  if (CandidateCount(job.options.plan.generator) > options_.normal_candidates) return kLargeCapture;
  return job.kind == "replan" ? kReplan : kCapture;
}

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
    if (running_) running_->Cancel("the server is stopping");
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
    id = NextId();
    job.id = id;
    job.created = Now();
    const int priority = Priority(job);
    queue_.insert({priority, id});
    jobs_[id] = std::move(job);
    // A capture of the usual size does not wait behind a larger one: that
    // one goes back to the queue and starts again after it.
    if (running_ && running_priority_ == kLargeCapture && priority == kCapture && !preempt_) {
      preempt_ = true;
      running_->Cancel("preempted by a capture of higher priority");
    }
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
    CancelToken cancel;
    {
      std::unique_lock<std::mutex> lock(mu_);
      cv_.wait(lock, [&] { return stopping_ || !queue_.empty(); });
      if (stopping_) return;
      running_priority_ = queue_.begin()->first;
      id = queue_.begin()->second;
      queue_.erase(queue_.begin());
      preempt_ = false;
      Job& j = jobs_[id];
      j.state = "running";
      j.started = Now();
      job = j;
      cancel.SetDeadline(std::chrono::steady_clock::now() +
                             std::chrono::duration_cast<std::chrono::steady_clock::duration>(
                                 std::chrono::duration<double>(options_.budget_seconds)),
                         BudgetMessage(options_.budget_seconds));
      running_ = &cancel;
    }
    cv_.notify_all();
    events_.Bump();
    std::string error;
    int status = 0;
    int64_t plan_row = 0;
    try {
      Capture capture = ReadCapture(job.capture_dir, options_.read);
      const std::string hash = CaptureHash(job.capture_dir, options_.read);
      cancel.ThrowIfCancelled();
      PlanRun run = PlanCapture(capture, hash, model_, job.options, &cancel);
      cancel.ThrowIfCancelled();  // a plan finished past its budget is not stored either
      const PlanRecord rec = store_.AddPlan(job.session, PlanRecordFor(capture, run));
      plan_row = rec.id;
      plans_.Put(rec.id, std::make_shared<PlanContext>(std::move(capture), std::move(run)));
      std::cerr << "serve: plan " << rec.id << " (" << rec.plan_id << ") for " << job.capture_dir
                << " in session " << job.session << "\n";
    } catch (const Cancelled& e) {
      std::unique_lock<std::mutex> lock(mu_);
      if (preempt_ && !stopping_) {
        running_ = nullptr;
        Job& j = jobs_[id];
        j.state = "queued";
        j.started = 0;
        queue_.insert({running_priority_, id});
        lock.unlock();
        std::cerr << "serve: job " << id << " preempted by a capture; queued again\n";
        cv_.notify_all();
        events_.Bump();
        continue;
      }
      error = std::string("planning cancelled: ") + e.what();
      status = stopping_ ? 503 : 422;
    } catch (const InputError& e) {
      error = std::string("cannot plan this capture: ") + e.what();
      status = 422;
    } catch (const std::exception& e) {
      error = std::string("planning failed: ") + e.what();
      status = 500;
    }
    if (!error.empty()) {
      std::cerr << "serve: job " << id << ": " << error << "\n";
      // The log keeps the server's paths; the client sees public names.
      error = public_names_.Apply(error);
      if (job.remove_dir_on_failure) {
        std::error_code ec;
        fs::remove_all(job.capture_dir, ec);
      }
    }
    {
      std::lock_guard<std::mutex> lock(mu_);
      running_ = nullptr;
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
