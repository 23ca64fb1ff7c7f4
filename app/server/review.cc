#include "app/server/review.h"

#include <string>

#include "app/pipeline/operator.h"
#include "app/server/http_util.h"

namespace oanbv::app {

using nlohmann::json;

PlanRecord PlanOr404(SessionStore& store, int64_t row) {
  auto rec = store.GetPlan(row);
  if (!rec) throw HttpError(404, "unknown plan " + std::to_string(row));
  return *rec;
}

int64_t CurrentRow(SessionStore& store, int64_t session) {
  const auto cur = store.CurrentPlan(session);
  return cur ? cur->id : 0;
}

namespace {

// Depth-1 members recommended_id and capture_stamp, and the element count
// of the depth-1 array "candidates"; everything else is skipped.
class FactsSax : public nlohmann::json_sax<json> {
 public:
  explicit FactsSax(PlanFacts* f) : f_(f) {}
  bool null() override { return Value(); }
  bool boolean(bool) override { return Value(); }
  bool number_integer(number_integer_t v) override { return Number(static_cast<double>(v)); }
  bool number_unsigned(number_unsigned_t v) override { return Number(static_cast<double>(v)); }
  bool number_float(number_float_t v, const string_t&) override { return Number(v); }
  bool string(string_t&) override { return Value(); }
  bool binary(binary_t&) override { return Value(); }
  bool start_object(std::size_t) override {
    Value();
    ++depth_;
    return true;
  }
  bool end_object() override {
    --depth_;
    return true;
  }
  bool start_array(std::size_t) override {
    Value();
    in_candidates_.push_back(depth_ == 1 && key_ == "candidates");
    ++depth_;
    return true;
  }
  bool end_array() override {
    --depth_;
    in_candidates_.pop_back();
    return true;
  }
  bool key(string_t& k) override {
    if (depth_ == 1) key_ = k;
    return true;
  }
  bool parse_error(std::size_t, const std::string&, const nlohmann::detail::exception&) override {
    return false;
  }

