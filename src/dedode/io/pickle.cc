#include "dedode/io/pickle.h"

#include <algorithm>
#include <cstring>
#include <stdexcept>
#include <unordered_map>

#include "dedode/io/pickle_opcodes.h"

namespace dedode::io {

PickleValue::~PickleValue() {
  if (items.empty() && dict.empty()) return;
  std::vector<PickleValuePtr> pending;
  // Moves v's children into `pending` (v's own destructor then finds none).
  const auto take = [&pending](PickleValue& v) {
    for (PickleValuePtr& c : v.items)
      if (c) pending.push_back(std::move(c));
    for (auto& [k, c] : v.dict) {
      if (k) pending.push_back(std::move(k));
      if (c) pending.push_back(std::move(c));
    }
    v.items.clear();
    v.dict.clear();
  };
  take(*this);
  while (!pending.empty()) {
    PickleValuePtr p = std::move(pending.back());
    pending.pop_back();
    if (p.use_count() == 1) take(*p);  // its last owner: its children are freed here, not inside it
  }
}

PickleValuePtr PickleValue::Make(Kind k) {
  auto v = std::make_shared<PickleValue>();
  v->kind = k;
  return v;
}
PickleValuePtr PickleValue::None() { return Make(Kind::kNone); }
PickleValuePtr PickleValue::Bool(bool b) {
  auto v = Make(Kind::kBool);
  v->b = b;
  return v;
}
PickleValuePtr PickleValue::Int(int64_t i) {
  auto v = Make(Kind::kInt);
  v->i = i;
  return v;
}
PickleValuePtr PickleValue::Float(double f) {
  auto v = Make(Kind::kFloat);
  v->f = f;
  return v;
}
PickleValuePtr PickleValue::String(std::string s) {
  auto v = Make(Kind::kString);
  v->s = std::move(s);
  return v;
}
PickleValuePtr PickleValue::Bytes(std::string s) {
  auto v = Make(Kind::kBytes);
  v->s = std::move(s);
  return v;
}
PickleValuePtr PickleValue::Global(const std::string& module, const std::string& name) {
  auto v = Make(Kind::kGlobal);
  v->s = module + "." + name;
  return v;
}
PickleValuePtr PickleValue::Object(std::string type, std::shared_ptr<void> payload) {
  auto v = Make(Kind::kObject);
  v->type = std::move(type);
  v->object = std::move(payload);
  return v;
}

PickleValuePtr PickleValue::Get(const std::string& key) const {
  if (kind != Kind::kDict) return nullptr;
  for (const auto& [k, v] : dict)
    if (k->kind == Kind::kString && k->s == key) return v;
  return nullptr;
}

std::string PickleValue::Describe() const {
  switch (kind) {
    case Kind::kNone:
      return "None";
    case Kind::kBool:
      return b ? "True" : "False";
    case Kind::kInt:
      return "int " + std::to_string(i);
    case Kind::kFloat:
      return "float " + std::to_string(f);
    case Kind::kString:
      return "str '" + s.substr(0, 64) + "'";
    case Kind::kBytes:
      return "bytes of length " + std::to_string(s.size());
    case Kind::kList:
      return "list of " + std::to_string(items.size());
    case Kind::kTuple:
      return "tuple of " + std::to_string(items.size());
    case Kind::kSet:
      return "set of " + std::to_string(items.size());
    case Kind::kDict:
      return "dict of " + std::to_string(dict.size());
    case Kind::kGlobal:
      return "global " + s;
    case Kind::kObject:
      return "object " + type;
  }
  return "?";
}

namespace {

using Kind = PickleValue::Kind;

class Unpickler {
 public:
  Unpickler(const std::string& data, const PickleHooks& hooks, const std::string& source, const PickleLimits& limits,
            size_t start = 0)
      : d_(data), hooks_(hooks), source_(source), lim_(limits), pos_(start) {}
  size_t position() const { return pos_; }

  ~Unpickler() {
    // On failure, break any reference cycle so nothing leaks, and take the graph apart
    // without recursion: hold every container first, then empty them all, so no
    // destructor ever runs down a long chain (a 10^6-deep list would overflow the stack).
    if (!ok_) {
      std::vector<PickleValuePtr> all;
      all.reserve(containers_.size());
      for (auto& w : containers_)
        if (auto c = w.lock()) all.push_back(std::move(c));
      for (auto& c : all) {
        c->items.clear();
        c->dict.clear();
      }
    }
  }

