#include "dedode/io/checkpoint.h"

#include <ATen/ATen.h>
#include <gtest/gtest.h>

#include <filesystem>

#include "dedode/io/zip_archive.h"
#include "dedode/util/test_util.h"

namespace dedode::io {
namespace {

using namespace std::string_literals;

std::string ErrorOf(const std::string& path) {
  try {
    LoadStateDict(path);
  } catch (const std::runtime_error& e) {
    return e.what();
  }
  return "";
}

void WriteArchive(const std::string& path, const std::string& pkl,
                  const std::vector<std::pair<std::string, std::string>>& storages = {}) {
  test::WriteTorchArchive(path, pkl, storages);
}
using test::BinUnicode;

TEST(Checkpoint, LoadsOfficialStateDict) {
  const StateDict sd = LoadStateDict(test::Reference("detector_L_random.pth"));
  ASSERT_EQ(sd.size(), 416u);
  EXPECT_EQ(sd.entries.front().first, "encoder.layers.0.weight");
  EXPECT_EQ(sd.entries.front().second.sizes(), (std::vector<int64_t>{64, 3, 3, 3}));
  const at::Tensor* nbt = sd.Find("encoder.layers.1.num_batches_tracked");
  ASSERT_NE(nbt, nullptr);
  EXPECT_EQ(nbt->scalar_type(), at::kLong);
  EXPECT_EQ(nbt->dim(), 0);
  const at::Tensor* w = sd.Find("decoder.layers.1.out_conv.weight");
  ASSERT_NE(w, nullptr);
  EXPECT_EQ(w->sizes(), (std::vector<int64_t>{2, 64, 1, 1}));
  // Fixture weights are multiples of 2^-12: a cheap check that bytes landed right.
  const at::Tensor x = sd.entries.front().second * 4096;
  EXPECT_EQ((x - x.round()).abs().max().item<float>(), 0.0f);
  EXPECT_GT(x.abs().sum().item<float>(), 0.0f);
}

TEST(Checkpoint, NestedStateDictAndDtypes) {
  const std::string dir = test::TempDir();
  // {"epoch": 3, "model": OrderedDict(w=HalfStorage view (2,3) with stride (1,2), b=bool)}
  std::string half;
  for (int i = 0; i < 6; ++i) {
    const uint16_t h[] = {0x0000, 0x3C00, 0x4000, 0x4200, 0x4400, 0x4500};  // 0..5 in fp16
    half.push_back(char(h[i] & 0xFF));
    half.push_back(char(h[i] >> 8));
  }
  const std::string rebuild = "ctorch._utils\n_rebuild_tensor_v2\nq\x01";
  std::string p = "\x80\x02}q\x00("s + BinUnicode("epoch") + "K\x03" + BinUnicode("model") +
                  "ccollections\nOrderedDict\nq\x02)R(" + BinUnicode("w") + rebuild + "((" + BinUnicode("storage") +
                  "ctorch\nHalfStorage\n" + BinUnicode("0") + BinUnicode("cpu") +
                  "K\x06tQK\x00K\x02K\x03\x86K\x01K\x02\x86\x89h\x02)RtR"s + BinUnicode("b") + "h\x01((" +
                  BinUnicode("storage") + "ctorch\nBoolStorage\n" + BinUnicode("1") + BinUnicode("cpu") +
                  "K\x01tQK\x00))\x89h\x02)RtR"s + "uu.";
  WriteArchive(dir + "/nested.pth", p, {{"0", half}, {"1", std::string("\x01", 1)}});
  const StateDict sd = LoadStateDict(dir + "/nested.pth");
  ASSERT_EQ(sd.size(), 2u);
  const at::Tensor& w = *sd.Find("w");
  EXPECT_EQ(w.scalar_type(), at::kHalf);
  EXPECT_EQ(w.sizes(), (std::vector<int64_t>{2, 3}));
  // stride (1, 2): w[i][j] = storage[i + 2j]
  EXPECT_EQ(w.to(at::kFloat)[1][2].item<float>(), 5.0f);
  EXPECT_EQ(w.to(at::kFloat)[0][1].item<float>(), 2.0f);
  EXPECT_EQ(sd.Find("b")->scalar_type(), at::kBool);
  EXPECT_TRUE(sd.Find("b")->item<bool>());
}

TEST(Checkpoint, RefusesMaliciousPickle) {
  const std::string dir = test::TempDir();
  const std::string marker = dir + "/marker";
  WriteArchive(dir + "/evil.pth",
               "\x80\x02"
               "cos\nsystem\n" +
                   BinUnicode("touch " + marker) + "\x85R.");
  const std::string err = ErrorOf(dir + "/evil.pth");
  EXPECT_NE(err.find("os.system"), std::string::npos) << err;
  EXPECT_NE(err.find("evil.pth"), std::string::npos) << err;
  EXPECT_FALSE(std::filesystem::exists(marker));
  // An allow-listed name used with a forbidden storage type.
  WriteArchive(dir + "/st.pth", "\x80\x02(" + BinUnicode("storage") + "cos\nsystem\n" + BinUnicode("0") +
                                    BinUnicode("cpu") + "K\x01tQ.");
  EXPECT_NE(ErrorOf(dir + "/st.pth").find("refused storage type global os.system"), std::string::npos)
      << ErrorOf(dir + "/st.pth");
}

TEST(Checkpoint, RejectsLyingStorages) {
  const std::string dir = test::TempDir();
  const std::string rebuild = "ctorch._utils\n_rebuild_tensor_v2\n";
  auto tensor_pkl = [&](int numel, int size) {
    return std::string("\x80\x02}(") + BinUnicode("w") + rebuild + "((" + BinUnicode("storage") +
           "ctorch\nFloatStorage\n" + BinUnicode("0") + BinUnicode("cpu") + "K" + char(numel) + "tQK\x00K"s +
           char(size) + "\x85K\x01\x85\x89}tRu.";
  };
  // Declares 8 floats, archive holds 4 (16 bytes).
  WriteArchive(dir + "/short.pth", tensor_pkl(8, 8), {{"0", std::string(16, '\0')}});
  EXPECT_NE(ErrorOf(dir + "/short.pth").find("declares 8 elements"), std::string::npos) << ErrorOf(dir + "/short.pth");
  // Storage fine (4 floats) but the view wants 9 elements.
  WriteArchive(dir + "/view.pth", tensor_pkl(4, 9), {{"0", std::string(16, '\0')}});
  EXPECT_NE(ErrorOf(dir + "/view.pth").find("reaches past its storage"), std::string::npos)
      << ErrorOf(dir + "/view.pth");
  // Storage record missing from the archive.
  WriteArchive(dir + "/missing.pth", tensor_pkl(4, 4));
  EXPECT_NE(ErrorOf(dir + "/missing.pth").find("missing from the archive"), std::string::npos);
  // Not a state dict at all.
  WriteArchive(dir + "/list.pth", "\x80\x02].");
  EXPECT_NE(ErrorOf(dir + "/list.pth").find("expected a state_dict"), std::string::npos);
  // A zip without data.pkl.
  {
    ZipWriter w(dir + "/nopkl.pth");
    w.Add("x/y", std::string("z"));
  }
  EXPECT_NE(ErrorOf(dir + "/nopkl.pth").find("no data.pkl"), std::string::npos);
}

}  // namespace
}  // namespace dedode::io

