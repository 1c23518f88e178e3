#include "dedode/util/launcher_env.h"

#include <gtest/gtest.h>

#include <map>
#include <stdexcept>
#include <string>

#include "dedode/util/test_util.h"

namespace dedode::util {
namespace {

EnvLookup Env(const std::map<std::string, std::string>& m) {
  auto copy = std::make_shared<std::map<std::string, std::string>>(m);
  return [copy](const char* name) -> const char* {
    auto it = copy->find(name);
    return it == copy->end() ? nullptr : it->second.c_str();
  };
}

TEST(LauncherEnv, TorchrunVariables) {
  const LauncherRank r = ReadLauncherRank(
      Env({{"RANK", "3"}, {"WORLD_SIZE", "4"}, {"MASTER_ADDR", "node7"}, {"MASTER_PORT", "29512"}, {"LOCAL_RANK", "1"}}));
  EXPECT_EQ(r.launcher, "torchrun");
  EXPECT_EQ(r.rank, 3);
  EXPECT_EQ(r.world_size, 4);
  EXPECT_EQ(r.local_rank, 1);
  EXPECT_EQ(r.master_addr, "node7");
  EXPECT_EQ(r.master_port, 29512);
  EXPECT_FALSE(ReadLauncherRank(Env({})).present());
  // MASTER_* alone (exported in a shell) is not a launch.
  EXPECT_FALSE(ReadLauncherRank(Env({{"MASTER_ADDR", "x"}, {"MASTER_PORT", "1"}})).present());
}

TEST(LauncherEnv, HalfSetOrBadValuesAreOneClearError) {
  test::ExpectError<std::invalid_argument>(
      [] { ReadLauncherRank(Env({{"RANK", "0"}, {"MASTER_ADDR", "a"}, {"MASTER_PORT", "5"}})); },
      {"WORLD_SIZE is missing", "RANK=0", "WORLD_SIZE=<unset>"});
  test::ExpectError<std::invalid_argument>([] { ReadLauncherRank(Env({{"RANK", "0"}, {"WORLD_SIZE", "2"}})); },
                                           {"MASTER_ADDR is missing"});
  test::ExpectError<std::invalid_argument>(
      [] {
        ReadLauncherRank(Env({{"RANK", "2"}, {"WORLD_SIZE", "2"}, {"MASTER_ADDR", "a"}, {"MASTER_PORT", "5"}}));
      },
      {"outside world size 2"});
  test::ExpectError<std::invalid_argument>(
      [] {
        ReadLauncherRank(Env({{"RANK", "-1"}, {"WORLD_SIZE", "2"}, {"MASTER_ADDR", "a"}, {"MASTER_PORT", "5"}}));
      },
      {"RANK='-1'"});
  test::ExpectError<std::invalid_argument>(
      [] {
        ReadLauncherRank(Env({{"RANK", "0"}, {"WORLD_SIZE", "2"}, {"MASTER_ADDR", "a"}, {"MASTER_PORT", "70000"}}));
      },
      {"outside 1..65535"});
  test::ExpectError<std::invalid_argument>(
      [] { ReadLauncherRank(Env({{"SLURM_STEP_ID", "0"}, {"SLURM_NTASKS", "4"}, {"SLURM_JOB_ID", "5"}})); },
      {"without SLURM_PROCID"});
}

TEST(LauncherEnv, SlurmSrunStep) {
  const std::map<std::string, std::string> base = {{"SLURM_STEP_ID", "0"},        {"SLURM_PROCID", "5"},
                                                   {"SLURM_NTASKS", "8"},         {"SLURM_STEP_NUM_TASKS", "6"},
                                                   {"SLURM_LOCALID", "2"},        {"SLURM_JOB_ID", "123456"},
                                                   {"SLURM_STEP_NODELIST", "gpu[07-09,12],cpu1"}};
  LauncherRank r = ReadLauncherRank(Env(base));
  EXPECT_EQ(r.launcher, "slurm");
  EXPECT_EQ(r.rank, 5);
  EXPECT_EQ(r.world_size, 6);  // the step's tasks, not the job's
  EXPECT_EQ(r.local_rank, 2);
  EXPECT_EQ(r.master_addr, "gpu07");
  EXPECT_EQ(r.master_port, 20000 + 123456 % 20000);
  auto with = base;
  with["MASTER_ADDR"] = "head";
  with["MASTER_PORT"] = "4000";
  r = ReadLauncherRank(Env(with));
  EXPECT_EQ(r.master_addr, "head");
  EXPECT_EQ(r.master_port, 4000);
  // A batch script (no job step) is not a rank.
  auto batch = base;
  batch.erase("SLURM_STEP_ID");
  EXPECT_FALSE(ReadLauncherRank(Env(batch)).present());
  // torchrun inside an allocation wins over Slurm's variables.
  with["RANK"] = "1";
  with["WORLD_SIZE"] = "2";
  EXPECT_EQ(ReadLauncherRank(Env(with)).launcher, "torchrun");
}

TEST(LauncherEnv, NodeLists) {
  EXPECT_EQ(FirstHostOfNodeList("n1"), "n1");
  EXPECT_EQ(FirstHostOfNodeList("n1,n2"), "n1");
  EXPECT_EQ(FirstHostOfNodeList("gpu[03-05,9],cpu1"), "gpu03");
  EXPECT_EQ(FirstHostOfNodeList("127.0.0.[1-2]"), "127.0.0.1");
  EXPECT_EQ(FirstHostOfNodeList("rack[2]-node"), "rack2-node");
  for (const char* bad : {"", "[1-2]", "n[", "n[]", "n[a-b]", "]x"})
    EXPECT_THROW(FirstHostOfNodeList(bad), std::invalid_argument) << bad;
}

TEST(LauncherEnv, ArrayJobShards) {
  LauncherShard s = ReadLauncherShard(Env({{"SLURM_ARRAY_TASK_ID", "3"},
                                           {"SLURM_ARRAY_TASK_MIN", "1"},
                                           {"SLURM_ARRAY_TASK_MAX", "4"},
                                           {"SLURM_ARRAY_TASK_COUNT", "4"}}));
  EXPECT_EQ(s.launcher, "slurm-array");
  EXPECT_EQ(s.index, 3);
  EXPECT_EQ(s.count, 4);
  s = ReadLauncherShard(Env({{"JOB_COMPLETION_INDEX", "0"}, {"DEDODE_SHARD_COUNT", "3"}}));
  EXPECT_EQ(s.launcher, "kubernetes");
  EXPECT_EQ(s.index, 1);
  EXPECT_EQ(s.count, 3);
  test::ExpectError<std::invalid_argument>([] { ReadLauncherShard(Env({})); }, {"no array job", "--shard k/n"});
  test::ExpectError<std::invalid_argument>([] { ReadLauncherShard(Env({{"JOB_COMPLETION_INDEX", "1"}})); },
                                           {"DEDODE_SHARD_COUNT"});
  test::ExpectError<std::invalid_argument>(
      [] { ReadLauncherShard(Env({{"JOB_COMPLETION_INDEX", "3"}, {"DEDODE_SHARD_COUNT", "3"}})); }, {"outside"});
  test::ExpectError<std::invalid_argument>(
      [] {
        ReadLauncherShard(Env({{"SLURM_ARRAY_TASK_ID", "4"},
                               {"SLURM_ARRAY_TASK_MIN", "0"},
                               {"SLURM_ARRAY_TASK_MAX", "8"},
                               {"SLURM_ARRAY_TASK_COUNT", "3"}}));  // --array=0-8:4
      },
      {"not one contiguous range"});
  test::ExpectError<std::invalid_argument>([] { ReadLauncherShard(Env({{"SLURM_ARRAY_TASK_ID", "4"}})); },
                                           {"without SLURM_ARRAY_TASK_MIN"});
}

TEST(LauncherEnv, LocalRankPicksTheCudaDevice) {
  EXPECT_EQ(DeviceForLocalRank(c10::Device("cuda"), 3), c10::Device("cuda:3"));
  EXPECT_EQ(DeviceForLocalRank(c10::Device("cuda:1"), 3), c10::Device("cuda:1"));  // an explicit index wins
  EXPECT_EQ(DeviceForLocalRank(c10::Device("cpu"), 3), c10::Device("cpu"));
  EXPECT_EQ(DeviceForLocalRank(c10::Device("cuda"), -1), c10::Device("cuda"));
}

}  // namespace
}  // namespace dedode::util