  PickleValuePtr Run() {
    while (true) {
      if (pos_ >= d_.size()) Fail("input ends before STOP (truncated?)");
      const size_t op_pos = pos_;
      const unsigned char op = Byte();
      op_pos_ = op_pos;
      if (op == pickle_op::kStop) break;
      Step(op);
    }
    if (stack_.size() != 1 || !marks_.empty())
      Fail("STOP with " + std::to_string(stack_.size()) + " values on the stack");
    PickleValuePtr result = stack_.back();
    // Every container ever built, reachable from the result or not, must be acyclic:
    // a cycle would leak and would send any recursive consumer into an endless loop.
    std::unordered_map<const PickleValue*, int> state;
    for (auto& w : containers_)
      if (auto c = w.lock()) CheckAcyclic(*c, 1, state);
    ok_ = true;
    return result;
  }

 private:
  const std::string& d_;
  const PickleHooks& hooks_;
  const std::string& source_;
  const PickleLimits& lim_;
  size_t pos_ = 0, op_pos_ = 0, values_ = 0;
  size_t bytes_ = 0;  // text copied so far (Charge)
  bool ok_ = false;
  std::vector<PickleValuePtr> stack_;
  std::vector<size_t> marks_;
  // Key -> position of every dict built here ("s" + str or "i" + int), see SetItems.
  // Entries are checked against the dict (size, key) before use: an address can be reused
  // by a later dict after the first one was freed.
  struct DictIndex {
    size_t size = 0;
    std::unordered_map<std::string, size_t> pos;
  };
  std::unordered_map<const PickleValue*, DictIndex> dict_index_;
  std::unordered_map<uint64_t, PickleValuePtr> memo_;
  std::vector<std::weak_ptr<PickleValue>> containers_;

  [[noreturn]] void Fail(const std::string& what) const {
    throw std::runtime_error(source_ + ": pickle error at byte " + std::to_string(op_pos_) + ": " + what);
  }

  // ---- input ----
  void Need(uint64_t n) const {
    if (n > d_.size() - pos_)
      Fail("needs " + std::to_string(n) + " bytes but only " + std::to_string(d_.size() - pos_) +
           " remain (truncated or lying length)");
  }
  unsigned char Byte() {
    Need(1);
    return static_cast<unsigned char>(d_[pos_++]);
  }
  uint64_t UInt(int n) {
    Need(n);
    uint64_t v = 0;
    for (int k = 0; k < n; ++k) v |= uint64_t(static_cast<unsigned char>(d_[pos_ + k])) << (8 * k);
    pos_ += n;
    return v;
  }
  // Counts `n` bytes of text copied against the budget (PickleLimits::max_bytes): copies
  // of memoised strings (names, dict keys) could otherwise make a small input allocate
  // without bound.
  void Charge(uint64_t n) {
    const uint64_t budget = lim_.max_bytes ? lim_.max_bytes : 8 * uint64_t(d_.size()) + (uint64_t(64) << 20);
    bytes_ += n;
    if (bytes_ > budget)
      Fail("reading would copy more than " + std::to_string(budget) +
           " bytes of text (8 x the input + 64 MiB): an allocation-amplifying pickle");
  }
  std::string Bytes(uint64_t n) {
    Need(n);
    Charge(n);
    std::string s = d_.substr(pos_, n);
    pos_ += n;
    return s;
  }
  std::string Line() {
    const size_t end = d_.find('\n', pos_);
    if (end == std::string::npos) Fail("unterminated text argument");
    Charge(end - pos_);
    std::string s = d_.substr(pos_, end - pos_);
    pos_ = end + 1;
    return s;
  }

