#include "dedode/io/pickle.h"

#include <gtest/gtest.h>

#include <filesystem>
#include <string>

#include "dedode/util/test_util.h"

namespace dedode::io {
namespace {

using Kind = PickleValue::Kind;
using namespace std::string_literals;

using test::BinUnicode;
using test::U32;

// No hooks: nothing may be called.
PickleValuePtr Plain(const std::string& data) { return Unpickle(data, PickleHooks{}, "test"); }

std::string ErrorOf(const std::string& data, const PickleHooks& hooks = {}) {
  try {
    Unpickle(data, hooks, "crafted.pkl");
  } catch (const std::runtime_error& e) {
    return e.what();
  }
  return "";
}

TEST(Pickle, BasicValues) {
  // {'a': [1, -2, 300, 70000, 1.5, True, None], 'b': ('x', b'yz')} in protocol 2.
  std::string p = "\x80\x02}q\x00("s + BinUnicode("a") + "](K\x01J" + U32(uint32_t(-2)) + "M\x2c\x01J" + U32(70000) +
                  "G\x3f\xf8\x00\x00\x00\x00\x00\x00\x88Ne"s + BinUnicode("b") + BinUnicode("x") + "C\x02yz\x86u.";
  PickleValuePtr v = Plain(p);
  ASSERT_EQ(v->kind, Kind::kDict);
  ASSERT_EQ(v->dict.size(), 2u);
  PickleValuePtr a = v->Get("a");
  ASSERT_TRUE(a && a->kind == Kind::kList);
  ASSERT_EQ(a->items.size(), 7u);
  EXPECT_EQ(a->items[0]->i, 1);
  EXPECT_EQ(a->items[1]->i, -2);
  EXPECT_EQ(a->items[2]->i, 300);
  EXPECT_EQ(a->items[3]->i, 70000);
  EXPECT_DOUBLE_EQ(a->items[4]->f, 1.5);
  EXPECT_TRUE(a->items[5]->b);
  EXPECT_EQ(a->items[6]->kind, Kind::kNone);
  PickleValuePtr b = v->Get("b");
  ASSERT_TRUE(b && b->kind == Kind::kTuple);
  EXPECT_EQ(b->items[0]->s, "x");
  EXPECT_EQ(b->items[1]->kind, Kind::kBytes);
  EXPECT_EQ(b->items[1]->s, "yz");
}

TEST(Pickle, MemoAndLong1) {
  // [big, big] via memo; LONG1 of 5 bytes = 2^32 + 1, LONG1 negative -1.
  std::string p =
      "\x80\x02](\x8a\x05\x01\x00\x00\x00\x01q\x01h\x01\x8a\x01\xff"
      "e."s;
  PickleValuePtr v = Plain(p);
  ASSERT_EQ(v->items.size(), 3u);
  EXPECT_EQ(v->items[0]->i, (int64_t(1) << 32) + 1);
  EXPECT_EQ(v->items[1].get(), v->items[0].get());
  EXPECT_EQ(v->items[2]->i, -1);
}

TEST(Pickle, RefusesOsSystemWithoutExecuting) {
  const std::string marker = test::TempDir() + "/pwned";
  // The classic: GLOBAL 'os system', ('touch <marker>',), REDUCE.
  const std::string p =
      "\x80\x02"
      "cos\nsystem\n" +
      BinUnicode("touch " + marker) + "\x85R.";
  const std::string err = ErrorOf(p);
  EXPECT_NE(err.find("os.system"), std::string::npos) << err;
  EXPECT_NE(err.find("allow-list"), std::string::npos) << err;
  EXPECT_NE(err.find("crafted.pkl"), std::string::npos) << err;
  EXPECT_FALSE(std::filesystem::exists(marker));
  // Same through STACK_GLOBAL (protocol 4) and posix.system.
  const std::string p4 =
      "\x80\x04"
      "\x8c\x05posix\x8c\x06system\x93" +
      BinUnicode("touch " + marker) + "\x85R.";
  EXPECT_NE(ErrorOf(p4).find("posix.system"), std::string::npos);
  EXPECT_FALSE(std::filesystem::exists(marker));
}

TEST(Pickle, RefusesEvalExecAndBuild) {
  for (const char* g : {"builtins\neval\n", "builtins\nexec\n", "__builtin__\ngetattr\n", "subprocess\nPopen\n"}) {
    const std::string p = std::string(
                              "\x80\x02"
                              "c") +
                          g + BinUnicode("1+1") + "\x85R.";
    const std::string err = ErrorOf(p);
    EXPECT_NE(err.find("refused"), std::string::npos) << err;
  }
  // NEWOBJ on a global and BUILD without a hook are refused too.
  EXPECT_NE(ErrorOf("\x80\x02"
                    "cos\n_wrap_close\n)\x81.")
                .find("refused"),
            std::string::npos);
  EXPECT_NE(ErrorOf("\x80\x02}}b.").find("refused BUILD"), std::string::npos);
  // INST / OBJ / EXT opcodes.
  EXPECT_NE(ErrorOf("\x80\x02(ios\nsystem\n.").find("INST"), std::string::npos);
  EXPECT_NE(ErrorOf("\x80\x02\x82\x01.").find("EXT"), std::string::npos);
}

TEST(Pickle, ResourceBounds) {
  // Nested-list bomb: 100000 x EMPTY_LIST then APPEND chains.
  std::string deep = "\x80\x02";
  for (int i = 0; i < 100000; ++i) deep += "]";
  for (int i = 0; i < 99999; ++i) deep += "a";
  deep += ".";
  EXPECT_NE(ErrorOf(deep).find("nesting deeper"), std::string::npos) << ErrorOf(deep);
  // Memo abuse: GET of an index never stored; self-referencing list (cycle).
  EXPECT_NE(ErrorOf("\x80\x02h\x07.").find("never stored"), std::string::npos);
  EXPECT_NE(ErrorOf("\x80\x02]q\x00h\x00"
                    "a."s)
                .find("cycle"),
            std::string::npos);
  // Huge BINUNICODE / BINBYTES lengths.
  EXPECT_NE(ErrorOf("\x80\x02X\xff\xff\xff\x7f"
                    "abc.")
                .find("remain"),
            std::string::npos);
  EXPECT_NE(ErrorOf(std::string("\x80\x02\x8e\xff\xff\xff\xff\xff\xff\xff\x7f", 11) + ".").find("remain"),
            std::string::npos);
  // Truncated input, stack underflow, empty input, bad protocol.
  EXPECT_NE(ErrorOf("\x80\x02]").find("truncated"), std::string::npos);
  EXPECT_NE(ErrorOf("\x80\x02"
                    "a.")
                .find("underflow"),
            std::string::npos);
  EXPECT_NE(ErrorOf("").find("truncated"), std::string::npos);
  EXPECT_NE(ErrorOf("\x80\x09.").find("protocol"), std::string::npos);
  // Stack limit.
  PickleLimits small;
  small.max_stack = 1000;
  std::string many = "\x80\x02";
  for (int i = 0; i < 2000; ++i) many += "N";
  many += ".";
  test::ExpectError<std::runtime_error>([&] { Unpickle(many, {}, "x", small); }, {"stack deeper"});
}

// Found by fuzz_npy (a 2026-12-21 ten-minute run): ~57,000 TUPLE1 opcodes nest tuples
// before any depth check, and a POP then dropped the last reference to the nest, whose
// recursive destruction overflowed the stack (ASan: stack-overflow in ~shared_ptr). The
// values now free their children without recursion, here 300,000 levels deep.
TEST(Pickle, DroppingADeepNestDoesNotRecurse) {
  std::string deep = "\x80\x02N";
  deep += std::string(300000, '\x85');  // TUPLE1: (((None,),),)...
  deep += "0N.";                        // POP the nest, push None, STOP
  const PickleValuePtr v = Unpickle(deep, {}, "deep.pkl");
  EXPECT_TRUE(v->is(PickleValue::Kind::kNone));
  // The same nest kept until the end is refused by the depth check, and freed likewise.
  std::string kept = "\x80\x02N" + std::string(300000, '\x85') + ".";
  EXPECT_NE(ErrorOf(kept).find("nesting deeper"), std::string::npos) << ErrorOf(kept);
  // A nest built by hand (no unpickler) is freed without recursion too.
  PickleValuePtr root = PickleValue::None();
  for (int i = 0; i < 300000; ++i) {
    PickleValuePtr t = PickleValue::Make(PickleValue::Kind::kList);
    t->items.push_back(std::move(root));
    root = std::move(t);
  }
  root.reset();
}

TEST(Pickle, HooksSeeArguments) {
  PickleHooks hooks;
  std::string seen;
  hooks.reduce = [&](const std::string& g, const PickleValue& args) -> PickleValuePtr {
    seen = g;
    if (g != "collections.OrderedDict") return nullptr;
    EXPECT_EQ(args.items.size(), 0u);
    return PickleValue::Make(Kind::kDict);
  };
  PickleValuePtr v = Unpickle(
      "\x80\x02"
      "ccollections\nOrderedDict\nq\x00)R"s +
          BinUnicode("k") + "K\x05s.",
      hooks, "t");
  EXPECT_EQ(seen, "collections.OrderedDict");
  ASSERT_EQ(v->kind, Kind::kDict);
  EXPECT_EQ(v->Get("k")->i, 5);
}

}  // namespace
}  // namespace dedode::io
