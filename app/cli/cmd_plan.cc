// `oanbv plan CAPTURE` — one planning step: extraction (Alg. 1), candidates
// (Eq. 1), OA-NBV scores (Eq. 2-3), ranked plan, previews and report.
#include <chrono>
#include <ctime>
#include <filesystem>
#include <iostream>
#include <memory>
#include <sstream>

#include "app/cli/command.h"
#include "app/cli/plan_flags.h"
#include "app/pipeline/app_util.h"
#include "app/pipeline/operator.h"
#include "app/pipeline/plan_outputs.h"
#include "app/pipeline/plan_path.h"
#include "core/body/body_template.h"
#include "core/geometry/error.h"

namespace oanbv::app {
namespace {

struct PlanArgs {
  std::string capture;
  std::string out;
  bool json = false;
  bool no_previews = false;
  PlanFlags planning;  // --seed, --weights, --generator, --positions, --pitches, occlusion
  PersonFlags person;  // --person-box, --person-click
  int top_k = 12;
  std::string segmentation = "auto";
  std::string alignment = "part";
  std::string body_model;
  ReaderFlags readers;  // reader limits, --allow-outside-links, --max-body-model-bytes
  int rows = 10;
  // --ask: terminal decision mode (the same session store as `oanbv serve`).
  bool ask = false;
  std::string db = "oanbv-sessions.db";
  std::string operator_name;  // default $USER
  std::string mission = "default";
  std::string session;  // default today's date (UTC)
};

PipelineOptions OptionsFrom(const PlanArgs& a) {
  PipelineOptions o;
  ApplyPlanFlags(a.planning, &o.plan);
  o.person = PersonHintFrom(a.person);
  o.hypothesis = a.person.hypothesis;
  o.plan.top_k = a.top_k;
  if (!SegmentationProviderFromString(a.segmentation, &o.extraction.segmentation.provider))
    throw InputError("--segmentation", "", "must be auto, capture, grabcut or silhouette");
  if (!AlignmentModeFromString(a.alignment, &o.extraction.alignment.mode))
    throw InputError("--alignment", "", "must be part, full or none");
  std::string err;
  if (!o.plan.IsValid(&err)) throw InputError("options", "", err);
  if (!o.extraction.IsValid(&err)) throw InputError("options", "", err);
  return o;
}

// ------------------------------------------------------------------ --ask --
// Reads one decision from the keyboard (plain lines on stdin, so it works
// over SSH and under tmux) and stores it with the plan in the session store.

const char* kAskHelp =
    "  a            approve the recommendation (top under the current weights)\n"
    "  a ID         approve candidate ID\n"
    "  o ID         override with candidate ID\n"
    "  o IX IY P    override with a custom viewpoint: map cell (IX, IY), pitch P rad\n"
    "  v IX IY P    evaluate a custom viewpoint without deciding\n"
    "  w WV WA WO   re-rank with other weights (Eq. 2; they must sum to 1)\n"
    "  r REASON     reject the plan\n"
    "  p REASON     ask for a replan\n"
    "  l [N]        list the top N candidates again\n"
    "  q            quit without a decision\n";

int AskDecision(const PlanArgs& a, Capture capture, PlanRun run) {
  std::string op = a.operator_name;
  if (op.empty())
    if (const char* u = std::getenv("USER")) op = u;
  if (op.empty()) throw InputError("--operator", "", "an operator name is required with --ask");
  auto store = OpenSqliteSessionStore(a.db);
  const SessionRecord session =
      OpenOperatorSession(*store, a.mission, a.session.empty() ? TodayUtc() : a.session);
  const PlanRecord rec = store->AddPlan(session.id, PlanRecordFor(capture, run));
  PlanContext context(std::move(capture), std::move(run));
  std::cout << "\nplan " << rec.id << " stored in session " << session.id << " (" << a.db
            << "); operator " << op << "\n";
  Weights weights = PlanWeights(context.plan());
  Plan shown = context.plan();
  auto recommended = [&] { return shown.recommended_id; };
  std::cout << "decide (h for help): " << std::flush;
  std::string line;
  while (std::getline(std::cin, line)) {
    std::istringstream in(line);
    std::string cmd;
    in >> cmd;
    std::string rest;
    std::getline(in >> std::ws, rest);
    try {
      DecisionRequest req;
      req.operator_name = op;
      req.weights = weights;
      bool decide = true;
      if (cmd.empty()) {
        decide = false;
      } else if (cmd == "h" || cmd == "?" || cmd == "help") {
        std::cout << kAskHelp;
        decide = false;
      } else if (cmd == "q" || cmd == "quit") {
        std::cout << "no decision recorded; plan " << rec.id << " stays pending\n";
        return kExitOk;
      } else if (cmd == "l") {
        const int n = rest.empty() ? a.rows : std::max(1, std::atoi(rest.c_str()));
        std::cout << PlanTable(shown, n);
        decide = false;
      } else if (cmd == "w") {
        std::istringstream r(rest);
        double w[3];
        if (!(r >> w[0] >> w[1] >> w[2]))
          throw InputError("w", "", "expected three numbers WV WA WO");
        weights = WeightsFromJson(nlohmann::json::array({w[0], w[1], w[2]}), "w");
        shown = Reweighted(context.plan(), weights.w_v, weights.w_a, weights.w_o);
        std::cout << PlanTable(shown, a.rows)
                  << "recommended under these weights: " << recommended() << "\n";
        decide = false;
      } else if (cmd == "a" || cmd == "approve") {
        req.action = DecisionAction::kApprove;
        req.candidate_id = rest.empty() ? recommended() : std::stoi(rest);
      } else if (cmd == "o" || cmd == "override" || cmd == "v") {
        std::istringstream r(rest);
        std::vector<double> v;
        double x;
        while (r >> x) v.push_back(x);
        if (v.size() == 1) {
          req.candidate_id = static_cast<int>(v[0]);
        } else if (v.size() == 3) {
          req.custom = CustomViewpointRequest{static_cast<int>(v[0]), static_cast<int>(v[1]), v[2],
                                              std::nullopt};
        } else {
          throw InputError(cmd, "", "expected a candidate ID, or IX IY PITCH");
        }
        req.action = DecisionAction::kOverride;
        if (cmd == "v") {
          if (!req.custom) throw InputError("v", "", "expected IX IY PITCH");
          const CustomViewpoint cv = context.EvaluateCustom(*req.custom, weights);
          std::printf(
              "cell (%d, %d): %s; base (%.2f, %.2f) yaw %.2f pitch %.2f; S_total %.4f (S_v %.3f, "
              "S_a %.4f, "
              "S_o %.3f)\n",
              cv.request.ix, cv.request.iy, cv.message.c_str(), cv.candidate.x, cv.candidate.y,
              cv.candidate.yaw, cv.candidate.pitch, cv.score.S_total, cv.score.S_v, cv.score.S_a,
              cv.score.S_o);
          decide = false;
        }
      } else if (cmd == "r" || cmd == "reject" || cmd == "p" || cmd == "replan") {
        req.action = cmd[0] == 'r' ? DecisionAction::kReject : DecisionAction::kReplan;
        req.reason = rest;
      } else {
        std::cout << "unknown command '" << cmd << "'\n" << kAskHelp;
        decide = false;
      }
      if (decide) {
        const DecisionRecord record = BuildDecision(context, rec, req);
        const DecisionOutcome out = store->Decide(record);
        if (!out.stored) {
          std::cerr << "refused: " << out.refusal << "\n";
          if (out.refusal.find("no longer current") != std::string::npos) return kExitBadInput;
        } else {
          std::cout << "stored: " << ToString(out.record.action) << " by " << op << " (decision "
                    << out.record.id << ", plan " << rec.id << ")\n";
          const auto now = store->GetPlan(rec.id);
          if (!out.record.goal.empty())
            std::cout << "goal: " << GoalJson(*now, out.record).dump() << "\n";
          if (out.record.action == DecisionAction::kReplan)
            std::cout << "replan requested: run `oanbv plan` again (e.g. --seed "
                      << context.plan().options.generator.seed + 1 << ") or send a new capture\n";
          return kExitOk;
        }
      }
    } catch (const InputError& e) {
      std::cout << "not recorded: " << e.what() << "\n";
    } catch (const std::invalid_argument&) {
      std::cout << "not recorded: expected a number\n";
    } catch (const std::out_of_range&) {
      std::cout << "not recorded: number out of range\n";
    }
    std::cout << "decide (h for help): " << std::flush;
  }
  std::cout << "\nend of input: no decision recorded; plan " << rec.id << " stays pending\n";
  return kExitBadInput;
}

int RunPlan(const PlanArgs& a) {
  const auto t0 = std::chrono::steady_clock::now();
  const PipelineOptions options = OptionsFrom(a);
  // --ask stores the plan: record the capture by its absolute path so the
  // server and `oanbv report` find it from any working directory.
  const std::string capture_dir =
      a.ask ? std::filesystem::weakly_canonical(a.capture).string() : a.capture;
  const CaptureReadOptions read = CaptureReadOptionsFrom(a.readers);
  Capture capture = ReadCapture(capture_dir, read);
  for (const auto& w : capture.warnings) std::cerr << "warning: " << w << "\n";
  const BodyModel model = SelectBodyModel(a.body_model, BodyModelReadOptionsFrom(a.readers));
  PlanRun run = PlanCapture(capture, CaptureHash(capture_dir, read), model, options);
  PlanOutputs outputs;
  if (!a.out.empty()) {
    PlanOutputOptions po;
    po.previews = !a.no_previews;
    outputs = RenderPlanOutputs(capture, run, po);
    WritePlanOutputs(a.out, run, outputs);
  }
  const double total = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  if (a.json) {
    std::cout << run.plan.ToJson().dump(1) << "\n";
  } else {
    std::cout << run.extraction.Summary() << "\n";
    std::cout << "candidates      " << run.plan.generator_message << "\n";
    std::cout << "evaluator       " << run.plan.evaluator_message << "\n";
    for (const auto& p : run.plan.providers) std::cout << "provider        " << p << "\n";
    std::cout << "occlusion       " << DescribeOcclusionTest(run.plan.options.evaluator) << "\n";
    for (const auto& n : run.plan.notes) std::cout << "note            " << n << "\n";
    std::cout << "\n" << PlanTable(run.plan, a.rows);
    if (const RankedCandidate* best = run.plan.Recommended()) {
      std::printf(
          "\nrecommended: candidate %d  base x %.3f y %.3f yaw %.3f rad, pitch %.3f rad  "
          "(S_total %.4f = %.2f*S_v %.3f + %.2f*S_a %.4f + %.2f*S_o %.3f)\n",
          best->candidate.id, best->candidate.x, best->candidate.y, best->candidate.yaw,
          best->candidate.pitch, best->score.S_total, run.plan.options.evaluator.w_v,
          best->score.S_v, run.plan.options.evaluator.w_a, best->score.S_a,
          run.plan.options.evaluator.w_o, best->score.S_o);
    } else {
      std::cout << "\nno recommendation: no reachable candidate sees the target\n";
    }
    std::printf("plan %s in %.2f s (extract %.2f, generate %.3f, score %.3f, render %.2f)\n",
                run.plan.plan_id.c_str(), total, run.seconds_extract, run.plan.seconds_generate,
                run.plan.seconds_score, outputs.seconds_render);
    if (!a.out.empty())
      std::cout << "wrote " << a.out
                << "/{plan.json, overlay.png, contact_sheet.png, report.html}\n";
  }
  if (a.ask) return AskDecision(a, std::move(capture), std::move(run));
  return kExitOk;
}

void Setup(CLI::App& parent, Action* action) {
  auto* cmd = parent.add_subcommand("plan",
                                    "Plan the next best view for a capture (OA-NBV, Eq. 1-3) and "
                                    "write plan.json, previews, report");
  auto a = std::make_shared<PlanArgs>();
  cmd->add_option("capture", a->capture, "Capture directory")->required();
  cmd->add_option("--out", a->out,
                  "Output directory (plan.json, overlay.png, contact_sheet.png, report.html)");
  cmd->add_flag("--json", a->json, "Print the plan as JSON (schema: docs/PLAN_SCHEMA.md)");
  cmd->add_flag("--no-previews", a->no_previews, "Skip the preview contact sheet");
  AddPlanFlags(cmd, &a->planning, "Candidate sampling seed (same seed, same plan)");
  AddPersonFlags(cmd, &a->person);
  cmd->add_option("--top-k", a->top_k, "previews in the contact sheet")->capture_default_str();
  cmd->add_option("--segmentation", a->segmentation, "auto, capture, grabcut or silhouette")
      ->capture_default_str();
  cmd->add_option("--alignment", a->alignment, "part, full or none")->capture_default_str();
  cmd->add_option("--body-model", a->body_model,
                  "SMPL .npz (default: $OANBV_BODY_MODEL, else the open model)");
  AddCaptureLimitFlags(cmd, &a->readers);
  AddOutsideLinksFlag(cmd, &a->readers);
  AddBodyModelLimitFlag(cmd, &a->readers);
  cmd->add_option("--rows", a->rows, "rows of the ranked table printed")->capture_default_str();
  cmd->add_flag("--ask", a->ask,
                "Terminal decision mode: store the plan in the session database and read approve / "
                "override / "
                "reject / replan from the keyboard (h lists the commands)");
  cmd->add_option("--db", a->db, "Session database for --ask (the one `oanbv serve --db` uses)")
      ->capture_default_str();
  cmd->add_option("--operator", a->operator_name, "Operator name for --ask (default $USER)");
  cmd->add_option("--mission", a->mission, "Mission name for --ask")->capture_default_str();
  cmd->add_option("--session", a->session, "Session name for --ask (default: today's date, UTC)");
  cmd->callback([a, action] { *action = [a] { return RunPlan(*a); }; });
}

}  // namespace
OANBV_REGISTER_COMMAND(plan, Setup);
}  // namespace oanbv::app
