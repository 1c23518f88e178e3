// Hostile inputs: crafted pickles, zips, .npy files, scene files and images.
// Every case runs in a forked child (test::RunIsolated) and must end in an error that
// names the problem, without crashing, executing anything, or growing the child's peak
// resident memory by 200 MiB or more; none may take longer than a few seconds.
#include <gtest/gtest.h>
#include <opencv2/imgcodecs.hpp>

#include <cstring>
#include <filesystem>
#include <functional>
#include <fstream>
#include <vector>

#include "dedode/eval/pose_pairs.h"
#include "dedode/feature/steerer.h"
#include "dedode/interop/features_h5.h"
#include "dedode/interop/matches_h5.h"
#include "dedode/interop/pairs.h"
#include "dedode/io/depth_h5.h"
#include "dedode/io/checkpoint.h"
#include "dedode/io/image.h"
#include "dedode/io/npy.h"
#include "dedode/io/numpy_pickle.h"
#include "dedode/io/pickle.h"
#include "dedode/io/zip_archive.h"
#include "dedode/io/colmap_model.h"
#include "dedode/io/prior_detections.h"
#include "dedode/util/test_util.h"

namespace dedode::io {
namespace {

using namespace std::string_literals;

constexpr double kMaxGrowthMiB = 200;

using test::BinUnicode;
using test::U32;

// A torch.save-style archive holding `pkl` as data.pkl (+ extra records), no version record.
void WriteArchive(const std::string& path, const std::string& pkl,
                  const std::vector<std::pair<std::string, std::string>>& records = {}) {
  test::WriteTorchArchive(path, pkl, records, /*with_version=*/false);
}

void WriteFile(const std::string& path, const std::string& bytes) { test::WriteBytes(path, bytes); }

// Runs `f` isolated; expects an error containing every `needles` entry.
void ExpectRefused(const std::string& what, const std::function<void()>& f, const std::vector<std::string>& needles) {
  SCOPED_TRACE(what);
  const test::IsolatedRun r = test::RunIsolated(f);
  EXPECT_EQ(r.signal, 0) << "crashed with signal " << r.signal;
  EXPECT_TRUE(r.threw) << "accepted";
  for (const auto& n : needles) EXPECT_NE(r.message.find(n), std::string::npos) << "message: " << r.message;
  EXPECT_LT(r.rss_growth_mib, kMaxGrowthMiB);
  EXPECT_LT(r.seconds, 20.0);
  std::cout << "[hostile] " << what << ": " << r.rss_growth_mib << " MiB, " << r.seconds
            << " s: " << r.message.substr(0, 120) << "\n";
}

void UnpickleNumpy(const std::string& bytes) { Unpickle(bytes, NumpyHooks(), "crafted.pkl"); }

TEST(HostileInputs, MeasurementDetectsAnAllocation) {
  // The control: a case that does allocate 300 MB must be seen as such (else the bound
  // checks below could not fail).
  const test::IsolatedRun r = test::RunIsolated([] {
    std::vector<char> big(300u << 20, 1);
    volatile char sink = big[12345];
    (void)sink;
    throw std::runtime_error("done");
  });
  EXPECT_TRUE(r.threw);
  EXPECT_GT(r.rss_growth_mib, 250);
  const test::IsolatedRun crash = test::RunIsolated([] { std::abort(); });
  EXPECT_NE(crash.signal, 0);
}

TEST(HostileInputs, Pickles) {
  const std::string dir = test::TempDir();
  const std::string marker = dir + "/marker";
  ExpectRefused("GLOBAL os.system + REDUCE",
                [&] {
                  UnpickleNumpy(
                      "\x80\x02"
                      "cos\nsystem\n" +
                      BinUnicode("touch " + marker) + "\x85R.");
                },
                {"os.system"});
  EXPECT_FALSE(std::filesystem::exists(marker));
  ExpectRefused("checkpoint with os.system",
                [&] {
                  WriteArchive(dir + "/evil.pth",
                               "\x80\x02"
                               "cos\nsystem\n" +
                                   BinUnicode("touch " + marker) + "\x85R.");
                  LoadStateDict(dir + "/evil.pth");
                },
                {"os.system", "evil.pth"});
  EXPECT_FALSE(std::filesystem::exists(marker));
  ExpectRefused("builtins.eval via STACK_GLOBAL",
                [] {
                  UnpickleNumpy(
                      "\x80\x04\x8c\x08"
                      "builtins\x8c\x04"
                      "eval\x93" +
                      BinUnicode("1+1") + "\x85R."s);
                },
                {"builtins.eval"});
  ExpectRefused("builtins.exec",
                [] {
                  UnpickleNumpy(
                      "\x80\x02"
                      "cbuiltins\nexec\n" +
                      BinUnicode("import os") + "\x85R.");
                },
                {"builtins.exec"});
  ExpectRefused("subprocess.Popen via NEWOBJ",
                [] {
                  UnpickleNumpy(
                      "\x80\x02"
                      "csubprocess\nPopen\n" +
                      BinUnicode("ls") + "\x85\x81.");
                },
                {"subprocess.Popen"});
  ExpectRefused("nesting bomb (1e6 empty lists appended into each other)",
                [] {
                  std::string p = "\x80\x02";
                  for (int i = 0; i < 1000000; ++i) p += "]";
                  for (int i = 0; i < 999999; ++i) p += "a";
                  UnpickleNumpy(p + ".");
                },
                {"crafted.pkl"});
  ExpectRefused("depth bomb (1000 nested lists)",
                [] { UnpickleNumpy("\x80\x02" + std::string(1000, ']') + std::string(999, 'a') + "."); },
                {"nesting deeper than 256"});
  ExpectRefused("mark bomb", [] { UnpickleNumpy("\x80\x02" + std::string(3000000, '(') + "."); }, {"stack"});
  ExpectRefused("memo abuse (5e6 MEMOIZE)",
                [] {
                  std::string p = "\x80\x04]";
                  p += std::string(5000000, '\x94');
                  UnpickleNumpy(p + ".");
                },
                {"memo entries"});
  ExpectRefused("huge BINUNICODE length", [] { UnpickleNumpy("\x80\x02X\xf0\xff\xff\xff"s + "abc."); }, {"bytes"});
  ExpectRefused("huge BINBYTES8 length",
                [] {
                  UnpickleNumpy(
                      "\x80\x04\x8e\xff\xff\xff\xff\xff\xff\xff\x7f"
                      "abc."s);
                },
                {"bytes"});
  ExpectRefused("memo GET of a missing index", [] { UnpickleNumpy("\x80\x02j\xff\xff\xff\x7f."s); }, {"memo"});
  ExpectRefused("self-referencing list (cycle)", [] { UnpickleNumpy("\x80\x02]q\x00h\x00\x61."s); }, {"cycle"});
  // A dict of 200k distinct keys (SETITEMS batches of 1000, as pickle writes them) is
  // within the limits and must stay fast (a linear key scan would take minutes).
  const test::IsolatedRun big = test::RunIsolated([] {
    std::string p = "\x80\x02}";
    for (int i = 0; i < 200000; ++i) {
      if (i % 1000 == 0) p += "(";
      p += "J" + U32(uint32_t(i)) + "N";
      if (i % 1000 == 999) p += "u";
    }
    UnpickleNumpy(p + ".");
  });
  EXPECT_FALSE(big.threw) << big.message;
  EXPECT_LT(big.seconds, 20.0);
  std::cout << "[hostile] dict of 200k keys: " << big.seconds << " s, " << big.rss_growth_mib << " MiB\n";
  ExpectRefused("numpy _reconstruct of a non-ndarray",
                [] {
                  UnpickleNumpy(
                      "\x80\x02"
                      "cnumpy.core.multiarray\n_reconstruct\n"
                      "cos\nsystem\n"
                      "K\x00\x85"s +
                      BinUnicode("b") + "\x87R."s);
                },
                {"crafted.pkl", "numpy.ndarray"});
}

TEST(HostileInputsShared, Zips) {
  DEDODE_REQUIRE_SHARED("fixtures/reference");
  const std::string dir = test::TempDir();
  const std::string good = test::ReadBytes(test::Reference("descriptor_B_random.pth"));
  ExpectRefused("truncated checkpoint",
                [&] {
                  WriteFile(dir + "/half.pth", good.substr(0, good.size() / 2));
                  LoadStateDict(dir + "/half.pth");
                },
                {"half.pth"});
  ExpectRefused("not a zip",
                [&] {
                  WriteFile(dir + "/text.pth", "hello, I am not a checkpoint\n");
                  LoadStateDict(dir + "/text.pth");
                },
                {"text.pth"});
  ExpectRefused("empty file",
                [&] {
                  WriteFile(dir + "/empty.pth", "");
                  LoadStateDict(dir + "/empty.pth");
                },
                {"empty.pth"});
  // Central directory claims a 2 GB entry in a tiny file.
  ExpectRefused("zip with a lying entry size",
                [&] {
                  {
                    ZipWriter w(dir + "/lying.zip");
                    w.Add("archive/data.pkl", std::string("\x80\x02}."));
                    w.Finish();
                  }
                  std::string z = test::ReadBytes(dir + "/lying.zip");
                  const size_t cd = z.find("PK\x01\x02");
                  ASSERT_NE(cd, std::string::npos);
                  std::memcpy(&z[cd + 20], U32(0x7fffffff).data(), 4);
                  std::memcpy(&z[cd + 24], U32(0x7fffffff).data(), 4);
                  WriteFile(dir + "/lying.zip", z);
                  LoadStateDict(dir + "/lying.zip");
                },
                {"lying.zip"});
  const std::string rebuild = "ctorch._utils\n_rebuild_tensor_v2\n";
  auto tensor_pkl = [&](uint32_t numel, uint32_t size) {
    return std::string("\x80\x02}(") + BinUnicode("w") + rebuild + "((" + BinUnicode("storage") +
           "ctorch\nFloatStorage\n" + BinUnicode("0") + BinUnicode("cpu") + "J" + U32(numel) + "tQK\x00J"s + U32(size) +
           "\x85K\x01\x85\x89}tRu.";
  };
  ExpectRefused("storage declaring 1e9 floats over 16 bytes",
                [&] {
                  WriteArchive(dir + "/short.pth", tensor_pkl(1000000000u, 4), {{"0", std::string(16, '\0')}});
                  LoadStateDict(dir + "/short.pth");
                },
                {"declares 1000000000 elements"});
  ExpectRefused("view past its storage",
                [&] {
                  WriteArchive(dir + "/view.pth", tensor_pkl(4, 2000000000u), {{"0", std::string(16, '\0')}});
                  LoadStateDict(dir + "/view.pth");
                },
                {"past its storage"});
}

TEST(HostileInputs, NpyAndScenes) {
  const std::string dir = test::TempDir();
  auto npy = [](const std::string& header) {
    std::string h = header;
    while ((10 + h.size() + 1) % 64) h += ' ';
    h += '\n';
    return "\x93NUMPY\x01\x00"s + char(h.size() & 0xff) + char(h.size() >> 8) + h;
  };
  ExpectRefused(
      ".npy declaring 1e12 floats",
      [&] {
        ParseNpy(npy("{'descr': '<f4', 'fortran_order': False, 'shape': (1000000, 1000000), }") + std::string(64, '\0'),
                 "lie.npy");
      },
      {"lie.npy"});
  ExpectRefused(".npy with overflowing shape",
                [&] {
                  ParseNpy(
                      npy("{'descr': '<f8', 'fortran_order': False, 'shape': (4294967296, 4294967296, 4294967296), }"),
                      "ovf.npy");
                },
                {"ovf.npy"});
  ExpectRefused(".npy header length past the end", [&] { ParseNpy("\x93NUMPY\x01\x00\xff\xff{'descr'"s, "hdr.npy"); },
                {"hdr.npy"});
  ExpectRefused(".npy with unknown dtype",
                [&] {
                  ParseNpy(npy("{'descr': '<c16', 'fortran_order': False, 'shape': (1,), }") + std::string(16, '\0'),
                           "c16.npy");
                },
                {"c16.npy"});
  ExpectRefused("pairs file with junk numbers",
                [&] {
                  WriteFile(dir + "/pairs.txt", "a.jpg b.jpg 1 0 0 0 1 0 0 0 x\n");
                  eval::ReadPairsCalibrated(dir + "/pairs.txt");
                },
                {"pairs.txt"});
  ExpectRefused("scene info that is a list",
                [&] {
                  WriteFile(dir + "/scene.npz", "\x80\x02]."s);
                  eval::ReadLoftrSceneInfo(dir + "/scene.npz");
                },
                {"scene.npz"});
  ExpectRefused("detections file with a negative key",
                [&] {
                  WriteFile(dir + "/det.npy", npy("{'descr': '|O', 'fortran_order': False, 'shape': (), }") +
                                                  "\x80\x02}J\xff\xff\xff\xff]s."s);
                  io::LoadDetectionsNpy(dir + "/det.npy");
                },
                {"det.npy"});
  ExpectRefused("COLMAP binary with 2^62 cameras",
                [&] {
                  const std::string m = dir + "/model";
                  std::filesystem::create_directories(m);
                  std::string cams(8, '\0');
                  const uint64_t n = 1ULL << 62;
                  std::memcpy(&cams[0], &n, 8);
                  WriteFile(m + "/cameras.bin", cams);
                  WriteFile(m + "/images.bin", std::string(8, '\0'));
                  WriteFile(m + "/points3D.bin", std::string(8, '\0'));
                  io::ReadColmapModel(m);
                },
                {"cameras.bin"});
}

TEST(HostileInputs, Images) {
  const std::string dir = test::TempDir();
  auto png_header = [](uint32_t w, uint32_t h) {
    auto be = [](uint32_t v) { return std::string{char(v >> 24), char(v >> 16), char(v >> 8), char(v)}; };
    return "\x89PNG\r\n\x1a\n"s + be(13) + "IHDR" + be(w) + be(h) + "\x08\x02\x00\x00\x00" + std::string(4, '\0') +
           std::string(64, '\0');
  };
  ExpectRefused("PNG declaring 100000 x 100000",
                [&] {
                  WriteFile(dir + "/huge.png", png_header(100000, 100000));
                  ReadImageRgb(dir + "/huge.png");
                },
                {"huge.png", "100000x100000", "limit"});
  // Found by fuzz_image: sides near 2^32 made the pixel count overflow (UBSan).
  ExpectRefused("PNG declaring 3318072773 x 3318072773",
                [&] {
                  WriteFile(dir + "/ovf.png", png_header(3318072773u, 3318072773u));
                  ReadImageRgb(dir + "/ovf.png");
                },
                {"ovf.png", "3318072773x3318072773", "limit"});
  ExpectRefused("PNG declaring 15000 x 15000 in 100 bytes",
                [&] {
                  WriteFile(dir + "/lie.png", png_header(15000, 15000));
                  ReadImageRgb(dir + "/lie.png");
                },
                {"lie.png", "only"});
  ExpectRefused("JPEG SOF declaring 65535 x 65535",
                [&] {
                  const std::string j =
                      "\xff\xd8\xff\xc0\x00\x11\x08\xff\xff\xff\xff\x03\x01\x22\x00\x02\x11\x01\x03\x11\x01"s +
                      std::string(200, '\0');
                  WriteFile(dir + "/huge.jpg", j);
                  ReadImageRgb(dir + "/huge.jpg");
                },
                {"huge.jpg", "jpeg"});
  // Found by fuzz_image: bytes between two segments (libjpeg skips them and decodes on) made
  // the header check give up, and 1.5 KB decoded into a 12096 x 14895 image (540 MB).
  ExpectRefused("JPEG with extraneous bytes before a SOF declaring 12096 x 14895",
                [&] {
                  const std::string sof =  // 14895 rows, 12096 columns, 3 components
                      "\xff\xc0\x00\x11\x08\x3a\x2f\x2f\x40\x03\x01\x22\x00\x02\x11\x01\x03\x11\x01"s;
                  const std::string j = "\xff\xd8\xff\xe0\x00\x04" "ab"s + "xyz" + sof + std::string(1400, '\0');
                  WriteFile(dir + "/sync.jpg", j);
                  ReadImageRgb(dir + "/sync.jpg");
                },
                {"sync.jpg", "12096x14895", "only"});
  ExpectRefused("PNG with zero width",
                [&] {
                  WriteFile(dir + "/zero.png", png_header(0, 10));
                  ReadImageRgb(dir + "/zero.png");
                },
                {"zero.png", "corrupt"});
  ExpectRefused("1x1 image",
                [&] {
                  cv::imwrite(dir + "/one.png", cv::Mat(1, 1, CV_8UC3, cv::Scalar(1, 2, 3)));
                  ReadImageRgb(dir + "/one.png");
                },
                {"one.png", "1x1", "minimum"});
  ExpectRefused("BMP declaring -2^31 rows",
                [&] {
                  std::string b =
                      "BM" + std::string(12, '\0') + U32(40) + U32(100) + U32(0x80000000u) + std::string(32, '\0');
                  WriteFile(dir + "/neg.bmp", b);
                  ReadImageRgb(dir + "/neg.bmp");
                },
                {"neg.bmp"});
  ExpectRefused("text file named .jpg",
                [&] {
                  WriteFile(dir + "/text.jpg", "this is not an image\n");
                  ReadImageRgb(dir + "/text.jpg");
                },
                {"text.jpg", "not a decodable image"});
  ExpectRefused("missing file", [&] { ReadImageRgb(dir + "/nope.jpg"); }, {"nope.jpg", "not found"});
  ExpectRefused("empty file",
                [&] {
                  WriteFile(dir + "/empty.jpg", "");
                  ReadImageRgb(dir + "/empty.jpg");
                },
                {"empty.jpg", "empty"});
}

// Allocation amplification: a few bytes that make a reader allocate far more
// than the file holds.
TEST(HostileInputsShared, AmplificationIsRefused) {
  DEDODE_REQUIRE_SHARED("fixtures/reference");
  const std::string dir = test::TempDir();
  // 64 central-directory names over one 8 MiB record: reading each storage once would
  // cost 64 x 8 MiB.
  ExpectRefused("zip: 64 names over one record",
                [&] {
                  const uint32_t numel = 2u << 20;  // 8 MiB of floats
                  std::string pkl = "\x80\x02}(";
                  std::vector<std::pair<std::string, std::string>> records{{"0", std::string(numel * 4, '\1')}};
                  for (int k = 0; k < 64; ++k) {
                    pkl += BinUnicode("w" + std::to_string(k)) + "ctorch._utils\n_rebuild_tensor_v2\n((" +
                           BinUnicode("storage") + "ctorch\nFloatStorage\n" + BinUnicode(std::to_string(k)) +
                           BinUnicode("cpu") + "J" + U32(numel) + "tQK\x00J"s + U32(numel) + "\x85K\x01\x85\x89}tR";
                    if (k > 0) records.emplace_back(std::to_string(k), "x");
                  }
                  pkl += "u.";
                  WriteArchive(dir + "/shared.pth", pkl, records);
                  // Point every other entry's central record at entry 0's local header and size.
                  std::string z = test::ReadBytes(dir + "/shared.pth");
                  std::vector<size_t> cds;
                  for (size_t p = z.find("PK\x01\x02"); p != std::string::npos; p = z.find("PK\x01\x02", p + 4))
                    cds.push_back(p);
                  auto name_at = [&](size_t c) {
                    const size_t len = uint8_t(z[c + 28]) | size_t(uint8_t(z[c + 29])) << 8;
                    return z.substr(c + 46, len);
                  };
                  size_t first = 0;
                  for (size_t c : cds)
                    if (name_at(c) == "archive/data/0") first = c;
                  ASSERT_NE(first, 0u);
                  for (size_t c : cds)
                    if (c != first && name_at(c).rfind("archive/data/", 0) == 0) {
                      std::memcpy(&z[c + 16], &z[first + 16], 12);  // crc, sizes
                      std::memcpy(&z[c + 42], &z[first + 42], 4);   // local header offset
                    }
                  WriteFile(dir + "/shared.pth", z);
                  LoadStateDict(dir + "/shared.pth");
                },
                {"shared.pth", "share or overlap"});
  // A memoised 1 MiB string fed to STACK_GLOBAL 500 times, each "module.name" kept.
  ExpectRefused("pickle: STACK_GLOBAL of a memoised 1 MiB name",
                [&] {
                  std::string p = "\x80\x04]\x94" + BinUnicode(std::string(1 << 20, 'm')) +
                                  "\x94"
                                  "0";
                  p += "(";
                  for (int k = 0; k < 500; ++k) p += "h\x01h\x01\x93";
                  p += "e.";
                  UnpickleNumpy(p);
                },
                {"global name of 1048576 + 1048576 bytes"});
  // The same string as the key of 400 dicts: each dict's key index would copy it.
  ExpectRefused("pickle: a memoised 1 MiB string as the key of 400 dicts",
                [&] {
                  std::string p = "\x80\x04]\x94" + BinUnicode(std::string(1 << 20, 'k')) +
                                  "\x94"
                                  "0";
                  p += "(";
                  for (int k = 0; k < 400; ++k) p += "}h\x01Ns";
                  p += "e.";
                  UnpickleNumpy(p);
                },
                {"allocation-amplifying pickle"});
  // Storages recorded as big-endian are refused, never read as little-endian garbage.
  ExpectRefused("checkpoint with byteorder 'big'",
                [&] {
                  ZipArchive in(test::Reference("descriptor_B_random.pth"));
                  ZipWriter w(dir + "/big.pth");
                  for (const ZipEntry& e : in.entries())
                    if (e.name.find("/byteorder") == std::string::npos) w.Add(e.name, in.Read(e.name));
                  w.Add(in.entries()[0].name.substr(0, in.entries()[0].name.find('/')) + "/byteorder", "big");
                  w.Finish();
                  LoadStateDict(dir + "/big.pth");
                },
                {"big.pth", "big-endian"});
  // HDF5 datasets declared huge but never written (chunked, gzip): a few KB of file, written
  // by h5py.
  DEDODE_REQUIRE_PYTHON("h5py");
  const std::string h5 = dir + "/huge.h5";
  ASSERT_EQ(test::RunCommand("/usr/bin/python3 -c \"import h5py; f = h5py.File('" + h5 +
                             "', 'w'); f.create_dataset('depth', shape=(30000, 30000), dtype='f4', chunks=(500, 500), "
                             "compression='gzip'); f.create_dataset('img/keypoints', shape=(1 << 24, 2), dtype='f4', "
                             "chunks=(4096, 2), compression='gzip'); f.create_dataset('a.jpg/b.jpg/matches0', "
                             "shape=(1 << 28,), dtype='i4', chunks=(65536,), compression='gzip')\""),
            0);
  ASSERT_LT(std::filesystem::file_size(h5), 100000u);
  ExpectRefused("HDF5 depth map of 30000 x 30000 declared in a tiny file", [&] { ReadDepthH5(h5); },
                {"huge.h5", "allocation-amplifying"});
  ExpectRefused("features.h5 with 2^24 declared keypoints",
                [&] { interop::ReadFeatures(io::H5File(h5, io::H5File::Mode::kRead), "img"); },
                {"huge.h5", "allocation-amplifying"});
  ExpectRefused("matches.h5 with 2^28 declared matches",
                [&] { interop::ReadPairMatches(io::H5File(h5, io::H5File::Mode::kRead), "a.jpg", "b.jpg"); },
                {"huge.h5"});
}

// The readers added since: hloc pairs files and steerer files (round 3).
TEST(HostileInputs, PairsFilesAndSteerers) {
  const std::string dir = test::TempDir();
  WriteFile(dir + "/one.txt", "a.jpg b.jpg\nc.jpg\n");
  ExpectRefused("pairs file with one name on a line", [&] { interop::ReadPairsFile(dir + "/one.txt"); },
                {"one.txt:2", "expected two image names"});
  WriteFile(dir + "/binary.txt", std::string("\x7f" "ELF\x00\x01", 6) + std::string(1 << 20, '\xff'));
  ExpectRefused("binary file as a pairs file", [&] { interop::ReadPairsFile(dir + "/binary.txt"); }, {"binary.txt"});
  // 50 MB on one line without a separator: refused as it is read, memory within the file's size.
  {
    std::ofstream f(dir + "/long.txt", std::ios::binary);
    const std::string chunk(1 << 20, 'x');
    for (int i = 0; i < 50; ++i) f << chunk;
  }
  ExpectRefused("pairs file with a 50 MB line", [&] { interop::ReadPairsFile(dir + "/long.txt"); }, {"long.txt"});
  // A steerer file (torch.save of one tensor) whose storage declares 1e9 floats over 16 bytes.
  const std::string pkl = std::string("\x80\x02") + "ctorch._utils\n_rebuild_tensor_v2\n((" + BinUnicode("storage") +
                          "ctorch\nFloatStorage\n" + BinUnicode("0") + BinUnicode("cpu") + "J" + U32(1000000000u) +
                          "tQK\x00J"s + U32(4) + "\x85K\x01\x85\x89}tR.";
  WriteArchive(dir + "/steerer.pth", pkl, {{"0", std::string(16, '\0')}});
  ExpectRefused("steerer file declaring 1e9 floats over 16 bytes",
                [&] { feature::MakeSteerer(dir + "/steerer.pth", 256); }, {"steerer.pth"});
  WriteFile(dir + "/junk.pth", "not a zip");
  ExpectRefused("junk steerer file", [&] { feature::MakeSteerer(dir + "/junk.pth:4", 256); }, {"junk.pth"});
}

}  // namespace
}  // namespace dedode::io
