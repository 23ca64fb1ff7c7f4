// The CDR reader and writer on their own, against hand-built byte strings.
#include "datasets/bag/cdr.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstring>
#include <string>
#include <vector>

#include "core/geometry/error.h"

namespace oanbv::bag {
namespace {

using Bytes = std::vector<uint8_t>;

// One struct of every kind of field, laid out by hand below:
//   uint8 a; uint16 b; uint32 c; uint8 d; float64 e; string s; int16[] seq;
//   float32[2] fixed; bool flag; int64 g
// Offsets are counted from the first byte after the 4-byte header.
Bytes Sample(bool little) {
  auto order = [&](Bytes be) {
    if (little) std::reverse(be.begin(), be.end());
    return be;
  };
  Bytes out = {0x00, static_cast<uint8_t>(little ? 0x01 : 0x00), 0x00, 0x00};
  auto put = [&](const Bytes& b) { out.insert(out.end(), b.begin(), b.end()); };
  put({0x7f});                                                   // a at 0
  put({0x00});                                                   // pad to 2
  put(order({0x12, 0x34}));                                      // b at 2
  put(order({0xde, 0xad, 0xbe, 0xef}));                          // c at 4
  put({0x05});                                                   // d at 8
  put(Bytes(7, 0x00));                                           // pad to 16
  put(order({0x3f, 0xf8, 0, 0, 0, 0, 0, 0}));                    // e = 1.5 at 16
  put(order({0, 0, 0, 4}));                                      // s length 4 at 24
  put({'a', 'b', 'c', 0});                                       // "abc\0" at 28
  put(order({0, 0, 0, 3}));                                      // seq count 3 at 32
  put(order({0xff, 0xfe}));                                      // -2 at 36
  put(order({0x00, 0x07}));                                      // 7
  put(order({0x80, 0x00}));                                      // -32768
  put({0x00, 0x00});                                             // pad to 44
  put(order({0x40, 0x20, 0, 0}));                                // 2.5f at 44
  put(order({0xc0, 0x80, 0, 0}));                                // -4.0f at 48
  put({0x01});                                                   // flag at 52
  put(Bytes(3, 0x00));                                           // pad to 56
  put(order({0xff, 0xff, 0xff, 0xff, 0xff, 0xff, 0xff, 0xfd}));  // g = -3 at 56
  return out;
}

struct SampleValues {
  uint8_t a;
  uint16_t b;
  uint32_t c;
  uint8_t d;
  double e;
  std::string s;
  std::vector<int16_t> seq;
  float fixed[2];
  bool flag;
  int64_t g;
};

SampleValues ReadSample(const Bytes& bytes) {
  CdrReader r(bytes.data(), bytes.size(), "sample");
  SampleValues v;
  v.a = r.U8("a");
  v.b = r.U16("b");
  v.c = r.U32("c");
  v.d = r.U8("d");
  v.e = r.F64("e");
  v.s = r.String("s");
  v.seq = r.Sequence<int16_t>("seq");
  r.Array("fixed", v.fixed, 2);
  v.flag = r.Bool("flag");
  v.g = r.I64("g");
  return v;
}

void WriteSample(CdrWriter& w) {
  w.U8(0x7f);
  w.U16(0x1234);
  w.U32(0xdeadbeef);
  w.U8(5);
  w.F64(1.5);
  w.String("abc");
  w.Sequence(std::vector<int16_t>{-2, 7, -32768});
  const float fixed[2] = {2.5f, -4.0f};
  w.Array(fixed, 2);
  w.Bool(true);
  w.I64(-3);
}

void ExpectSample(const SampleValues& v) {
  EXPECT_EQ(v.a, 0x7f);
  EXPECT_EQ(v.b, 0x1234);
  EXPECT_EQ(v.c, 0xdeadbeefu);
  EXPECT_EQ(v.d, 5);
  EXPECT_EQ(v.e, 1.5);
  EXPECT_EQ(v.s, "abc");
  EXPECT_EQ(v.seq, (std::vector<int16_t>{-2, 7, -32768}));
  EXPECT_EQ(v.fixed[0], 2.5f);
  EXPECT_EQ(v.fixed[1], -4.0f);
  EXPECT_TRUE(v.flag);
  EXPECT_EQ(v.g, -3);
}

TEST(CdrReader, ReadsLittleEndianAlignedFromTheHeaderEnd) {
  const Bytes bytes = Sample(true);
  ASSERT_EQ(bytes.size(), 4u + 64u);
  CdrReader r(bytes.data(), bytes.size(), "sample");
  EXPECT_EQ(r.endian(), CdrEndian::kLittle);
  ExpectSample(ReadSample(bytes));
}

TEST(CdrReader, ReadsBigEndian) {
  const Bytes bytes = Sample(false);
  CdrReader r(bytes.data(), bytes.size(), "sample");
  EXPECT_EQ(r.endian(), CdrEndian::kBig);
  ExpectSample(ReadSample(bytes));
}

TEST(CdrReader, AlignmentCountsFromTheByteAfterTheHeader) {
  // uint8 then uint64: the uint64 starts at body offset 8 (absolute 12),
  // not at absolute 8, which would be the answer if the header counted.
  Bytes bytes = {0x00, 0x01, 0x00, 0x00, 0xaa, 0, 0, 0, 0, 0, 0, 0, 1, 2, 3, 4, 5, 6, 7, 8};
  CdrReader r(bytes.data(), bytes.size(), "m");
  EXPECT_EQ(r.U8("a"), 0xaa);
  EXPECT_EQ(r.U64("b"), 0x0807060504030201ull);
  EXPECT_EQ(r.offset(), bytes.size());
  EXPECT_EQ(r.remaining(), 0u);
}

TEST(CdrReader, AnEmptySequenceDoesNotAlign) {
  // float64[] with no elements, then a uint32: the uint32 follows the count.
  Bytes bytes = {0x00, 0x01, 0x00, 0x00, 0, 0, 0, 0, 0x2a, 0, 0, 0};
  CdrReader r(bytes.data(), bytes.size(), "m");
  EXPECT_TRUE(r.Sequence<double>("d").empty());
  EXPECT_EQ(r.U32("after"), 42u);
}

TEST(CdrWriter, WritesTheHandBuiltBytesInBothEndiannesses) {
  for (const bool little : {true, false}) {
    CdrWriter w(little ? CdrEndian::kLittle : CdrEndian::kBig);
    WriteSample(w);
    EXPECT_EQ(w.data(), Sample(little)) << (little ? "little" : "big") << "-endian";
  }
  CdrWriter defaults;
  defaults.U8(1);
  EXPECT_EQ(defaults.data(), (Bytes{0x00, 0x01, 0x00, 0x00, 0x01}));
}

TEST(CdrReader, Strings) {
  CdrWriter w;
  w.String("");
  w.String("frame");
  w.StringSequence({"elevation", "", "variance"});
  const Bytes bytes = w.Take();
  // "" is length 1 and the NUL.
  EXPECT_EQ(Bytes(bytes.begin() + 4, bytes.begin() + 9), (Bytes{1, 0, 0, 0, 0}));
  CdrReader r(bytes.data(), bytes.size(), "m");
  EXPECT_EQ(r.String("empty"), "");
  EXPECT_EQ(r.String("frame_id"), "frame");
  EXPECT_EQ(r.StringSequence("layers"), (std::vector<std::string>{"elevation", "", "variance"}));

  // A length of 0 (no NUL at all) reads as "".
  const Bytes zero = {0x00, 0x01, 0x00, 0x00, 0, 0, 0, 0};
  CdrReader z(zero.data(), zero.size(), "m");
  EXPECT_EQ(z.String("s"), "");
}

TEST(CdrReader, AStringWithoutItsNulIsRefused) {
  const Bytes bytes = {0x00, 0x01, 0x00, 0x00, 3, 0, 0, 0, 'a', 'b', 'c'};
  CdrReader r(bytes.data(), bytes.size(), "topic /x");
  try {
    r.String("frame_id");
    FAIL() << "no throw";
  } catch (const InputError& e) {
    EXPECT_EQ(e.where(), "topic /x");
    EXPECT_EQ(e.field(), "frame_id");
    EXPECT_NE(std::string(e.what()).find("NUL"), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("at byte 8"), std::string::npos) << e.what();
  }
}

TEST(CdrReader, NestedSequencesAndFixedArrays) {
  // struct Row { uint16[] cells; float64[3] xyz; } Row[] rows; string tail
  CdrWriter w(CdrEndian::kBig);
  w.SequenceLength(3);
  for (int i = 0; i < 3; ++i) {
    std::vector<uint16_t> cells(static_cast<size_t>(i), static_cast<uint16_t>(100 + i));
    w.Sequence(cells);
    const double xyz[3] = {i + 0.5, -i * 2.0, 1e-9 * i};
    w.Array(xyz, 3);
  }
  w.String("tail");
  const Bytes bytes = w.Take();
  CdrReader r(bytes.data(), bytes.size(), "m");
  const uint32_t rows = r.SequenceLength("rows", 4 + 24);
  ASSERT_EQ(rows, 3u);
  for (uint32_t i = 0; i < rows; ++i) {
    const auto cells = r.Sequence<uint16_t>("rows.cells");
    EXPECT_EQ(cells, std::vector<uint16_t>(i, static_cast<uint16_t>(100 + i)));
    double xyz[3];
    r.Array("rows.xyz", xyz, 3);
    EXPECT_EQ(xyz[0], i + 0.5);
    EXPECT_EQ(xyz[1], -2.0 * i);
    EXPECT_EQ(xyz[2], 1e-9 * i);
  }
  EXPECT_EQ(r.String("tail"), "tail");
  EXPECT_EQ(r.remaining(), 0u);
}

TEST(CdrReader, EveryTruncationThrowsAndNeverReadsOutOfBounds) {
  for (const bool little : {true, false}) {
    const Bytes full = Sample(little);
    for (size_t n = 0; n < full.size(); ++n) {
      // A copy of exactly n bytes, so a read past it is an out-of-bounds
      // read a sanitizer build reports.
      const Bytes prefix(full.begin(), full.begin() + static_cast<std::ptrdiff_t>(n));
      EXPECT_THROW(ReadSample(prefix), InputError) << n << " of " << full.size() << " bytes";
    }
    EXPECT_NO_THROW(ReadSample(full));
  }
}

TEST(CdrReader, AHugeSequenceCountIsRefusedBeforeAllocating) {
  // 0xfffffff0 float64 would be 32 GiB: a reader that allocated first would
  // die or throw std::bad_alloc, not InputError.
  const Bytes bytes = {0x00, 0x01, 0x00, 0x00, 0xf0, 0xff, 0xff, 0xff, 1, 2, 3, 4, 5, 6, 7, 8};
  {
    CdrReader r(bytes.data(), bytes.size(), "m");
    try {
      r.Sequence<double>("data");
      FAIL() << "no throw";
    } catch (const InputError& e) {
      EXPECT_EQ(e.field(), "data");
      EXPECT_NE(std::string(e.what()).find("cannot fit"), std::string::npos) << e.what();
    }
  }
  {
    CdrReader r(bytes.data(), bytes.size(), "m");
    EXPECT_THROW(r.SequenceLength("transforms", 72), InputError);
  }
  {
    CdrReader r(bytes.data(), bytes.size(), "m");
    EXPECT_THROW(r.StringSequence("layers"), InputError);
  }
  // A count that fits exactly is accepted.
  const Bytes fits = {0x00, 0x01, 0x00, 0x00, 2, 0, 0, 0, 1, 0, 0, 0, 2, 0, 0, 0};
  CdrReader r(fits.data(), fits.size(), "m");
  EXPECT_EQ(r.Sequence<uint32_t>("data"), (std::vector<uint32_t>{1, 2}));
}

TEST(CdrReader, RefusesOtherEncapsulations) {
  const std::vector<std::pair<Bytes, std::string>> cases = {
      {{0x00, 0x03, 0x00, 0x00, 0, 0, 0, 0}, "PL_CDR"},
      {{0x00, 0x02, 0x00, 0x00, 0, 0, 0, 0}, "PL_CDR"},
      {{0x00, 0x07, 0x00, 0x00, 0, 0, 0, 0}, "XCDR2"},
      {{0x00, 0x0b, 0x00, 0x00, 0, 0, 0, 0}, "XCDR2"},
      {{0x01, 0x01, 0x00, 0x00, 0, 0, 0, 0}, "01 01"},
      {{0x00, 0x01, 0x00}, "shorter"},
      {{}, "shorter"},
  };
  for (const auto& [bytes, expect] : cases) {
    try {
      CdrReader r(bytes.data(), bytes.size(), "bag.mcap: /topic");
      FAIL() << "accepted " << expect;
    } catch (const InputError& e) {
      EXPECT_EQ(e.field(), "encapsulation");
      EXPECT_NE(std::string(e.what()).find(expect), std::string::npos) << e.what();
    }
  }
}

TEST(CdrReader, AnErrorNamesTheFieldAndTheOffset) {
  CdrWriter w;
  w.U32(1);
  w.F64(2.0);
  Bytes bytes = w.Take();
  bytes.pop_back();
  CdrReader r(bytes.data(), bytes.size(), "/tf message 3");
  r.U32("count");
  try {
    r.F64("transforms[0].transform.translation.x");
    FAIL() << "no throw";
  } catch (const InputError& e) {
    EXPECT_EQ(std::string(e.what()),
              "/tf message 3: field 'transforms[0].transform.translation.x': at byte 12: "
              "message truncated: 8 bytes needed, 7 remain");
  }
}

TEST(CdrWriter, RoundTripsEveryPrimitiveInBothEndiannesses) {
  for (const CdrEndian endian : {CdrEndian::kLittle, CdrEndian::kBig}) {
    CdrWriter w(endian);
    w.Bool(false);
    w.I8(-7);
    w.I16(-12345);
    w.U16(65535);
    w.I32(-2000000000);
    w.U32(4000000000u);
    w.I64(-9000000000000000000ll);
    w.U64(18000000000000000000ull);
    w.F32(-0.15625f);
    w.F64(std::nextafter(1.0, 2.0));
    w.ByteSequence({1, 2, 255});
    w.Sequence(std::vector<double>{NAN, -0.0});
    const Bytes bytes = w.Take();
    CdrReader r(bytes.data(), bytes.size(), "m");
    EXPECT_EQ(r.endian(), endian);
    EXPECT_FALSE(r.Bool("a"));
    EXPECT_EQ(r.I8("b"), -7);
    EXPECT_EQ(r.I16("c"), -12345);
    EXPECT_EQ(r.U16("d"), 65535);
    EXPECT_EQ(r.I32("e"), -2000000000);
    EXPECT_EQ(r.U32("f"), 4000000000u);
    EXPECT_EQ(r.I64("g"), -9000000000000000000ll);
    EXPECT_EQ(r.U64("h"), 18000000000000000000ull);
    EXPECT_EQ(r.F32("i"), -0.15625f);
    EXPECT_EQ(r.F64("j"), std::nextafter(1.0, 2.0));
    EXPECT_EQ(r.ByteSequence("k"), (Bytes{1, 2, 255}));
    const auto l = r.Sequence<double>("l");
    ASSERT_EQ(l.size(), 2u);
    EXPECT_TRUE(std::isnan(l[0]));
    EXPECT_TRUE(std::signbit(l[1]));
    EXPECT_EQ(r.remaining(), 0u);
  }
}

}  // namespace
}  // namespace oanbv::bag
