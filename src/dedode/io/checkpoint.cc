#include "dedode/io/checkpoint.h"

#include <ATen/ATen.h>

#include <algorithm>
#include <cctype>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <functional>
#include <map>
#include <stdexcept>

#include "dedode/io/pickle_writer.h"
#include "dedode/io/zip_archive.h"
#include "dedode/util/atomic_file.h"

namespace dedode::io {

void CheckpointOptions::Check() const {
  if (limits.max_stack == 0 || limits.max_memo == 0 || limits.max_depth < 1 || limits.max_values == 0)
    throw std::invalid_argument("CheckpointOptions: pickle limits must be positive");
}
namespace {

using Kind = PickleValue::Kind;

// torch.<X>Storage -> dtype; the only storage classes a checkpoint may name.
bool StorageDtype(const std::string& global, at::ScalarType* out) {
  static const std::map<std::string, at::ScalarType> kTypes = {
      {"torch.FloatStorage", at::kFloat},   {"torch.HalfStorage", at::kHalf}, {"torch.BFloat16Storage", at::kBFloat16},
      {"torch.DoubleStorage", at::kDouble}, {"torch.LongStorage", at::kLong}, {"torch.IntStorage", at::kInt},
      {"torch.ShortStorage", at::kShort},   {"torch.CharStorage", at::kChar}, {"torch.ByteStorage", at::kByte},
      {"torch.BoolStorage", at::kBool},
  };
  auto it = kTypes.find(global);
  if (it == kTypes.end()) return false;
  *out = it->second;
  return true;
}

std::vector<int64_t> IntTuple(const PickleValue& v, const std::string& what, const std::string& src) {
  if (v.kind != Kind::kTuple && v.kind != Kind::kList)
    throw std::runtime_error(src + ": " + what + " is " + v.Describe() + ", expected a tuple of ints");
  if (v.items.size() > 64) throw std::runtime_error(src + ": " + what + " has too many dimensions");
  std::vector<int64_t> out;
  for (const auto& it : v.items) {
    if (it->kind != Kind::kInt || it->i < 0) throw std::runtime_error(src + ": " + what + " holds " + it->Describe());
    out.push_back(it->i);
  }
  return out;
}

// The restricted torch.save loader: the allow-listed globals (OrderedDict, tensor and
// parameter rebuilds) and storages fetched through `fetch` (from the zip archive, or laid
// out after the pickles in the legacy format).
struct Loader {
  using Fetch = std::function<at::Tensor(const std::string& key, at::ScalarType dtype, uint64_t numel)>;
  Fetch fetch;
  std::string src;
  std::map<std::string, at::Tensor> storages;

  PickleValuePtr Persistent(const PickleValue& pid) {
    // zip: ('storage', storage_type, key, location, numel)
    // legacy: ('storage', storage_type, key, location, numel, view_metadata = None)
    if (pid.kind != Kind::kTuple || (pid.items.size() != 5 && pid.items.size() != 6) ||
        pid.items[0]->kind != Kind::kString || pid.items[0]->s != "storage")
      throw std::runtime_error(src + ": unsupported persistent id " + pid.Describe());
    if (pid.items.size() == 6 && pid.items[5]->kind != Kind::kNone)
      throw std::runtime_error(src + ": storage views (legacy view_metadata " + pid.items[5]->Describe() +
                               ") are not supported");
    const auto& type = *pid.items[1];
    const auto& key = *pid.items[2];
    const auto& numel_v = *pid.items[4];
    at::ScalarType dtype;
    if (type.kind != Kind::kGlobal || !StorageDtype(type.s, &dtype))
      throw std::runtime_error(src + ": refused storage type " + type.Describe() +
                               " (allowed: torch.{Float,Half,BFloat16,Double,Long,Int,Short,"
                               "Char,Byte,Bool}Storage)");
    if (key.kind != Kind::kString || numel_v.kind != Kind::kInt || numel_v.i < 0)
      throw std::runtime_error(src + ": malformed storage record " + pid.Describe());
    auto cached = storages.find(key.s);
    if (cached != storages.end()) {
      if (cached->second.scalar_type() != dtype)
        throw std::runtime_error(src + ": storage '" + key.s + "' used with two dtypes");
      return PickleValue::Object("torch.Storage", std::make_shared<at::Tensor>(cached->second));
    }
    at::Tensor t = fetch(key.s, dtype, static_cast<uint64_t>(numel_v.i));
    storages[key.s] = t;
    return PickleValue::Object("torch.Storage", std::make_shared<at::Tensor>(t));
  }

