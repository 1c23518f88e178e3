#include "dedode/io/zip_archive.h"

#include <algorithm>
#include <cerrno>
#include <cstring>
#include <stdexcept>

#include <zlib.h>

#include "dedode/util/atomic_file.h"

namespace dedode::io {
namespace {

constexpr uint32_t kEocdSig = 0x06054b50;
constexpr uint32_t kEocd64Sig = 0x06064b50;
constexpr uint32_t kEocd64LocSig = 0x07064b50;
constexpr uint32_t kCentralSig = 0x02014b50;
constexpr uint32_t kLocalSig = 0x04034b50;
constexpr uint64_t kMaxEntries = 1u << 20;

uint16_t U16(const unsigned char* p) { return uint16_t(p[0] | (p[1] << 8)); }
uint32_t U32(const unsigned char* p) {
  return uint32_t(p[0]) | (uint32_t(p[1]) << 8) | (uint32_t(p[2]) << 16) | (uint32_t(p[3]) << 24);
}
uint64_t U64(const unsigned char* p) { return uint64_t(U32(p)) | (uint64_t(U32(p + 4)) << 32); }

}  // namespace

ZipArchive::ZipArchive(const std::string& path) : path_(path) {
  in_.open(path, std::ios::binary);
  if (!in_) throw std::runtime_error(path + ": cannot open file");
  in_.seekg(0, std::ios::end);
  file_size_ = static_cast<uint64_t>(in_.tellg());
  auto fail = [&](const std::string& what) {
    throw std::runtime_error(path + ": not a valid zip archive (" + what + ")");
  };
  if (file_size_ < 22) fail("file is only " + std::to_string(file_size_) + " bytes");

  // The end-of-central-directory record is in the last 22 + 65535 bytes.
  const uint64_t tail_size = std::min<uint64_t>(file_size_, 22 + 65535);
  std::vector<unsigned char> tail(tail_size);
  ReadAt(file_size_ - tail_size, tail.data(), tail_size);
  int64_t eocd = -1;
  for (int64_t i = int64_t(tail_size) - 22; i >= 0; --i) {
    if (U32(&tail[i]) == kEocdSig) {
      eocd = i;
      break;
    }
  }
  if (eocd < 0) fail("end of central directory not found; truncated file?");
  const unsigned char* e = &tail[eocd];
  uint64_t num_entries = U16(e + 10);
  uint64_t cd_size = U32(e + 12);
  uint64_t cd_offset = U32(e + 16);
  const uint64_t eocd_pos = file_size_ - tail_size + uint64_t(eocd);
  if (num_entries == 0xFFFF || cd_size == 0xFFFFFFFFu || cd_offset == 0xFFFFFFFFu) {
    if (eocd_pos < 20) fail("ZIP64 locator missing");
    unsigned char loc[20];
    ReadAt(eocd_pos - 20, loc, 20);
    if (U32(loc) != kEocd64LocSig) fail("ZIP64 locator missing");
    const uint64_t eocd64 = U64(loc + 8);
    if (eocd64 > file_size_ - 56) fail("ZIP64 end record out of range");
    unsigned char rec[56];
    ReadAt(eocd64, rec, 56);
    if (U32(rec) != kEocd64Sig) fail("bad ZIP64 end record");
    num_entries = U64(rec + 32);
    cd_size = U64(rec + 40);
    cd_offset = U64(rec + 48);
  }
  if (num_entries > kMaxEntries) fail("too many entries: " + std::to_string(num_entries));
  if (cd_offset > file_size_ || cd_size > file_size_ - cd_offset) fail("central directory out of range");
  if (cd_size < num_entries * 46) fail("central directory too small for its entry count");

  std::vector<unsigned char> cd(cd_size);
  ReadAt(cd_offset, cd.data(), cd_size);
  uint64_t pos = 0;
  entries_.reserve(num_entries);
  struct Record {
    uint64_t start, end;  // local header offset, one past the last data byte
    size_t entry;
  };
  std::vector<Record> records;
  records.reserve(num_entries);
  for (uint64_t n = 0; n < num_entries; ++n) {
    if (pos + 46 > cd_size || U32(&cd[pos]) != kCentralSig) fail("corrupt central directory");
    const unsigned char* c = &cd[pos];
    const uint16_t method = U16(c + 10);
    const uint32_t crc = U32(c + 16);
    uint64_t comp_size = U32(c + 20);
    uint64_t size = U32(c + 24);
    const uint16_t name_len = U16(c + 28);
    const uint16_t extra_len = U16(c + 30);
    const uint16_t comment_len = U16(c + 32);
    uint64_t local_offset = U32(c + 42);
    if (pos + 46 + name_len + extra_len + comment_len > cd_size) fail("corrupt central directory");
    std::string name(reinterpret_cast<const char*>(c + 46), name_len);
    // ZIP64 extended information: present fields replace the 0xFFFFFFFF markers in order.
    const unsigned char* x = c + 46 + name_len;
    for (uint32_t k = 0; k + 4 <= extra_len;) {
      const uint16_t id = U16(x + k), len = U16(x + k + 2);
      if (k + 4 + len > extra_len) break;
      if (id == 0x0001) {
        const unsigned char* f = x + k + 4;
        uint32_t used = 0;
        auto next = [&](uint64_t& v) {
          if (v == 0xFFFFFFFFu) {
            if (used + 8 > len) fail("short ZIP64 field for " + name);
            v = U64(f + used);
            used += 8;
          }
        };
        next(size);
        next(comp_size);
        next(local_offset);
      }
      k += 4 + len;
    }
    if (method != 0)
      fail("entry '" + name + "' is compressed (method " + std::to_string(method) +
           "); only stored entries are supported");
    if (comp_size != size) fail("entry '" + name + "' has inconsistent sizes");
    if (local_offset > file_size_ - std::min<uint64_t>(file_size_, 30))
      fail("entry '" + name + "' local header out of range");
    unsigned char lh[30];
    ReadAt(local_offset, lh, 30);
    if (U32(lh) != kLocalSig) fail("entry '" + name + "' has no local header");
    const uint64_t data_offset = local_offset + 30 + U16(lh + 26) + U16(lh + 28);
    if (data_offset > file_size_ || size > file_size_ - data_offset)
      fail("entry '" + name + "' (" + std::to_string(size) + " bytes) runs past the end of the " +
           std::to_string(file_size_) + "-byte file; truncated?");
    if (index_.count(name)) fail("duplicate entry '" + name + "'");
    index_[name] = entries_.size();
    entries_.push_back({name, data_offset, size, crc});
    records.push_back({local_offset, data_offset + size, entries_.size() - 1});
    pos += 46 + name_len + extra_len + comment_len;
  }
  // Every entry owns its bytes: records (local header + data) may neither overlap nor be
  // shared by several names, and all lie before the central directory. So reading every
  // entry costs at most the file's size (many names over one large record would otherwise
  // let a small file make the reader allocate that record once per name).
  std::sort(records.begin(), records.end(), [](const Record& a, const Record& b) { return a.start < b.start; });
  for (size_t k = 0; k < records.size(); ++k) {
    const Record& r = records[k];
    if (r.end > cd_offset) fail("entry '" + entries_[r.entry].name + "' overlaps the central directory");
    if (k + 1 < records.size() && r.end > records[k + 1].start)
      fail("entries '" + entries_[r.entry].name + "' and '" + entries_[records[k + 1].entry].name +
           "' share or overlap their data (bytes " + std::to_string(records[k + 1].start) + "-" +
           std::to_string(r.end) + ")");
  }
}

const ZipEntry* ZipArchive::Find(const std::string& name) const {
  auto it = index_.find(name);
  return it == index_.end() ? nullptr : &entries_[it->second];
}

std::string ZipArchive::Read(const std::string& name) const {
  const ZipEntry* e = Find(name);
  if (!e) throw std::runtime_error(path_ + ": archive has no entry '" + name + "'");
  std::string out(e->size, '\0');
  ReadInto(*e, out.data());
  return out;
}

void ZipArchive::ReadInto(const ZipEntry& entry, void* dst) const {
  ReadAt(entry.data_offset, dst, entry.size);
  if (Crc32(dst, entry.size) != entry.crc32)
    throw std::runtime_error(path_ + ": CRC mismatch in entry '" + entry.name + "' (file corrupt)");
}

void ZipArchive::ReadAt(uint64_t offset, void* dst, uint64_t size) const {
  if (offset > file_size_ || size > file_size_ - offset) throw std::runtime_error(path_ + ": read past end of file");
  in_.clear();
  in_.seekg(static_cast<std::streamoff>(offset));
  in_.read(static_cast<char*>(dst), static_cast<std::streamsize>(size));
  if (!in_ || uint64_t(in_.gcount()) != size)
    throw std::runtime_error(path_ + ": read error at offset " + std::to_string(offset));
}

uint32_t ZipArchive::Crc32(const void* data, size_t size) {
  uLong c = crc32(0L, Z_NULL, 0);
  const auto* p = static_cast<const Bytef*>(data);
  while (size > 0) {  // zlib takes 32-bit lengths
    const uInt n = static_cast<uInt>(std::min<size_t>(size, 1u << 30));
    c = crc32(c, p, n);
    p += n;
    size -= n;
  }
  return static_cast<uint32_t>(c);
}

namespace {
void Put16(std::string& s, uint16_t v) {
  s.push_back(char(v & 0xFF));
  s.push_back(char(v >> 8));
}
void Put32(std::string& s, uint32_t v) {
  for (int k = 0; k < 4; ++k) s.push_back(char((v >> (8 * k)) & 0xFF));
}
}  // namespace

ZipWriter::ZipWriter(const std::string& path) : path_(path), out_(path, std::ios::binary) {
  if (!out_) throw std::runtime_error(path + ": cannot open for writing");
}

ZipWriter::~ZipWriter() {
  if (!finished_) {
    try {
      Finish();
    } catch (...) {}
  }
}

void ZipWriter::Write(const void* p, size_t n) {
  errno = 0;
  out_.write(static_cast<const char*>(p), static_cast<std::streamsize>(n));
  if (!out_) throw std::runtime_error(path_ + ": " + util::WriteErrorText(errno ? errno : EIO));
  pos_ += n;
}

void ZipWriter::Add(const std::string& name, const void* data, size_t size) {
  if (finished_) throw std::logic_error("ZipWriter::Add after Finish");
  if (size >= 0xFFFFFFFFu || pos_ + size >= 0xFFFFFFFFu)
    throw std::runtime_error(path_ + ": archive would exceed 4 GiB (ZIP64 writing is not supported)");
  const uint32_t crc = ZipArchive::Crc32(data, size);
  // Pad through the extra field so the data starts on a 64-byte boundary, as torch does.
  const uint64_t header_end = pos_ + 30 + name.size() + 4;
  const uint16_t pad = uint16_t((64 - header_end % 64) % 64);
  std::string h;
  Put32(h, kLocalSig);
  Put16(h, 20);    // version needed
  Put16(h, 0);     // flags
  Put16(h, 0);     // method: stored
  Put16(h, 0);     // time
  Put16(h, 0x21);  // date (1980-01-01)
  Put32(h, crc);
  Put32(h, uint32_t(size));
  Put32(h, uint32_t(size));
  Put16(h, uint16_t(name.size()));
  Put16(h, uint16_t(4 + pad));
  h += name;
  Put16(h, 0x5446);  // private "FT" padding block, as PyTorch writes
  Put16(h, pad);
  h.append(pad, 'Z');
  records_.push_back({name, crc, uint32_t(size), uint32_t(pos_)});
  Write(h.data(), h.size());
  if (size) Write(data, size);
}

void ZipWriter::Finish() {
  if (finished_) return;
  finished_ = true;
  if (records_.size() >= 0xFFFF) throw std::runtime_error(path_ + ": too many entries for a non-ZIP64 archive");
  const uint64_t cd_start = pos_;
  for (const auto& r : records_) {
    std::string c;
    Put32(c, kCentralSig);
    Put16(c, 20);
    Put16(c, 20);
    Put16(c, 0);
    Put16(c, 0);
    Put16(c, 0);
    Put16(c, 0x21);
    Put32(c, r.crc);
    Put32(c, r.size);
    Put32(c, r.size);
    Put16(c, uint16_t(r.name.size()));
    Put16(c, 0);
    Put16(c, 0);
    Put16(c, 0);
    Put16(c, 0);
    Put32(c, 0);
    Put32(c, r.offset);
    c += r.name;
    Write(c.data(), c.size());
  }
  std::string e;
  Put32(e, kEocdSig);
  Put16(e, 0);
  Put16(e, 0);
  Put16(e, uint16_t(records_.size()));
  Put16(e, uint16_t(records_.size()));
  Put32(e, uint32_t(pos_ - cd_start));
  Put32(e, uint32_t(cd_start));
  Put16(e, 0);
  Write(e.data(), e.size());
  out_.close();
  if (!out_) throw std::runtime_error(path_ + ": close failed");
}

}  // namespace dedode::io
