// Shard records: a bench output directory holds one run; resuming it with
// other options is refused, and the merge refuses shards of different runs
// or an incomplete set (the Slurm test drives the same through sbatch).
#include <gtest/gtest.h>

#include <nlohmann/json.hpp>

#include "app/experiments/benchmark.h"
#include "core/geometry/error.h"
#include "tests/test_util.h"

namespace oanbv {
namespace {

TEST(BenchShard, TheRecordNamesTheFirstDifference) {
  BenchOptions a;
  BenchOptions b = a;
  b.scorers.oanbv.w_v = 0.1;
  b.scorers.oanbv.w_o = 0.76;
  ShardRecord ra{"0.1.0+abc", BenchOptionsJson(a), 0, 4};
  ShardRecord rb{"0.1.0+abc", BenchOptionsJson(b), 1, 4};
  EXPECT_NE(ShardDifference(ra, rb).find("options.oanbv.weights"), std::string::npos)
      << ShardDifference(ra, rb);
  rb.options = ra.options;
  EXPECT_EQ(ShardDifference(ra, rb), "");  // shard index differs: still one run
  rb.version = "0.1.0+def";
  EXPECT_NE(ShardDifference(ra, rb).find("version"), std::string::npos);
  rb.version = ra.version;
  rb.count = 3;
  EXPECT_NE(ShardDifference(ra, rb).find("shard count"), std::string::npos);
  // Thread counts do not change a row, so they are not part of the record.
  BenchOptions c = a;
  c.scorers.oanbv.num_threads = 1;
  EXPECT_EQ(BenchOptionsJson(c), BenchOptionsJson(a));
  // Round trip and a malformed record.
  const ShardRecord back = ShardRecord::FromJson(ra.ToJson(), "shard.json");
  EXPECT_EQ(ShardDifference(back, ra), "");
  EXPECT_EQ(back.index, 0);
  EXPECT_THROW(ShardRecord::FromJson(nlohmann::json{{"format", "x"}}, "shard.json"), InputError);
}

TEST(BenchShard, ResumingWithOtherOptionsIsRefused) {
  const std::string out = test::TempDir() + "/run";
  const std::string common =
      " --trials 1 --iterations 1 --families outdoor --quiet --methods random";
  const test::CliResult first = test::RunCli("bench --out " + out + common);
  ASSERT_EQ(first.exit_code, 0) << first.out << first.err;
  const std::string csv = test::ReadText(out + "/bench.csv");
  const test::CliResult again = test::RunCli("bench --out " + out + common);
  EXPECT_EQ(again.exit_code, 0) << again.err;  // same run: resumes (nothing left to do)
  const test::CliResult other = test::RunCli("bench --out " + out + common + " --seed 3");
  EXPECT_EQ(other.exit_code, 2);
  EXPECT_NE(other.err.find("options.seed"), std::string::npos) << other.err;
  EXPECT_EQ(test::ReadText(out + "/bench.csv"), csv);  // nothing appended
}

}  // namespace
}  // namespace oanbv