  PickleValuePtr RebuildTensor(const PickleValue& args) {
    // _rebuild_tensor_v2(storage, storage_offset, size, stride, requires_grad,
    //                    backward_hooks[, metadata])
    if (args.items.size() < 6 || args.items.size() > 7)
      throw std::runtime_error(src + ": _rebuild_tensor_v2 takes 6-7 arguments, got " +
                               std::to_string(args.items.size()));
    const auto& st = *args.items[0];
    if (st.kind != Kind::kObject || st.type != "torch.Storage")
      throw std::runtime_error(src + ": _rebuild_tensor_v2 storage argument is " + st.Describe());
    const at::Tensor& storage = *std::static_pointer_cast<at::Tensor>(st.object);
    if (args.items[1]->kind != Kind::kInt || args.items[1]->i < 0)
      throw std::runtime_error(src + ": bad storage offset " + args.items[1]->Describe());
    const int64_t offset = args.items[1]->i;
    const auto size = IntTuple(*args.items[2], "tensor size", src);
    const auto stride = IntTuple(*args.items[3], "tensor stride", src);
    if (size.size() != stride.size()) throw std::runtime_error(src + ": tensor size and stride differ in length");
    // Highest element index touched must lie inside the storage (overflow-safe).
    bool empty = false;
    unsigned __int128 last = static_cast<uint64_t>(offset);
    for (size_t d = 0; d < size.size(); ++d) {
      if (size[d] == 0)
        empty = true;
      else
        last += static_cast<unsigned __int128>(size[d] - 1) * static_cast<uint64_t>(stride[d]);
    }
    if (!empty && last >= static_cast<unsigned __int128>(storage.numel()))
      throw std::runtime_error(src + ": tensor view (offset " + std::to_string(offset) +
                               ") reaches past its storage of " + std::to_string(storage.numel()) + " elements");
    at::Tensor t = empty ? at::empty(size, storage.options()) : storage.as_strided(size, stride, offset);
    return PickleValue::Object("torch.Tensor", std::make_shared<at::Tensor>(t));
  }

  PickleValuePtr Reduce(const std::string& global, const PickleValue& args) {
    if (global == "collections.OrderedDict") {
      if (!args.items.empty())
        throw std::runtime_error(src + ": OrderedDict with constructor arguments is not supported");
      return PickleValue::Make(Kind::kDict);
    }
    if (global == "torch._utils._rebuild_tensor_v2") return RebuildTensor(args);
    if (global == "torch._utils._rebuild_parameter" || global == "torch._utils._rebuild_parameter_with_state") {
      if (args.items.size() < 3 || args.items[0]->kind != Kind::kObject || args.items[0]->type != "torch.Tensor")
        throw std::runtime_error(src + ": malformed " + global + " call");
      return args.items[0];
    }
    return nullptr;  // refused: the unpickler names the global
  }