 private:
  // A value starts: an element of the candidates array is counted.
  bool Value() {
    if (depth_ == 2 && !in_candidates_.empty() && in_candidates_.back()) ++f_->n_candidates;
    return true;
  }
  bool Number(double v) {
    if (depth_ == 1 && key_ == "recommended_id") f_->recommended_id = static_cast<int>(v);
    if (depth_ == 1 && key_ == "capture_stamp") f_->capture_stamp = v;
    return Value();
  }
  PlanFacts* f_;
  int depth_ = 0;
  std::string key_;
  std::vector<bool> in_candidates_;
};

}  // namespace

PlanFacts PlanFactsOf(const std::string& plan_json) {
  PlanFacts f;
  FactsSax sax(&f);
  if (!json::sax_parse(plan_json, &sax)) return PlanFacts();
  return f;
}

json PlanSummary(const PlanRecord& p, const std::vector<DecisionRecord>& decisions,
                 int64_t current_row, const PlanFacts* given) {
  json j = {{"plan", p.id},
            {"plan_id", p.plan_id},
            {"session", p.session_id},
            {"created", p.created},
            {"capture_hash", p.capture_hash},
            {"capture_dir", p.capture_dir},
            {"superseded", p.superseded},
            {"superseded_reason", p.superseded_reason},
            {"current", p.id == current_row},
            {"state", PlanState(p, decisions)},
            {"decisions", decisions.size()}};
  j["weights"] = json::parse(p.weights, nullptr, false);
  j["robot_pose"] = json::parse(p.robot_pose, nullptr, false);
  const PlanFacts facts = given ? *given : PlanFactsOf(p.plan_json);
  j["recommended_id"] = facts.recommended_id;
  j["capture_stamp"] = facts.capture_stamp;
  j["n_candidates"] = facts.n_candidates;
  const std::string base = "/api/plans/" + std::to_string(p.id);
  j["urls"] = {{"self", base},
               {"overlay", base + "/overlay.png"},
               {"camera", base + "/camera.png"},
               {"scene", base + "/scene"},
               {"preview", base + "/previews/{candidate_id}.png"},
               {"ranking", base + "/ranking?w_v={w_v}&w_a={w_a}&w_o={w_o}"},
               {"decision", base + "/decision"},
               {"goal", base + "/goal"}};
  return j;
}

void AddHypothesisUrls(int64_t row, json* plan_json) {
  if (!plan_json->contains("template_fit") || !(*plan_json)["template_fit"].is_object()) return;
  json& hyps = (*plan_json)["template_fit"]["hypotheses"];
  for (size_t k = 0; k < hyps.size(); ++k)
    hyps[k]["overlay_url"] =
        "/api/plans/" + std::to_string(row) + "/hypotheses/" + std::to_string(k) + "/overlay.png";
}

json FullPlan(SessionStore& store, const PlanRecord& rec) {
  const auto decisions = store.Decisions(rec.id);
  json plan = json::parse(rec.plan_json);
  // The summary's numbers from the document parsed here, not a second pass.
  PlanFacts facts;
  facts.recommended_id = plan.value("recommended_id", -1);
  facts.capture_stamp = plan.value("capture_stamp", 0.0);
  facts.n_candidates = plan.contains("candidates") ? plan["candidates"].size() : 0;
  json j = PlanSummary(rec, decisions, CurrentRow(store, rec.session_id), &facts);
  AddHypothesisUrls(rec.id, &plan);
  j["plan_json"] = std::move(plan);
  json ds = json::array();
  for (const auto& d : decisions) ds.push_back(DecisionJson(d));
  j["decision_list"] = ds;
  const auto goal = store.GoalDecision(rec.id);
  j["goal"] = goal ? GoalJson(rec, *goal) : json(nullptr);
  return j;
}

json Timeline(SessionStore& store, int64_t session_id, const Observations::Loader& load) {
  const auto session = store.Session(session_id);
  if (!session) throw HttpError(404, "unknown session " + std::to_string(session_id));
  const auto plans = store.Plans(session_id);
  Observations observations(load);
  PredictionTotals session_totals;
  const int64_t current = plans.empty() ? 0 : plans.back().id;
  json entries = json::array();
  for (size_t i = 0; i < plans.size(); ++i) {
    const auto& p = plans[i];
    const auto decisions = store.Decisions(p.id);
    json e = PlanSummary(p, decisions, current);
    json ds = json::array();
    for (const auto& d : decisions) {
      json dj = DecisionJson(d);
      const std::string base = "/api/plans/" + std::to_string(p.id);
      if (d.candidate_id) {
        dj["preview_url"] = base + "/previews/" + std::to_string(*d.candidate_id) + ".png";
      } else if (dj["custom"].is_object() && dj["custom"].contains("cell")) {
        const auto& c = dj["custom"];
        dj["preview_url"] = base + "/viewpoint.png?ix=" + std::to_string(c["cell"][0].get<int>()) +
                            "&iy=" + std::to_string(c["cell"][1].get<int>()) +
                            "&pitch=" + json(c["pitch"].get<double>()).dump();
      }
      ds.push_back(dj);
    }
    e["decision_list"] = ds;
    // The capture the robot took after moving to this plan's goal: the next plan's.
    if (store.GoalDecision(p.id) && i + 1 < plans.size()) {
      const auto& n = plans[i + 1];
      e["after_move"] = {{"plan", n.id},
                         {"capture_hash", n.capture_hash},
                         {"capture_dir", n.capture_dir},
                         {"overlay", "/api/plans/" + std::to_string(n.id) + "/overlay.png"},
                         {"camera", "/api/plans/" + std::to_string(n.id) + "/camera.png"}};
    } else {
      e["after_move"] = nullptr;
    }
    // What the plan predicted for the goal's view against the after capture.
    const auto check = CheckMove(store, plans, i, observations);
    if (check) session_totals.Add(*check);
    e["prediction_check"] = check ? check->ToJson() : json(nullptr);
    entries.push_back(e);
  }
  json j = {{"session",
             {{"id", session->id},
              {"name", session->name},
              {"mission", session->mission_id},
              {"created", session->created}}},
            {"entries", entries}};
  for (const auto& m : store.Missions())
    if (m.id == session->mission_id) j["mission"] = {{"id", m.id}, {"name", m.name}};
  j["predictions"] = {
      {"session", session_totals.ToJson()},
      {"mission", MissionPredictionTotals(store, session->mission_id, observations).ToJson()}};
  return j;
}

json MissionsJson(SessionStore& store, int64_t active_session) {
  json out = json::array();
  for (const auto& m : store.Missions()) {
    json ss = json::array();
    for (const auto& s : store.Sessions(m.id)) {
      const auto plans = store.Plans(s.id);
      size_t n_dec = 0;
      for (const auto& p : plans) n_dec += store.Decisions(p.id).size();
      ss.push_back({{"id", s.id},
                    {"name", s.name},
                    {"created", s.created},
                    {"plans", plans.size()},
                    {"decisions", n_dec},
                    {"active", s.id == active_session}});
    }
    out.push_back({{"id", m.id}, {"name", m.name}, {"created", m.created}, {"sessions", ss}});
  }
  return out;
}

}  // namespace oanbv::app
