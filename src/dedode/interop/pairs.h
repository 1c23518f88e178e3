// Image pairs to match: hloc's pair generators and pairs files ("name0 name1" per line,
// hloc/pairs_from_exhaustive.py, pairs_from_sequential.py) and hloc's pair keys in
// matches.h5 (hloc/utils/io.py names_to_pair / find_pair).
#pragma once

#include <string>
#include <utility>
#include <vector>

namespace dedode::interop {

using ImagePair = std::pair<std::string, std::string>;

// Every unordered pair (i < j) of `names` in order.
std::vector<ImagePair> ExhaustivePairs(const std::vector<std::string>& names);
// Each image with the next `window` images (video / sequential capture); window >= 1.
std::vector<ImagePair> SequentialPairs(const std::vector<std::string>& names, int window);

// Reads a pairs file: two names per line separated by blanks (extra columns are ignored,
// as hloc does; blank lines and lines starting with '#' are skipped). Throws naming the
// file and line for a line with one name or a pair of an image with itself.
std::vector<ImagePair> ReadPairsFile(const std::string& path);

// Shard k of n (1 <= k <= n) of a pair list: with repeated pairs dropped first (either
// order; the first is kept, so no pair is in two shards), the contiguous block
// [floor((k-1) N / n), floor(k N / n)) of the N left, so the n shards together are the list,
// each within one pair of N / n (contiguous: an image's pairs stay together for the
// description cache).
std::vector<ImagePair> PairsOfShard(const std::vector<ImagePair>& pairs, int k, int n);
// Writes "name0 name1" lines (names may not contain blanks or newlines: refused; a pair
// whose first name starts with '#' is written the other way round, as the line would be a
// comment; both names starting with '#' is refused).
void WritePairsFile(const std::vector<ImagePair>& pairs, const std::string& path);
// What WritePairsFile refuses (names empty or with blanks; both names starting with '#'),
// as std::invalid_argument starting with `where`, without writing anything.
void CheckPairsFileNames(const std::vector<ImagePair>& pairs, const std::string& where);

// hloc's key of a pair: each name with '/' replaced by '-', joined by '/', so a pair is a
// group two levels deep ("a-b.jpg/c.jpg"). hloc looks up (name0, name1) and then
// (name1, name0).
std::string NamesToPair(const std::string& name0, const std::string& name1);

// Throws std::runtime_error (starting with `where`) when two different pairs have the same
// hloc key ('/' as '-': (a/b.jpg, c.jpg) and (a-b.jpg, c.jpg)): they would share a group of
// matches.h5, and one image would get the other's matches. A pair repeated is not a clash.
void CheckPairKeysDistinct(const std::vector<ImagePair>& pairs, const std::string& where);

}  // namespace dedode::interop
