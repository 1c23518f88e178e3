#include "dedode/train/colmap_model.h"

#include <ATen/ATen.h>
#include <gtest/gtest.h>
#include <opencv2/calib3d.hpp>

#include <filesystem>
#include <random>
#include <stdexcept>

#include "dedode/io/npy.h"
#include "dedode/io/numpy_pickle.h"
#include "dedode/io/pickle_writer.h"
#include "dedode/train/prior_detections.h"
#include "dedode/util/test_util.h"

namespace dedode::train {
namespace {

namespace fs = std::filesystem;

// Runs f, which must throw std::exception whose message contains every needle.
template <typename F>
void ExpectError(F&& f, std::initializer_list<const char*> needles) {
  try {
    f();
    ADD_FAILURE() << "no exception; expected one mentioning '" << *needles.begin() << "'";
  } catch (const std::exception& e) {
    for (const char* n : needles) EXPECT_NE(std::string(e.what()).find(n), std::string::npos) << e.what();
  }
}

ColmapModel SampleModel() {
  ColmapModel m;
  m.cameras[1] = {1, "PINHOLE", 640, 480, {500.5, 501.25, 320.125, 239.875}};
  m.cameras[3] = {3, "SIMPLE_RADIAL", 1024, 768, {800.0, 512.0, 384.0, -0.0123456789012345}};
  ColmapImage a;
  a.id = 2;
  a.qvec = {0.5, 0.5, -0.5, 0.5};
  a.tvec = {0.1, -2.5, 3e-7};
  a.camera_id = 1;
  a.name = "a.jpg";
  a.points2D = {{10.5, 20.25, 1}, {11.0, 0.1, -1}, {600.75, 470.5, 4}};
  ColmapImage b;
  b.id = 9;
  b.qvec = RotationToQvec(QvecToRotation({0.9, 0.1, 0.2, 0.3}));
  b.tvec = {1.0 / 3, 2e10, -7};
  b.camera_id = 3;
  b.name = "sub/b.jpg";
  b.points2D = {{1.0 / 3, 2.0 / 3, 4}, {5, 6, 7}};
  ColmapImage c;  // no keypoints: an empty POINTS2D line
  c.id = 5;
  c.camera_id = 1;
  c.name = "x/c.jpg";
  m.images[a.id] = a;
  m.images[b.id] = b;
  m.images[c.id] = c;
  ColmapPoint3D p1{1, {1, 2, 3}, {255, 0, 17}, 0.5, {{2, 0}}};
  ColmapPoint3D p4{4, {-1e-3, 1e5, 0.1}, {1, 2, 3}, 1.25, {{2, 2}, {9, 0}}};
  ColmapPoint3D p7{7, {0.1, 0.2, 0.3}, {9, 8, 7}, 0.0, {{9, 1}}};
  for (const auto& p : {p1, p4, p7}) m.points3D[p.id] = p;
  return m;
}

void ExpectSameModel(const ColmapModel& a, const ColmapModel& b) {
  ASSERT_EQ(a.cameras.size(), b.cameras.size());
  ASSERT_EQ(a.images.size(), b.images.size());
  ASSERT_EQ(a.points3D.size(), b.points3D.size());
  for (const auto& [id, c] : a.cameras) {
    ASSERT_TRUE(b.cameras.count(id)) << "camera " << id;
    const ColmapCamera& d = b.cameras.at(id);
    EXPECT_EQ(d.id, c.id);
    EXPECT_EQ(d.model, c.model);
    EXPECT_EQ(d.width, c.width);
    EXPECT_EQ(d.height, c.height);
    EXPECT_EQ(d.params, c.params) << "camera " << id;
  }
  for (const auto& [id, im] : a.images) {
    ASSERT_TRUE(b.images.count(id)) << "image " << id;
    const ColmapImage& jm = b.images.at(id);
    EXPECT_EQ(jm.qvec, im.qvec);
    EXPECT_EQ(jm.tvec, im.tvec);
    EXPECT_EQ(jm.camera_id, im.camera_id);
    EXPECT_EQ(jm.name, im.name);
    ASSERT_EQ(jm.points2D.size(), im.points2D.size()) << "image " << id;
    for (size_t i = 0; i < im.points2D.size(); ++i) {
      EXPECT_EQ(jm.points2D[i].x, im.points2D[i].x);
      EXPECT_EQ(jm.points2D[i].y, im.points2D[i].y);
      EXPECT_EQ(jm.points2D[i].point3D_id, im.points2D[i].point3D_id);
    }
  }
  for (const auto& [id, p] : a.points3D) {
    ASSERT_TRUE(b.points3D.count(id)) << "point " << id;
    const ColmapPoint3D& q = b.points3D.at(id);
    EXPECT_EQ(q.xyz, p.xyz);
    EXPECT_EQ(q.rgb, p.rgb);
    EXPECT_EQ(q.error, p.error);
    ASSERT_EQ(q.track.size(), p.track.size());
    for (size_t i = 0; i < p.track.size(); ++i) {
      EXPECT_EQ(q.track[i].image_id, p.track[i].image_id);
      EXPECT_EQ(q.track[i].point2D_idx, p.track[i].point2D_idx);
    }
  }
}

std::vector<std::string> Lines(const std::string& text) {
  std::vector<std::string> out;
  size_t b = 0;
  while (b < text.size()) {
    size_t e = text.find('\n', b);
    if (e == std::string::npos) e = text.size();
    out.push_back(text.substr(b, e - b));
    b = e + 1;
  }
  return out;
}

TEST(ColmapModel, TextRoundTripIsLossless) {
  const std::string dir = test::TempDir() + "/sparse";
  const ColmapModel m = SampleModel();
  WriteColmapModelText(m, dir);
  ExpectSameModel(m, ReadColmapModel(dir));
  // COLMAP's layout: 3 header lines (4 for images.txt, which the official
  // prep_keypoints.py skips by count), then the records in id order.
  const auto cams = Lines(test::ReadBytes(dir + "/cameras.txt"));
  ASSERT_EQ(cams.size(), 5u);
  EXPECT_EQ(cams[2].rfind("# Number of cameras: 2", 0), 0u) << cams[2];
  EXPECT_EQ(cams[3], "1 PINHOLE 640 480 500.5 501.25 320.125 239.875");
  const auto ims = Lines(test::ReadBytes(dir + "/images.txt"));
  ASSERT_EQ(ims.size(), 4u + 2 * 3);
  for (int i = 0; i < 4; ++i) EXPECT_EQ(ims[size_t(i)][0], '#');
  EXPECT_EQ(ims[4], "2 0.5 0.5 -0.5 0.5 0.1 -2.5 3e-07 1 a.jpg");
  EXPECT_EQ(ims[5], "10.5 20.25 1 11 0.1 -1 600.75 470.5 4");
  EXPECT_EQ(ims[6].substr(0, 2), "5 ");  // image 5 before 9
  EXPECT_EQ(ims[7], "");                 // its empty POINTS2D line
  const auto pts = Lines(test::ReadBytes(dir + "/points3D.txt"));
  ASSERT_EQ(pts.size(), 6u);
  EXPECT_EQ(pts[3], "1 1 2 3 255 0 17 0.5 2 0");
}

TEST(ColmapModel, BinaryRoundTripIsLossless) {
  const std::string dir = test::TempDir();
  const ColmapModel m = SampleModel();
  WriteColmapModelBinary(m, dir);
  ExpectSameModel(m, ReadColmapModelBinary(dir));
  ExpectSameModel(m, ReadColmapModel(dir));
  // Layout: u64 count, then per camera u32 id, i32 model, u64 w, u64 h, f64 params.
  const std::string cams = test::ReadBytes(dir + "/cameras.bin");
  EXPECT_EQ(cams.size(), 8u + (24 + 4 * 8) + (24 + 4 * 8));
  EXPECT_EQ(cams[0], 2);
  EXPECT_EQ(cams[8 + 4], 1);  // PINHOLE's model id
  // -1 (no 3-D point) is COLMAP's invalid id, 2^64 - 1.
  const std::string ims = test::ReadBytes(dir + "/images.bin");
  const size_t first_point = 8 + 4 + 56 + 4 + std::string("a.jpg").size() + 1 + 8;
  EXPECT_EQ(ims.substr(first_point + 24 + 16, 8), std::string(8, '\xff'));
  // Binary wins when both formats are present (COLMAP's order).
  ColmapModel other = SampleModel();
  other.images.erase(5);
  WriteColmapModelText(other, dir);
  EXPECT_EQ(ReadColmapModel(dir).images.size(), 3u);
  EXPECT_EQ(ReadColmapModelText(dir).images.size(), 2u);
}

TEST(ColmapModel, ParsesCommentsBlankLinesCrLfTabsAndEmptyPointLines) {
  const std::string dir = test::TempDir();
  test::WriteBytes(dir + "/cameras.txt",
                   "# Camera list with one line of data per camera:\n#   CAMERA_ID, MODEL, WIDTH, HEIGHT, PARAMS[]\n"
                   "# Number of cameras: 1\n\n1 SIMPLE_PINHOLE 100\t80 90 50 40\r\n");
  test::WriteBytes(dir + "/images.txt",
                   "# comment\r\n#\n"
                   "1 1 0 0 0 0.5 -1 2 1 my image.jpg\r\n"
                   "\r\n"
                   "2 0.7071067811865476 0 0.7071067811865476 0 0 0 0 1 b.jpg\n"
                   "10.5 20.5 3  30 40 -1\n");
  test::WriteBytes(dir + "/points3D.txt", "# points\n3 1.5 2.5 -3.5 10 20 30 0.25 2 0\n");
  const ColmapModel m = ReadColmapModel(dir);
  ASSERT_EQ(m.cameras.size(), 1u);
  EXPECT_EQ(m.cameras.at(1).model, "SIMPLE_PINHOLE");
  EXPECT_EQ(m.cameras.at(1).height, 80);
  EXPECT_EQ(m.cameras.at(1).params, (std::vector<double>{90, 50, 40}));
  ASSERT_EQ(m.images.size(), 2u);
  EXPECT_EQ(m.images.at(1).name, "my image.jpg");
  EXPECT_TRUE(m.images.at(1).points2D.empty());
  EXPECT_EQ(m.images.at(1).tvec, cv::Vec3d(0.5, -1, 2));
  const ColmapImage& b = m.images.at(2);
  EXPECT_EQ(b.name, "b.jpg");
  ASSERT_EQ(b.points2D.size(), 2u);
  EXPECT_EQ(b.points2D[0].x, 10.5);
  EXPECT_EQ(b.points2D[0].point3D_id, 3);
  EXPECT_EQ(b.points2D[1].point3D_id, -1);
  ASSERT_EQ(m.points3D.size(), 1u);
  const ColmapPoint3D& p = m.points3D.at(3);
  EXPECT_EQ(p.xyz, cv::Vec3d(1.5, 2.5, -3.5));
  EXPECT_EQ(p.rgb, cv::Vec3b(10, 20, 30));
  ASSERT_EQ(p.track.size(), 1u);
  EXPECT_EQ(p.track[0].image_id, 2u);
  EXPECT_EQ(p.track[0].point2D_idx, 0u);
}

TEST(ColmapModel, MissingModelOrFileIsNamed) {
  const std::string dir = test::TempDir();
  ExpectError([&] { ReadColmapModel(dir); }, {"no COLMAP model", "cameras.bin", "cameras.txt"});
  ExpectError([&] { ReadColmapModel(dir + "/nope"); }, {"not a directory"});
  WriteColmapModelText(SampleModel(), dir);
  fs::remove(dir + "/images.txt");
  ExpectError([&] { ReadColmapModel(dir); }, {"images.txt", "missing"});
}

TEST(ColmapModel, MalformedTextNamesFileLineAndField) {
  const std::string dir = test::TempDir();
  WriteColmapModelText(SampleModel(), dir);
  const std::string cams = test::ReadBytes(dir + "/cameras.txt");
  const std::string pts = test::ReadBytes(dir + "/points3D.txt");
  const auto expect = [&](const char* file, const std::string& text, std::initializer_list<const char*> needles) {
    test::WriteBytes(dir + "/" + file, text);
    ExpectError([&] { ReadColmapModel(dir); }, needles);
    WriteColmapModelText(SampleModel(), dir);
  };
  expect("cameras.txt", "1 PINHOLE 640 480 500 500 320\n", {"cameras.txt:1", "takes 4 parameters, got 3"});
  expect("cameras.txt", "#\n1 PINHOLE 640 abc 500 500 320 240\n", {"cameras.txt:2", "HEIGHT", "'abc'"});
  expect("cameras.txt", "1 PINHOLE -640 480 500 500 320 240\n", {"WIDTH"});
  expect("cameras.txt", "1 NOPE 640 480 1\n", {"unknown camera model 'NOPE'"});
  expect("cameras.txt", "1 PINHOLE 640\n", {"CAMERA_ID MODEL WIDTH HEIGHT"});
  expect("cameras.txt", cams + cams.substr(cams.find("\n1 ") + 1), {"duplicate CAMERA_ID 1"});
  expect("images.txt", "1 1 0 0 0 0 0 0 1 a.jpg\n1 2 3 4\n", {"images.txt:2", "triples", "got 4"});
  expect("images.txt", "1 1 0 0 0 0 0 0 1 a.jpg\n1 2 -2\n", {"images.txt:2", "POINT3D_ID", "'-2'"});
  expect("images.txt", "1 1 0 0 0 0 0 1 a.jpg\n\n", {"images.txt:1", "got 9 fields"});
  expect("images.txt", "4294967296 1 0 0 0 0 0 0 1 a.jpg\n\n", {"IMAGE_ID", "4294967296"});
  expect("images.txt", "1 1 0 0 0 0 0 0 1 a.jpg\n1.5 2e 3\n", {"images.txt:2", "'2e'"});
  expect("points3D.txt", "1 0 0 0 256 0 0 0\n", {"points3D.txt:1", "RGB", "'256'"});
  expect("points3D.txt", "1 0 0 0 1 2 3 0.5 7\n", {"points3D.txt:1", "pairs"});
  expect("points3D.txt", pts + "1 0 0 0 1 2 3 0.5\n", {"duplicate POINT3D_ID 1"});
}

TEST(ColmapModel, TruncatedBinaryFilesAreNamed) {
  const std::string dir = test::TempDir();
  WriteColmapModelBinary(SampleModel(), dir);
  for (const char* file : {"cameras.bin", "images.bin", "points3D.bin"}) {
    const std::string path = dir + "/" + file;
    const std::string good = test::ReadBytes(path);
    for (size_t len = 0; len < good.size(); ++len) {
      test::WriteBytes(path, good.substr(0, len));
      try {
        ReadColmapModel(dir);
        ADD_FAILURE() << file << " truncated to " << len << " bytes was accepted";
      } catch (const std::runtime_error& e) {
        const std::string msg = e.what();
        EXPECT_NE(msg.find(file), std::string::npos) << msg;
        EXPECT_TRUE(msg.find("truncated") != std::string::npos || msg.find("declares") != std::string::npos) << msg;
      }
    }
    test::WriteBytes(path, good + "x");
    ExpectError([&] { ReadColmapModel(dir); }, {file, "1 unexpected trailing bytes"});
    test::WriteBytes(path, good);
  }
  ExpectSameModel(SampleModel(), ReadColmapModel(dir));
}

TEST(ColmapModel, HostileBinaryCountsAndIdsAreRefused) {
  const std::string dir = test::TempDir();
  WriteColmapModelBinary(SampleModel(), dir);
  const std::string cams = test::ReadBytes(dir + "/cameras.bin");
  const std::string ims = test::ReadBytes(dir + "/images.bin");
  const std::string pts = test::ReadBytes(dir + "/points3D.bin");
  const auto with = [&](const char* file, const std::string& bytes, std::initializer_list<const char*> needles) {
    test::WriteBytes(dir + "/" + file, bytes);
    ExpectError([&] { ReadColmapModel(dir); }, needles);
    WriteColmapModelBinary(SampleModel(), dir);
  };
  // A count of 2^40 cameras is refused before anything is allocated.
  std::string big = cams;
  big.replace(0, 8, std::string("\0\0\0\0\0\x01\0\0", 8));
  with("cameras.bin", big, {"cameras.bin", "declares 1099511627776 cameras"});
  std::string model = cams;
  model[8 + 4] = 99;
  with("cameras.bin", model, {"cameras.bin", "unknown camera model id 99"});
  // 2^62 points2D in the first image.
  std::string np = ims;
  const size_t count_at = 8 + 4 + 56 + 4 + 6;
  np.replace(count_at, 8, std::string("\0\0\0\0\0\0\0\x40", 8));
  with("images.bin", np, {"images.bin", "points2D"});
  std::string name = std::string("\x01\0\0\0\0\0\0\0", 8) + ims.substr(8, 4 + 56 + 4) + "no-terminator";
  with("images.bin", name, {"images.bin", "NUL"});
  // point3D_id 2^63 (neither valid nor COLMAP's invalid marker).
  std::string id = pts;
  id.replace(8, 8, std::string("\0\0\0\0\0\0\0\x80", 8));
  with("points3D.bin", id, {"points3D.bin", "point3D_id", "out of range"});
  // Random byte flips: each file either parses or is refused with a runtime_error.
  std::mt19937_64 rng(7);
  for (int trial = 0; trial < 300; ++trial) {
    const char* file = trial % 3 == 0 ? "cameras.bin" : trial % 3 == 1 ? "images.bin" : "points3D.bin";
    std::string bytes = trial % 3 == 0 ? cams : trial % 3 == 1 ? ims : pts;
    for (int f = 0; f < 3; ++f) bytes[rng() % bytes.size()] = char(rng());
    test::WriteBytes(dir + "/" + file, bytes);
    try {
      ReadColmapModel(dir);
    } catch (const std::runtime_error& e) {
      EXPECT_NE(std::string(e.what()).find(file), std::string::npos) << e.what();
    }
    WriteColmapModelBinary(SampleModel(), dir);
  }
}

TEST(ColmapModel, WritersRefuseUnrepresentableModels) {
  const std::string dir = test::TempDir();
  ColmapModel m = SampleModel();
  m.cameras[1].params.pop_back();
  ExpectError([&] { WriteColmapModelBinary(m, dir); }, {"camera 1", "takes 4 parameters, got 3"});
  m = SampleModel();
  m.cameras[1].model = "WEIRD";
  ExpectError([&] { WriteColmapModelText(m, dir); }, {"unknown COLMAP camera model 'WEIRD'"});
  m = SampleModel();
  m.images[2].id = 3;
  ExpectError([&] { WriteColmapModelText(m, dir); }, {"image map key 2", "id 3"});
  m = SampleModel();
  m.images[2].name = "two\nlines.jpg";
  ExpectError([&] { WriteColmapModelText(m, dir); }, {"image 2", "images.txt"});
}

TEST(ColmapModel, QuaternionsMatchRotations) {
  std::mt19937_64 rng(3);
  std::normal_distribution<double> g(0, 1.5);
  std::vector<cv::Matx33d> Rs = {cv::Matx33d::eye(), cv::Matx33d(1, 0, 0, 0, -1, 0, 0, 0, -1),
                                 cv::Matx33d(-1, 0, 0, 0, 1, 0, 0, 0, -1), cv::Matx33d(-1, 0, 0, 0, -1, 0, 0, 0, 1)};
  for (int i = 0; i < 50; ++i) {
    cv::Matx33d R;
    cv::Rodrigues(cv::Vec3d(g(rng), g(rng), g(rng)), R);
    Rs.push_back(R);
  }
  for (const cv::Matx33d& R : Rs) {
    const cv::Vec4d q = RotationToQvec(R);
    EXPECT_NEAR(cv::norm(q), 1.0, 1e-12);
    EXPECT_GE(q[0], 0.0);
    EXPECT_LT(cv::norm(QvecToRotation(q) - R, cv::NORM_INF), 1e-12);
  }
  // COLMAP's convention: (w, x, y, z), a rotation by theta about z is (cos t/2, 0, 0, sin t/2).
  const cv::Matx33d Rz = QvecToRotation({std::cos(0.25), 0, 0, std::sin(0.25)});
  EXPECT_NEAR(Rz(1, 0), std::sin(0.5), 1e-14);
  EXPECT_NEAR(Rz(0, 1), -std::sin(0.5), 1e-14);
  EXPECT_THROW(QvecToRotation({0, 0, 0, 0}), std::invalid_argument);
}

// ---------------------------------------------------------------------------------------
// Prior detections (official data_prep/prep_keypoints.py).

TEST(PriorDetections, ImagesTxtOrderAndColumns) {
  const PriorDetections d = ComputePriorDetections(SampleModel());
  ASSERT_EQ(d.detections.size(), 3u);
  EXPECT_EQ(d.image_ids, (std::vector<int64_t>{2, 5, 9}));  // sorted by IMAGE_ID
  EXPECT_EQ(d.names[2], "sub/b.jpg");
  // Image 2: the point without a 3-D point (id -1) is dropped.
  ASSERT_EQ(d.detections[0].size(), 2u);
  EXPECT_EQ(d.detections[0][0], cv::Vec3f(10.5f, 20.25f, 1.f));
  EXPECT_EQ(d.detections[0][1], cv::Vec3f(600.75f, 470.5f, 4.f));
  EXPECT_TRUE(d.detections[1].empty());
  ASSERT_EQ(d.detections[2].size(), 2u);
  EXPECT_EQ(d.detections[2][0], cv::Vec3f(float(1.0 / 3), float(2.0 / 3), 4.f));
  EXPECT_EQ(d.num_missing, 0);
  EXPECT_EQ(d.num_dangling, 0);
  // Dense 3-D table: row id = xyz, zeros for ids without a point.
  EXPECT_EQ(d.max_point3D_id, 7);
  ASSERT_EQ(d.points3D.size(), 8u);
  EXPECT_EQ(d.points3D[4], cv::Vec3d(-1e-3, 1e5, 0.1));
  EXPECT_EQ(d.points3D[0], cv::Vec3d(0, 0, 0));
  EXPECT_EQ(d.points3D[5], cv::Vec3d(0, 0, 0));
}

TEST(PriorDetections, OrderedByBasenames) {
  const ColmapModel m = SampleModel();
  const std::vector<std::string> order = {"Undistorted_SfM/s/images/b.jpg", "", "missing.jpg", "c.jpg"};
  const PriorDetections d = ComputePriorDetections(m, &order);
  ASSERT_EQ(d.detections.size(), 4u);
  EXPECT_EQ(d.image_ids, (std::vector<int64_t>{9, -1, -1, 5}));
  EXPECT_EQ(d.detections[0].size(), 2u);
  EXPECT_TRUE(d.detections[1].empty());
  EXPECT_TRUE(d.detections[2].empty());
  EXPECT_EQ(d.num_missing, 1);  // the empty (None) entry is not a miss
  // A dangling point id (not in points3D) is kept, as the official script does, and
  // the 3-D table grows to hold it.
  ColmapModel dangling = m;
  dangling.images[9].points2D.push_back({1, 2, 20});
  const PriorDetections e = ComputePriorDetections(dangling, &order);
  EXPECT_EQ(e.num_dangling, 1);
  EXPECT_EQ(e.points3D.size(), 21u);
  // Two model images with one basename cannot be told apart.
  ColmapModel twins = m;
  twins.images[5].name = "other/b.jpg";
  ExpectError([&] { ComputePriorDetections(twins, &order); }, {"ambiguous", "b.jpg"});
  // Ids too large for a dense table.
  ColmapModel huge = m;
  huge.points3D[kMaxDensePoint3DId] = {kMaxDensePoint3DId, {0, 0, 0}, {0, 0, 0}, 0, {}};
  ExpectError([&] { ComputePriorDetections(huge); }, {"too large"});
}

TEST(PriorDetections, DetectionsNpyRoundTrip) {
  const std::string dir = test::TempDir();
  const PriorDetections d = ComputePriorDetections(SampleModel());
  WriteDetectionsNpy(d, dir + "/detections_s.npy");
  // The pickled object is a dict with int keys 0..n-1 and float32 (n, 3) arrays.
  const io::PickleValuePtr v = io::LoadNumpyPickle(dir + "/detections_s.npy");
  ASSERT_EQ(v->kind, io::PickleValue::Kind::kDict);
  ASSERT_EQ(v->dict.size(), 3u);
  for (size_t k = 0; k < 3; ++k) {
    ASSERT_EQ(v->dict[k].first->kind, io::PickleValue::Kind::kInt);
    EXPECT_EQ(v->dict[k].first->i, int64_t(k));
    const io::NumpyArray* a = io::NumpyOf(*v->dict[k].second);
    ASSERT_NE(a, nullptr);
    EXPECT_EQ(a->kind, 'f');
    EXPECT_EQ(a->itemsize, 4);
    EXPECT_EQ(a->shape, (std::vector<int64_t>{int64_t(d.detections[k].size()), 3}));
  }
  EXPECT_EQ(LoadDetectionsNpy(dir + "/detections_s.npy"), d.detections);
  WriteDetections3DNpy(d, dir + "/detections3D_s.npy");
  const at::Tensor t = io::ReadNpy(dir + "/detections3D_s.npy");
  EXPECT_EQ(t.scalar_type(), at::kDouble);
  ASSERT_EQ(t.sizes().vec(), (std::vector<int64_t>{8, 3}));
  EXPECT_EQ(t[4][1].item<double>(), 1e5);
  EXPECT_EQ(t[5].abs().sum().item<double>(), 0.0);
  // An empty model still writes well-formed files.
  const PriorDetections none = ComputePriorDetections(ColmapModel{});
  WriteDetectionsNpy(none, dir + "/empty.npy");
  EXPECT_TRUE(LoadDetectionsNpy(dir + "/empty.npy").empty());
  WriteDetections3DNpy(none, dir + "/empty3D.npy");
  EXPECT_EQ(io::ReadNpy(dir + "/empty3D.npy").sizes().vec(), (std::vector<int64_t>{0, 3}));
}

TEST(PriorDetections, LoadDetectionsNpyValidates) {
  const std::string dir = test::TempDir();
  const std::string p = dir + "/d.npy";
  const auto f32 = [](std::vector<int64_t> shape, std::vector<float> v) {
    return io::MakeNumpyArray('f', 4, std::move(shape),
                              std::string(reinterpret_cast<const char*>(v.data()), v.size() * sizeof(float)));
  };
  const auto dict = [](std::vector<std::pair<io::PickleValuePtr, io::PickleValuePtr>> items) {
    auto d = io::PickleValue::Make(io::PickleValue::Kind::kDict);
    d->dict = std::move(items);
    return d;
  };
  // Sparse keys, (n, 2) arrays (no 3-D id: -1) and empty arrays are accepted.
  io::WriteNpyObject(*dict({{io::PickleValue::Int(3), f32({1, 2}, {7, 8})},
                            {io::PickleValue::Int(1), f32({0}, {})},
                            {io::PickleValue::Int(0), io::MakeNumpyF64({1, 3}, {1.5, 2.5, 9})}}),
                     p);
  const auto d = LoadDetectionsNpy(p);
  ASSERT_EQ(d.size(), 4u);
  EXPECT_EQ(d[0], (std::vector<cv::Vec3f>{{1.5f, 2.5f, 9.f}}));
  EXPECT_TRUE(d[1].empty() && d[2].empty());
  EXPECT_EQ(d[3], (std::vector<cv::Vec3f>{{7.f, 8.f, -1.f}}));
  io::WriteNpyObject(*io::MakeDict({{"0", f32({1, 3}, {1, 2, 3})}}), p);
  ExpectError([&] { LoadDetectionsNpy(p); }, {"d.npy", "key str '0'", "not an int"});
  io::WriteNpyObject(*dict({{io::PickleValue::Int(-1), f32({1, 3}, {1, 2, 3})}}), p);
  ExpectError([&] { LoadDetectionsNpy(p); }, {"d.npy", "key -1", "outside [0, 10000000)"});
  io::WriteNpyObject(*dict({{io::PickleValue::Int(10000000), f32({1, 3}, {1, 2, 3})}}), p);
  ExpectError([&] { LoadDetectionsNpy(p); }, {"key 10000000", "outside"});
  io::WriteNpyObject(*dict({{io::PickleValue::Int(2), f32({2, 4}, {1, 2, 3, 4, 5, 6, 7, 8})}}), p);
  ExpectError([&] { LoadDetectionsNpy(p); }, {"d.npy: key 2", "(n, 3) or (n, 2)", "(2, 4)"});
  io::WriteNpyObject(*dict({{io::PickleValue::Int(5), io::PickleValue::String("x")}}), p);
  ExpectError([&] { LoadDetectionsNpy(p); }, {"d.npy: key 5", "numeric", "str 'x'"});
  io::WriteNpyObject(*io::MakeList({}), p);
  ExpectError([&] { LoadDetectionsNpy(p); }, {"d.npy", "expected a dict", "list of 0"});
  test::WriteBytes(p, "garbage");
  EXPECT_THROW(LoadDetectionsNpy(p), std::runtime_error);
}

TEST(PriorDetections, SceneInfoImagePaths) {
  const std::string dir = test::TempDir();
  io::WriteNpyObject(
      *io::MakeDict({{"image_paths", io::MakeNumpyObjectArray({io::PickleValue::String("Undistorted_SfM/s/images/a.jpg"),
                                                                io::PickleValue::None()})}}),
      dir + "/s.npy");
  EXPECT_EQ(ReadSceneInfoImagePaths(dir + "/s.npy"), (std::vector<std::string>{"Undistorted_SfM/s/images/a.jpg", ""}));
  io::WriteNpyObject(*io::MakeDict({{"depth_paths", io::MakeList({})}}), dir + "/t.npy");
  ExpectError([&] { ReadSceneInfoImagePaths(dir + "/t.npy"); }, {"t.npy", "no 'image_paths'"});
  io::WriteNpyObject(*io::MakeDict({{"image_paths", io::MakeList({io::PickleValue::Int(3)})}}), dir + "/u.npy");
  ExpectError([&] { ReadSceneInfoImagePaths(dir + "/u.npy"); }, {"u.npy", "image_paths[0]", "int 3"});
}

// NumPy itself reads our files as it reads the official ones, and we read what NumPy
// writes (Debian's python3-numpy).
TEST(PriorDetections, NumpyReadsAndWritesTheSameFiles) {
  if (!fs::exists("/usr/bin/python3") || test::RunCommand("/usr/bin/python3 -I -c 'import numpy'") != 0)
    GTEST_SKIP() << "/usr/bin/python3 with numpy is not available";
  const std::string dir = test::TempDir();
  const PriorDetections d = ComputePriorDetections(SampleModel());
  WriteDetectionsNpy(d, dir + "/detections_s.npy");
  WriteDetections3DNpy(d, dir + "/detections3D_s.npy");
  PriorDetections many;  // keys past 255 and 65535 use other pickle int opcodes
  many.detections.resize(70001);
  many.detections[300] = {{1, 2, 3}};
  many.detections[70000] = {{4, 5, 6}, {7, 8, 9}};
  WriteDetectionsNpy(many, dir + "/many.npy");
  const std::string py =
      "import numpy as np\n"
      "m = np.load('many.npy', allow_pickle=True).item()\n"
      "assert list(m) == list(range(70001)) and m[300].tolist() == [[1, 2, 3]] and m[70000].shape == (2, 3)\n"
      "d = np.load('detections_s.npy', allow_pickle=True).item()\n"
      "assert type(d) is dict and list(d) == [0, 1, 2], d\n"
      "assert all(type(k) is int for k in d)\n"
      "assert all(a.dtype == np.float32 and a.ndim == 2 and a.shape[1] == 3 for a in d.values())\n"
      "assert [a.shape[0] for a in d.values()] == [2, 0, 2]\n"
      "assert d[0].tolist() == [[10.5, 20.25, 1.0], [600.75, 470.5, 4.0]], d[0]\n"
      "assert d[2][:, 2].tolist() == [4.0, 7.0]\n"
      "t = np.load('detections3D_s.npy')\n"
      "assert t.dtype == np.float64 and t.shape == (8, 3) and t[4].tolist() == [-1e-3, 1e5, 0.1], t\n"
      "assert not t[[0, 2, 3, 5, 6]].any()\n"
      "# As the official prep_keypoints.py writes them.\n"
      "np.save('official.npy', {0: np.array([[1.5, 2.5, 3]], dtype=np.float32),\n"
      "                         2: np.zeros((0, 3), dtype=np.float32),\n"
      "                         1: np.arange(3000, dtype=np.float32).reshape(1000, 3),\n"
      "                         300: np.ones((1, 3), dtype=np.float32), 70000: np.ones((2, 3), dtype=np.float32)},\n"
      "        allow_pickle=True)\n"
      "print('numpy-ok')\n";
  test::WriteBytes(dir + "/check.py", py);
  std::string out;
  ASSERT_EQ(test::RunCommand("cd " + dir + " && /usr/bin/python3 -I check.py", &out), 0) << out;
  EXPECT_NE(out.find("numpy-ok"), std::string::npos) << out;
  const auto official = LoadDetectionsNpy(dir + "/official.npy");
  ASSERT_EQ(official.size(), 70001u);
  EXPECT_EQ(official[300], (std::vector<cv::Vec3f>{{1, 1, 1}}));
  EXPECT_EQ(official[70000].size(), 2u);
  EXPECT_TRUE(official[299].empty());
  EXPECT_EQ(official[0], (std::vector<cv::Vec3f>{{1.5f, 2.5f, 3.f}}));
  ASSERT_EQ(official[1].size(), 1000u);
  EXPECT_EQ(official[1][999], cv::Vec3f(2997, 2998, 2999));
  EXPECT_TRUE(official[2].empty());
}

}  // namespace
}  // namespace dedode::train
