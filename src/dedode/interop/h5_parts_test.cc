#include "dedode/interop/h5_parts.h"

#include <ATen/ATen.h>
#include <gtest/gtest.h>

#include <chrono>
#include <filesystem>

#include "dedode/test_paths.h"
#include "dedode/util/test_util.h"

namespace dedode::interop {
namespace {

namespace fs = std::filesystem;

void Put(PartedH5Writer& w, const std::string& name, float value) {
  w.Current().WriteDataset(name + "/v", at::full({3}, value));
  w.MarkWritten(name);
}

float Get(const std::string& path, const std::string& name) {
  return io::H5File(path, io::H5File::Mode::kRead).ReadDataset(name + "/v", at::kFloat, 1, 3)[0].item<float>();
}

TEST(PartedH5Writer, UncommittedWorkIsLostCommittedPartsResume) {
  const std::string out = test::TempDir() + "/out.h5";
  {
    PartedH5Writer w(out);
    EXPECT_EQ(w.done_count(), 0u);
    Put(w, "a/1.jpg", 1);
    Put(w, "a/2.jpg", 2);
    w.Commit();
    Put(w, "b.jpg", 3);  // never committed: the "kill" below loses it
    test::ExpectError<std::runtime_error>(
        [] { PartedH5Writer second(test::TempDir() + "/unused.h5"), again(second.output()); },
        {"being written by another process"});
  }
  EXPECT_FALSE(fs::exists(out));  // nothing was finished: the output is untouched
  {
    PartedH5Writer w(out);
    EXPECT_EQ(w.resumed_parts(), 1);
    EXPECT_EQ(w.done_count(), 2u);
    EXPECT_TRUE(w.IsDone("a/1.jpg") && w.IsDone("a/2.jpg"));
    EXPECT_FALSE(w.IsDone("b.jpg") || w.IsDone("a") || w.IsDone("a/1.jpg/"));
    Put(w, "b.jpg", 3);
    w.Finish();
  }
  EXPECT_FALSE(fs::exists(out + ".parts"));
  EXPECT_EQ(io::H5File(out, io::H5File::Mode::kRead).LeafGroups(),
            (std::vector<std::string>{"a/1.jpg", "a/2.jpg", "b.jpg"}));
  {
    // A later run adds to the finished file; the old groups are kept as they were.
    PartedH5Writer w(out);
    EXPECT_EQ(w.done_count(), 3u);
    EXPECT_TRUE(w.IsDone("b.jpg"));
    Put(w, "c.jpg", 4);
    w.Finish();
  }
  EXPECT_EQ(Get(out, "a/2.jpg"), 2);
  EXPECT_EQ(Get(out, "c.jpg"), 4);
}

// A run with nothing to write (an empty pair list) still leaves a valid OUTPUT, with no
// groups, for the next step to open; an existing OUTPUT is left as it is.
TEST(PartedH5Writer, NothingWrittenGivesAnEmptyOutput) {
  const std::string out = test::TempDir() + "/empty.h5";
  PartedH5Writer(out).Finish();
  ASSERT_TRUE(fs::exists(out));
  EXPECT_TRUE(io::H5File(out, io::H5File::Mode::kRead).LeafGroups().empty());
  EXPECT_FALSE(fs::exists(out + ".parts"));
  {
    PartedH5Writer w(out);
    Put(w, "a.jpg", 1);
    w.Finish();
  }
  const auto before = fs::last_write_time(out);
  PartedH5Writer(out).Finish();
  EXPECT_EQ(fs::last_write_time(out), before);
  EXPECT_EQ(Get(out, "a.jpg"), 1);
}

TEST(PartedH5Writer, UnreadablePartIsDroppedAndTemporariesRemoved) {
  const std::string out = test::TempDir() + "/out.h5";
  fs::create_directories(out + ".parts");
  test::WriteBytes(out + ".parts/part-000000.h5", "not hdf5");
  test::WriteBytes(out + ".parts/part-000001.h5.tmp-99", "half");
  test::WriteBytes(out + ".tmp-12345", "a final merge killed part-way");
  test::WriteBytes(out + ".tmp-notes", "not ours");
  PartedH5Writer w(out);
  EXPECT_EQ(w.dropped_parts(), 1);
  EXPECT_FALSE(fs::exists(out + ".parts/part-000001.h5.tmp-99"));
  EXPECT_FALSE(fs::exists(out + ".tmp-12345"));
  EXPECT_TRUE(fs::exists(out + ".tmp-notes"));
  EXPECT_EQ(w.done_count(), 0u);
}

TEST(PartedH5Writer, CorruptOutputIsRefusedNotOverwritten) {
  const std::string out = test::TempDir() + "/out.h5";
  test::WriteBytes(out, "garbage");
  test::ExpectError<std::runtime_error>([&] { PartedH5Writer w(out); }, {"not an HDF5 file"});
  EXPECT_EQ(test::ReadBytes(out), "garbage");
}

TEST(MergeH5Files, ShardsJoinDuplicatesRefusedOrKept) {
  const std::string dir = test::TempDir();
  for (int s = 0; s < 2; ++s) {
    io::H5File f(dir + "/s" + std::to_string(s) + ".h5", io::H5File::Mode::kCreate);
    f.WriteDataset("d/img" + std::to_string(s) + "/v", at::full({3}, float(s)));
    f.WriteDataset("shared/v", at::full({3}, float(10 + s)));
    f.Close();
  }
  test::ExpectError<std::runtime_error>(
      [&] {
        MergeH5Files({dir + "/s0.h5", dir + "/s1.h5"}, dir + "/m.h5");
      },
      {"'shared' is in both"});
  EXPECT_FALSE(fs::exists(dir + "/m.h5"));
  const MergeReport r = MergeH5Files({dir + "/s0.h5", dir + "/s1.h5"}, dir + "/m.h5", DuplicateGroups::kKeepFirst);
  EXPECT_EQ(r.groups, 3);
  EXPECT_EQ(r.duplicates, 1);
  EXPECT_EQ(Get(dir + "/m.h5", "shared"), 10);
  EXPECT_EQ(Get(dir + "/m.h5", "d/img1"), 1);
  // A leaf group nested below another one comes along with it, once.
  {
    io::H5File f(dir + "/n.h5", io::H5File::Mode::kCreate);
    f.WriteDataset("a/v", at::zeros({3}));
    f.WriteDataset("a-b/v", at::zeros({3}));
    f.WriteDataset("a/b/v", at::ones({3}));
    f.Close();
  }
  EXPECT_EQ(MergeH5Files({dir + "/n.h5"}, dir + "/n.h5").groups, 2);  // output may be an input
  EXPECT_EQ(Get(dir + "/n.h5", "a/b"), 1);
}

// The final merge of a resumed run starts from a byte copy of the old output, so the old
// groups are not copied again: with nothing to add the output is the old file byte for
// byte; added groups come after, a group repeated keeps the old copy, nested leaf groups
// count once, and the file mode stays (plus the owner's write bit).
TEST(AppendToCopyOf, StartsFromTheOldFileAndAddsTheOthersGroups) {
  const std::string dir = test::TempDir(), base = dir + "/base.h5", part = dir + "/part.h5";
  {
    io::H5File f(base, io::H5File::Mode::kCreate);
    f.WriteDataset("a/1.jpg/v", at::full({3}, 1.f));
    f.WriteDataset("b/v", at::full({3}, 2.f));
    f.WriteDataset("b/n/v", at::full({3}, 5.f));
    f.WriteAttribute("a/1.jpg", "note", 7);
    f.Close();
    io::H5File p(part, io::H5File::Mode::kCreate);
    p.WriteDataset("b/v", at::full({3}, 9.f));  // already in base: base's copy wins
    p.WriteDataset("c/v", at::full({3}, 3.f));
    p.Close();
  }
  const MergeReport same = AppendToCopyOf(base, {}, dir + "/same.h5");
  EXPECT_EQ(same.groups, 2);  // a/1.jpg and b (b/n came along with b)
  EXPECT_EQ(test::ReadBytes(dir + "/same.h5"), test::ReadBytes(base));

  const std::string before = test::ReadBytes(base);
  test::ExpectError<std::runtime_error>([&] { AppendToCopyOf(base, {part}, base); }, {"'b' is in both"});
  EXPECT_EQ(test::ReadBytes(base), before);  // refused: the old file stays as it was
  EXPECT_FALSE(fs::exists(util::TemporaryPathFor(base)));
  {
    // A group of that name without datasets of its own ('a' is a parent in base): refused
    // in either mode, naming the input.
    io::H5File q(dir + "/parent.h5", io::H5File::Mode::kCreate);
    q.WriteDataset("a/v", at::full({3}, 4.f));
    q.Close();
  }
  const std::string which = "'a' of " + dir + "/parent.h5";
  test::ExpectError<std::runtime_error>(
      [&] { AppendToCopyOf(base, {dir + "/parent.h5"}, base, DuplicateGroups::kKeepFirst); },
      {which.c_str(), "holds no datasets"});
  EXPECT_EQ(test::ReadBytes(base), before);
  fs::permissions(base, fs::perms::owner_read | fs::perms::group_read, fs::perm_options::replace);
  const MergeReport r = AppendToCopyOf(base, {part}, base, DuplicateGroups::kKeepFirst);
  EXPECT_EQ(r.groups, 3);
  EXPECT_EQ(r.duplicates, 1);
  EXPECT_EQ(io::H5File(base, io::H5File::Mode::kRead).LeafGroups(),
            (std::vector<std::string>{"a/1.jpg", "b", "b/n", "c"}));
  EXPECT_EQ(Get(base, "b"), 2);
  EXPECT_EQ(Get(base, "b/n"), 5);
  EXPECT_EQ(Get(base, "c"), 3);
  EXPECT_EQ(fs::status(base).permissions(), fs::perms::owner_read | fs::perms::owner_write | fs::perms::group_read);
  EXPECT_FALSE(fs::exists(util::TemporaryPathFor(base)));
  test::ExpectError<std::runtime_error>([&] { AppendToCopyOf(dir + "/missing.h5", {part}, dir + "/x.h5"); },
                                        {"missing.h5"});
  EXPECT_FALSE(fs::exists(dir + "/x.h5"));
  EXPECT_FALSE(fs::exists(util::TemporaryPathFor(dir + "/x.h5")));
}

// If the child that appends crashes (here on purpose), the merge is done again into a new
// file, said on stderr, with the same groups.
TEST(AppendToCopyOf, AChildCrashFallsBackToACopyOfEveryGroup) {
  const std::string dir = test::TempDir(), base = dir + "/base.h5", part = dir + "/part.h5";
  for (const std::string& f : {base, part}) {
    io::H5File h(f, io::H5File::Mode::kCreate);
    h.WriteDataset((f == base ? "x" : "y") + std::string("/v"), at::full({3}, f == base ? 1.f : 2.f));
    h.Close();
  }
  setenv("DEDODE_TEST_APPEND_CRASH", "1", 1);
  testing::internal::CaptureStderr();
  const MergeReport r = AppendToCopyOf(base, {part}, base);
  const std::string err = testing::internal::GetCapturedStderr();
  unsetenv("DEDODE_TEST_APPEND_CRASH");
  EXPECT_NE(err.find("libhdf5 crashed: signal 11"), std::string::npos) << err;
  EXPECT_NE(err.find("copying every group into a new file instead"), std::string::npos) << err;
  EXPECT_EQ(r.groups, 2);
  EXPECT_EQ(Get(base, "x"), 1);
  EXPECT_EQ(Get(base, "y"), 2);
  EXPECT_FALSE(fs::exists(util::TemporaryPathFor(base)));
}

// An h5py file (default "earliest" format bounds, old-style groups) extended with groups
// added below one of its existing groups reads back in h5py, old and new data intact.
TEST(AppendToCopyOf, ExtendsAnH5pyFile) {
  DEDODE_REQUIRE_PYTHON("h5py");
  const std::string dir = test::TempDir(), base = dir + "/hloc.h5", part = dir + "/part.h5";
  test::WriteBytes(dir + "/make.py", R"PY(
import sys, h5py, numpy as np
with h5py.File(sys.argv[1], "w") as f:
    for i in range(12):  # more than 8 links: a dense group once the 1.8 format takes over
        g = f.create_group("scene/%02d.jpg" % i)
        g["keypoints"] = np.full((5, 2), i, np.float32)
        g["descriptors"] = np.full((4, 5), i, np.float16)
)PY");
  test::WriteBytes(dir + "/check.py", R"PY(
import sys, h5py, numpy as np
with h5py.File(sys.argv[1], "r") as f:
    names = sorted(f["scene"].keys())
    assert names == ["%02d.jpg" % i for i in range(12)] + ["new%d.jpg" % i for i in range(3)], names
    for i in range(12):
        assert (f["scene/%02d.jpg/keypoints" % i][()] == i).all()
    for i in range(3):
        assert (f["scene/new%d.jpg/v" % i][()] == 100 + i).all()
print("ok")
)PY");
  std::string out;
  ASSERT_EQ(test::RunCommand("/usr/bin/python3 " + dir + "/make.py " + base, &out), 0) << out;
  {
    io::H5File p(part, io::H5File::Mode::kCreate);
    for (int i = 0; i < 3; ++i) p.WriteDataset("scene/new" + std::to_string(i) + ".jpg/v", at::full({2}, 100.f + i));
    p.Close();
  }
  const MergeReport r = AppendToCopyOf(base, {part}, base);
  EXPECT_EQ(r.groups, 15);
  ASSERT_EQ(test::RunCommand("/usr/bin/python3 " + dir + "/check.py " + base, &out), 0) << out;
  EXPECT_NE(out.find("ok"), std::string::npos) << out;
}

// The merge copies groups itself (not H5Ocopy, which crashes on a failed write): whatever
// h5py writes comes through: nested groups, chunked + gzip datasets, scalars, empty and
// null-space datasets, fixed and variable-length string attributes, soft links, objects
// under two hard links (copied once, linked again; 40 doubly linked levels take 41 copies,
// not 2^40); checked by h5py.
TEST(MergeH5Files, CopiesWhatH5pyWritesExactly) {
  DEDODE_REQUIRE_PYTHON("h5py");
  const std::string dir = test::TempDir();
  test::WriteBytes(dir + "/make.py", R"PY(
import sys, h5py, numpy as np
mode, path = sys.argv[1], sys.argv[2]
def fill(f):
    g = f.create_group("scene/a.jpg")
    g.attrs["note"] = "variable length"
    g.attrs["fixed"] = np.bytes_("fixed")
    g.attrs["vec"] = np.arange(3, dtype=np.int16)
    d = g.create_dataset("descriptors", data=np.arange(6000, dtype=np.float32).reshape(60, 100),
                         chunks=(7, 100), compression="gzip")
    d.attrs["uncertainty"] = 0.5
    g.create_dataset("scalar", data=np.float64(2.5))
    g.create_dataset("empty", shape=(0, 3), dtype=np.int64)
    g.create_dataset("half", data=np.linspace(0, 1, 11).astype(np.float16))
    g.create_dataset("names", data=["x", "yy", "zzz"], dtype=h5py.string_dtype())
    g["alias"] = h5py.SoftLink("/scene/a.jpg/scalar")
    g["again"] = d  # a second hard link to the same dataset
    g.create_dataset("null", data=h5py.Empty("f"))
    f.create_group("b.jpg").create_dataset("keypoints", data=np.ones((4, 2), np.float32))
    # 40 levels of groups, each linked twice from the one above: 2^40 paths, 41 objects.
    top = f.create_group("bomb.jpg")
    top.create_dataset("v", data=np.ones(2, np.int32))
    level = top
    for i in range(40):
        nxt = f.create_group("levels/%d" % i)
        level["a"] = nxt
        level["b"] = nxt
        level = nxt
    level.create_dataset("bottom", data=np.zeros(3, np.float32))
if mode == "make":
    with h5py.File(path, "w") as f: fill(f)
else:
    ref = path + ".ref.h5"  # next to the checked file, in the test's own directory
    with h5py.File(ref, "w") as f: fill(f)
    a, b = h5py.File(ref, "r"), h5py.File(path, "r")
    def same(x, y, name):
        assert set(x.attrs) == set(y.attrs), name
        for k in x.attrs:
            assert np.array_equal(np.asarray(x.attrs[k]), np.asarray(y.attrs[k])), (name, k)
            assert np.asarray(x.attrs[k]).dtype == np.asarray(y.attrs[k]).dtype, (name, k)
        if isinstance(x, h5py.Dataset) and x.shape is None:
            assert y.shape is None and x.dtype == y.dtype, name
        elif isinstance(x, h5py.Dataset):
            assert x.dtype == y.dtype and x.shape == y.shape and x.chunks == y.chunks, name
            assert x.compression == y.compression, name
            assert np.array_equal(x[()], y[()]), name
        else:
            assert set(x) == set(y), name
            for k in x: same(x[k], y[k], name + "/" + k)
    same(a["scene"], b["scene"], "scene")
    same(a["b.jpg"], b["b.jpg"], "b.jpg")
    assert b["scene/a.jpg/again"].id == b["scene/a.jpg/descriptors"].id  # linked, not copied twice
    g = b["bomb.jpg"]
    for i in range(40):
        assert g["a"].id == g["b"].id
        g = g["a"]
    assert np.array_equal(g["bottom"][()], np.zeros(3, np.float32))
    assert b.get("scene/a.jpg/alias", getlink=True).path == "/scene/a.jpg/scalar"
    print("same")
)PY");
  std::string out;
  ASSERT_EQ(test::RunCommand("/usr/bin/python3 " + dir + "/make.py make " + dir + "/in.h5", &out), 0) << out;
  const auto t0 = std::chrono::steady_clock::now();
  const MergeReport r = MergeH5Files({dir + "/in.h5"}, dir + "/out.h5", DuplicateGroups::kKeepFirst);
  EXPECT_LT(std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count(), 10);
  EXPECT_GE(r.groups, 3);
  ASSERT_EQ(test::RunCommand("/usr/bin/python3 " + dir + "/make.py check " + dir + "/out.h5", &out), 0) << out;
  EXPECT_NE(out.find("same"), std::string::npos) << out;
}

}  // namespace
}  // namespace dedode::interop