  // ---- values ----
  PickleValuePtr New(PickleValuePtr v) {
    if (++values_ > lim_.max_values) Fail("more than " + std::to_string(lim_.max_values) + " values");
    if (v->kind == Kind::kList || v->kind == Kind::kDict || v->kind == Kind::kSet || v->kind == Kind::kTuple ||
        v->kind == Kind::kObject)
      containers_.push_back(v);
    return v;
  }
  void Push(PickleValuePtr v) {
    if (stack_.size() >= lim_.max_stack) Fail("stack deeper than " + std::to_string(lim_.max_stack));
    stack_.push_back(std::move(v));
  }
  PickleValuePtr Pop() {
    if (stack_.empty() || (!marks_.empty() && stack_.size() <= marks_.back())) Fail("stack underflow");
    PickleValuePtr v = std::move(stack_.back());
    stack_.pop_back();
    return v;
  }
  PickleValuePtr& Top() {
    if (stack_.empty() || (!marks_.empty() && stack_.size() <= marks_.back())) Fail("stack underflow");
    return stack_.back();
  }
  std::vector<PickleValuePtr> PopMark() {
    if (marks_.empty()) Fail("no MARK on the stack");
    const size_t m = marks_.back();
    marks_.pop_back();
    std::vector<PickleValuePtr> items(stack_.begin() + m, stack_.end());
    stack_.resize(m);
    return items;
  }
  PickleValuePtr Tuple(std::vector<PickleValuePtr> items) {
    auto t = New(PickleValue::Make(Kind::kTuple));
    t->items = std::move(items);
    return t;
  }
  void Memo(uint64_t key) {
    if (stack_.empty()) Fail("memo store with an empty stack");
    if (memo_.size() >= lim_.max_memo && !memo_.count(key))
      Fail("more than " + std::to_string(lim_.max_memo) + " memo entries");
    memo_[key] = stack_.back();
  }
  PickleValuePtr MemoGet(uint64_t key) {
    auto it = memo_.find(key);
    if (it == memo_.end()) Fail("memo key " + std::to_string(key) + " was never stored");
    return it->second;
  }
  void SetItems(PickleValue& d, std::vector<PickleValuePtr>& kv) {
    if (kv.size() % 2) Fail("odd number of items for SETITEMS");
    if (d.kind != Kind::kDict) Fail("SETITEM(S) on " + d.Describe());
    // Python dict semantics: an existing str/int key is overwritten in place. A hash index
    // per dict keeps this O(1) per key (a linear scan would let a file with millions of
    // keys run for hours).
    auto key_of = [this](const PickleValue& k) {
      Charge(k.s.size() + 24);
      return k.kind == Kind::kString ? "s" + k.s : "i" + std::to_string(k.i);
    };
    auto indexable = [](const PickleValue& k) { return k.kind == Kind::kString || k.kind == Kind::kInt; };
    DictIndex& index = dict_index_[&d];
    auto rebuild = [&] {
      index.pos.clear();
      for (size_t n = 0; n < d.dict.size(); ++n)
        if (indexable(*d.dict[n].first)) index.pos.emplace(key_of(*d.dict[n].first), n);
      index.size = d.dict.size();
    };
    if (index.size != d.dict.size()) rebuild();
    for (size_t k = 0; k < kv.size(); k += 2) {
      if (indexable(*kv[k])) {
        const std::string key = key_of(*kv[k]);
        auto found = index.pos.find(key);
        if (found != index.pos.end()) {
          const bool in_range = found->second < d.dict.size();
          const PickleValue* old = in_range ? d.dict[found->second].first.get() : nullptr;
          if (!old || old->kind != kv[k]->kind || old->s != kv[k]->s || old->i != kv[k]->i) {
            rebuild();  // stale (reused address): index again, then look up again
            found = index.pos.find(key);
          }
        }
        if (found != index.pos.end()) {
          d.dict[found->second].second = kv[k + 1];
          continue;
        }
        index.pos.emplace(key, d.dict.size());
      }
      d.dict.emplace_back(kv[k], kv[k + 1]);
      index.size = d.dict.size();
    }
  }

  // A global's value ("module.name"), its text charged and its parts bounded in length.
  PickleValuePtr MakeGlobal(const std::string& module, const std::string& name) {
    if (module.size() > lim_.max_global_name || name.size() > lim_.max_global_name)
      Fail("global name of " + std::to_string(module.size()) + " + " + std::to_string(name.size()) +
           " bytes (at most " + std::to_string(lim_.max_global_name) + " each)");
    Charge(module.size() + name.size() + 1);
    return PickleValue::Global(module, name);
  }

