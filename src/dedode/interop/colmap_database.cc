#include "dedode/interop/colmap_database.h"

#include <ATen/ATen.h>
#include <sqlite3.h>

#include <filesystem>
#include <stdexcept>

namespace dedode::interop {
namespace {

constexpr int64_t kMaxNumImages = 2147483647;  // COLMAP's kMaxNumImages

// COLMAP 3.8's schema (src/base/database.cc CreateTables), same names and types.
const char* kSchema = R"sql(
CREATE TABLE IF NOT EXISTS cameras (
  camera_id INTEGER PRIMARY KEY AUTOINCREMENT NOT NULL,
  model INTEGER NOT NULL, width INTEGER NOT NULL, height INTEGER NOT NULL,
  params BLOB, prior_focal_length INTEGER NOT NULL);
CREATE TABLE IF NOT EXISTS images (
  image_id INTEGER PRIMARY KEY AUTOINCREMENT NOT NULL,
  name TEXT NOT NULL UNIQUE, camera_id INTEGER NOT NULL,
  prior_qw REAL, prior_qx REAL, prior_qy REAL, prior_qz REAL,
  prior_tx REAL, prior_ty REAL, prior_tz REAL,
  CONSTRAINT image_id_check CHECK(image_id >= 0 and image_id < 2147483647),
  FOREIGN KEY(camera_id) REFERENCES cameras(camera_id));
CREATE UNIQUE INDEX IF NOT EXISTS index_name ON images(name);
CREATE TABLE IF NOT EXISTS keypoints (
  image_id INTEGER PRIMARY KEY NOT NULL, rows INTEGER NOT NULL, cols INTEGER NOT NULL, data BLOB,
  FOREIGN KEY(image_id) REFERENCES images(image_id) ON DELETE CASCADE);
CREATE TABLE IF NOT EXISTS descriptors (
  image_id INTEGER PRIMARY KEY NOT NULL, rows INTEGER NOT NULL, cols INTEGER NOT NULL, data BLOB,
  FOREIGN KEY(image_id) REFERENCES images(image_id) ON DELETE CASCADE);
CREATE TABLE IF NOT EXISTS matches (
  pair_id INTEGER PRIMARY KEY NOT NULL, rows INTEGER NOT NULL, cols INTEGER NOT NULL, data BLOB);
CREATE TABLE IF NOT EXISTS two_view_geometries (
  pair_id INTEGER PRIMARY KEY NOT NULL, rows INTEGER NOT NULL, cols INTEGER NOT NULL, data BLOB,
  config INTEGER NOT NULL, F BLOB, E BLOB, H BLOB, qvec BLOB, tvec BLOB);
)sql";

// A prepared statement, finalised on scope exit.
struct Statement {
  sqlite3_stmt* s = nullptr;
  Statement(sqlite3* db, const char* sql, const std::string& path) {
    if (sqlite3_prepare_v2(db, sql, -1, &s, nullptr) != SQLITE_OK)
      throw std::runtime_error(path + ": " + sqlite3_errmsg(db));
  }
  ~Statement() { sqlite3_finalize(s); }
};

void Step(sqlite3* db, Statement& st, const std::string& path, const std::string& what) {
  if (sqlite3_step(st.s) != SQLITE_DONE) throw std::runtime_error(path + ": " + what + ": " + sqlite3_errmsg(db));
}

}  // namespace

int64_t ColmapDatabase::PairId(int64_t a, int64_t b) {
  if (a > b) std::swap(a, b);
  return a * kMaxNumImages + b;
}

ColmapDatabase::ColmapDatabase(const std::string& path, bool overwrite) : path_(path) {
  namespace fs = std::filesystem;
  if (fs::exists(path)) {
    if (!overwrite) throw std::runtime_error(path + ": database exists (use --overwrite to replace it)");
    fs::remove(path);
  }
  if (sqlite3_open_v2(path.c_str(), &db_, SQLITE_OPEN_READWRITE | SQLITE_OPEN_CREATE, nullptr) != SQLITE_OK) {
    const std::string msg = db_ ? sqlite3_errmsg(db_) : "out of memory";
    sqlite3_close(db_);
    db_ = nullptr;
    throw std::runtime_error(path + ": cannot create database: " + msg);
  }
  Exec(kSchema);
}

ColmapDatabase::~ColmapDatabase() {
  if (db_) sqlite3_close(db_);
}

