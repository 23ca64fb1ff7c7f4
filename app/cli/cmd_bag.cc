// `oanbv bag info BAG` and `oanbv import BAG --out DIR`: ROS 2 bags (MCAP
// or SQLite) to capture v1 directories (datasets/bag/bag_import.h).
#include <chrono>
#include <filesystem>
#include <fstream>
#include <iomanip>
#include <iostream>
#include <memory>
#include <random>

#include <nlohmann/json.hpp>

#include "app/cli/command.h"
#include "app/pipeline/app_util.h"
#include "core/geometry/error.h"
#include "datasets/bag/bag.h"
#include "datasets/bag/bag_import.h"
#include "datasets/capture.h"

namespace oanbv::app {
namespace {
namespace fs = std::filesystem;
using nlohmann::json;

struct BagArgs {
  std::string bag;
  std::string topics_file;
  bool json = false;
  bool quiet = false;
  // import
  std::string out;
  std::string at;
  int64_t index = -1;
  double every = 0;
  bool overwrite = false;
};

bag::ImportTopics TopicsFrom(const BagArgs& a) {
  if (a.topics_file.empty()) return bag::ImportTopics();
  std::ifstream in(a.topics_file);
  if (!in) throw InputError(a.topics_file, "", "cannot read the --topics file");
  const json j = json::parse(in, nullptr, false);
  if (j.is_discarded()) throw InputError(a.topics_file, "", "is not valid JSON");
  return bag::ImportTopics::FromJson(j, a.topics_file);
}

// A capture just written must read back; one that does not is removed
// (a bug of the importer, not of the bag).
void ValidateOrThrow(const std::string& dir) {
  const ValidationReport r = ValidateCapture(dir);
  if (r.ok) return;
  std::error_code ec;
  fs::remove_all(dir, ec);
  throw std::runtime_error("the imported capture " + dir + " does not validate (" + r.error +
                           "); nothing was kept");
}

// A bar over the bag's bytes for reads that scan (a bag without a summary).
struct ByteProgress {
  std::unique_ptr<Progress> bar;
  bool quiet = false;
  bag::ProgressCallback Callback() {
    return [this](uint64_t done, uint64_t total) {
      if (quiet || total == 0) return;
      if (!bar) bar = std::make_unique<Progress>("reading bag (MB)", total >> 20);
      bar->Update(done >> 20);
    };
  }
  void Finish() {
    if (bar) bar->Finish();
    bar.reset();
  }
};

std::unique_ptr<bag::BagReader> Open(const BagArgs& a, ByteProgress* progress) {
  bag::BagReadOptions o;
  o.progress = progress->Callback();
  auto reader = bag::OpenBag(a.bag, o);
  progress->Finish();
  return reader;
}

int RunInfo(const BagArgs& a) {
  ByteProgress progress;
  progress.quiet = a.quiet || a.json;
  auto reader = Open(a, &progress);
  const bag::BagInfo info = bag::InspectBag(*reader, TopicsFrom(a));
  if (a.json)
    std::cout << info.ToJson().dump(2) << "\n";
  else
    std::cout << info.ToText();
  return kExitOk;
}

int RunImport(const BagArgs& a) {
  const int modes = (!a.at.empty()) + (a.index >= 0) + (a.every > 0);
  if (modes > 1) throw InputError("import", "", "give at most one of --at, --index and --every");
  if (a.out.empty()) throw InputError("import", "--out", "is required");
  bag::ImportSelection sel;
  if (!a.at.empty()) {
    sel = bag::SelectionAt(a.at);
  } else if (a.index >= 0) {
    sel.mode = bag::ImportSelection::Mode::kIndex;
    sel.index = static_cast<uint64_t>(a.index);
  } else if (a.every > 0) {
    sel.mode = bag::ImportSelection::Mode::kEvery;
    sel.every = a.every;
  }
  const fs::path out(a.out);
  if (fs::exists(out) && !a.overwrite)
    throw InputError(a.out, "--out", "already exists (pass --overwrite to replace it)");
  const bag::ImportTopics topics = TopicsFrom(a);
  const auto t0 = std::chrono::steady_clock::now();
  ByteProgress progress;
  progress.quiet = a.quiet;
  auto reader = Open(a, &progress);
  // Every frame is built (and checked) before anything is written.
  std::vector<bag::ImportedFrame> frames =
      bag::ImportFrames(*reader, topics, sel, progress.Callback());
  progress.Finish();
  const double read_s =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  WriteOptions wo;
  wo.overwrite = a.overwrite;
  if (sel.mode != bag::ImportSelection::Mode::kEvery) {
    WriteCapture(frames.front().capture, a.out, wo);
    ValidateOrThrow(a.out);
    std::cout << "imported " << a.out << " from " << a.bag << " (image at " << std::fixed
              << std::setprecision(3) << frames.front().capture.stamp << " s; read in " << read_s
              << " s)\n";
  } else {
    // Many captures: staged in a sibling directory, swapped in at the end.
    std::random_device rd;
    const fs::path staging =
        out.parent_path() / ("." + out.filename().string() + ".tmp-" + std::to_string(rd()));
    try {
      fs::create_directories(staging);
      for (size_t i = 0; i < frames.size(); ++i) {
        char name[32];
        std::snprintf(name, sizeof name, "frame_%04zu", i);
        WriteCapture(frames[i].capture, (staging / name).string());
        ValidateOrThrow((staging / name).string());
      }
      if (fs::exists(out)) fs::remove_all(out);
      fs::create_directories(out.parent_path().empty() ? fs::path(".") : out.parent_path());
      fs::rename(staging, out);
    } catch (...) {
      std::error_code ec;
      fs::remove_all(staging, ec);
      throw;
    }
    std::cout << "imported " << frames.size() << " captures into " << a.out << "/frame_NNNN from "
              << a.bag << " (one every " << a.every << " s; read in " << read_s << " s)\n";
  }
  return kExitOk;
}

void AddTopicsFlag(CLI::App* c, BagArgs* a) {
  c->add_option("--topics", a->topics_file,
                "JSON naming the topic of each capture input, the world and base frames and the "
                "time tolerances (keys as in `oanbv bag info --json`'s inputs; docs/BAGS.md)")
      ->check(CLI::ExistingFile);
}

void SetupBag(CLI::App& parent, Action* action) {
  auto* cmd = parent.add_subcommand("bag", "Inspect ROS 2 bags (MCAP or SQLite)");
  cmd->require_subcommand(1);
  auto a = std::make_shared<BagArgs>();
  auto* info = cmd->add_subcommand(
      "info",
      "Topics, types, message counts, time range, TF frames and the topic each capture input "
      "would be imported from");
  info->add_option("bag", a->bag, "A .mcap file, a rosbag2 directory (metadata.yaml) or a .db3")
      ->required();
  info->add_flag("--json", a->json, "Print as JSON");
  info->add_flag("--quiet", a->quiet, "No progress bar");
  AddTopicsFlag(info, a.get());
  info->callback([a, action] { *action = [a] { return RunInfo(*a); }; });
}

void SetupImport(CLI::App& parent, Action* action) {
  auto a = std::make_shared<BagArgs>();
  auto* c = parent.add_subcommand(
      "import",
      "Write capture v1 directories from a ROS 2 bag: by default its newest colour image; "
      "--at, --index or --every choose others");
  c->add_option("bag", a->bag, "A .mcap file, a rosbag2 directory (metadata.yaml) or a .db3")
      ->required();
  c->add_option("--out", a->out, "Capture directory to write (with --every: a directory of them)")
      ->required();
  c->add_option("--at", a->at,
                "The colour image nearest this time: seconds from the bag's start, or '@' and a "
                "UNIX time");
  c->add_option("--index", a->index, "The N-th colour image (0 = first)")
      ->check(CLI::NonNegativeNumber);
  c->add_option("--every", a->every, "One capture every SECONDS of colour images")
      ->check(CLI::PositiveNumber);
  c->add_flag("--overwrite", a->overwrite, "Replace --out if it exists");
  c->add_flag("--quiet", a->quiet, "No progress bar");
  AddTopicsFlag(c, a.get());
  c->callback([a, action] { *action = [a] { return RunImport(*a); }; });
}

}  // namespace
OANBV_REGISTER_COMMAND(bag, SetupBag);
OANBV_REGISTER_COMMAND(import, SetupImport);
}  // namespace oanbv::app
