#include "datasets/bag/cdr.h"

#include <cassert>
#include <cstdio>
#include <cstring>
#include <limits>
#include <stdexcept>
#include <utility>

#include "core/geometry/error.h"

namespace oanbv::bag {
namespace {

// The CDR header is counted out of the alignment (the body starts at 0).
constexpr size_t kHeaderBytes = 4;

CdrEndian HostEndian() {
  const uint16_t probe = 1;
  uint8_t first;
  std::memcpy(&first, &probe, 1);
  return first == 1 ? CdrEndian::kLittle : CdrEndian::kBig;
}

void SwapEach(uint8_t* p, size_t element_size, size_t n) {
  if (element_size == 1) return;
  for (size_t i = 0; i < n; ++i, p += element_size)
    for (size_t a = 0, b = element_size - 1; a < b; ++a, --b) std::swap(p[a], p[b]);
}

const char* KindName(uint8_t kind) {
  switch (kind) {
    case 0x02:
      return "PL_CDR_BE (parameter list)";
    case 0x03:
      return "PL_CDR_LE (parameter list)";
    case 0x06:
      return "CDR2_BE (XCDR2)";
    case 0x07:
      return "CDR2_LE (XCDR2)";
    case 0x08:
      return "D_CDR2_BE (XCDR2 delimited)";
    case 0x09:
      return "D_CDR2_LE (XCDR2 delimited)";
    case 0x0a:
      return "PL_CDR2_BE (XCDR2 parameter list)";
    case 0x0b:
      return "PL_CDR2_LE (XCDR2 parameter list)";
    default:
      return "unknown";
  }
}

}  // namespace

CdrReader::CdrReader(const uint8_t* data, size_t size, std::string where)
    : data_(data), size_(size), where_(std::move(where)) {
  if (size_ < kHeaderBytes || data_ == nullptr)
    Fail("encapsulation", "message of " + std::to_string(size) +
                              " bytes is shorter than the 4-byte CDR encapsulation header");
  const uint8_t kind = data_[1];
  if (data_[0] != 0 || (kind != 0x00 && kind != 0x01)) {
    char hex[8];
    std::snprintf(hex, sizeof(hex), "%02x %02x", data_[0], data_[1]);
    Fail("encapsulation", std::string("encapsulation kind ") + hex + " (" + KindName(kind) +
                              ") is not supported; expected plain CDR (00 00 big-endian or "
                              "00 01 little-endian) as ROS 2 writes it");
  }
  endian_ = kind == 0x01 ? CdrEndian::kLittle : CdrEndian::kBig;
  pos_ = kHeaderBytes;
}

void CdrReader::Fail(std::string_view field, const std::string& message) const {
  throw InputError(where_, std::string(field), "at byte " + std::to_string(pos_) + ": " + message);
}

void CdrReader::Need(std::string_view field, size_t bytes, const char* what) const {
  if (bytes > size_ - pos_)
    Fail(field, std::string("message truncated: ") + what + " needs " + std::to_string(bytes) +
                    " bytes, " + std::to_string(size_ - pos_) + " remain");
}

void CdrReader::Align(std::string_view field, size_t alignment) {
  const size_t body = pos_ - kHeaderBytes;
  const size_t pad = (alignment - body % alignment) % alignment;
  Need(field, pad, "alignment padding");
  pos_ += pad;
}

void CdrReader::ReadArray(std::string_view field, void* out, size_t element_size, size_t n) {
  if (n == 0) return;
  Align(field, element_size);
  if (n > (size_ - pos_) / element_size) {
    const std::string need =
        n == 1 ? std::to_string(element_size) + " bytes"
               : std::to_string(n) + " elements of " + std::to_string(element_size) + " bytes";
    Fail(field,
         "message truncated: " + need + " needed, " + std::to_string(size_ - pos_) + " remain");
  }
  const size_t bytes = n * element_size;
  std::memcpy(out, data_ + pos_, bytes);
  if (endian_ != HostEndian()) SwapEach(static_cast<uint8_t*>(out), element_size, n);
  pos_ += bytes;
}

bool CdrReader::Bool(std::string_view field) { return U8(field) != 0; }

std::string CdrReader::String(std::string_view field) {
  const uint32_t length = U32(field);
  if (length == 0) return std::string();
  Need(field, length, "string");
  if (data_[pos_ + length - 1] != 0)
    Fail(field, "string of length " + std::to_string(length) +
                    " does not end with the NUL its length counts");
  std::string s(reinterpret_cast<const char*>(data_ + pos_), length - 1);
  pos_ += length;
  return s;
}

uint32_t CdrReader::SequenceLength(std::string_view field, size_t min_element_bytes) {
  assert(min_element_bytes >= 1);
  const uint32_t count = U32(field);
  if (min_element_bytes == 0) min_element_bytes = 1;
  if (count > (size_ - pos_) / min_element_bytes)
    Fail(field, "sequence count " + std::to_string(count) + " cannot fit in the " +
                    std::to_string(size_ - pos_) + " bytes that remain (each element is at least " +
                    std::to_string(min_element_bytes) + " bytes)");
  return count;
}

std::vector<std::string> CdrReader::StringSequence(std::string_view field) {
  const uint32_t n = SequenceLength(field, 4);
  std::vector<std::string> out;
  out.reserve(n);
  for (uint32_t i = 0; i < n; ++i)
    out.push_back(String(std::string(field) + "[" + std::to_string(i) + "]"));
  return out;
}

CdrWriter::CdrWriter(CdrEndian endian) : endian_(endian) {
  buf_ = {0x00, static_cast<uint8_t>(endian == CdrEndian::kLittle ? 0x01 : 0x00), 0x00, 0x00};
}

void CdrWriter::Align(size_t alignment) {
  const size_t body = buf_.size() - kHeaderBytes;
  buf_.resize(buf_.size() + (alignment - body % alignment) % alignment, 0);
}

void CdrWriter::WriteArray(const void* v, size_t element_size, size_t n) {
  if (n == 0) return;
  Align(element_size);
  const size_t at = buf_.size();
  buf_.resize(at + n * element_size);
  std::memcpy(buf_.data() + at, v, n * element_size);
  if (endian_ != HostEndian()) SwapEach(buf_.data() + at, element_size, n);
}

void CdrWriter::String(std::string_view s) {
  SequenceLength(s.size() + 1);
  buf_.insert(buf_.end(), s.begin(), s.end());
  buf_.push_back(0);
}

void CdrWriter::SequenceLength(size_t n) {
  if (n > std::numeric_limits<uint32_t>::max())
    throw std::length_error("CDR sequence of " + std::to_string(n) +
                            " elements exceeds the uint32 count");
  U32(static_cast<uint32_t>(n));
}

void CdrWriter::StringSequence(const std::vector<std::string>& v) {
  SequenceLength(v.size());
  for (const std::string& s : v) String(s);
}

}  // namespace oanbv::bag