  void Append(PickleValue& list, std::vector<PickleValuePtr>& items) {
    if (list.kind != Kind::kList && list.kind != Kind::kSet) Fail("APPEND(S)/ADDITEMS on " + list.Describe());
    for (auto& v : items) list.items.push_back(v);
  }
  // Decimal text of a protocol-0 INT / LONG argument; fails on junk or > 64 bits.
  int64_t TextInt(const std::string& l, const char* op) const {
    try {
      size_t used = 0;
      const long long v = std::stoll(l, &used);
      if (used == l.size()) return v;
    } catch (const std::exception&) {}
    Fail(std::string("bad or too large ") + op + " text");
  }
  static int64_t SignedLE(const std::string& b) {
    if (b.empty()) return 0;
    uint64_t v = 0;
    for (size_t k = 0; k < b.size(); ++k) v |= uint64_t(static_cast<unsigned char>(b[k])) << (8 * k);
    if (b.size() < 8 && (static_cast<unsigned char>(b.back()) & 0x80)) v |= ~uint64_t(0) << (8 * b.size());
    return static_cast<int64_t>(v);
  }
  // Runs a caller hook; its errors are reported with the source and byte offset.
  template <typename F>
  PickleValuePtr Hook(F&& f) {
    try {
      return f();
    } catch (const std::exception& e) {
      const std::string what = e.what();
      if (what.rfind(source_, 0) == 0) throw;  // already names the input
      Fail(what);
    }
  }
  PickleValuePtr Reduce(const PickleValuePtr& callable, const PickleValuePtr& args, const char* op) {
    if (callable->kind != Kind::kGlobal)
      Fail(std::string(op) + " on " + callable->Describe() + " (only allow-listed globals)");
    if (args->kind != Kind::kTuple) Fail(std::string(op) + " arguments are " + args->Describe());
    PickleValuePtr r = hooks_.reduce ? Hook([&] { return hooks_.reduce(callable->s, *args); }) : nullptr;
    if (!r) Fail("refused to call " + callable->s + ": it is not on the allow-list");
    return New(r);
  }

  // Returns the height of the sub-tree at `v` (1 for a leaf); fails on a cycle or when a
  // height exceeds max_depth. `state` memoises heights (-1 while a node is on the path), so
  // shared sub-trees are visited once and the recursion is at most max_depth deep.
  int CheckAcyclic(const PickleValue& v, int depth, std::unordered_map<const PickleValue*, int>& state) {
    if (v.items.empty() && v.dict.empty()) return 1;
    if (depth > lim_.max_depth) Fail("nesting deeper than " + std::to_string(lim_.max_depth));
    auto it = state.find(&v);
    if (it != state.end()) {
      if (it->second < 0) Fail("reference cycle in pickle data");
      return it->second;
    }
    state[&v] = -1;
    int h = 0;
    for (const auto& c : v.items) h = std::max(h, CheckAcyclic(*c, depth + 1, state));
    for (const auto& [k, c] : v.dict) {
      h = std::max(h, CheckAcyclic(*k, depth + 1, state));
      h = std::max(h, CheckAcyclic(*c, depth + 1, state));
    }
    if (h + 1 > lim_.max_depth) Fail("nesting deeper than " + std::to_string(lim_.max_depth));
    state[&v] = h + 1;
    return h + 1;
  }

