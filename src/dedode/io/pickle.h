// A restricted unpickler: it understands the pickle opcodes that torch.save and numpy
// write (protocols 2-5) and builds a tree of plain values. It never imports or calls
// anything: GLOBAL / STACK_GLOBAL only produce a reference, and REDUCE / BUILD / NEWOBJ on
// such a reference are handed to a caller-supplied allow-list (PickleHooks). Anything not
// on the list is refused with an error naming the global.
//
// Resource bounds: every length is checked against the bytes left in the input; the
// stack, memo, value count and nesting depth are capped (PickleLimits), and reference
// cycles (a list appended into itself through the memo) are refused, so hostile input
// cannot make it allocate without bound, recurse without bound, leak or hang. The result
// is always a finite tree (shared sub-trees allowed) of depth <= max_depth.
#pragma once

#include <cstdint>
#include <functional>
#include <memory>
#include <string>
#include <utility>
#include <vector>

namespace dedode::io {

struct PickleValue;
using PickleValuePtr = std::shared_ptr<PickleValue>;

struct PickleValue {
  enum class Kind { kNone, kBool, kInt, kFloat, kString, kBytes, kList, kTuple, kDict, kSet, kGlobal, kObject };
  Kind kind = Kind::kNone;
  bool b = false;
  int64_t i = 0;
  double f = 0.0;
  std::string s;                                                // kString (UTF-8), kBytes; kGlobal: "module.name"
  std::vector<PickleValuePtr> items;                            // kList, kTuple, kSet
  std::vector<std::pair<PickleValuePtr, PickleValuePtr>> dict;  // kDict, insertion order
  std::string type;                                             // kObject: what the hook built (e.g. "torch.Tensor")
  std::shared_ptr<void> object;                                 // kObject: the hook's payload

  PickleValue() = default;
  PickleValue(const PickleValue&) = default;
  PickleValue(PickleValue&&) = default;
  PickleValue& operator=(const PickleValue&) = default;
  PickleValue& operator=(PickleValue&&) = default;
  // Frees the children without recursion: a hostile pickle can nest ~10^5 containers before
  // any depth check (a POP of such a value destroyed it recursively and overflowed the stack).
  ~PickleValue();

  static PickleValuePtr None();
  static PickleValuePtr Bool(bool v);
  static PickleValuePtr Int(int64_t v);
  static PickleValuePtr Float(double v);
  static PickleValuePtr String(std::string v);
  static PickleValuePtr Bytes(std::string v);
  static PickleValuePtr Make(Kind k);
  static PickleValuePtr Global(const std::string& module, const std::string& name);
  static PickleValuePtr Object(std::string type, std::shared_ptr<void> payload);

  bool is(Kind k) const { return kind == k; }
  // Dict lookup by string key; nullptr if absent or not a dict.
  PickleValuePtr Get(const std::string& key) const;
  // Short description for error messages ("int 3", "tuple of 5", "global torch.X").
  std::string Describe() const;
};

struct PickleLimits {
  size_t max_stack = 1 << 20;    // values on the stack (all marks together)
  size_t max_memo = 1 << 20;     // memo entries (~60 bytes each)
  int max_depth = 256;           // nesting of containers
  size_t max_values = 1 << 19;   // values created in total (~220 bytes each: <= ~120 MB)
  size_t max_bytes = 0;          // bytes of text copied in total (strings, names, dict-key index);
                                 // 0: 8 x the input + 64 MiB (no amplification past that)
  size_t max_global_name = 256;  // length of a global's module and of its name
};

// What the caller allows. Each hook gets the global's "module.name" and returns a value,
// or nullptr to refuse (the unpickler then throws naming the global).
struct PickleHooks {
  // REDUCE: callable(*args). Also used for NEWOBJ (cls.__new__(cls, *args)).
  std::function<PickleValuePtr(const std::string& global, const PickleValue& args)> reduce;
  // BUILD: obj.__setstate__(state). Returns the (possibly new) object or nullptr to refuse.
  std::function<PickleValuePtr(PickleValuePtr obj, const PickleValue& state)> build;
  // BINPERSID / PERSID: persistent_load(pid).
  std::function<PickleValuePtr(const PickleValue& pid)> persistent_load;
};

// Unpickles `data`. `source` names the input in error messages (e.g. "x.pth:archive/data.pkl").
PickleValuePtr Unpickle(const std::string& data, const PickleHooks& hooks, const std::string& source,
                        const PickleLimits& limits = {});
// The pickle that starts at `*offset` of `data` (inputs holding several pickles in a row,
// such as torch's legacy format); `*offset` is set past its STOP.
PickleValuePtr UnpickleAt(const std::string& data, size_t* offset, const PickleHooks& hooks, const std::string& source,
                          const PickleLimits& limits = {});

}  // namespace dedode::io
