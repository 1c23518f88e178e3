// Crash-safe, resumable writing of an HDF5 output made of many independent groups (one per
// image in features.h5, one per pair in matches.h5).
//
// Work is committed in part files: groups are written into a temporary file
// "OUTPUT.parts/part-NNNNNN.h5.tmp-PID", which Commit() syncs and renames to
// "part-NNNNNN.h5" (util::CommitFile). Finish() joins OUTPUT (when it exists) and the parts
// into a temporary file (a copy of OUTPUT with the parts' groups added: AppendToCopyOf),
// renames it over OUTPUT and removes the parts. So a kill at any
// moment leaves OUTPUT as it was and every committed part intact; the next run with the
// same OUTPUT counts the groups of both as done and redoes only the uncommitted work.
// A lock on OUTPUT (util::FileLock) keeps two processes from writing it at once.
#pragma once

#include <memory>
#include <cstdint>
#include <unordered_set>
#include <string>
#include <vector>

#include "dedode/io/h5_file.h"
#include "dedode/util/atomic_file.h"

namespace dedode::interop {

class PartedH5Writer {
 public:
  // Locks `output` and reads the names already done (leaf groups of OUTPUT and of the
  // committed parts; a part that does not open is reported and removed). Removes the
  // temporaries of a killed run (parts being filled, OUTPUT.tmp-PID of a final merge).
  // Throws when OUTPUT exists but is not a readable HDF5 file.
  explicit PartedH5Writer(const std::string& output);
  ~PartedH5Writer();

  const std::string& output() const { return output_; }
  // Whether `name` is a leaf group of OUTPUT or of a committed part, or was written since.
  bool IsDone(const std::string& name) const;
  // How many names are done.
  size_t done_count() const { return done_.size(); }
  // Parts left by an interrupted run that were found, and how many were unreadable.
  int resumed_parts() const { return resumed_parts_; }
  int dropped_parts() const { return dropped_parts_; }

  // The part file being filled (created on first use).
  io::H5File& Current();
  // Records that group `name` has been written to Current().
  void MarkWritten(const std::string& name);
  // Groups written to Current() since the last commit.
  int pending() const { return pending_; }
  // Makes the pending groups durable (closes and renames the current part); no-op if none.
  void Commit();
  // Commit(), then joins OUTPUT and every part into OUTPUT and removes the parts folder;
  // with nothing written and no OUTPUT yet, OUTPUT is created empty (no groups).
  void Finish();
  // The end of a run: Finish(), or for a run that was told to stop only Commit() (the parts
  // stay for the next run, which resumes them; the merge waits for the end).
  void End(bool stopped) { stopped ? Commit() : Finish(); }

 private:
  std::string output_, parts_dir_;
  util::FileLock lock_;
  // The done names as 128-bit digests (two different 64-bit hashes, FNV-1a and a
  // multiply-rotate one, both ours so that the digest is the same everywhere; a false "done"
  // needs both to collide, ~n^2 / 2^129 for n names that are not crafted to collide): ~32
  // bytes per name instead of ~150-200 for the names in a std::set, which match-pairs paid
  // per pair.
  struct Digest {
    uint64_t a = 0, b = 0;
    bool operator==(const Digest& o) const noexcept { return a == o.a && b == o.b; }
  };
  struct DigestHash {
    size_t operator()(const Digest& d) const noexcept { return static_cast<size_t>(d.b); }
  };
  static Digest DigestOf(const std::string& name);
  std::unordered_set<Digest, DigestHash> done_;
  std::vector<std::string> parts_;  // committed part files, in order
  std::unique_ptr<io::H5File> current_;
  std::string current_tmp_, current_final_;
  int next_part_ = 0, pending_ = 0, resumed_parts_ = 0, dropped_parts_ = 0;
};

// What to do with a group that is in more than one input of MergeH5Files / AppendToCopyOf.
enum class DuplicateGroups { kRefuse, kKeepFirst };

struct MergeReport {
  int64_t groups = 0;      // groups in the output
  int64_t duplicates = 0;  // groups found again in a later input (kept from the first)
};

// Copies every leaf group of `inputs` into a new `output` (written to a temporary file and
// renamed): the merge of shards written by `dedode extract --shard k/n` or of match files.
// `output` may be one of the inputs. Throws naming both files on a duplicate under kRefuse.
MergeReport MergeH5Files(const std::vector<std::string>& inputs, const std::string& output,
                         DuplicateGroups duplicates = DuplicateGroups::kRefuse);

// MergeH5Files({base, others...}, output, duplicates), but `output` starts as a byte copy
// of `base` (a reflink where the file system has them, else an in-kernel copy) and only
// the groups of `others` are copied into it: PartedH5Writer::Finish's merge, where `base`
// is the output of an earlier run (or the first part), and `dedode merge` when -o is its
// first input. So adding to a large file costs its new groups, not a copy of every old group.
// Unlike MergeH5Files, `base` is not repacked: whatever it holds besides its leaf groups
// (external links, named datatypes, groups without datasets) stays as it is, its groups are
// not held to CopyBudget, and `output` keeps `base`'s file mode plus the owner's read and
// write bits. The append runs in a forked child (libhdf5 writes into structures of the copy
// that the read-only probe of `base` never decoded); if the child crashes, the merge is
// done as MergeH5Files does, said on stderr. Throws naming the file: `base` missing, not
// HDF5 or refused by the probe; a failed copy or write (a full disk); a duplicate under
// kRefuse; a group of `others` whose name is a group of the output without datasets of its
// own. On any error `output` is unchanged and the temporary removed. `output` may be `base`.
MergeReport AppendToCopyOf(const std::string& base, const std::vector<std::string>& others, const std::string& output,
                           DuplicateGroups duplicates = DuplicateGroups::kRefuse);

}  // namespace dedode::interop
