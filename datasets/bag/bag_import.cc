#include "datasets/bag/bag_import.h"

#include <algorithm>
#include <cmath>
#include <cstring>
#include <filesystem>
#include <iomanip>
#include <set>
#include <sstream>

#include <opencv2/imgproc.hpp>

#include "core/geometry/error.h"
#include "datasets/bag/mcap_writer.h"

namespace oanbv::bag {
namespace fs = std::filesystem;
using json = nlohmann::json;

namespace {

constexpr TimeNs kSecond = 1'000'000'000;

TimeNs ToNs(double seconds) { return static_cast<TimeNs>(std::llround(seconds * 1e9)); }
double ToSeconds(TimeNs ns) { return static_cast<double>(ns) * 1e-9; }

std::string Seconds(TimeNs ns) {
  std::ostringstream s;
  s << std::fixed << std::setprecision(3) << ToSeconds(ns);
  return s.str();
}

// Types each input accepts.
const std::map<std::string, std::set<std::string>>& InputTypes() {
  static const std::map<std::string, std::set<std::string>> types = {
      {"rgb", {"sensor_msgs/msg/Image", "sensor_msgs/msg/CompressedImage"}},
      {"camera_info", {"sensor_msgs/msg/CameraInfo"}},
      {"depth", {"sensor_msgs/msg/Image", "sensor_msgs/msg/CompressedImage"}},
      {"cloud", {"sensor_msgs/msg/PointCloud2"}},
      {"elevation", {"unitree_go/msg/HeightMap", "grid_map_msgs/msg/GridMap"}},
      {"human", {"std_msgs/msg/String"}},
      {"mask", {"sensor_msgs/msg/Image"}},
      {"detections", {"vision_msgs/msg/Detection2DArray"}},
      {"tf", {"tf2_msgs/msg/TFMessage"}},
      {"tf_static", {"tf2_msgs/msg/TFMessage"}},
  };
  return types;
}

const std::vector<std::string>& InputOrder() {
  static const std::vector<std::string> order = {"rgb",       "camera_info", "depth", "cloud",
                                                 "elevation", "human",       "mask",  "detections",
                                                 "tf",        "tf_static"};
  return order;
}

std::vector<std::string> Names(const ImportTopics& t, const std::string& input) {
  if (input == "rgb") return t.rgb;
  if (input == "camera_info") return t.camera_info;
  if (input == "depth") return t.depth;
  if (input == "cloud") return t.cloud;
  if (input == "elevation") return t.elevation;
  if (input == "human") return t.human;
  if (input == "mask") return t.mask;
  if (input == "detections") return t.detections;
  if (input == "tf") return {t.tf};
  return {t.tf_static};
}

bool Required(const std::string& input) { return input == "rgb" || input == "camera_info"; }

std::vector<TopicChoice> ChooseTopics(const BagSummary& s, const ImportTopics& topics) {
  std::vector<TopicChoice> out;
  for (const std::string& input : InputOrder()) {
    TopicChoice c;
    c.input = input;
    c.required = Required(input);
    c.tried = Names(topics, input);
    for (const std::string& name : c.tried) {
      if (name.empty()) continue;
      const BagTopic* t = s.FindTopic(name);
      if (!t) continue;
      if (!InputTypes().at(input).count(t->type))
        throw InputError(
            s.path, "topic " + name,
            "has type " + t->type + ", which cannot be the " + input + " input (expected one of: " +
                [&] {
                  std::string l;
                  for (const auto& ty : InputTypes().at(input)) l += (l.empty() ? "" : ", ") + ty;
                  return l;
                }() +
                ")");
      c.topic = name;
      c.type = t->type;
      c.count = t->message_count;
      break;
    }
    out.push_back(std::move(c));
  }
  return out;
}

const TopicChoice& Choice(const std::vector<TopicChoice>& v, const std::string& input) {
  for (const auto& c : v)
    if (c.input == input) return c;
  throw std::logic_error("no input " + input);
}

std::string JoinNames(const std::vector<std::string>& names) {
  std::string s;
  for (const auto& n : names) s += (s.empty() ? "" : ", ") + n;
  return s.empty() ? "(none)" : s;
}

std::vector<std::string> Problems(const std::vector<TopicChoice>& choices) {
  std::vector<std::string> p;
  for (const auto& c : choices)
    if (c.required && c.topic.empty())
      p.push_back("no " + c.input + " topic: looked for " + JoinNames(c.tried) +
                  " (name another in --topics FILE)");
  if (Choice(choices, "depth").topic.empty() && Choice(choices, "cloud").topic.empty())
    p.push_back("neither a depth topic (looked for " + JoinNames(Choice(choices, "depth").tried) +
                ") nor a cloud topic (looked for " + JoinNames(Choice(choices, "cloud").tried) +
                "): a capture needs one");
  if (Choice(choices, "tf").topic.empty() && Choice(choices, "tf_static").topic.empty())
    p.push_back("no TF topics (" + JoinNames(Choice(choices, "tf").tried) + ", " +
                JoinNames(Choice(choices, "tf_static").tried) + "): the frames come from TF");
  return p;
}

// A message copied out of a read, for decoding after it.
struct Stored {
  TimeNs log_time = 0;
  std::vector<uint8_t> data;
};

// Reads every message of `topics` in [start, end] (log time); a topic in
// `narrow` is kept only within its own, narrower [start, end] (depth and
// camera info, matched to the image within the sync tolerance, need not
// be copied over the whole window of the maps and estimates).
using Narrow = std::map<std::string, std::pair<TimeNs, TimeNs>>;
std::map<std::string, std::vector<Stored>> ReadWindow(BagReader& bag,
                                                      const std::set<std::string>& topics,
                                                      TimeNs start, TimeNs end,
                                                      const ProgressCallback& progress,
                                                      const Narrow& narrow = {}) {
  std::map<std::string, std::vector<Stored>> out;
  if (topics.empty()) return out;
  ReadFilter f;
  f.topics = topics;
  f.start_ns = start;
  f.end_ns = end;
  bag.Read(
      f,
      [&](const BagMessage& m) {
        const auto n = narrow.find(m.topic->name);
        if (n != narrow.end() &&
            (m.log_time_ns < n->second.first || m.log_time_ns > n->second.second))
          return true;
        out[m.topic->name].push_back(
            {m.log_time_ns, std::vector<uint8_t>(m.data, m.data + m.size)});
        return true;
      },
      progress);
  return out;
}

void AddTf(TfBuffer* tf, const std::vector<Stored>& messages, const std::string& topic,
           bool is_static) {
  for (const Stored& m : messages)
    for (const RosTransform& t : DecodeTfMessage(m.data.data(), m.data.size(), topic).transforms)
      tf->Add(t, is_static);
}

TimeNs SaturatingAdd(TimeNs a, TimeNs b) {
  if (b > 0 && a > kTimeMax - b) return kTimeMax;
  if (b < 0 && a < kTimeMin - b) return kTimeMin;
  return a + b;
}

Rigid3d FromTranslationRotation(const Eigen::Vector3d& t, const Eigen::Quaterniond& q) {
  Rigid3d x = Rigid3d::Identity();
  x.linear() = q.normalized().toRotationMatrix();
  x.translation() = t;
  return x;
}

}  // namespace

// ------------------------------------------------------------------ topics --

json ImportTopics::ToJson() const {
  return {{"rgb", rgb},
          {"camera_info", camera_info},
          {"depth", depth},
          {"cloud", cloud},
          {"elevation", elevation},
          {"elevation_layer", elevation_layer},
          {"human", human},
          {"mask", mask},
          {"detections", detections},
          {"tf", tf},
          {"tf_static", tf_static},
          {"world_frame", world_frame},
          {"base_frame", base_frame},
          {"sync_tolerance", sync_tolerance},
          {"max_age", max_age},
          {"robot",
           {{"standing_height", robot.standing_height},
            {"step_height", robot.step_height},
            {"pitch_range", robot.pitch_range},
            {"footprint_radius", robot.footprint_radius}}}};
}

ImportTopics ImportTopics::FromJson(const json& j, const std::string& where) {
  if (!j.is_object()) throw InputError(where, "", "must be a JSON object");
  ImportTopics t;
  auto list = [&](const char* key, std::vector<std::string>* out) {
    if (!j.contains(key)) return;
    const json& v = j[key];
    if (v.is_string()) {
      *out = {v.get<std::string>()};
    } else if (v.is_array()) {
      out->clear();
      for (const json& e : v) {
        if (!e.is_string()) throw InputError(where, key, "must be a topic name or a list of them");
        out->push_back(e.get<std::string>());
      }
    } else {
      throw InputError(where, key, "must be a topic name or a list of them");
    }
  };
  auto text = [&](const char* key, std::string* out) {
    if (!j.contains(key)) return;
    if (!j[key].is_string()) throw InputError(where, key, "must be a string");
    *out = j[key].get<std::string>();
  };
  auto number = [&](const char* key, double* out) {
    if (!j.contains(key)) return;
    if (!j[key].is_number()) throw InputError(where, key, "must be a number");
    *out = j[key].get<double>();
  };
  // The keys are ToJson's: a file holds what `bag info --json` shows.
  const json known = ImportTopics().ToJson();
  std::string names;
  for (const auto& [k, v] : known.items()) names += (names.empty() ? "" : ", ") + k;
  for (const auto& [k, v] : j.items())
    if (!known.contains(k)) throw InputError(where, k, "unknown key (known: " + names + ")");
  list("rgb", &t.rgb);
  list("camera_info", &t.camera_info);
  list("depth", &t.depth);
  list("cloud", &t.cloud);
  list("elevation", &t.elevation);
  text("elevation_layer", &t.elevation_layer);
  list("human", &t.human);
  list("mask", &t.mask);
  list("detections", &t.detections);
  text("tf", &t.tf);
  text("tf_static", &t.tf_static);
  text("world_frame", &t.world_frame);
  text("base_frame", &t.base_frame);
  number("sync_tolerance", &t.sync_tolerance);
  number("max_age", &t.max_age);
  if (j.contains("robot")) {
    const json& r = j["robot"];
    if (!r.is_object()) throw InputError(where, "robot", "must be an object");
    auto rn = [&](const char* key, double* out) {
      if (!r.contains(key)) return;
      if (!r[key].is_number())
        throw InputError(where, std::string("robot.") + key, "must be a number");
      *out = r[key].get<double>();
    };
    rn("standing_height", &t.robot.standing_height);
    rn("step_height", &t.robot.step_height);
    rn("footprint_radius", &t.robot.footprint_radius);
    if (r.contains("pitch_range")) {
      const json& p = r["pitch_range"];
      if (!p.is_array() || p.size() != 2 || !p[0].is_number() || !p[1].is_number())
        throw InputError(where, "robot.pitch_range", "must be [min, max] in radians");
      t.robot.pitch_range = {p[0].get<double>(), p[1].get<double>()};
    }
  }
  std::string error;
  if (!t.IsValid(&error)) throw InputError(where, "", error);
  return t;
}

bool ImportTopics::IsValid(std::string* error) const {
  auto fail = [&](const std::string& e) {
    if (error) *error = e;
    return false;
  };
  if (rgb.empty()) return fail("rgb: at least one colour image topic is needed");
  if (camera_info.empty()) return fail("camera_info: at least one camera info topic is needed");
  if (world_frame.empty() || base_frame.empty())
    return fail("world_frame and base_frame must be frame names");
  if (!(sync_tolerance > 0 && sync_tolerance <= 10))
    return fail("sync_tolerance must be in (0, 10] seconds (got " + std::to_string(sync_tolerance) +
                ")");
  if (!(max_age > 0 && max_age <= 3600))
    return fail("max_age must be in (0, 3600] seconds (got " + std::to_string(max_age) + ")");
  std::string field, e;
  if (!robot.IsValid(&field, &e)) return fail("robot." + field + ": " + e);
  return true;
}

// ---------------------------------------------------------------------- TF --

void TfBuffer::Add(const RosTransform& t, bool is_static) {
  const std::string& parent = t.header.frame_id;
  const std::string& child = t.child_frame_id;
  if (parent.empty() || child.empty() || parent == child) return;
  if (!t.translation.allFinite() || !t.rotation.coeffs().allFinite() || t.rotation.norm() < 1e-6)
    throw InputError("TF", child, "transform " + parent + " <- " + child + " is not finite");
  Edge& e = edges_[child];
  if (e.samples.empty()) {
    e.parent = parent;
    e.is_static = is_static;
  } else if (e.parent != parent) {
    throw InputError("TF", child,
                     "frame '" + child + "' has two parents, '" + e.parent + "' and '" + parent +
                         "': TF must be a tree");
  }
  if (is_static) {
    e.is_static = true;
    e.samples.assign(1, {0, t.translation, t.rotation.normalized()});
    return;
  }
  if (e.is_static) return;  // a static edge is not overridden by dynamic samples
  Sample s{t.header.stamp_ns, t.translation, t.rotation.normalized()};
  auto it = std::lower_bound(e.samples.begin(), e.samples.end(), s.stamp,
                             [](const Sample& a, TimeNs b) { return a.stamp < b; });
  if (it != e.samples.end() && it->stamp == s.stamp)
    *it = s;
  else
    e.samples.insert(it, s);
}

Rigid3d TfBuffer::ParentFromChild(const std::string& child, const Edge& e, TimeNs t) const {
  if (e.is_static) return FromTranslationRotation(e.samples[0].translation, e.samples[0].rotation);
  const auto& s = e.samples;
  auto it = std::lower_bound(s.begin(), s.end(), t,
                             [](const Sample& a, TimeNs b) { return a.stamp < b; });
  if (it != s.end() && it->stamp == t)
    return FromTranslationRotation(it->translation, it->rotation);
  const Sample* before = it == s.begin() ? nullptr : &*(it - 1);
  const Sample* after = it == s.end() ? nullptr : &*it;
  if (before && after && after->stamp - before->stamp <= max_gap_ns_) {
    const double a =
        static_cast<double>(t - before->stamp) / static_cast<double>(after->stamp - before->stamp);
    const Eigen::Vector3d tr = (1 - a) * before->translation + a * after->translation;
    const Eigen::Quaterniond q = before->rotation.slerp(a, after->rotation);
    return FromTranslationRotation(tr, q);
  }
  // One side only (the edge's first or last stamp), close enough to hold.
  const Sample* near = nullptr;
  if (before && t - before->stamp <= max_gap_ns_) near = before;
  if (after && after->stamp - t <= max_gap_ns_ && (!near || after->stamp - t < t - near->stamp))
    near = after;
  if (near) return FromTranslationRotation(near->translation, near->rotation);
  std::string nearest;
  if (before) nearest += "the last before at " + Seconds(before->stamp) + " s";
  if (after)
    nearest +=
        std::string(before ? ", " : "") + "the first after at " + Seconds(after->stamp) + " s";
  throw InputError("TF", child,
                   "no transform " + e.parent + " <- " + child + " within " + Seconds(max_gap_ns_) +
                       " s of " + Seconds(t) + " s (" + nearest + ")");
}

Rigid3d TfBuffer::Lookup(const std::string& target, const std::string& source, TimeNs t) const {
  if (target == source) return Rigid3d::Identity();
  // Chains to the root: frame -> its ancestors.
  auto chain = [&](const std::string& f) {
    std::vector<std::string> c{f};
    std::set<std::string> seen{f};
    for (auto it = edges_.find(f); it != edges_.end(); it = edges_.find(it->second.parent)) {
      if (!seen.insert(it->second.parent).second)
        throw InputError("TF", f, "the TF tree has a cycle through '" + it->second.parent + "'");
      c.push_back(it->second.parent);
    }
    return c;
  };
  const std::vector<std::string> up_source = chain(source), up_target = chain(target);
  std::string common;
  for (const std::string& f : up_source)
    if (std::find(up_target.begin(), up_target.end(), f) != up_target.end()) {
      common = f;
      break;
    }
  if (common.empty()) {
    const bool known_s = edges_.count(source) ||
                         std::any_of(edges_.begin(), edges_.end(),
                                     [&](const auto& e) { return e.second.parent == source; });
    const bool known_t = edges_.count(target) ||
                         std::any_of(edges_.begin(), edges_.end(),
                                     [&](const auto& e) { return e.second.parent == target; });
    std::string why = !known_s   ? "frame '" + source + "' is not in the TF tree"
                      : !known_t ? "frame '" + target + "' is not in the TF tree"
                                 : "they are in different trees (roots '" + up_source.back() +
                                       "' and '" + up_target.back() + "')";
    throw InputError("TF", target + " <- " + source,
                     "no TF path from '" + source + "' to '" + target + "': " + why);
  }
  // common_from_source and common_from_target.
  auto to_common = [&](const std::vector<std::string>& up) {
    Rigid3d x = Rigid3d::Identity();
    for (const std::string& f : up) {
      if (f == common) break;
      x = ParentFromChild(f, edges_.at(f), t) * x;
    }
    return x;
  };
  return to_common(up_target).inverse() * to_common(up_source);
}

std::map<std::string, std::string> TfBuffer::Parents() const {
  std::map<std::string, std::string> p;
  for (const auto& [child, e] : edges_) p[child] = e.parent;
  return p;
}

// --------------------------------------------------------------------- info --

json BagInfo::ToJson() const {
  json topics = json::array();
  for (const BagTopic& t : summary.topics)
    topics.push_back({{"name", t.name},
                      {"type", t.type},
                      {"encoding", t.encoding},
                      {"messages", t.message_count}});
  json inputs = json::object();
  for (const TopicChoice& c : this->inputs)
    inputs[c.input] = {{"topic", c.topic.empty() ? json(nullptr) : json(c.topic)},
                       {"type", c.type},
                       {"messages", c.count},
                       {"required", c.required},
                       {"looked_for", c.tried}};
  return {{"path", summary.path},
          {"storage", summary.storage},
          {"files", summary.files},
          {"bytes", summary.bytes},
          {"indexed", summary.indexed},
          {"messages", summary.message_count},
          {"start", ToSeconds(summary.start_ns)},
          {"end", ToSeconds(summary.end_ns)},
          {"duration", ToSeconds(summary.end_ns - summary.start_ns)},
          {"topics", topics},
          {"tf_frames", frames},
          {"inputs", inputs},
          {"problems", problems},
          {"importable", problems.empty()}};
}

std::string BagInfo::ToText() const {
  std::ostringstream s;
  s << summary.path << ": rosbag2 " << summary.storage << ", " << summary.bytes / 1e6 << " MB, "
    << summary.message_count << " messages over " << Seconds(summary.end_ns - summary.start_ns)
    << " s (from " << Seconds(summary.start_ns) << " to " << Seconds(summary.end_ns) << ")"
    << (summary.indexed ? "" : "; no summary section: read by a linear scan") << "\n";
  s << "topics:\n";
  for (const BagTopic& t : summary.topics)
    s << "  " << std::left << std::setw(52) << t.name << " " << std::setw(36) << t.type << " "
      << t.message_count << (t.encoding == "cdr" ? "" : "  (" + t.encoding + ": not readable)")
      << "\n";
  s << "TF frames (child <- parent):";
  if (frames.empty()) s << " none";
  s << "\n";
  for (const auto& [child, parent] : frames) s << "  " << child << " <- " << parent << "\n";
  s << "capture inputs:\n";
  for (const TopicChoice& c : inputs)
    s << "  " << std::left << std::setw(12) << c.input << " "
      << (c.topic.empty() ? std::string(c.required ? "MISSING" : "-") + " (looked for " +
                                JoinNames(c.tried) + ")"
                          : c.topic + " (" + std::to_string(c.count) + ")")
      << "\n";
  if (problems.empty())
    s << "importable: yes\n";
  else
    for (const auto& p : problems) s << "cannot import: " << p << "\n";
  return s.str();
}

BagInfo InspectBag(BagReader& bag, const ImportTopics& topics) {
  BagInfo info;
  info.summary = bag.Summary();
  info.inputs = ChooseTopics(info.summary, topics);
  info.problems = Problems(info.inputs);
  // The tree: every static transform and the dynamic ones of the first
  // 10 s (enough to name the frames without reading the whole bag).
  TfBuffer tf;
  const std::string& tfs = Choice(info.inputs, "tf_static").topic;
  const std::string& tfd = Choice(info.inputs, "tf").topic;
  if (!tfs.empty()) AddTf(&tf, ReadWindow(bag, {tfs}, kTimeMin, kTimeMax, {})[tfs], tfs, true);
  if (!tfd.empty())
    AddTf(&tf,
          ReadWindow(bag, {tfd}, kTimeMin, SaturatingAdd(info.summary.start_ns, 10 * kSecond),
                     {})[tfd],
          tfd, false);
  info.frames = tf.Parents();
  return info;
}

// ------------------------------------------------------------------ import --

ImportSelection SelectionAt(const std::string& text) {
  ImportSelection s;
  s.mode = ImportSelection::Mode::kAt;
  std::string v = text;
  if (!v.empty() && v[0] == '@') {
    s.at_unix = true;
    v = v.substr(1);
  }
  size_t used = 0;
  try {
    s.at = std::stod(v, &used);
  } catch (const std::exception&) {
    used = 0;
  }
  if (used == 0 || used != v.size() || !std::isfinite(s.at))
    throw InputError("--at", "",
                     "'" + text +
                         "' is not a time: give seconds from the bag's start (12.5) "
                         "or a UNIX time after '@' (@1765580000.25)");
  return s;
}

namespace {

struct Picked {
  TimeNs log_time;
  std::vector<uint8_t> data;
};

// The colour images `sel` names, by log time.
std::vector<Picked> PickImages(BagReader& bag, const BagSummary& s, const std::string& topic,
                               const ImportSelection& sel, const ProgressCallback& progress) {
  std::vector<Picked> out;
  const BagTopic* t = s.FindTopic(topic);
  if (!t || t->message_count == 0) throw InputError(s.path, "topic " + topic, "has no messages");
  ReadFilter f;
  f.topics = {topic};
  auto keep = [&](const BagMessage& m) {
    out.push_back({m.log_time_ns, std::vector<uint8_t>(m.data, m.data + m.size)});
  };
  switch (sel.mode) {
    case ImportSelection::Mode::kNewest: {
      // Widening windows back from the end: a seek, not a scan, for an indexed bag.
      for (TimeNs back = 2 * kSecond; out.empty(); back *= 4) {
        f.start_ns = s.end_ns - back;
        bag.Read(
            f,
            [&](const BagMessage& m) {
              out.assign(1, {m.log_time_ns, std::vector<uint8_t>(m.data, m.data + m.size)});
              return true;
            },
            progress);
        if (f.start_ns <= s.start_ns) break;
      }
      break;
    }
    case ImportSelection::Mode::kAt: {
      const TimeNs at = sel.at_unix ? ToNs(sel.at) : SaturatingAdd(s.start_ns, ToNs(sel.at));
      if (at < s.start_ns || at > s.end_ns)
        throw InputError(s.path, "--at",
                         "time " + Seconds(at) + " s is outside the bag (" + Seconds(s.start_ns) +
                             " to " + Seconds(s.end_ns) + " s, i.e. 0 to " +
                             Seconds(s.end_ns - s.start_ns) + " s from its start)");
      std::optional<Picked> best;
      for (TimeNs half = 1 * kSecond; !best; half *= 4) {
        f.start_ns = at - half;
        f.end_ns = SaturatingAdd(at, half);
        bag.Read(
            f,
            [&](const BagMessage& m) {
              if (!best || std::llabs(m.log_time_ns - at) < std::llabs(best->log_time - at))
                best = Picked{m.log_time_ns, std::vector<uint8_t>(m.data, m.data + m.size)};
              return true;
            },
            progress);
        if (f.start_ns <= s.start_ns && f.end_ns >= s.end_ns) break;
      }
      if (best) out.push_back(std::move(*best));
      break;
    }
    case ImportSelection::Mode::kIndex: {
      if (sel.index >= t->message_count)
        throw InputError(s.path, "--index",
                         "image " + std::to_string(sel.index) + " does not exist: topic " + topic +
                             " has " + std::to_string(t->message_count) + " images (0 to " +
                             std::to_string(t->message_count - 1) + ")");
      uint64_t i = 0;
      bag.Read(
          f,
          [&](const BagMessage& m) {
            if (i++ < sel.index) return true;
            keep(m);
            return false;
          },
          progress);
      break;
    }
    case ImportSelection::Mode::kEvery: {
      if (!(sel.every > 0)) throw InputError("--every", "", "must be a positive number of seconds");
      const TimeNs step = ToNs(sel.every);
      TimeNs next = kTimeMin;
      bag.Read(
          f,
          [&](const BagMessage& m) {
            if (m.log_time_ns < next) return true;
            keep(m);
            next = SaturatingAdd(m.log_time_ns, step);
            return true;
          },
          progress);
      break;
    }
  }
  if (out.empty()) throw InputError(s.path, "topic " + topic, "no image at the requested time");
  return out;
}

// Header stamp of a message on `input`'s topic (for matching), decoding
// just enough of it.
TimeNs StampOf(const std::string& input, const std::string& type, const std::string& topic,
               const Stored& m) {
  const uint8_t* d = m.data.data();
  const size_t n = m.data.size();
  if (type == "sensor_msgs/msg/Image") return DecodeImage(d, n, topic).header.stamp_ns;
  if (type == "sensor_msgs/msg/CompressedImage")
    return DecodeCompressedImage(d, n, topic).header.stamp_ns;
  if (type == "sensor_msgs/msg/CameraInfo") return DecodeCameraInfo(d, n, topic).header.stamp_ns;
  if (type == "sensor_msgs/msg/PointCloud2") return DecodePointCloud2(d, n, topic).header.stamp_ns;
  if (type == "unitree_go/msg/HeightMap") return ToNs(DecodeHeightMap(d, n, topic).stamp);
  if (type == "grid_map_msgs/msg/GridMap") return DecodeGridMap(d, n, topic).header.stamp_ns;
  if (type == "vision_msgs/msg/Detection2DArray")
    return DecodeDetection2DArray(d, n, topic).header.stamp_ns;
  (void)input;
  return m.log_time;  // std_msgs/String has no header: its log time
}

// Index of the message on `choice` nearest `t` within `tolerance` (mode
// nearest), or the newest at or before t + tolerance and no older than
// t - max_age (mode newest); -1 when none.
int Match(const TopicChoice& choice, const std::vector<Stored>& messages, TimeNs t,
          TimeNs tolerance, TimeNs max_age, bool nearest, std::vector<TimeNs>* stamps) {
  stamps->clear();
  int best = -1;
  for (size_t i = 0; i < messages.size(); ++i) {
    const TimeNs s = StampOf(choice.input, choice.type, choice.topic, messages[i]);
    stamps->push_back(s);
    if (nearest) {
      if (std::llabs(s - t) <= tolerance &&
          (best < 0 || std::llabs(s - t) < std::llabs((*stamps)[best] - t)))
        best = static_cast<int>(i);
    } else if (s <= t + tolerance && s >= t - max_age && (best < 0 || s >= (*stamps)[best])) {
      best = static_cast<int>(i);
    }
  }
  return best;
}

// The capture's elevation map (world frame) from a map in `frame`.
ElevationMap MapToWorld(ElevationMap map, const Rigid3d& world_from_map, const std::string& where) {
  const Eigen::Matrix3d r = world_from_map.linear();
  const double yaw = std::atan2(r(1, 0), r(0, 0));
  const Eigen::Matrix3d flat = Eigen::AngleAxisd(yaw, Eigen::Vector3d::UnitZ()).toRotationMatrix();
  if ((r - flat).cwiseAbs().maxCoeff() > 1e-3)
    throw InputError(where, "frame",
                     "the map's frame is tilted against the world frame; an elevation map must "
                     "lie in a frame whose z is the world's z");
  if (std::abs(yaw) > 1e-6) {
    // Rotated about z: resample onto a world-aligned grid (nearest cell).
    ElevationMap out;
    out.resolution = map.resolution;
    Eigen::Vector2d lo(1e300, 1e300), hi(-1e300, -1e300);
    for (int cx : {0, map.width - 1})
      for (int cy : {0, map.height - 1}) {
        const Eigen::Vector3d p = world_from_map * Eigen::Vector3d(map.CellCentre(cx, cy).x(),
                                                                   map.CellCentre(cx, cy).y(), 0);
        lo = lo.cwiseMin(p.head<2>());
        hi = hi.cwiseMax(p.head<2>());
      }
    out.origin = lo;
    out.width = static_cast<int>(std::floor((hi.x() - lo.x()) / out.resolution)) + 1;
    out.height = static_cast<int>(std::floor((hi.y() - lo.y()) / out.resolution)) + 1;
    out.data.assign(static_cast<size_t>(out.width) * out.height, NAN);
    const Rigid3d map_from_world = world_from_map.inverse();
    for (int iy = 0; iy < out.height; ++iy)
      for (int ix = 0; ix < out.width; ++ix) {
        const Eigen::Vector2d c = out.CellCentre(ix, iy);
        const Eigen::Vector3d q = map_from_world * Eigen::Vector3d(c.x(), c.y(), 0);
        const auto cell = map.CellOf(q.head<2>());
        if (cell && map.Valid(cell->x(), cell->y()))
          out.At(ix, iy) = map.At(cell->x(), cell->y()) + world_from_map.translation().z();
      }
    return out;
  }
  map.origin += world_from_map.translation().head<2>();
  for (double& h : map.data)
    if (std::isfinite(h)) h += world_from_map.translation().z();
  return map;
}

}  // namespace

std::vector<ImportedFrame> ImportFrames(BagReader& bag, const ImportTopics& topics,
                                        const ImportSelection& selection,
                                        const ProgressCallback& progress) {
  std::string error;
  if (!topics.IsValid(&error)) throw InputError("topics", "", error);
  const BagSummary& s = bag.Summary();
  const std::vector<TopicChoice> choices = ChooseTopics(s, topics);
  const std::vector<std::string> problems = Problems(choices);
  if (!problems.empty()) throw InputError(s.path, "topics", problems.front());
  const TopicChoice& rgb = Choice(choices, "rgb");

  // Static transforms hold at any time: read once.
  TfBuffer tf_static;
  const std::string& tfs = Choice(choices, "tf_static").topic;
  if (!tfs.empty())
    AddTf(&tf_static, ReadWindow(bag, {tfs}, kTimeMin, kTimeMax, {})[tfs], tfs, true);

  const TimeNs tolerance = ToNs(topics.sync_tolerance);
  const TimeNs max_age = ToNs(topics.max_age);
  std::vector<ImportedFrame> frames;
  for (Picked& image : PickImages(bag, s, rgb.topic, selection, progress)) {
    const std::string where_rgb = rgb.topic;
    Capture c;
    c.source = "import";
    c.robot = topics.robot;
    json prov = {{"bag", fs::path(s.path).filename().string()},
                 {"storage", s.storage},
                 {"importer", "oanbv import"},
                 {"world_frame", topics.world_frame},
                 {"base_frame", topics.base_frame}};
    json inputs = json::object();

    // The colour image.
    RosHeader image_header;
    if (rgb.type == "sensor_msgs/msg/Image") {
      RosImage m = DecodeImage(image.data.data(), image.data.size(), where_rgb);
      image_header = m.header;
      cv::Mat mat = ImageToMat(m, where_rgb);
      if (mat.type() == CV_8UC1) cv::cvtColor(mat, mat, cv::COLOR_GRAY2BGR);
      if (mat.type() != CV_8UC3)
        throw InputError(where_rgb, "encoding",
                         "'" + m.encoding + "' is not a colour image (rgb8, bgr8 or mono8)");
      c.rgb = mat;
    } else {
      RosCompressedImage m = DecodeCompressedImage(image.data.data(), image.data.size(), where_rgb);
      image_header = m.header;
      cv::Mat mat = CompressedImageToMat(m, where_rgb);
      if (mat.type() == CV_8UC1) cv::cvtColor(mat, mat, cv::COLOR_GRAY2BGR);
      if (mat.type() != CV_8UC3)
        throw InputError(where_rgb, "format", "'" + m.format + "' is not a colour image");
      c.rgb = mat;
    }
    const TimeNs t = image_header.stamp_ns;
    const std::string camera_frame = image_header.frame_id;
    if (camera_frame.empty())
      throw InputError(where_rgb, "header.frame_id",
                       "is empty: the camera's frame is needed to place it with TF");
    c.stamp = ToSeconds(t);
    inputs["rgb"] = {{"topic", rgb.topic},
                     {"type", rgb.type},
                     {"stamp", ToSeconds(t)},
                     {"log_time", ToSeconds(image.log_time)},
                     {"frame_id", camera_frame}};

    // Everything else within the window around it.
    std::set<std::string> wanted;
    for (const TopicChoice& ch : choices)
      if (!ch.topic.empty() && ch.input != "rgb" && ch.input != "tf_static")
        wanted.insert(ch.topic);
    const TimeNs margin = kSecond;
    Narrow narrow;
    for (const char* input : {"camera_info", "depth"})
      if (!Choice(choices, input).topic.empty())
        narrow[Choice(choices, input).topic] = {image.log_time - tolerance - margin,
                                                SaturatingAdd(image.log_time, tolerance + margin)};
    auto window = ReadWindow(bag, wanted, image.log_time - max_age - margin,
                             SaturatingAdd(image.log_time, tolerance + margin), progress, narrow);
    std::vector<TimeNs> stamps;
    auto pick = [&](const std::string& input, bool nearest) -> const Stored* {
      const TopicChoice& ch = Choice(choices, input);
      if (ch.topic.empty()) return nullptr;
      const auto& msgs = window[ch.topic];
      const int i = Match(ch, msgs, t, tolerance, max_age, nearest, &stamps);
      if (i < 0) {
        if (!nearest) return nullptr;
        std::string seen;
        TimeNs closest = 0;
        for (TimeNs st : stamps)
          if (seen.empty() || std::llabs(st - t) < std::llabs(closest - t)) {
            closest = st;
            seen = "the nearest at " + Seconds(st) + " s";
          }
        throw InputError(ch.topic, input,
                         "no message within " + Seconds(tolerance) + " s of the image at " +
                             Seconds(t) + " s (" + (seen.empty() ? "none in the window" : seen) +
                             "; raise sync_tolerance in --topics FILE if the sensors are slower)");
      }
      inputs[input] = {{"topic", ch.topic},
                       {"type", ch.type},
                       {"stamp", ToSeconds(stamps[i])},
                       {"log_time", ToSeconds(msgs[i].log_time)}};
      return &msgs[i];
    };

    // Frames: static edges plus the dynamic ones of this window.
    TfBuffer tf = tf_static;
    const std::string& tfd = Choice(choices, "tf").topic;
    if (!tfd.empty()) AddTf(&tf, window[tfd], tfd, false);
    c.world_from_base = tf.Lookup(topics.world_frame, topics.base_frame, t);
    c.base_from_camera = tf.Lookup(topics.base_frame, camera_frame, t);

    // 1. Camera.
    {
      const Stored* m = pick("camera_info", true);
      const std::string& topic = Choice(choices, "camera_info").topic;
      const RosCameraInfo info = DecodeCameraInfo(m->data.data(), m->data.size(), topic);
      c.camera = CameraFromInfo(info, topic);
      if (c.camera.width != c.rgb.cols || c.camera.height != c.rgb.rows)
        throw InputError(topic, "width",
                         "camera info is " + std::to_string(c.camera.width) + "x" +
                             std::to_string(c.camera.height) + ", the colour image " +
                             std::to_string(c.rgb.cols) + "x" + std::to_string(c.rgb.rows));
    }
    // 2. Depth.
    if (const Stored* m = pick("depth", true)) {
      const TopicChoice& ch = Choice(choices, "depth");
      cv::Mat depth;
      std::string frame;
      if (ch.type == "sensor_msgs/msg/Image") {
        const RosImage im = DecodeImage(m->data.data(), m->data.size(), ch.topic);
        frame = im.header.frame_id;
        depth = ImageToMat(im, ch.topic);
      } else {
        const RosCompressedImage im =
            DecodeCompressedImage(m->data.data(), m->data.size(), ch.topic);
        frame = im.header.frame_id;
        depth = CompressedImageToMat(im, ch.topic);
      }
      depth = DepthToMillimetres(depth, ch.topic);
      if (depth.cols != c.rgb.cols || depth.rows != c.rgb.rows)
        throw InputError(ch.topic, "width",
                         "depth is " + std::to_string(depth.cols) + "x" +
                             std::to_string(depth.rows) + ", the colour image " +
                             std::to_string(c.rgb.cols) + "x" + std::to_string(c.rgb.rows) +
                             ": the depth must be registered to the colour image (record "
                             "aligned_depth_to_color)");
      if (!frame.empty() && frame != camera_frame)
        throw InputError(ch.topic, "header.frame_id",
                         "is '" + frame + "', the colour image's is '" + camera_frame +
                             "': the depth must be registered to the colour camera");
      c.depth = depth;
    }
    // 3. Cloud, in the world frame at its own stamp.
    if (const Stored* m = pick("cloud", false)) {
      const std::string& topic = Choice(choices, "cloud").topic;
      const RosPointCloud2 pc = DecodePointCloud2(m->data.data(), m->data.size(), topic);
      const Rigid3d world_from_cloud =
          tf.Lookup(topics.world_frame, pc.header.frame_id, pc.header.stamp_ns);
      auto cloud = std::make_shared<Cloud>();
      for (const Eigen::Vector3f& p : PointCloudXyz(pc, topic)) {
        const Eigen::Vector3d w = world_from_cloud * p.cast<double>();
        PointT q;
        q.x = static_cast<float>(w.x());
        q.y = static_cast<float>(w.y());
        q.z = static_cast<float>(w.z());
        q.r = q.g = q.b = 200;
        cloud->push_back(q);
      }
      if (cloud->empty()) throw InputError(topic, "data", "the cloud has no finite point");
      c.cloud = cloud;
      inputs["cloud"]["frame_id"] = pc.header.frame_id;
      inputs["cloud"]["points"] = cloud->size();
    }
    // The elevation map, moved into the world frame.
    if (const Stored* m = pick("elevation", false)) {
      const TopicChoice& ch = Choice(choices, "elevation");
      ElevationMap map;
      std::string frame;
      TimeNs stamp = 0;
      if (ch.type == "unitree_go/msg/HeightMap") {
        const RosHeightMap hm = DecodeHeightMap(m->data.data(), m->data.size(), ch.topic);
        map = ElevationFromHeightMap(hm, ch.topic);
        frame = hm.frame_id;
        stamp = ToNs(hm.stamp);
      } else {
        const RosGridMap gm = DecodeGridMap(m->data.data(), m->data.size(), ch.topic);
        map = ElevationFromGridMap(gm, topics.elevation_layer, ch.topic);
        frame = gm.header.frame_id;
        stamp = gm.header.stamp_ns;
        inputs["elevation"]["layer"] = topics.elevation_layer;
      }
      if (frame.empty()) frame = topics.world_frame;
      c.elevation =
          MapToWorld(std::move(map), tf.Lookup(topics.world_frame, frame, stamp), ch.topic);
      inputs["elevation"]["frame_id"] = frame;
    }
    // The mesh estimator's output, the mask and the boxes.
    if (const Stored* m = pick("human", false)) {
      const std::string& topic = Choice(choices, "human").topic;
      const std::string text = DecodeString(m->data.data(), m->data.size(), topic);
      const json j = json::parse(text, nullptr, false);
      if (j.is_discarded())
        throw InputError(topic, "data", "is not JSON (it must hold human.json)");
      std::vector<std::string> warnings;
      HumanEstimate h = ParseHumanJson(j, topic, &warnings);
      if (h.mesh_file)
        throw InputError(topic, "mesh",
                         "names a mesh file, which cannot travel in a topic: publish SMPL "
                         "parameters (\"smpl\")");
      c.human = h;
      for (auto& w : warnings) c.warnings.push_back(topic + ": " + w);
      inputs["human"]["provider"] = h.provider;
    }
    if (const Stored* m = pick("mask", false)) {
      const std::string& topic = Choice(choices, "mask").topic;
      const RosImage im = DecodeImage(m->data.data(), m->data.size(), topic);
      cv::Mat mask = ImageToMat(im, topic);
      if (mask.type() != CV_8UC1)
        throw InputError(topic, "encoding", "'" + im.encoding + "': a person mask must be mono8");
      if (mask.cols != c.rgb.cols || mask.rows != c.rgb.rows)
        throw InputError(topic, "width", "the mask is not the colour image's size");
      c.mask = mask;
    }
    if (const Stored* m = pick("detections", false)) {
      const std::string& topic = Choice(choices, "detections").topic;
      const RosDetection2DArray d = DecodeDetection2DArray(m->data.data(), m->data.size(), topic);
      json boxes = json::array();
      for (const RosDetection2D& det : d.detections) {
        json b = {{"bbox",
                   {det.center_x - det.size_x / 2, det.center_y - det.size_y / 2,
                    det.center_x + det.size_x / 2, det.center_y + det.size_y / 2}},
                  {"theta", det.theta},
                  {"id", det.id}};
        json hyp = json::array();
        for (const auto& r : det.results)
          hyp.push_back({{"class_id", r.class_id}, {"score", r.score}});
        b["results"] = hyp;
        boxes.push_back(b);
      }
      inputs["detections"]["boxes"] = boxes;
    }
    prov["inputs"] = inputs;
    prov["frames"] = {
        {"world", topics.world_frame}, {"base", topics.base_frame}, {"camera", camera_frame}};
    c.provenance = prov;
    CheckCapture(c, s.path + " at " + Seconds(t) + " s");
    frames.push_back({std::move(c), t});
  }
  return frames;
}

// ------------------------------------------------------------------ export --

void WriteCaptureBag(const Capture& c, const std::string& path, const std::string& compression) {
  CheckCapture(c, "capture");
  const ImportTopics d;
  McapWriteOptions options;
  options.compression = compression;
  McapWriter w(path, options);
  std::map<std::string, uint16_t> schemas;
  auto channel = [&](const std::string& topic, const std::string& type) {
    auto it = schemas.find(type);
    if (it == schemas.end())
      it = schemas.emplace(type, w.AddSchema(type, "ros2msg", Ros2MsgDefinition(type))).first;
    return w.AddChannel(topic, it->second, "cdr");
  };
  const TimeNs t = ToNs(c.stamp);
  const std::string camera_frame = "camera_color_optical_frame";
  const RosHeader camera_header{t, camera_frame};
  auto write = [&](uint16_t ch, TimeNs at, const std::vector<uint8_t>& bytes) {
    w.Write(ch, at, at, bytes.data(), bytes.size());
  };
  // Transforms first, so that a reader of the first image has them.
  auto transform = [&](const std::string& parent, const std::string& child, const Rigid3d& x,
                       TimeNs stamp) {
    RosTransform r;
    r.header = {stamp, parent};
    r.child_frame_id = child;
    r.translation = x.translation();
    r.rotation = Eigen::Quaterniond(x.linear());
    return r;
  };
  const uint16_t tf_static = channel(d.tf_static, "tf2_msgs/msg/TFMessage");
  const uint16_t tf = channel(d.tf, "tf2_msgs/msg/TFMessage");
  write(tf_static, t,
        EncodeTfMessage({{transform(d.base_frame, camera_frame, c.base_from_camera, t)}}));
  // The base pose at the image and around it, as a robot's odometry is.
  for (TimeNs dt : {-kSecond / 10, TimeNs{0}, kSecond / 10})
    write(tf, t + dt,
          EncodeTfMessage({{transform(d.world_frame, d.base_frame, c.world_from_base, t + dt)}}));
  if (c.elevation) {
    RosHeightMap hm;
    hm.stamp = ToSeconds(t);
    hm.frame_id = d.world_frame;
    hm.resolution = static_cast<float>(c.elevation->resolution);
    hm.width = static_cast<uint32_t>(c.elevation->width);
    hm.height = static_cast<uint32_t>(c.elevation->height);
    // HeightMap's origin is the corner of cell (0, 0); the capture's is its centre.
    hm.origin = {static_cast<float>(c.elevation->origin.x() - 0.5 * c.elevation->resolution),
                 static_cast<float>(c.elevation->origin.y() - 0.5 * c.elevation->resolution)};
    hm.data.reserve(c.elevation->data.size());
    for (double h : c.elevation->data)
      hm.data.push_back(std::isfinite(h) ? static_cast<float>(h) : 1.0e9f);
    write(channel(d.elevation.front(), "unitree_go/msg/HeightMap"), t, EncodeHeightMap(hm));
  }
  if (c.cloud && !c.cloud->empty()) {
    RosPointCloud2 pc;
    pc.header = {t, d.world_frame};
    pc.height = 1;
    pc.width = static_cast<uint32_t>(c.cloud->size());
    pc.fields = {{"x", 0, 7, 1}, {"y", 4, 7, 1}, {"z", 8, 7, 1}};
    pc.point_step = 12;
    pc.row_step = 12 * pc.width;
    pc.is_dense = true;
    pc.data.resize(static_cast<size_t>(pc.row_step));
    size_t o = 0;
    for (const PointT& p : *c.cloud) {
      const float xyz[3] = {p.x, p.y, p.z};
      std::memcpy(pc.data.data() + o, xyz, 12);
      o += 12;
    }
    write(channel(d.cloud.front(), "sensor_msgs/msg/PointCloud2"), t, EncodePointCloud2(pc));
  }
  RosCameraInfo info;
  info.header = camera_header;
  info.width = static_cast<uint32_t>(c.camera.width);
  info.height = static_cast<uint32_t>(c.camera.height);
  info.distortion_model = "plumb_bob";
  info.d = {0, 0, 0, 0, 0};
  info.k = c.camera.K();
  info.r = {1, 0, 0, 0, 1, 0, 0, 0, 1};
  info.p = {c.camera.fx, 0, c.camera.cx, 0, 0, c.camera.fy, c.camera.cy, 0, 0, 0, 1, 0};
  write(channel(d.camera_info.front(), "sensor_msgs/msg/CameraInfo"), t, EncodeCameraInfo(info));
  if (c.has_depth())
    write(channel(d.depth.front(), "sensor_msgs/msg/Image"), t,
          EncodeImage(MatToImage(c.depth, camera_header)));
  if (c.human && c.human->smpl)
    write(channel(d.human.front(), "std_msgs/msg/String"), t,
          EncodeString(HumanToJson(*c.human).dump()));
  if (!c.mask.empty())
    write(channel(d.mask.front(), "sensor_msgs/msg/Image"), t,
          EncodeImage(MatToImage(c.mask, camera_header)));
  // The colour image last: a reader that stops at it has everything else.
  write(channel(d.rgb.front(), "sensor_msgs/msg/Image"), t,
        EncodeImage(MatToImage(c.rgb, camera_header, true)));
  w.Close();
}

}  // namespace oanbv::bag