  PickleValuePtr Build(PickleValuePtr obj, const PickleValue& state) {
    // OrderedDict.__setstate__ from the `_metadata` attribute of a state_dict: accepted
    // and dropped (it only records module versions).
    if (obj->kind == Kind::kDict && (state.kind == Kind::kDict || state.kind == Kind::kNone)) return obj;
    return nullptr;
  }
};

bool IsTensorDict(const PickleValue& v) {
  if (v.kind != Kind::kDict || v.dict.empty()) return false;
  for (const auto& [k, val] : v.dict)
    if (k->kind != Kind::kString || !TensorOf(*val)) return false;
  return true;
}

}  // namespace

const at::Tensor* TensorOf(const PickleValue& v) {
  if (v.kind != Kind::kObject || v.type != "torch.Tensor") return nullptr;
  return static_cast<const at::Tensor*>(v.object.get());
}

const at::Tensor* StateDict::Find(const std::string& key) const {
  for (const auto& [k, t] : entries)
    if (k == key) return &t;
  return nullptr;
}

int64_t StateDict::NumParameters() const {
  int64_t n = 0;
  for (const auto& [k, t] : entries)
    if (at::isFloatingType(t.scalar_type())) n += t.numel();
  return n;
}

namespace {

// torch.save's legacy (pre-1.6, `_use_new_zipfile_serialization=False`) layout, five
// pickles and the raw storages in a row (torch/serialization.py _legacy_save):
//   1. the magic number 0x1950a86a20f9469cfc6c (a 10-byte LONG1)
//   2. the protocol version 1001
//   3. sys_info {"protocol_version", "little_endian", "type_sizes"}
//   4. the object; storages are persistent ids ('storage', type, key, location, numel, None)
//   5. the sorted list of storage keys
// then per key: numel as a little-endian int64 and numel * element-size raw bytes.
constexpr char kLegacyMagic[] = "\x80\x02\x8a\x0a\x6c\xfc\x9c\x46\xf9\x20\x6a\xa8\x50\x19.";
constexpr size_t kLegacyMagicSize = sizeof(kLegacyMagic) - 1;

bool IsLegacyTorchFile(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  char head[kLegacyMagicSize] = {};
  in.read(head, kLegacyMagicSize);
  return in.gcount() == static_cast<std::streamsize>(kLegacyMagicSize) &&
         std::memcmp(head, kLegacyMagic, kLegacyMagicSize) == 0;
}

PickleValuePtr LoadLegacyTorchPickle(const std::string& path, const PickleLimits& limits) {
  const uint64_t file_size = std::filesystem::file_size(path);
  if (file_size > (uint64_t(1) << 36)) throw std::runtime_error(path + ": implausibly large legacy checkpoint");
  std::string data(file_size, '\0');
  {
    std::ifstream in(path, std::ios::binary);
    in.read(data.data(), static_cast<std::streamsize>(file_size));
    if (static_cast<uint64_t>(in.gcount()) != file_size) throw std::runtime_error(path + ": read error");
  }
  const std::string src = path + " (legacy torch.save format)";
  size_t off = kLegacyMagicSize;
  const PickleHooks plain;
  const PickleValuePtr protocol = UnpickleAt(data, &off, plain, src + " protocol", limits);
  if (protocol->kind != Kind::kInt || protocol->i != 1001)
    throw std::runtime_error(src + ": protocol version " + protocol->Describe() + ", expected 1001");
  const PickleValuePtr info = UnpickleAt(data, &off, plain, src + " sys_info", limits);
  const PickleValuePtr little = info->kind == Kind::kDict ? info->Get("little_endian") : nullptr;
  if (!little || little->kind != Kind::kBool)
    throw std::runtime_error(src + ": sys_info " + info->Describe() + " has no little_endian flag");
  if (!little->b)
    throw std::runtime_error(src + ": written on a big-endian machine; only little-endian checkpoints are supported");

  // Storages are allocated when the object names them (their bytes come after it), each
  // bounded by what the file can still hold, so the total never exceeds the file's size.
  struct Pending {
    at::Tensor tensor;
    uint64_t numel;
  };
  std::map<std::string, Pending> pending;
  uint64_t reserved = 0;
  Loader loader;
  loader.src = src;
  loader.fetch = [&](const std::string& key, at::ScalarType dtype, uint64_t numel) {
    const uint64_t elem = at::elementSize(dtype);
    const uint64_t room = file_size - std::min<uint64_t>(file_size, reserved + 8);
    if (numel > room / elem)
      throw std::runtime_error(src + ": storage '" + key + "' declares " + std::to_string(numel) + " elements of " +
                               std::to_string(elem) + " bytes, more than the file holds");
    reserved += numel * elem + 8;
    at::Tensor t = at::empty({static_cast<int64_t>(numel)}, at::TensorOptions().dtype(dtype));
    pending[key] = {t, numel};
    return t;
  };
  PickleHooks hooks;
  hooks.reduce = [&](const std::string& g, const PickleValue& a) { return loader.Reduce(g, a); };
  hooks.build = [&](PickleValuePtr o, const PickleValue& st) { return loader.Build(o, st); };
  hooks.persistent_load = [&](const PickleValue& pid) { return loader.Persistent(pid); };
  PickleValuePtr root = UnpickleAt(data, &off, hooks, src, limits);
  const PickleValuePtr keys = UnpickleAt(data, &off, plain, src + " storage keys", limits);
  if (keys->kind != Kind::kList || keys->items.size() != pending.size())
    throw std::runtime_error(src + ": storage key list " + keys->Describe() + " does not list the " +
                             std::to_string(pending.size()) + " storages the object uses");
  for (const PickleValuePtr& k : keys->items) {
    const auto it = k->kind == Kind::kString ? pending.find(k->s) : pending.end();
    if (it == pending.end())
      throw std::runtime_error(src + ": storage key " + k->Describe() + " is not used or repeated");
    if (data.size() - off < 8) throw std::runtime_error(src + ": truncated before storage '" + k->s + "'");
    int64_t numel = 0;
    std::memcpy(&numel, data.data() + off, 8);
    off += 8;
    const at::Tensor& t = it->second.tensor;
    if (numel < 0 || static_cast<uint64_t>(numel) != it->second.numel)
      throw std::runtime_error(src + ": storage '" + k->s + "' records " + std::to_string(numel) +
                               " elements, its tensor " + std::to_string(it->second.numel));
    const uint64_t bytes = it->second.numel * t.element_size();
    if (data.size() - off < bytes)
      throw std::runtime_error(src + ": storage '" + k->s + "' is truncated (" + std::to_string(bytes) + " bytes, " +
                               std::to_string(data.size() - off) + " left)");
    if (bytes > 0) std::memcpy(t.data_ptr(), data.data() + off, bytes);  // an empty storage has no data pointer
    off += bytes;
    pending.erase(it);
  }
  if (off != data.size())
    throw std::runtime_error(src + ": " + std::to_string(data.size() - off) + " unexpected bytes after the storages");
  return root;
}

}  // namespace

PickleValuePtr LoadTorchPickle(const std::string& path, const PickleLimits& limits) {
  if (IsLegacyTorchFile(path)) return LoadLegacyTorchPickle(path, limits);
  ZipArchive zip(path);
  // torch.save writes "<name>/data.pkl", "<name>/data/<key>", "<name>/version".
  const ZipEntry* pkl = nullptr;
  for (const auto& e : zip.entries()) {
    const std::string suffix = "data.pkl";
    if (e.name.size() >= suffix.size() && e.name.compare(e.name.size() - suffix.size(), suffix.size(), suffix) == 0 &&
        std::count(e.name.begin(), e.name.end(), '/') <= 1) {
      pkl = &e;
      break;
    }
  }
  if (!pkl)
    throw std::runtime_error(path +
                             ": no data.pkl in the archive; not a torch.save file "
                             "(TorchScript archives are not supported)");
  const std::string prefix = pkl->name.substr(0, pkl->name.size() - 8);  // "archive/" of "archive/data.pkl"
  Loader loader;
  loader.src = path + ":" + pkl->name;
  loader.fetch = [&zip, prefix, &loader](const std::string& key, at::ScalarType dtype, uint64_t numel) {
    const std::string name = prefix + "data/" + key;
    const ZipEntry* e = zip.Find(name);
    if (!e) throw std::runtime_error(loader.src + ": storage '" + name + "' missing from the archive");
    const uint64_t elem = at::elementSize(dtype);
    if (numel > e->size / elem || numel * elem != e->size)
      throw std::runtime_error(loader.src + ": storage '" + name + "' declares " + std::to_string(numel) +
                               " elements of " + std::to_string(elem) + " bytes but holds " + std::to_string(e->size) +
                               " bytes");
    at::Tensor t = at::empty({static_cast<int64_t>(numel)}, at::TensorOptions().dtype(dtype));
    zip.ReadInto(*e, t.data_ptr());
    return t;
  };
  // torch >= 1.13 records the byte order of the storages; without the record they are
  // little-endian (what every earlier writer produced on the machines torch ran on).
  if (const ZipEntry* bo = zip.Find(prefix + "byteorder")) {
    if (bo->size > 16) throw std::runtime_error(path + ": " + bo->name + " is " + std::to_string(bo->size) + " bytes");
    std::string order = zip.Read(bo->name);
    while (!order.empty() && std::isspace(static_cast<unsigned char>(order.back()))) order.pop_back();
    if (order == "big")
      throw std::runtime_error(path + ": the storages are big-endian (" + bo->name +
                               " = 'big'); only little-endian checkpoints are supported (re-save it with torch.save "
                               "on a little-endian machine)");
    if (order != "little")
      throw std::runtime_error(path + ": " + bo->name + " is '" + order + "', expected 'little' or 'big'");
  }
  if (pkl->size > (uint64_t(1) << 31))
    throw std::runtime_error(path + ": data.pkl of " + std::to_string(pkl->size) + " bytes is implausibly large");
  const std::string data = zip.Read(pkl->name);
  PickleHooks hooks;
  hooks.reduce = [&](const std::string& g, const PickleValue& a) { return loader.Reduce(g, a); };
  hooks.build = [&](PickleValuePtr o, const PickleValue& s) { return loader.Build(o, s); };
  hooks.persistent_load = [&](const PickleValue& pid) { return loader.Persistent(pid); };
  return Unpickle(data, hooks, loader.src, limits);
}

StateDict LoadStateDict(const std::string& path, const CheckpointOptions& options) {
  options.Check();
  PickleValuePtr root = LoadTorchPickle(path, options.limits);
  const PickleValue* sd = nullptr;
  if (!options.nested_key.empty()) {
    PickleValuePtr v = root->Get(options.nested_key);
    if (!v || !IsTensorDict(*v))
      throw std::runtime_error(path + ": no state_dict under key '" + options.nested_key + "'");
    sd = v.get();
  } else if (IsTensorDict(*root)) {
    sd = root.get();
  } else if (root->kind == Kind::kDict) {
    std::vector<const PickleValue*> nested;
    for (const auto& [k, v] : root->dict)
      if (IsTensorDict(*v)) nested.push_back(v.get());
    if (nested.size() == 1) sd = nested[0];
    for (const char* key : {"state_dict", "model", "model_state_dict", "weights"}) {
      if (sd) break;
      PickleValuePtr v = root->Get(key);
      if (v && IsTensorDict(*v)) sd = v.get();
    }
    if (!sd) {
      std::string keys;
      for (const auto& [k, v] : root->dict) keys += (keys.empty() ? "" : ", ") + k->Describe();
      throw std::runtime_error(path + ": top-level dict (keys: " + keys +
                               ") is not a state_dict and holds no unique nested one");
    }
  } else {
    throw std::runtime_error(path + ": top-level object is " + root->Describe() +
                             ", expected a state_dict (dict of tensors)");
  }
  StateDict out;
  out.source = path;
  for (const auto& [k, v] : sd->dict) out.entries.emplace_back(k->s, *TensorOf(*v));
  return out;
}

namespace {

const char* StorageName(at::ScalarType t) {
  switch (t) {
    case at::kFloat:
      return "FloatStorage";
    case at::kHalf:
      return "HalfStorage";
    case at::kBFloat16:
      return "BFloat16Storage";
    case at::kDouble:
      return "DoubleStorage";
    case at::kLong:
      return "LongStorage";
    case at::kInt:
      return "IntStorage";
    case at::kShort:
      return "ShortStorage";
    case at::kChar:
      return "CharStorage";
    case at::kByte:
      return "ByteStorage";
    case at::kBool:
      return "BoolStorage";
    default:
      throw std::runtime_error(std::string("SaveStateDict: unsupported dtype ") + at::toString(t));
  }
}

}  // namespace

void SaveStateDict(const StateDict& sd, const std::string& path, const std::string& archive_name) {
  PickleEncoder p;
  p.out = "\x80\x02";
  p.Global("collections", "OrderedDict");
  p.out += ")R(";
  std::vector<at::Tensor> storages;
  for (size_t i = 0; i < sd.entries.size(); ++i) {
    const auto& [key, tensor] = sd.entries[i];
    const at::Tensor t = tensor.detach().to(at::kCPU).contiguous();
    storages.push_back(t);
    p.Str(key);
    p.Global("torch._utils", "_rebuild_tensor_v2");
    p.out += "((";  // args; persistent id ('storage', torch.<X>Storage, key, 'cpu', numel)
    p.Str("storage");
    p.Global("torch", StorageName(t.scalar_type()));
    p.Str(std::to_string(i));
    p.Str("cpu");
    p.Int(t.numel());
    p.out += "tQ";
    p.Int(0);
    p.IntTuple(t.sizes().vec());
    p.IntTuple(t.strides().vec());
    p.out += "\x89";  // requires_grad False
    p.Global("collections", "OrderedDict");
    p.out += ")RtR";  // backward_hooks = OrderedDict(); close args; REDUCE
  }
  p.out += "u.";
  const std::string tmp = util::TemporaryPathFor(path);
  try {
    ZipWriter w(tmp);
    w.Add(archive_name + "/data.pkl", p.out);
    w.Add(archive_name + "/byteorder", std::string("little"));
    for (size_t i = 0; i < storages.size(); ++i)
      w.Add(archive_name + "/data/" + std::to_string(i), storages[i].data_ptr(), storages[i].nbytes());
    w.Add(archive_name + "/version", std::string("3\n"));
    w.Finish();
  } catch (const std::exception& e) {  // a full disk: no temporary left, the previous file untouched
    std::error_code ec;
    std::filesystem::remove(tmp, ec);
    throw std::runtime_error(path + ": not saved (" + e.what() + "); the previous file (if any) is unchanged");
  }
  util::CommitFile(tmp, path);  // a crash never leaves a half-written .pth
}

}  // namespace dedode::io