void ColmapDatabase::Exec(const std::string& sql) {
  char* err = nullptr;
  if (sqlite3_exec(db_, sql.c_str(), nullptr, nullptr, &err) != SQLITE_OK) {
    const std::string msg = err ? err : "unknown error";
    sqlite3_free(err);
    throw std::runtime_error(path_ + ": " + msg);
  }
}

void ColmapDatabase::BeginTransaction() { Exec("BEGIN TRANSACTION;"); }
void ColmapDatabase::CommitTransaction() { Exec("COMMIT;"); }

int64_t ColmapDatabase::AddCamera(int model_id, int64_t width, int64_t height, const std::vector<double>& params,
                                  bool prior_focal_length) {
  if (width <= 0 || height <= 0) throw std::invalid_argument(path_ + ": camera size must be positive");
  Statement st(db_, "INSERT INTO cameras(model, width, height, params, prior_focal_length) VALUES(?, ?, ?, ?, ?);",
               path_);
  sqlite3_bind_int64(st.s, 1, model_id);
  sqlite3_bind_int64(st.s, 2, width);
  sqlite3_bind_int64(st.s, 3, height);
  sqlite3_bind_blob(st.s, 4, params.data(), static_cast<int>(params.size() * sizeof(double)), SQLITE_TRANSIENT);
  sqlite3_bind_int64(st.s, 5, prior_focal_length ? 1 : 0);
  Step(db_, st, path_, "adding a camera");
  return sqlite3_last_insert_rowid(db_);
}

int64_t ColmapDatabase::AddImage(const std::string& name, int64_t camera_id) {
  Statement st(db_, "INSERT INTO images(name, camera_id) VALUES(?, ?);", path_);
  sqlite3_bind_text(st.s, 1, name.c_str(), static_cast<int>(name.size()), SQLITE_TRANSIENT);
  sqlite3_bind_int64(st.s, 2, camera_id);
  Step(db_, st, path_, "adding image '" + name + "'");
  return sqlite3_last_insert_rowid(db_);
}

void ColmapDatabase::AddKeypoints(int64_t image_id, const at::Tensor& keypoints) {
  if (!keypoints.defined() || keypoints.dim() != 2 || keypoints.size(1) != 2)
    throw std::invalid_argument(path_ + ": keypoints of image " + std::to_string(image_id) + " must be (N, 2)");
  const at::Tensor k = keypoints.cpu().to(at::kFloat).contiguous();
  Statement st(db_, "INSERT INTO keypoints(image_id, rows, cols, data) VALUES(?, ?, 2, ?);", path_);
  sqlite3_bind_int64(st.s, 1, image_id);
  sqlite3_bind_int64(st.s, 2, k.size(0));
  sqlite3_bind_blob64(st.s, 3, k.data_ptr(), static_cast<sqlite3_uint64>(k.numel() * 4), SQLITE_TRANSIENT);
  Step(db_, st, path_, "adding keypoints of image " + std::to_string(image_id));
}

void ColmapDatabase::AddMatches(int64_t id1, int64_t id2, const at::Tensor& matches) {
  if (id1 == id2) throw std::invalid_argument(path_ + ": matches of image " + std::to_string(id1) + " with itself");
  if (!matches.defined() || matches.dim() != 2 || matches.size(1) != 2)
    throw std::invalid_argument(path_ + ": matches must be (K, 2)");
  at::Tensor m = matches.cpu().to(at::kLong);
  if (m.numel() > 0 && ((m < 0).any().item<bool>() || (m > INT32_MAX).any().item<bool>()))
    throw std::invalid_argument(path_ + ": match indices out of range");
  if (id1 > id2) m = m.flip({1});   // COLMAP stores (smaller id, larger id)
  m = m.to(at::kInt).contiguous();  // uint32 in COLMAP; indices are < 2^31 here
  Statement st(db_, "INSERT INTO matches(pair_id, rows, cols, data) VALUES(?, ?, 2, ?);", path_);
  sqlite3_bind_int64(st.s, 1, PairId(id1, id2));
  sqlite3_bind_int64(st.s, 2, m.size(0));
  sqlite3_bind_blob64(st.s, 3, m.data_ptr(), static_cast<sqlite3_uint64>(m.numel() * 4), SQLITE_TRANSIENT);
  Step(db_, st, path_, "adding matches of images " + std::to_string(id1) + " and " + std::to_string(id2));
}

}  // namespace dedode::interop
