// The ROS 2 bag containers (datasets/bag/bag.h): MCAP files written by the
// MCAP project's own TypeScript writer (tests/bag/write_container_fixtures.mjs,
// run with node), rosbag2 SQLite bags written here with the SQLite C API, and
// the round trip of our MCAP writer through our reader and through
// @mcap/core's readers (tests/bag/read_with_mcap_core.mjs).
//
// The node fixtures need node and the npm dev dependencies (package.json).
// When they are missing the tests that use them FAIL under CI=true and are
// skipped (reported as skipped, never passed) elsewhere.
#include <gtest/gtest.h>
#include <sqlite3.h>
#include <sys/wait.h>
#include <unistd.h>
#include <zstd.h>

#include <algorithm>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <functional>
#include <map>
#include <tuple>

#include <nlohmann/json.hpp>

#include "core/geometry/error.h"
#include "datasets/bag/bag.h"
#include "datasets/bag/mcap.h"
#include "datasets/bag/mcap_writer.h"
#include "tests/test_util.h"

namespace oanbv::bag {
namespace {
namespace fs = std::filesystem;
using json = nlohmann::json;

// One message as a test compares it.
struct Msg {
  std::string topic;
  TimeNs log_ns = 0, publish_ns = 0;
  std::string data;
  bool operator==(const Msg& o) const {
    return topic == o.topic && log_ns == o.log_ns && publish_ns == o.publish_ns && data == o.data;
  }
};
std::ostream& operator<<(std::ostream& os, const Msg& m) {
  return os << m.topic << " @" << m.log_ns << " pub " << m.publish_ns << " (" << m.data.size()
            << " B)";
}

std::vector<Msg> ReadAll(BagReader& reader, const ReadFilter& filter = {},
                         const ProgressCallback& progress = {}) {
  std::vector<Msg> out;
  reader.Read(
      filter,
      [&](const BagMessage& m) {
        out.push_back({m.topic->name, m.log_time_ns, m.publish_time_ns,
                       std::string(reinterpret_cast<const char*>(m.data), m.size)});
        return true;
      },
      progress);
  return out;
}

// Log-time order, ties in stored order.
std::vector<Msg> SortedByLogTime(std::vector<Msg> v) {
  std::stable_sort(v.begin(), v.end(),
                   [](const Msg& a, const Msg& b) { return a.log_ns < b.log_ns; });
  return v;
}

std::vector<Msg> Where(const std::vector<Msg>& v, const std::function<bool(const Msg&)>& keep) {
  std::vector<Msg> out;
  for (const auto& m : v)
    if (keep(m)) out.push_back(m);
  return out;
}

std::string FromHex(const std::string& hex) {
  std::string out(hex.size() / 2, '\0');
  for (size_t i = 0; i < out.size(); ++i)
    out[i] = static_cast<char>(std::stoi(hex.substr(2 * i, 2), nullptr, 16));
  return out;
}

std::vector<Msg> MessagesFromJson(const json& list) {
  std::vector<Msg> out;
  for (const auto& m : list)
    out.push_back({m.at("topic").get<std::string>(),
                   std::stoll(m.at("log_time").get<std::string>()),
                   std::stoll(m.at("publish_time").get<std::string>()),
                   FromHex(m.at("data").get<std::string>())});
  return out;
}

// Runs `f` expecting an InputError whose message holds every needle.
void ExpectInputError(const std::function<void()>& f, std::initializer_list<std::string> needles) {
  try {
    f();
    ADD_FAILURE() << "no InputError";
  } catch (const InputError& e) {
    const std::string msg = e.what();
    EXPECT_EQ(msg.find('\n'), std::string::npos) << msg;
    for (const auto& n : needles)
      EXPECT_NE(msg.find(n), std::string::npos) << n << " not in: " << msg;
  }
}

std::string ReadBytes(const std::string& path) { return test::ReadText(path); }
void WriteBytes(const std::string& path, const std::string& bytes) {
  std::ofstream f(path, std::ios::binary);
  f << bytes;
}

bool CiRun() {
  const char* ci = std::getenv("CI");
  return ci && std::string(ci) == "true";
}

// --- the node fixtures --------------------------------------------------------

struct NodeFixtures {
  bool ready = false;
  std::string why;  // when not ready
  std::string dir;
  json expected;
};

NodeFixtures& Fixtures() {
  static NodeFixtures f;
  return f;
}

// Why node cannot run the fixture scripts, or "".
std::string NodeMissing() {
  const std::string node = OANBV_NODE;
  if (node.empty() || ::access(node.c_str(), X_OK) != 0)
    return "node was not found at configure time (OANBV_NODE='" + node + "')";
  for (const char* pkg : {"@mcap/core", "@foxglove/wasm-zstd", "lz4js"})
    if (!fs::exists(test::SourceDir() + "/node_modules/" + pkg + "/package.json"))
      return std::string("npm package ") + pkg + " is not installed (run npm ci in " +
             test::SourceDir() + ")";
  return "";
}

// Runs a node script; returns its exit code, stdout in *out, stderr in *err.
int RunNode(const std::string& script, const std::string& args, std::string* out,
            std::string* err) {
  char tmpl[] = "/tmp/oanbv-node-XXXXXX";
  const std::string tmp = ::mkdtemp(tmpl);
  const std::string cmd = std::string(OANBV_NODE) + " " + test::SourceDir() + "/tests/bag/" +
                          script + " " + args + " >" + tmp + "/out 2>" + tmp + "/err";
  const int status = std::system(cmd.c_str());
  *out = test::ReadText(tmp + "/out");
  *err = test::ReadText(tmp + "/err");
  fs::remove_all(tmp);
  return WIFEXITED(status) ? WEXITSTATUS(status) : -1;
}

// The fixtures are deterministic, so every test process shares one copy,
// keyed by the script's text: a process that finds none writes its own into
// a private directory and renames it into place.
void MakeNodeFixtures() {
  NodeFixtures& f = Fixtures();
  if (f.ready || !f.why.empty()) return;
  f.why = NodeMissing();
  if (!f.why.empty()) return;
  const std::string script =
      test::ReadText(test::SourceDir() + "/tests/bag/write_container_fixtures.mjs");
  const std::string dir = test::ArtifactDir() + "/bag_container_fixtures-" +
                          std::to_string(std::hash<std::string>()(script));
  if (!fs::exists(dir + "/messages.json")) {
    const std::string mine = dir + ".tmp" + std::to_string(::getpid());
    fs::remove_all(mine);
    std::string out, err;
    if (RunNode("write_container_fixtures.mjs", mine, &out, &err) != 0) {
      f.why = "write_container_fixtures.mjs failed: " + err;
      fs::remove_all(mine);
      return;
    }
    std::error_code ec;
    fs::rename(mine, dir, ec);  // fails if another process got there first
    fs::remove_all(mine);
  }
  f.dir = dir;
  f.expected = json::parse(test::ReadText(dir + "/messages.json"));
  f.ready = true;
}

class NodeFixtureTest : public ::testing::Test {
 protected:
  static void SetUpTestSuite() { MakeNodeFixtures(); }
  void SetUp() override {
    if (Fixtures().ready) return;
    if (CiRun()) FAIL() << "the MCAP fixtures cannot be written under CI: " << Fixtures().why;
    GTEST_SKIP() << "the MCAP fixtures cannot be written: " << Fixtures().why;
  }
  static std::string File(const std::string& name) { return Fixtures().dir + "/" + name; }
  // The CDR messages of `name` in the order they were written.
  static std::vector<Msg> Written(const std::string& name) {
    return Where(MessagesFromJson(Fixtures().expected.at("files").at(name)),
                 [](const Msg& m) { return m.topic != "/diagnostics_json"; });
  }
  // A copy of fixture `name` in this test's directory, to be patched.
  static std::string Copy(const std::string& name) {
    const std::string to = test::TempDir() + "/" + name;
    fs::copy_file(File(name), to, fs::copy_options::overwrite_existing);
    return to;
  }
};

// The offsets of the top-level records of an MCAP file (a walk for the
// tests that patch bytes; the reader under test is not used for it).
std::vector<std::pair<uint8_t, uint64_t>> Records(const std::string& bytes) {
  std::vector<std::pair<uint8_t, uint64_t>> out;
  uint64_t pos = 8;
  while (pos + 9 <= bytes.size() - 8) {
    uint64_t len;
    std::memcpy(&len, bytes.data() + pos + 1, 8);
    out.emplace_back(static_cast<uint8_t>(bytes[pos]), pos);
    if (bytes[pos] == mcap::kFooter) break;
    pos += 9 + len;
  }
  return out;
}
uint64_t FirstRecord(const std::string& bytes, uint8_t op) {
  for (const auto& [o, at] : Records(bytes))
    if (o == op) return at;
  return 0;
}
uint64_t SummaryStart(const std::string& bytes) {
  uint64_t s;
  std::memcpy(&s, bytes.data() + bytes.size() - 8 - 29 + 9, 8);
  return s;
}

// --- every fixture, every field -------------------------------------------

struct FixtureCase {
  std::string file;
  bool indexed;
};

class BagMcapFixture : public NodeFixtureTest, public ::testing::WithParamInterface<FixtureCase> {};

TEST_P(BagMcapFixture, ReadsEveryMessageAndTheSummary) {
  const FixtureCase& c = GetParam();
  auto reader = OpenBag(File(c.file));
  const BagSummary& s = reader->Summary();
  EXPECT_EQ(s.storage, "mcap");
  EXPECT_EQ(s.profile, "ros2");
  EXPECT_EQ(s.indexed, c.indexed);
  EXPECT_EQ(s.path, File(c.file));
  EXPECT_EQ(s.files, std::vector<std::string>{File(c.file)});
  EXPECT_EQ(s.bytes, fs::file_size(File(c.file)));

  const std::vector<Msg> all =
      MessagesFromJson(Fixtures().expected.at("files").at(c.file));  // json topic too
  EXPECT_EQ(s.message_count, all.size());
  TimeNs lo = kTimeMax, hi = kTimeMin;
  for (const auto& m : all) lo = std::min(lo, m.log_ns), hi = std::max(hi, m.log_ns);
  EXPECT_EQ(s.start_ns, lo);
  EXPECT_EQ(s.end_ns, hi);

  // Topics sorted by name, with type, encodings, schema and count.
  const json& topics = Fixtures().expected.at("topics");
  ASSERT_EQ(s.topics.size(), topics.size());
  for (size_t i = 1; i < s.topics.size(); ++i) EXPECT_LT(s.topics[i - 1].name, s.topics[i].name);
  for (const auto& t : topics) {
    const BagTopic* got = s.FindTopic(t.at("name").get<std::string>());
    ASSERT_NE(got, nullptr) << t.at("name");
    EXPECT_EQ(got->type, t.at("type").get<std::string>());
    EXPECT_EQ(got->encoding, t.at("encoding").get<std::string>());
    EXPECT_EQ(got->schema_encoding, t.at("schema_encoding").get<std::string>());
    EXPECT_EQ(got->schema, t.at("schema").get<std::string>());
    EXPECT_EQ(got->message_count,
              Where(all, [&](const Msg& m) { return m.topic == got->name; }).size());
  }
  EXPECT_EQ(s.FindTopic("/nope"), nullptr);

  // Every CDR message, every field, in log-time order (ties in stored order).
  const std::vector<Msg> expected = SortedByLogTime(Written(c.file));
  const std::vector<Msg> got = ReadAll(*reader);
  ASSERT_EQ(got.size(), expected.size());
  for (size_t i = 0; i < got.size(); ++i) ASSERT_EQ(got[i], expected[i]) << "message " << i;

  // A window inside the recording: exactly the messages in it (both ends inclusive).
  ReadFilter window;
  window.start_ns = expected[57].log_ns;
  window.end_ns = expected[131].log_ns;
  EXPECT_EQ(ReadAll(*reader, window), Where(expected, [&](const Msg& m) {
              return m.log_ns >= window.start_ns && m.log_ns <= window.end_ns;
            }));
  // Reading twice gives the same (buffers are reused between reads).
  EXPECT_EQ(ReadAll(*reader), expected);
}

INSTANTIATE_TEST_SUITE_P(BagFiles, BagMcapFixture,
                         ::testing::Values(FixtureCase{"chunked_zstd.mcap", true},
                                           FixtureCase{"chunked_lz4.mcap", true},
                                           FixtureCase{"unchunked.mcap", false},
                                           FixtureCase{"no_summary.mcap", false},
                                           FixtureCase{"overlapping.mcap", true}),
                         [](const auto& info) {
                           std::string n = info.param.file;
                           return n.substr(0, n.find('.'));
                         });

using BagMcap = NodeFixtureTest;

TEST_F(BagMcap, ATimeWindowDecompressesOnlyTheChunksThatMeetIt) {
  auto reader = OpenBag(File("chunked_zstd.mcap"));
  const std::vector<Msg> expected = SortedByLogTime(Written("chunked_zstd.mcap"));
  ReadFilter window;
  window.start_ns = expected[100].log_ns;
  window.end_ns = expected[110].log_ns;
  uint64_t done = 0, total = 0;
  int calls = 0;
  const auto got = ReadAll(*reader, window, [&](uint64_t d, uint64_t t) {
    done = d, total = t;
    ++calls;
  });
  EXPECT_EQ(got, Where(expected, [&](const Msg& m) {
              return m.log_ns >= window.start_ns && m.log_ns <= window.end_ns;
            }));
  EXPECT_GE(calls, 1);
  EXPECT_EQ(done, total);
  // The chunks read hold ~11 of ~270 messages: a small part of the file.
  EXPECT_GT(total, 0u);
  EXPECT_LT(total, fs::file_size(File("chunked_zstd.mcap")) / 5);

  // A window outside the recording reads nothing.
  window.start_ns = expected.back().log_ns + 1;
  window.end_ns = kTimeMax;
  EXPECT_TRUE(ReadAll(*reader, window).empty());
}

TEST_F(BagMcap, TopicFilterReturnsOnlyThoseTopics) {
  for (const std::string file : {"chunked_zstd.mcap", "no_summary.mcap", "unchunked.mcap"}) {
    SCOPED_TRACE(file);
    auto reader = OpenBag(File(file));
    const std::vector<Msg> expected = SortedByLogTime(Written(file));
    ReadFilter f;
    f.topics = {"/tf", "/camera/depth/image_raw", "/not/in/the/bag"};
    const auto got = ReadAll(*reader, f);
    EXPECT_EQ(got,
              Where(expected, [](const Msg& m) { return m.topic != "/camera/color/image_raw"; }));
    EXPECT_EQ(got.size(),
              reader->Summary().FindTopic("/tf")->message_count +
                  reader->Summary().FindTopic("/camera/depth/image_raw")->message_count);
    // Topic and window together.
    f.topics = {"/tf"};
    f.start_ns = expected[40].log_ns;
    f.end_ns = expected[200].log_ns;
    EXPECT_EQ(ReadAll(*reader, f), Where(expected, [&](const Msg& m) {
                return m.topic == "/tf" && m.log_ns >= f.start_ns && m.log_ns <= f.end_ns;
              }));
  }
}

TEST_F(BagMcap, OverlappingChunksAreMergedInLogTimeOrder) {
  const std::vector<Msg> written = Written("overlapping.mcap");
  // The fixture stores messages out of time order, so its chunks overlap.
  ASSERT_FALSE(std::is_sorted(written.begin(), written.end(),
                              [](const Msg& a, const Msg& b) { return a.log_ns < b.log_ns; }));
  auto reader = OpenBag(File("overlapping.mcap"));
  const auto got = ReadAll(*reader);
  EXPECT_EQ(got, SortedByLogTime(written));
  // The same messages as the file written in order (ties may be stored in
  // another order there, so compare as sets).
  auto canonical = [](std::vector<Msg> v) {
    std::sort(v.begin(), v.end(), [](const Msg& a, const Msg& b) {
      return std::tie(a.log_ns, a.topic, a.data) < std::tie(b.log_ns, b.topic, b.data);
    });
    return v;
  };
  EXPECT_EQ(canonical(got), canonical(Written("chunked_zstd.mcap")));
}

TEST_F(BagMcap, StopsWhenTheCallbackSaysSo) {
  auto reader = OpenBag(File("chunked_lz4.mcap"));
  int n = 0;
  reader->Read({}, [&](const BagMessage&) { return ++n < 5; });
  EXPECT_EQ(n, 5);
}

TEST_F(BagMcap, AnotherMessageEncodingIsListedButNotRead) {
  for (const std::string file : {"chunked_zstd.mcap", "no_summary.mcap"}) {
    auto reader = OpenBag(File(file));
    const BagTopic* t = reader->Summary().FindTopic("/diagnostics_json");
    ASSERT_NE(t, nullptr);
    EXPECT_EQ(t->encoding, "json");
    EXPECT_EQ(t->message_count, 30u);
    ReadFilter f;
    f.topics = {"/diagnostics_json"};
    ExpectInputError([&] { ReadAll(*reader, f); },
                     {File(file),
                      "topic /diagnostics_json: unsupported message encoding 'json' "
                      "(only cdr)"});
  }
}

TEST_F(BagMcap, OpeningAFileWithoutSummaryReportsProgress) {
  std::vector<std::pair<uint64_t, uint64_t>> calls;
  BagReadOptions o;
  o.progress = [&](uint64_t done, uint64_t total) { calls.emplace_back(done, total); };
  auto reader = OpenBag(File("no_summary.mcap"), o);
  const uint64_t size = fs::file_size(File("no_summary.mcap"));
  ASSERT_FALSE(calls.empty());
  EXPECT_EQ(calls.back(), std::make_pair(size, size));
  for (size_t i = 1; i < calls.size(); ++i) EXPECT_LE(calls[i - 1].first, calls[i].first);
  EXPECT_FALSE(reader->Summary().indexed);
}

TEST_F(BagMcap, ARosbag2DirectoryOfMcapFiles) {
  const std::string dir = test::TempDir() + "/bag";
  fs::create_directories(dir);
  fs::copy_file(File("chunked_zstd.mcap"), dir + "/bag_0.mcap");
  fs::copy_file(File("no_summary.mcap"), dir + "/bag_1.mcap");
  test::WriteText(dir + "/metadata.yaml",
                  "rosbag2_bagfile_information:\n  version: 5\n  storage_identifier: mcap\n"
                  "  relative_file_paths:\n    - bag_0.mcap\n    - bag_1.mcap\n"
                  "  compression_format: \"\"\n  compression_mode: \"\"\n");
  auto reader = OpenBag(dir);
  const BagSummary& s = reader->Summary();
  EXPECT_EQ(s.storage, "mcap");
  EXPECT_EQ(s.path, dir);
  EXPECT_EQ(s.files, (std::vector<std::string>{dir + "/bag_0.mcap", dir + "/bag_1.mcap"}));
  EXPECT_FALSE(s.indexed);  // one of its files has no summary
  EXPECT_EQ(s.message_count, 600u);
  EXPECT_EQ(s.FindTopic("/tf")->message_count, 2 * 90u);
  // The two files hold the same messages: merged by time, file order for ties.
  std::vector<Msg> both = Written("chunked_zstd.mcap");
  for (const auto& m : Written("no_summary.mcap")) both.push_back(m);
  EXPECT_EQ(ReadAll(*reader), SortedByLogTime(both));
}

// --- bad input ----------------------------------------------------------------

using BagMcapErrors = NodeFixtureTest;

TEST_F(BagMcapErrors, TruncatedFile) {
  for (const std::string name : {"chunked_zstd.mcap", "no_summary.mcap"}) {
    const std::string path = Copy(name);
    const std::string bytes = ReadBytes(path);
    WriteBytes(path, bytes.substr(0, bytes.size() / 2));
    ExpectInputError([&] { OpenBag(path); },
                     {path, "truncated", "offset " + std::to_string(bytes.size() / 2 - 8)});
    WriteBytes(path, bytes.substr(0, 20));
    ExpectInputError([&] { OpenBag(path); }, {path, "truncated"});
  }
}

TEST_F(BagMcapErrors, BadMagic) {
  const std::string path = Copy("chunked_zstd.mcap");
  std::string bytes = ReadBytes(path);
  bytes[1] = 'X';
  WriteBytes(path, bytes);
  ExpectInputError([&] { OpenBag(path); }, {path, "bad magic at offset 0"});
}

TEST_F(BagMcapErrors, ARecordRunningPastTheEnd) {
  const std::string path = Copy("no_summary.mcap");
  std::string bytes = ReadBytes(path);
  const uint64_t chunk = FirstRecord(bytes, mcap::kChunk);
  ASSERT_GT(chunk, 0u);
  const uint64_t huge = bytes.size();
  std::memcpy(&bytes[chunk + 1], &huge, 8);
  WriteBytes(path, bytes);
  ExpectInputError([&] { OpenBag(path); },
                   {path, "Chunk at offset " + std::to_string(chunk), "runs past the end"});
}

TEST_F(BagMcapErrors, ChunkCrcMismatch) {
  // overlapping.mcap has uncompressed chunks: a payload byte is in the clear.
  const std::string path = Copy("overlapping.mcap");
  std::string bytes = ReadBytes(path);
  const Msg victim = Written("overlapping.mcap")[40];
  const size_t at = bytes.find(victim.data);
  ASSERT_NE(at, std::string::npos);
  bytes[at + victim.data.size() / 2] ^= 0x5a;
  WriteBytes(path, bytes);
  uint64_t chunk = 0;
  for (const auto& [op, off] : Records(bytes))
    if (op == mcap::kChunk && off < at) chunk = off;
  {
    auto reader = OpenBag(path);  // the summary is intact
    ExpectInputError([&] { ReadAll(*reader); },
                     {path, "uncompressed_crc", "chunk at offset " + std::to_string(chunk)});
  }
  // check_crc = false reads it, flipped byte and all.
  BagReadOptions o;
  o.check_crc = false;
  auto reader = OpenBag(path, o);
  const auto got = ReadAll(*reader);
  ASSERT_EQ(got.size(), Written("overlapping.mcap").size());
  int differing = 0;
  const auto expected = SortedByLogTime(Written("overlapping.mcap"));
  for (size_t i = 0; i < got.size(); ++i) differing += !(got[i] == expected[i]);
  EXPECT_EQ(differing, 1);
}

TEST_F(BagMcapErrors, DataSectionCrcMismatch) {
  // unchunked.mcap has no chunk indexes, so opening it scans the data section.
  const std::string path = Copy("unchunked.mcap");
  std::string bytes = ReadBytes(path);
  const Msg victim = Written("unchunked.mcap")[7];
  const size_t at = bytes.find(victim.data);
  ASSERT_NE(at, std::string::npos);
  bytes[at + 10] ^= 0x01;
  WriteBytes(path, bytes);
  ExpectInputError([&] { OpenBag(path); },
                   {path, "data_section_crc",
                    "DataEnd at offset " + std::to_string(FirstRecord(bytes, mcap::kDataEnd))});
  BagReadOptions o;
  o.check_crc = false;
  EXPECT_EQ(OpenBag(path, o)->Summary().message_count, 300u);
}

TEST_F(BagMcapErrors, SummaryCrcMismatch) {
  const std::string path = Copy("chunked_zstd.mcap");
  std::string bytes = ReadBytes(path);
  const uint64_t summary = SummaryStart(bytes);
  const size_t at = bytes.find("uint32 height", summary);
  ASSERT_NE(at, std::string::npos);
  bytes[at] = 'U';
  WriteBytes(path, bytes);
  ExpectInputError([&] { OpenBag(path); },
                   {path, "summary_crc", "summary at offset " + std::to_string(summary)});
}

TEST_F(BagMcapErrors, UnknownCompression) {
  const std::string zstd_field("\x04\x00\x00\x00zstd", 8);
  // Without a summary the scan at open meets the chunk.
  {
    const std::string path = Copy("no_summary.mcap");
    std::string bytes = ReadBytes(path);
    const uint64_t chunk = FirstRecord(bytes, mcap::kChunk);
    const size_t at = bytes.find(zstd_field, chunk);
    ASSERT_LT(at, chunk + 64);
    bytes[at + 7] = 'x';
    WriteBytes(path, bytes);
    ExpectInputError(
        [&] { OpenBag(path); },
        {path, "unknown compression 'zstx' in chunk at offset " + std::to_string(chunk)});
  }
  // With one, the read that decompresses the chunk does.
  {
    const std::string path = Copy("chunked_zstd.mcap");
    std::string bytes = ReadBytes(path);
    const uint64_t chunk = FirstRecord(bytes, mcap::kChunk);
    const size_t at = bytes.find(zstd_field, chunk);
    ASSERT_LT(at, chunk + 64);
    bytes[at + 4] = 'Q';
    WriteBytes(path, bytes);
    auto reader = OpenBag(path);
    ExpectInputError(
        [&] { ReadAll(*reader); },
        {path, "unknown compression 'Qstd' in chunk at offset " + std::to_string(chunk)});
  }
}

TEST_F(BagMcapErrors, LimitsAreCheckedBeforeAllocating) {
  BagReadOptions o;
  o.max_chunk_bytes = 1000;  // the fixture's chunks are ~4 KiB uncompressed
  ExpectInputError([&] { OpenBag(File("chunked_zstd.mcap"), o); },
                   {"uncompressed_size", "max_chunk_bytes"});
  ExpectInputError([&] { OpenBag(File("no_summary.mcap"), o); }, {"max_chunk_bytes"});
  BagReadOptions m;
  m.max_message_bytes = 500;
  ExpectInputError(
      [&] {
        auto r = OpenBag(File("unchunked.mcap"), m);
        ReadAll(*r);
      },
      {"max_message_bytes"});
  o.max_chunk_bytes = 0;
  ExpectInputError([&] { OpenBag(File("chunked_zstd.mcap"), o); }, {"max_chunk_bytes must be"});
}

// Random damage (flipped bytes, truncation) is an InputError or, where the
// damage misses everything checked, a successful read; never a crash or
// another exception. With check_crc = false the parsers meet the damage
// themselves.
TEST_F(BagMcapErrors, RandomDamageIsAnInputErrorOrHarmless) {
  uint64_t rng = 99;
  auto next = [&] {
    return rng = rng * 6364136223846793005ull + 1442695040888963407ull, rng >> 33;
  };
  int errors = 0, runs = 0;
  for (const std::string name :
       {"chunked_zstd.mcap", "chunked_lz4.mcap", "no_summary.mcap", "overlapping.mcap"}) {
    const std::string original = ReadBytes(File(name));
    const std::string path = test::TempDir() + "/" + name;
    for (int k = 0; k < 60; ++k) {
      std::string bytes = original;
      if (k % 10 == 9) {
        bytes.resize(next() % bytes.size());
      } else {
        for (int flips = 1 + k % 4; flips > 0; --flips)
          bytes[next() % bytes.size()] ^= static_cast<char>(1 + next() % 255);
      }
      WriteBytes(path, bytes);
      BagReadOptions o;
      o.check_crc = k % 2 == 0;
      o.max_chunk_bytes = 64 << 20;
      ++runs;
      try {
        auto reader = OpenBag(path, o);
        ReadAll(*reader);
      } catch (const InputError&) {
        ++errors;
      }
    }
  }
  EXPECT_GT(errors, runs / 4);
}

TEST(BagOpen, MissingFileAndNotABag) {
  const std::string dir = test::TempDir();
  ExpectInputError([&] { OpenBag(dir + "/missing.mcap"); },
                   {dir + "/missing.mcap", "no such file"});
  test::WriteText(dir + "/notes.txt", "hello");
  ExpectInputError([&] { OpenBag(dir + "/notes.txt"); }, {dir + "/notes.txt", "not a ROS 2 bag"});
  ExpectInputError([&] { OpenBag(dir); }, {dir, "no metadata.yaml"});
  test::WriteText(dir + "/empty.mcap", "");
  ExpectInputError([&] { OpenBag(dir + "/empty.mcap"); }, {dir + "/empty.mcap", "bad magic"});
}

// --- rosbag2 SQLite bags ------------------------------------------------------

// Writes a rosbag2 .db3 file: Humble's schema, or Jazzy's (extra
// type_description_hash column, schema/metadata/message_definitions tables).
struct DbMessage {
  int64_t topic_id;
  TimeNs t;
  std::string data;
};
void WriteDb3(const std::string& path, bool jazzy,
              const std::vector<std::tuple<int64_t, std::string, std::string, std::string>>& topics,
              const std::vector<DbMessage>& messages) {
  sqlite3* db = nullptr;
  ASSERT_EQ(sqlite3_open(path.c_str(), &db), SQLITE_OK);
  auto exec = [&](const std::string& sql) {
    char* err = nullptr;
    ASSERT_EQ(sqlite3_exec(db, sql.c_str(), nullptr, nullptr, &err), SQLITE_OK) << err << sql;
  };
  exec(std::string("CREATE TABLE topics(id INTEGER PRIMARY KEY, name TEXT NOT NULL, type TEXT NOT "
                   "NULL, serialization_format TEXT NOT NULL, offered_qos_profiles TEXT NOT NULL") +
       (jazzy ? ", type_description_hash TEXT NOT NULL)" : ")"));
  exec(
      "CREATE TABLE messages(id INTEGER PRIMARY KEY, topic_id INTEGER NOT NULL, timestamp "
      "INTEGER NOT NULL, data BLOB NOT NULL)");
  exec("CREATE INDEX timestamp_idx ON messages (timestamp ASC)");
  if (jazzy) {
    exec("CREATE TABLE schema(schema_version INTEGER PRIMARY KEY, ros_distro TEXT NOT NULL)");
    exec("INSERT INTO schema VALUES (4, 'jazzy')");
    exec(
        "CREATE TABLE metadata(id INTEGER PRIMARY KEY, metadata_version INTEGER NOT NULL, "
        "metadata TEXT NOT NULL)");
    exec(
        "CREATE TABLE message_definitions(id INTEGER PRIMARY KEY, topic_type TEXT NOT NULL, "
        "encoding TEXT NOT NULL, encoded_message_definition TEXT NOT NULL, "
        "type_description_hash TEXT NOT NULL)");
  }
  for (const auto& [id, name, type, format] : topics) {
    exec("INSERT INTO topics VALUES (" + std::to_string(id) + ", '" + name + "', '" + type +
         "', '" + format + "', ''" + (jazzy ? ", 'RIHS01_00'" : "") + ")");
    if (jazzy)
      exec(
          "INSERT INTO message_definitions (topic_type, encoding, encoded_message_definition, "
          "type_description_hash) VALUES ('" +
          type + "', 'ros2msg', 'definition of " + type + "', 'RIHS01_00')");
  }
  exec("BEGIN");
  sqlite3_stmt* insert = nullptr;
  ASSERT_EQ(
      sqlite3_prepare_v2(db, "INSERT INTO messages (topic_id, timestamp, data) VALUES (?, ?, ?)",
                         -1, &insert, nullptr),
      SQLITE_OK);
  for (const auto& m : messages) {
    sqlite3_bind_int64(insert, 1, m.topic_id);
    sqlite3_bind_int64(insert, 2, m.t);
    sqlite3_bind_blob(insert, 3, m.data.data(), static_cast<int>(m.data.size()), SQLITE_TRANSIENT);
    ASSERT_EQ(sqlite3_step(insert), SQLITE_DONE);
    sqlite3_reset(insert);
  }
  sqlite3_finalize(insert);
  exec("COMMIT");
  sqlite3_close(db);
}

std::string Metadata(const std::vector<std::string>& files, const std::string& mode = "",
                     const std::string& format = "") {
  std::string y =
      "rosbag2_bagfile_information:\n  version: 5\n  storage_identifier: sqlite3\n"
      "  duration:\n    nanoseconds: 1000\n  relative_file_paths:\n";
  for (const auto& f : files) y += "    - " + f + "\n";
  y += "  compression_format: \"" + format + "\"\n  compression_mode: \"" + mode + "\"\n";
  return y;
}

std::string Payload(int i, size_t n) {
  std::string s("\x00\x01\x00\x00", 4);
  for (size_t k = 0; k < n; ++k) s += static_cast<char>((i * 31 + k * 7) & 0xff);
  return s;
}

const std::vector<std::tuple<int64_t, std::string, std::string, std::string>> kDbTopics = {
    {1, "/camera/color/image_raw", "sensor_msgs/msg/Image", "cdr"},
    {2, "/tf", "tf2_msgs/msg/TFMessage", "cdr"},
    {3, "/odd", "std_msgs/msg/String", "json"}};

// A two-file bag whose files interleave in time (a merge is needed), with
// ties within a file and across the files. Returns the messages as a
// reader must give them.
std::vector<Msg> WriteTwoFileBag(const std::string& dir) {
  fs::create_directories(dir);
  std::vector<DbMessage> a, b;
  std::vector<Msg> expected;
  const TimeNs base = 1'700'000'000'000'000'000;
  for (int i = 0; i < 120; ++i) {
    const TimeNs t = base + (i / 3) * 1'000'000;  // triples share a time, across files too
    const int64_t topic = i % 3 == 0 ? 2 : 1;
    DbMessage m{topic, t, Payload(i, 16 + i % 40)};
    (i % 4 < 2 ? a : b).push_back(m);
  }
  a.push_back({3, base, "{\"a\": 1}"});
  // Stored order: file a before file b, in id order within each.
  std::vector<std::pair<int, DbMessage>> all;
  for (const auto& m : a) all.push_back({0, m});
  for (const auto& m : b) all.push_back({1, m});
  std::stable_sort(all.begin(), all.end(), [](const auto& x, const auto& y) {
    return std::tie(x.second.t, x.first) < std::tie(y.second.t, y.first);
  });
  for (const auto& [file, m] : all)
    if (m.topic_id != 3)
      expected.push_back({m.topic_id == 1 ? "/camera/color/image_raw" : "/tf", m.t, m.t, m.data});
  WriteDb3(dir + "/bag_0.db3", false, kDbTopics, a);
  WriteDb3(dir + "/bag_1.db3", true, {kDbTopics[1], kDbTopics[0]}, b);
  test::WriteText(dir + "/metadata.yaml", Metadata({"bag_0.db3", "bag_1.db3"}));
  return expected;
}

TEST(BagSqlite, ReadsADirectoryOfTwoFilesMergedByTime) {
  const std::string dir = test::TempDir() + "/bag";
  const std::vector<Msg> expected = WriteTwoFileBag(dir);
  auto reader = OpenBag(dir);
  const BagSummary& s = reader->Summary();
  EXPECT_EQ(s.storage, "sqlite3");
  EXPECT_TRUE(s.indexed);
  EXPECT_EQ(s.files, (std::vector<std::string>{dir + "/bag_0.db3", dir + "/bag_1.db3"}));
  EXPECT_EQ(s.message_count, 121u);
  EXPECT_EQ(s.start_ns, expected.front().log_ns);
  EXPECT_EQ(s.end_ns, expected.back().log_ns);
  ASSERT_EQ(s.topics.size(), 3u);
  EXPECT_EQ(s.FindTopic("/tf")->message_count, 40u);
  EXPECT_EQ(s.FindTopic("/camera/color/image_raw")->message_count, 80u);
  EXPECT_EQ(s.FindTopic("/camera/color/image_raw")->type, "sensor_msgs/msg/Image");
  EXPECT_EQ(s.FindTopic("/odd")->encoding, "json");

  EXPECT_EQ(ReadAll(*reader), expected);
  ReadFilter f;
  f.start_ns = expected[30].log_ns;
  f.end_ns = expected[70].log_ns;
  f.topics = {"/tf"};
  EXPECT_EQ(ReadAll(*reader, f), Where(expected, [&](const Msg& m) {
              return m.topic == "/tf" && m.log_ns >= f.start_ns && m.log_ns <= f.end_ns;
            }));
  f.topics = {"/odd"};
  ExpectInputError([&] { ReadAll(*reader, f); },
                   {"topic /odd: unsupported message encoding 'json' (only cdr)"});
}

TEST(BagSqlite, ASingleDb3FileWithJazzyTables) {
  const std::string dir = test::TempDir();
  WriteTwoFileBag(dir + "/bag");
  auto reader = OpenBag(dir + "/bag/bag_1.db3");
  const BagSummary& s = reader->Summary();
  EXPECT_EQ(s.message_count, 60u);
  EXPECT_EQ(s.FindTopic("/tf")->schema, "definition of tf2_msgs/msg/TFMessage");
  EXPECT_EQ(s.FindTopic("/tf")->schema_encoding, "ros2msg");
  EXPECT_EQ(ReadAll(*reader).size(), 60u);
  // The reader opened it read-only and immutable: no journal files appeared.
  for (const auto& e : fs::directory_iterator(dir + "/bag"))
    EXPECT_EQ(e.path().string().find("-wal"), std::string::npos) << e.path();
}

TEST(BagSqlite, ZstdMessageModeIsRead) {
  const std::string dir = test::TempDir() + "/bag";
  fs::create_directories(dir);
  std::vector<DbMessage> stored;
  std::vector<Msg> expected;
  for (int i = 0; i < 20; ++i) {
    const std::string raw = Payload(i, 500);
    std::string z(ZSTD_compressBound(raw.size()), '\0');
    z.resize(ZSTD_compress(z.data(), z.size(), raw.data(), raw.size(), 3));
    stored.push_back({1, 1000 + i, z});
    expected.push_back({"/camera/color/image_raw", 1000 + i, 1000 + i, raw});
  }
  WriteDb3(dir + "/c_0.db3", false, kDbTopics, stored);
  test::WriteText(dir + "/metadata.yaml", Metadata({"c_0.db3"}, "MESSAGE", "zstd"));
  EXPECT_EQ(ReadAll(*OpenBag(dir)), expected);
}

TEST(BagSqlite, BadBags) {
  const std::string dir = test::TempDir();
  // Not a database.
  test::WriteText(dir + "/text.db3", std::string(4096, 'x'));
  ExpectInputError([&] { OpenBag(dir + "/text.db3"); },
                   {dir + "/text.db3", "not an SQLite database"});
  // A database without the tables.
  sqlite3* db = nullptr;
  ASSERT_EQ(sqlite3_open((dir + "/other.db3").c_str(), &db), SQLITE_OK);
  sqlite3_exec(db, "CREATE TABLE things(a INTEGER)", nullptr, nullptr, nullptr);
  sqlite3_close(db);
  ExpectInputError([&] { OpenBag(dir + "/other.db3"); },
                   {dir + "/other.db3", "no table 'topics'", "not a rosbag2 bag"});
  // A compressed (FILE mode) bag is refused, naming the mode.
  fs::create_directories(dir + "/zbag");
  test::WriteText(dir + "/zbag/z_0.db3.zstd", "compressed");
  test::WriteText(dir + "/zbag/metadata.yaml", Metadata({"z_0.db3.zstd"}, "FILE", "zstd"));
  ExpectInputError([&] { OpenBag(dir + "/zbag"); }, {"compression_mode FILE", "zstd"});
  // metadata.yaml naming a missing file, an unknown storage, broken YAML.
  fs::create_directories(dir + "/missing");
  test::WriteText(dir + "/missing/metadata.yaml", Metadata({"gone.db3"}));
  ExpectInputError([&] { OpenBag(dir + "/missing"); }, {"relative_file_paths", "'gone.db3'"});
  test::WriteText(dir + "/missing/metadata.yaml",
                  "rosbag2_bagfile_information:\n  storage_identifier: rosbag_v1\n"
                  "  relative_file_paths: [a.bag]\n");
  ExpectInputError([&] { OpenBag(dir + "/missing"); }, {"storage_identifier", "'rosbag_v1'"});
  test::WriteText(dir + "/missing/metadata.yaml", "rosbag2_bagfile_information: [\n");
  ExpectInputError([&] { OpenBag(dir + "/missing"); }, {"metadata.yaml", "YAML"});
}

// --- our writer ---------------------------------------------------------------

// Messages on two topics, some out of time order, payloads of several sizes.
std::vector<Msg> WriterMessages(int n) {
  std::vector<Msg> out;
  for (int i = 0; i < n; ++i) {
    const TimeNs t = 1'000'000'000'000 + (i + (i % 7 == 3 ? -2 : 0)) * 1'000'000 + (i % 11 == 5);
    out.push_back({i % 4 == 0 ? "/tf" : "/camera/color/image_raw", t, t - 17,
                   Payload(i, i % 4 == 0 ? 40 : 300 + (i * 37) % 2000)});
  }
  return out;
}

void WriteWithOurWriter(const std::string& path, const McapWriteOptions& o,
                        const std::vector<Msg>& messages) {
  McapWriter w(path, o);
  const uint16_t image = w.AddSchema("sensor_msgs/msg/Image", "ros2msg", "uint32 height\n");
  const uint16_t tf = w.AddSchema("tf2_msgs/msg/TFMessage", "ros2msg", "");
  const uint16_t image_channel = w.AddChannel("/camera/color/image_raw", image);
  const uint16_t tf_channel = w.AddChannel("/tf", tf);
  for (const auto& m : messages)
    w.Write(m.topic == "/tf" ? tf_channel : image_channel, m.log_ns, m.publish_ns,
            reinterpret_cast<const uint8_t*>(m.data.data()), m.data.size());
  w.Close();
}

struct WriterCase {
  std::string name;
  McapWriteOptions options;
};
WriterCase Case(const std::string& name, const std::string& compression, bool chunked,
                bool summary) {
  McapWriteOptions o;
  o.compression = compression;
  o.chunked = chunked;
  o.summary = summary;
  o.chunk_size = 16 << 10;
  return {name, o};
}

class BagMcapWriter : public ::testing::TestWithParam<WriterCase> {};

TEST_P(BagMcapWriter, RoundTripsThroughOurReader) {
  const auto& c = GetParam();
  const std::string path = test::TempDir() + "/out.mcap";
  const std::vector<Msg> messages = WriterMessages(500);
  WriteWithOurWriter(path, c.options, messages);
  EXPECT_FALSE(fs::exists(path + ".partial"));
  auto reader = OpenBag(path);
  const BagSummary& s = reader->Summary();
  EXPECT_EQ(s.indexed, c.options.summary && c.options.chunked);
  EXPECT_EQ(s.profile, "ros2");
  EXPECT_EQ(s.message_count, 500u);
  EXPECT_EQ(s.FindTopic("/tf")->message_count, 125u);
  EXPECT_EQ(s.FindTopic("/tf")->type, "tf2_msgs/msg/TFMessage");
  EXPECT_EQ(s.FindTopic("/camera/color/image_raw")->schema, "uint32 height\n");
  const auto expected = SortedByLogTime(messages);
  EXPECT_EQ(s.start_ns, expected.front().log_ns);
  EXPECT_EQ(s.end_ns, expected.back().log_ns);
  EXPECT_EQ(ReadAll(*reader), expected);
  ReadFilter f;
  f.start_ns = expected[200].log_ns;
  f.end_ns = expected[260].log_ns;
  EXPECT_EQ(ReadAll(*reader, f), Where(expected, [&](const Msg& m) {
              return m.log_ns >= f.start_ns && m.log_ns <= f.end_ns;
            }));
}

INSTANTIATE_TEST_SUITE_P(BagOptions, BagMcapWriter,
                         ::testing::Values(Case("zstd", "zstd", true, true),
                                           Case("lz4", "lz4", true, true),
                                           Case("uncompressed", "", true, true),
                                           Case("unchunked", "", false, true),
                                           Case("no_summary", "zstd", true, false)),
                         [](const auto& info) { return info.param.name; });

TEST(BagMcapWriterFile, AnAbandonedWriteLeavesNothing) {
  const std::string path = test::TempDir() + "/out.mcap";
  {
    McapWriter w(path);
    const uint16_t c = w.AddChannel("/tf", 0);
    const uint8_t data[4] = {0, 1, 0, 0};
    w.Write(c, 1, 1, data, sizeof(data));
    EXPECT_TRUE(fs::exists(path + ".partial"));
    EXPECT_THROW(w.Write(7, 1, 1, data, sizeof(data)), std::invalid_argument);
  }
  EXPECT_FALSE(fs::exists(path));
  EXPECT_FALSE(fs::exists(path + ".partial"));

  McapWriteOptions bad;
  bad.compression = "brotli";
  std::string error;
  EXPECT_FALSE(bad.IsValid(&error));
  EXPECT_NE(error.find("brotli"), std::string::npos);
  EXPECT_THROW(McapWriter(path, bad), InputError);
}

using BagMcapWriterInterop = NodeFixtureTest;

// @mcap/core's indexed reader (summary, chunk and message indexes, CRCs) and
// its stream reader (every record, chunk CRCs) accept what we write.
TEST_F(BagMcapWriterInterop, OurFilesAreReadByMcapCore) {
  // Distinct log times, so the order of ties is not in question.
  std::vector<Msg> messages;
  for (const auto& m : WriterMessages(300)) messages.push_back(m);
  for (size_t i = 0; i < messages.size(); ++i)
    messages[i].log_ns = 5'000'000'000 + static_cast<TimeNs>((i * 7919) % 300) * 1000;
  for (const auto& c :
       {Case("zstd", "zstd", true, true), Case("lz4", "lz4", true, true),
        Case("unchunked", "", false, true), Case("no_summary", "zstd", true, false)}) {
    SCOPED_TRACE(c.name);
    const std::string path = test::TempDir(c.name) + "/ours.mcap";
    WriteWithOurWriter(path, c.options, messages);
    std::string out, err;
    ASSERT_EQ(RunNode("read_with_mcap_core.mjs", path, &out, &err), 0) << err;
    const json got = json::parse(out);
    EXPECT_EQ(got.at("profile"), "ros2");
    EXPECT_EQ(MessagesFromJson(got.at("stream")), messages);  // file order = write order
    if (c.options.summary) {
      EXPECT_EQ(got.at("statistics").at("message_count"), "300");
      // McapIndexedReader reads messages through chunk indexes only.
      EXPECT_EQ(MessagesFromJson(got.at("indexed")),
                c.options.chunked ? SortedByLogTime(messages) : std::vector<Msg>{});
    } else {
      EXPECT_TRUE(got.at("indexed").is_null());
    }
  }
}

}  // namespace
}  // namespace oanbv::bag
