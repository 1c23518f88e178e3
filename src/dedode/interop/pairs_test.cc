#include "dedode/interop/pairs.h"

#include <gtest/gtest.h>

#include <algorithm>

#include "dedode/util/test_util.h"

namespace dedode::interop {
namespace {

TEST(Pairs, GeneratorsFilesAndHlocKeys) {
  const std::vector<std::string> names{"a", "b", "c", "d", "e"};
  EXPECT_EQ(ExhaustivePairs(names).size(), 10u);
  EXPECT_EQ(ExhaustivePairs({"x"}).size(), 0u);
  const auto seq = SequentialPairs(names, 2);
  EXPECT_EQ(seq, (std::vector<ImagePair>{
                     {"a", "b"}, {"a", "c"}, {"b", "c"}, {"b", "d"}, {"c", "d"}, {"c", "e"}, {"d", "e"}}));
  EXPECT_EQ(SequentialPairs(names, 100).size(), 10u);
  test::ExpectError<std::invalid_argument>([&] { SequentialPairs(names, 0); }, {"--window"});

  const std::string dir = test::TempDir();
  WritePairsFile(seq, dir + "/pairs.txt");
  EXPECT_EQ(ReadPairsFile(dir + "/pairs.txt"), seq);
  test::WriteBytes(dir + "/p2.txt", "# comment\n\nx/1.jpg  y/2.jpg extra\n");
  EXPECT_EQ(ReadPairsFile(dir + "/p2.txt"), (std::vector<ImagePair>{{"x/1.jpg", "y/2.jpg"}}));
  test::WriteBytes(dir + "/bad.txt", "a b\nlonely\n");
  test::ExpectError<std::runtime_error>([&] { ReadPairsFile(dir + "/bad.txt"); }, {"bad.txt:2", "two image names"});
  test::WriteBytes(dir + "/self.txt", "a a\n");
  test::ExpectError<std::runtime_error>([&] { ReadPairsFile(dir + "/self.txt"); }, {"with itself"});
  test::ExpectError<std::invalid_argument>(
      [&] {
        WritePairsFile({{"a b", "c"}}, dir + "/w.txt");
      },
      {"contains blanks"});
  test::ExpectError<std::runtime_error>([&] { ReadPairsFile(dir + "/none.txt"); }, {"cannot open"});

  EXPECT_EQ(NamesToPair("dir/a.jpg", "b.jpg"), "dir-a.jpg/b.jpg");
}

TEST(Pairs, ShardsSplitTheListEvenlyAndCompletely) {
  std::vector<std::string> names;
  for (int i = 0; i < 11; ++i) names.push_back("im" + std::to_string(i) + ".jpg");
  const std::vector<ImagePair> all = ExhaustivePairs(names);  // 55 pairs
  for (int n : {1, 2, 3, 7, 55, 60}) {
    std::vector<ImagePair> joined;
    size_t smallest = all.size(), largest = 0;
    for (int k = 1; k <= n; ++k) {
      const std::vector<ImagePair> s = PairsOfShard(all, k, n);
      smallest = std::min(smallest, s.size());
      largest = std::max(largest, s.size());
      joined.insert(joined.end(), s.begin(), s.end());
    }
    ASSERT_EQ(joined.size(), all.size()) << n;
    for (size_t i = 0; i < all.size(); ++i) EXPECT_TRUE(joined[i] == all[i]) << n << " " << i;
    EXPECT_LE(largest - smallest, 1u) << n;
  }
  EXPECT_THROW(PairsOfShard(all, 0, 2), std::invalid_argument);
  EXPECT_THROW(PairsOfShard(all, 3, 2), std::invalid_argument);
}

// A pair listed twice (as hloc's retrieval lists do, in both orders) is in one shard only:
// the repeats are dropped before the split, the first occurrence kept.
TEST(Pairs, ARepeatedPairIsInOneShardOnly) {
  const std::vector<ImagePair> listed{{"a", "b"}, {"c", "d"}, {"b", "a"}, {"e", "f"}, {"c", "d"}, {"g", "h"}};
  std::vector<ImagePair> joined;
  for (int k = 1; k <= 2; ++k) {
    const std::vector<ImagePair> s = PairsOfShard(listed, k, 2);
    EXPECT_EQ(s.size(), 2u) << k;
    joined.insert(joined.end(), s.begin(), s.end());
  }
  EXPECT_EQ(joined, (std::vector<ImagePair>{{"a", "b"}, {"c", "d"}, {"e", "f"}, {"g", "h"}}));
}

// (a/b.jpg, c.jpg) and (a-b.jpg, c.jpg) share the hloc key "a-b.jpg/c.jpg": one group of
// matches.h5 (one image would get the other's matches). Refused, naming both pairs.
TEST(Pairs, PairsWithTheSameHlocKeyAreRefused) {
  // Same-key names without a common partner, and a pair repeated in the other order, are fine.
  CheckPairKeysDistinct({{"a/b.jpg", "c.jpg"}, {"a-b.jpg", "d.jpg"}, {"c.jpg", "a/b.jpg"}, {"x", "y"}}, "test");
  test::ExpectError<std::runtime_error>(
      [] {
        CheckPairKeysDistinct({{"a/b.jpg", "c.jpg"}, {"x", "y"}, {"c.jpg", "a-b.jpg"}}, "match-pairs");
      },
      {"match-pairs: the pairs (a/b.jpg, c.jpg) and (c.jpg, a-b.jpg) have the same hloc pair key"});
}

// A line that starts with '#' is a comment (to COLMAP's matches_importer and to our reader):
// such a pair is written with that name second, so that it is read back.
TEST(Pairs, ANameStartingWithAHashIsWrittenSecond) {
  const std::string dir = test::TempDir();
  WritePairsFile({{"#1.jpg", "b.jpg"}, {"a.jpg", "#2.jpg"}}, dir + "/hash.txt");
  EXPECT_EQ(test::ReadBytes(dir + "/hash.txt"), "b.jpg #1.jpg\na.jpg #2.jpg\n");
  EXPECT_EQ(ReadPairsFile(dir + "/hash.txt"), (std::vector<ImagePair>{{"b.jpg", "#1.jpg"}, {"a.jpg", "#2.jpg"}}));
  test::ExpectError<std::invalid_argument>(
      [&] {
        WritePairsFile({{"#1.jpg", "#2.jpg"}}, dir + "/both.txt");
      },
      {"start with '#'"});
}

}  // namespace
}  // namespace dedode::interop