  void Step(unsigned char op) {
    switch (op) {
      case pickle_op::kProto: {
        const unsigned p = Byte();
        if (p > 5) Fail("unsupported pickle protocol " + std::to_string(p));
        return;
      }
      case pickle_op::kFrame:
        UInt(8);
        return;  // FRAME: just a length hint
      case pickle_op::kMark:
        marks_.push_back(stack_.size());
        return;
      case pickle_op::kPop:
        Pop();
        return;
      case pickle_op::kPopMark:
        PopMark();
        return;
      case pickle_op::kDup:
        Push(Top());
        return;
      case pickle_op::kNone:
        Push(New(PickleValue::None()));
        return;
      case pickle_op::kNewTrue:
        Push(New(PickleValue::Bool(true)));
        return;
      case pickle_op::kNewFalse:
        Push(New(PickleValue::Bool(false)));
        return;
      case pickle_op::kBinInt:
        Push(New(PickleValue::Int(static_cast<int32_t>(UInt(4)))));
        return;
      case pickle_op::kBinInt1:
        Push(New(PickleValue::Int(static_cast<int64_t>(UInt(1)))));
        return;
      case pickle_op::kBinInt2:
        Push(New(PickleValue::Int(static_cast<int64_t>(UInt(2)))));
        return;
      case pickle_op::kLong1: {
        const uint64_t n = Byte();
        if (n > 8) Fail("integer of " + std::to_string(n) + " bytes does not fit in 64 bits");
        Push(New(PickleValue::Int(SignedLE(Bytes(n)))));
        return;
      }
      case pickle_op::kLong4: {
        const uint64_t n = UInt(4);
        if (n > 8) Fail("integer of " + std::to_string(n) + " bytes does not fit in 64 bits");
        Push(New(PickleValue::Int(SignedLE(Bytes(n)))));
        return;
      }
      case pickle_op::kInt: {  // INT (text)
        const std::string l = Line();
        if (l == "01" || l == "00") {
          Push(New(PickleValue::Bool(l == "01")));
          return;
        }
        Push(New(PickleValue::Int(TextInt(l, "INT"))));
        return;
      }
      case pickle_op::kLong: {  // LONG (text), e.g. "12L"
        std::string l = Line();
        if (!l.empty() && l.back() == 'L') l.pop_back();
        Push(New(PickleValue::Int(TextInt(l, "LONG"))));
        return;
      }
      case pickle_op::kBinFloat: {  // BINFLOAT, big-endian double
        Need(8);
        uint64_t bits = 0;
        for (int k = 0; k < 8; ++k) bits = (bits << 8) | static_cast<unsigned char>(d_[pos_ + k]);
        pos_ += 8;
        double f;
        std::memcpy(&f, &bits, 8);
        Push(New(PickleValue::Float(f)));
        return;
      }
      case pickle_op::kFloat: {  // FLOAT (text)
        const std::string l = Line();
        try {
          Push(New(PickleValue::Float(std::stod(l))));
        } catch (const std::exception&) {
          Fail("bad FLOAT text");
        }
        return;
      }
      case pickle_op::kBinUnicode:
        Push(New(PickleValue::String(Bytes(UInt(4)))));
        return;
      case pickle_op::kShortBinUnicode:
        Push(New(PickleValue::String(Bytes(UInt(1)))));
        return;
      case pickle_op::kBinUnicode8:
        Push(New(PickleValue::String(Bytes(UInt(8)))));
        return;
      case pickle_op::kUnicode:
        Push(New(PickleValue::String(Line())));
        return;  // raw-unicode-escape, ASCII subset
      case pickle_op::kBinBytes:
        Push(New(PickleValue::Bytes(Bytes(UInt(4)))));
        return;
      case pickle_op::kShortBinBytes:
        Push(New(PickleValue::Bytes(Bytes(UInt(1)))));
        return;
      case pickle_op::kBinBytes8:
        Push(New(PickleValue::Bytes(Bytes(UInt(8)))));
        return;
      case pickle_op::kByteArray8:
        Push(New(PickleValue::Bytes(Bytes(UInt(8)))));
        return;  // BYTEARRAY8
      // Python-2 str (numpy files written by py2, read with encoding='latin1'): bytes.
      case pickle_op::kBinString:
        Push(New(PickleValue::Bytes(Bytes(UInt(4)))));
        return;
      case pickle_op::kShortBinString:
        Push(New(PickleValue::Bytes(Bytes(UInt(1)))));
        return;
      case pickle_op::kEmptyTuple:
        Push(Tuple({}));
        return;
      case pickle_op::kTuple:
        Push(Tuple(PopMark()));
        return;
      case pickle_op::kTuple1: {
        auto a = Pop();
        Push(Tuple({a}));
        return;
      }
      case pickle_op::kTuple2: {
        auto b = Pop(), a = Pop();
        Push(Tuple({a, b}));
        return;
      }
      case pickle_op::kTuple3: {
        auto c = Pop(), b = Pop(), a = Pop();
        Push(Tuple({a, b, c}));
        return;
      }
      case pickle_op::kEmptyList:
        Push(New(PickleValue::Make(Kind::kList)));
        return;
      case pickle_op::kList: {
        auto l = New(PickleValue::Make(Kind::kList));
        l->items = PopMark();
        Push(l);
        return;
      }
      case pickle_op::kEmptyDict:
        Push(New(PickleValue::Make(Kind::kDict)));
        return;
      case pickle_op::kDict: {
        auto items = PopMark();
        auto d = New(PickleValue::Make(Kind::kDict));
        SetItems(*d, items);
        Push(d);
        return;
      }
      case pickle_op::kEmptySet:
        Push(New(PickleValue::Make(Kind::kSet)));
        return;
      case pickle_op::kFrozenSet: {
        auto s = New(PickleValue::Make(Kind::kSet));
        s->items = PopMark();
        Push(s);
        return;
      }
      case pickle_op::kAppend: {
        std::vector<PickleValuePtr> v{Pop()};
        Append(*Top(), v);
        return;
      }
      case pickle_op::kAppends:
      case pickle_op::kAddItems: {  // APPENDS, ADDITEMS
        auto items = PopMark();
        Append(*Top(), items);
        return;
      }
      case pickle_op::kSetItem: {
        auto v = Pop(), k = Pop();
        std::vector<PickleValuePtr> kv{k, v};
        SetItems(*Top(), kv);
        return;
      }
      case pickle_op::kSetItems: {
        auto kv = PopMark();
        SetItems(*Top(), kv);
        return;
      }
      case pickle_op::kPut: {
        const std::string l = Line();
        try {
          Memo(std::stoull(l));
        } catch (const std::invalid_argument&) {
          Fail("bad PUT index");
        }
        return;
      }
      case pickle_op::kBinPut:
        Memo(UInt(1));
        return;
      case pickle_op::kLongBinPut:
        Memo(UInt(4));
        return;
      case pickle_op::kMemoize:
        Memo(memo_.size());
        return;  // MEMOIZE
      case pickle_op::kGet: {
        const std::string l = Line();
        try {
          Push(MemoGet(std::stoull(l)));
        } catch (const std::invalid_argument&) {
          Fail("bad GET index");
        }
        return;
      }
      case pickle_op::kBinGet:
        Push(MemoGet(UInt(1)));
        return;
      case pickle_op::kLongBinGet:
        Push(MemoGet(UInt(4)));
        return;
      case pickle_op::kGlobal: {  // GLOBAL "module\nname\n"
        const std::string module = Line();
        const std::string name = Line();
        Push(New(MakeGlobal(module, name)));
        return;
      }
      case pickle_op::kStackGlobal: {
        auto name = Pop(), module = Pop();
        if (module->kind != Kind::kString || name->kind != Kind::kString) Fail("STACK_GLOBAL needs two strings");
        Push(New(MakeGlobal(module->s, name->s)));
        return;
      }
      case pickle_op::kReduce: {
        auto args = Pop(), callable = Pop();
        Push(Reduce(callable, args, "REDUCE"));
        return;
      }
      case pickle_op::kNewObj: {  // NEWOBJ cls.__new__(cls, *args)
        auto args = Pop(), cls = Pop();
        Push(Reduce(cls, args, "NEWOBJ"));
        return;
      }
      case pickle_op::kNewObjEx: {  // NEWOBJ_EX
        auto kwargs = Pop(), args = Pop(), cls = Pop();
        if (kwargs->kind != Kind::kDict || !kwargs->dict.empty())
          Fail("NEWOBJ_EX with keyword arguments is not supported");
        Push(Reduce(cls, args, "NEWOBJ_EX"));
        return;
      }
      case pickle_op::kBuild: {
        auto state = Pop();
        auto obj = Pop();
        PickleValuePtr r = hooks_.build ? Hook([&] { return hooks_.build(obj, *state); }) : nullptr;
        if (!r) Fail("refused BUILD (setstate) on " + obj->Describe());
        Push(New(r));
        return;
      }
      case pickle_op::kBinPersId: {
        auto pid = Pop();
        PickleValuePtr r = hooks_.persistent_load ? Hook([&] { return hooks_.persistent_load(*pid); }) : nullptr;
        if (!r) Fail("refused persistent id " + pid->Describe());
        Push(New(r));
        return;
      }
      case pickle_op::kPersId:
        Fail("text persistent ids (PERSID) are not supported");
      case pickle_op::kInst:
        Fail("INST opcode (old-style class instantiation) is refused");
      case pickle_op::kObj:
        Fail("OBJ opcode (old-style class instantiation) is refused");
      case pickle_op::kExt1:
      case pickle_op::kExt2:
      case pickle_op::kExt4:
        Fail("extension registry opcodes (EXT1/2/4) are refused");
      case pickle_op::kNextBuffer:
      case pickle_op::kReadOnlyBuffer:
        Fail("out-of-band buffers (protocol 5) are not supported");
      case pickle_op::kString:
        Fail("protocol-0 STRING opcode is not supported");
      default: {
        char buf[8];
        std::snprintf(buf, sizeof buf, "0x%02x", op);
        Fail(std::string("unknown opcode ") + buf);
      }
    }
  }
};

}  // namespace

PickleValuePtr Unpickle(const std::string& data, const PickleHooks& hooks, const std::string& source,
                        const PickleLimits& limits) {
  Unpickler u(data, hooks, source, limits);
  return u.Run();
}

PickleValuePtr UnpickleAt(const std::string& data, size_t* offset, const PickleHooks& hooks, const std::string& source,
                          const PickleLimits& limits) {
  if (*offset > data.size()) throw std::invalid_argument(source + ": pickle offset past the end");
  Unpickler u(data, hooks, source, limits, *offset);
  PickleValuePtr v = u.Run();
  *offset = u.position();
  return v;
}

}  // namespace dedode::io
