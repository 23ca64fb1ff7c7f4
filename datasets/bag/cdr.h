// CDR as ROS 2 serializes a message (Fast DDS / rmw: plain CDR, XCDR1 final
// types): the one decoder and encoder of the bag importer, written once.
//
// Wire format:
// * A 4-byte encapsulation header: byte 0 is 0, byte 1 the kind (0x00 CDR
//   big-endian, 0x01 CDR little-endian), bytes 2-3 options (ignored).
//   Parameter-list (PL_CDR) and XCDR2 kinds are refused: ROS 2 does not
//   write them for .msg types and their layout differs.
// * Primitives aligned to their own size (1, 2, 4, 8), counted from the
//   first byte after the encapsulation header; padding bytes are skipped.
// * bool as one byte; string as uint32 length (the terminating NUL
//   included) then the bytes and the NUL; a length of 0 is read as "";
//   sequences (T[]) as uint32 count then the elements; fixed arrays (T[N])
//   as N elements without a count. A sequence or array of primitives aligns
//   once, before its first element (an empty one does not align).
// * Trailing bytes after the last field are allowed (DDS may pad).
//
// Errors: every read is bounds-checked. A malformed message throws
// InputError(where, field, "at byte N: ...") naming the field and the offset
// (from the start of the message, header included); nothing is read out of
// bounds and no sequence count is trusted before it is shown to fit in the
// bytes that remain.
#pragma once

#include <cstddef>
#include <cstdint>
#include <string>
#include <string_view>
#include <type_traits>
#include <vector>

namespace oanbv::bag {

enum class CdrEndian { kLittle, kBig };

class CdrReader {
 public:
  // Reads and checks the encapsulation header. `where` names the message
  // (topic and index, file...) in every error.
  CdrReader(const uint8_t* data, size_t size, std::string where);

  CdrEndian endian() const { return endian_; }
  const std::string& where() const { return where_; }
  size_t offset() const { return pos_; }  // from the start, header included
  size_t remaining() const { return size_ - pos_; }

  bool Bool(std::string_view field);  // any non-zero byte is true
  uint8_t U8(std::string_view field) { return Primitive<uint8_t>(field); }
  int8_t I8(std::string_view field) { return Primitive<int8_t>(field); }
  uint16_t U16(std::string_view field) { return Primitive<uint16_t>(field); }
  int16_t I16(std::string_view field) { return Primitive<int16_t>(field); }
  uint32_t U32(std::string_view field) { return Primitive<uint32_t>(field); }
  int32_t I32(std::string_view field) { return Primitive<int32_t>(field); }
  uint64_t U64(std::string_view field) { return Primitive<uint64_t>(field); }
  int64_t I64(std::string_view field) { return Primitive<int64_t>(field); }
  float F32(std::string_view field) { return Primitive<float>(field); }
  double F64(std::string_view field) { return Primitive<double>(field); }
  std::string String(std::string_view field);

  // A sequence's uint32 count. Refused when `count * min_element_bytes`
  // exceeds the bytes that remain, so a caller may reserve `count` elements
  // (min_element_bytes: the smallest serialized element, >= 1; a string
  // is at least 4 bytes, a struct the sum of its smallest fields).
  uint32_t SequenceLength(std::string_view field, size_t min_element_bytes);

  // n primitives without a count (a fixed array T[N], or the elements after
  // SequenceLength); byte-swapped to the host order.
  template <typename T>
  void Array(std::string_view field, T* out, size_t n) {
    static_assert(std::is_arithmetic_v<T> && !std::is_same_v<T, bool>);
    ReadArray(field, out, sizeof(T), n);
  }
  // A sequence of primitives (uint32 count, then the elements).
  template <typename T>
  std::vector<T> Sequence(std::string_view field) {
    static_assert(std::is_arithmetic_v<T> && !std::is_same_v<T, bool>);
    const uint32_t n = SequenceLength(field, sizeof(T));
    std::vector<T> out(n);
    ReadArray(field, out.data(), sizeof(T), n);
    return out;
  }
  // uint8[] as raw bytes.
  std::vector<uint8_t> ByteSequence(std::string_view field) { return Sequence<uint8_t>(field); }
  // string[].
  std::vector<std::string> StringSequence(std::string_view field);

  // Throws InputError(where, field, "at byte <offset>: message").
  [[noreturn]] void Fail(std::string_view field, const std::string& message) const;

 private:
  template <typename T>
  T Primitive(std::string_view field) {
    T v;
    ReadArray(field, &v, sizeof(T), 1);
    return v;
  }
  void Align(std::string_view field, size_t alignment);
  void Need(std::string_view field, size_t bytes, const char* what) const;
  void ReadArray(std::string_view field, void* out, size_t element_size, size_t n);

  const uint8_t* data_;
  size_t size_;
  size_t pos_ = 0;
  CdrEndian endian_ = CdrEndian::kLittle;
  std::string where_;
};

// Mirrors CdrReader: writes the encapsulation header (CDR_LE or CDR_BE,
// options 0), then each field aligned as CdrReader expects it, with zero
// padding bytes.
class CdrWriter {
 public:
  explicit CdrWriter(CdrEndian endian = CdrEndian::kLittle);

  void Bool(bool v) { U8(v ? 1 : 0); }
  void U8(uint8_t v) { Primitive(v); }
  void I8(int8_t v) { Primitive(v); }
  void U16(uint16_t v) { Primitive(v); }
  void I16(int16_t v) { Primitive(v); }
  void U32(uint32_t v) { Primitive(v); }
  void I32(int32_t v) { Primitive(v); }
  void U64(uint64_t v) { Primitive(v); }
  void I64(int64_t v) { Primitive(v); }
  void F32(float v) { Primitive(v); }
  void F64(double v) { Primitive(v); }
  void String(std::string_view s);
  // Throws std::length_error for n > UINT32_MAX.
  void SequenceLength(size_t n);

  template <typename T>
  void Array(const T* v, size_t n) {
    static_assert(std::is_arithmetic_v<T> && !std::is_same_v<T, bool>);
    WriteArray(v, sizeof(T), n);
  }
  template <typename T>
  void Sequence(const std::vector<T>& v) {
    SequenceLength(v.size());
    Array(v.data(), v.size());
  }
  void ByteSequence(const std::vector<uint8_t>& v) { Sequence(v); }
  void StringSequence(const std::vector<std::string>& v);

  const std::vector<uint8_t>& data() const { return buf_; }
  std::vector<uint8_t> Take() { return std::move(buf_); }

 private:
  template <typename T>
  void Primitive(T v) {
    WriteArray(&v, sizeof(T), 1);
  }
  void Align(size_t alignment);
  void WriteArray(const void* v, size_t element_size, size_t n);

  std::vector<uint8_t> buf_;
  CdrEndian endian_;
};

}  // namespace oanbv::bag