namespace dedode::io {
namespace {

TEST(Checkpoint, SaveStateDictRoundTripAndPythonTorchLoad) {
  const std::string dir = test::TempDir();
  StateDict sd;
  sd.source = "mem";
  sd.entries.emplace_back("a.weight", at::arange(12, at::kFloat).reshape({3, 4}));
  sd.entries.emplace_back("a.bias", at::tensor({1.5, -2.0}, at::kDouble));
  sd.entries.emplace_back("bn.num_batches_tracked", at::tensor(int64_t(7)));
  sd.entries.emplace_back("h", at::ones({2, 2}, at::kHalf).t());  // non-contiguous input
  SaveStateDict(sd, dir + "/x.pth");
  const StateDict back = LoadStateDict(dir + "/x.pth");
  ASSERT_EQ(back.size(), 4u);
  EXPECT_TRUE(at::equal(*back.Find("a.weight"), sd.entries[0].second));
  EXPECT_EQ(back.Find("bn.num_batches_tracked")->item<int64_t>(), 7);
  EXPECT_EQ(back.Find("h")->scalar_type(), at::kHalf);
  // Python's torch.load (Debian python3-torch) reads it as an OrderedDict of tensors.
  const std::string py =
      "import torch, collections\n"
      "d = torch.load('" +
      dir +
      "/x.pth', map_location='cpu')\n"
      "assert isinstance(d, collections.OrderedDict), type(d)\n"
      "assert list(d) == ['a.weight', 'a.bias', 'bn.num_batches_tracked', 'h']\n"
      "assert d['a.weight'].shape == (3, 4) and d['a.weight'][2, 3].item() == 11\n"
      "assert d['a.bias'].dtype == torch.float64 and d['bn.num_batches_tracked'].item() == 7\n"
      "print('torch-ok')\n";
  test::WriteBytes(dir + "/check.py", py);
  std::string out;
  ASSERT_EQ(test::RunCommand("cd " + dir + " && /usr/bin/python3 check.py", &out), 0) << out;
  EXPECT_NE(out.find("torch-ok"), std::string::npos) << out;
  // The official-format fixture survives a load -> save -> load cycle bit for bit.
  const StateDict det = LoadStateDict(test::Reference("detector_L_random.pth"));
  SaveStateDict(det, dir + "/det.pth", "det");
  const StateDict det2 = LoadStateDict(dir + "/det.pth");
  ASSERT_EQ(det2.size(), det.size());
  for (size_t i = 0; i < det.size(); i += 17) {
    EXPECT_EQ(det2.entries[i].first, det.entries[i].first);
    EXPECT_TRUE(at::equal(det2.entries[i].second, det.entries[i].second));
  }
}

}  // namespace
}  // namespace dedode::io
