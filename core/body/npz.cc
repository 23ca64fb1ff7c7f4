#include "core/body/npz.h"

#include <zlib.h>

#include <algorithm>
#include <cctype>
#include <cstring>
#include <fstream>
#include <limits>
#include <sstream>

#include "core/geometry/error.h"

namespace oanbv {
namespace {

// Little-endian readers with bounds checks (zip and .npy are little-endian).
uint64_t ReadLE(const std::string& b, uint64_t pos, int n) {
  uint64_t v = 0;
  for (int i = n - 1; i >= 0; --i) v = (v << 8) | static_cast<unsigned char>(b[pos + i]);
  return v;
}

constexpr uint32_t kLocalHeaderSig = 0x04034b50;
constexpr uint32_t kCentralHeaderSig = 0x02014b50;
constexpr uint32_t kEndOfCentralDirSig = 0x06054b50;
constexpr uint32_t kZip64EndSig = 0x06064b50;
constexpr uint32_t kZip64LocatorSig = 0x07064b50;

std::string StripNpy(const std::string& name) {
  if (name.size() > 4 && name.compare(name.size() - 4, 4, ".npy") == 0)
    return name.substr(0, name.size() - 4);
  return name;
}

// ---- .npy header: a Python dict literal such as
// {'descr': '<f8', 'fortran_order': False, 'shape': (6890, 3), }
struct NpyHeader {
  std::string descr;
  bool fortran_order = false;
  std::vector<int64_t> shape;
};

// Finds `'key':` in the dict and returns the position just after the colon.
size_t FindKey(const std::string& h, const std::string& key, const std::string& where) {
  for (const char q : {'\'', '"'}) {
    const std::string pattern = std::string(1, q) + key + std::string(1, q);
    size_t p = h.find(pattern);
    if (p == std::string::npos) continue;
    p += pattern.size();
    while (p < h.size() && std::isspace(static_cast<unsigned char>(h[p]))) ++p;
    if (p < h.size() && h[p] == ':') return p + 1;
  }
  throw InputError(where, "", "npy header has no '" + key + "' entry: " + h);
}

size_t SkipSpace(const std::string& h, size_t p) {
  while (p < h.size() && std::isspace(static_cast<unsigned char>(h[p]))) ++p;
  return p;
}

NpyHeader ParseHeader(const std::string& h, const std::string& where) {
  NpyHeader header;
  {
    size_t p = SkipSpace(h, FindKey(h, "descr", where));
    if (p >= h.size() || (h[p] != '\'' && h[p] != '"'))
      throw InputError(where, "",
                       "npy header 'descr' is not a string (structured dtypes are not supported)");
    const char q = h[p];
    const size_t end = h.find(q, p + 1);
    if (end == std::string::npos)
      throw InputError(where, "", "npy header 'descr' is not terminated");
    header.descr = h.substr(p + 1, end - p - 1);
  }
  {
    const size_t p = SkipSpace(h, FindKey(h, "fortran_order", where));
    if (h.compare(p, 4, "True") == 0) {
      header.fortran_order = true;
    } else if (h.compare(p, 5, "False") == 0) {
      header.fortran_order = false;
    } else {
      throw InputError(where, "", "npy header 'fortran_order' is neither True nor False");
    }
  }
  {
    size_t p = SkipSpace(h, FindKey(h, "shape", where));
    if (p >= h.size() || h[p] != '(')
      throw InputError(where, "", "npy header 'shape' is not a tuple");
    ++p;
    while (true) {
      p = SkipSpace(h, p);
      if (p >= h.size()) throw InputError(where, "", "npy header 'shape' is not terminated");
      if (h[p] == ')') break;
      if (!std::isdigit(static_cast<unsigned char>(h[p])))
        throw InputError(where, "", "npy header 'shape' has a non-integer entry");
      int64_t v = 0;
      while (p < h.size() && std::isdigit(static_cast<unsigned char>(h[p]))) {
        if (v > (std::numeric_limits<int64_t>::max() - 9) / 10)
          throw InputError(where, "", "npy header 'shape' entry is too large");
        v = v * 10 + (h[p] - '0');
        ++p;
      }
      if (p < h.size() && h[p] == 'L') ++p;  // Python 2 long literal
      header.shape.push_back(v);
      p = SkipSpace(h, p);
      if (p < h.size() && h[p] == ',') ++p;
    }
  }
  return header;
}

}  // namespace

int64_t NpyArray::size() const {
  // A zero dimension makes the product 0 even when the others would overflow.
  for (const int64_t d : shape)
    if (d == 0) return 0;
  int64_t n = 1;
  for (const int64_t d : shape) n *= d;
  return n;
}

std::string NpyArray::ShapeString() const {
  std::ostringstream s;
  s << "(";
  for (size_t i = 0; i < shape.size(); ++i) s << (i ? ", " : "") << shape[i];
  if (shape.size() == 1) s << ",";
  s << ")";
  return s.str();
}

NpyArray ParseNpy(const std::string& bytes, const std::string& where) {
  static const char kMagic[] = "\x93NUMPY";
  if (bytes.size() < 10 || bytes.compare(0, 6, kMagic, 6) != 0)
    throw InputError(where, "", "not a .npy array (bad magic string)");
  const int major = static_cast<unsigned char>(bytes[6]);
  uint64_t header_len = 0, header_start = 0;
  if (major == 1) {
    header_len = ReadLE(bytes, 8, 2);
    header_start = 10;
  } else if (major == 2 || major == 3) {
    if (bytes.size() < 12) throw InputError(where, "", "truncated .npy header");
    header_len = ReadLE(bytes, 8, 4);
    header_start = 12;
  } else {
    throw InputError(where, "", "unsupported .npy format version " + std::to_string(major));
  }
  if (header_start + header_len > bytes.size())
    throw InputError(where, "", "truncated .npy header");
  const NpyHeader header = ParseHeader(bytes.substr(header_start, header_len), where);

  NpyArray array;
  array.dtype = header.descr;
  array.shape = header.shape;
  if (header.fortran_order)
    throw InputError(where, "",
                     "array is in Fortran order; save it in C order (np.ascontiguousarray)");
  // '|' marks single-byte types; only the listed little-endian types are supported.
  const std::string& d = header.descr;
  int item = 0;
  char kind = 0;
  if (d.size() == 3 && (d[0] == '<' || d[0] == '=')) {
    kind = d[1];
    item = d[2] - '0';
  }
  const bool ok = (kind == 'f' && (item == 4 || item == 8)) ||
                  (kind == 'i' && (item == 4 || item == 8)) || (kind == 'u' && item == 4);
  if (!ok)
    throw InputError(where, "",
                     "unsupported dtype '" + d +
                         "' (expected little-endian float32, float64, int32, int64 or uint32)");
  for (const int64_t dim : array.shape)
    if (dim < 0) throw InputError(where, "", "negative dimension in shape");
  // The product of the non-zero dimensions must be a count this process can
  // hold, even when a zero dimension makes the array empty.
  long double nonzero_ld = 1, count_ld = 1;
  for (const int64_t dim : array.shape) {
    count_ld *= static_cast<long double>(dim);
    if (dim != 0) nonzero_ld *= static_cast<long double>(dim);
  }
  if (nonzero_ld > static_cast<long double>(uint64_t{1} << 53))
    throw InputError(
        where, "", "npy header 'shape' " + array.ShapeString() + " declares more than 2^53 values");
  const uint64_t data_start = header_start + header_len;
  if (count_ld * item > static_cast<long double>(bytes.size() - data_start))
    throw InputError(where, "",
                     "truncated array data: shape " + array.ShapeString() + " needs " +
                         std::to_string(static_cast<uint64_t>(count_ld) * item) + " bytes, found " +
                         std::to_string(bytes.size() - data_start));
  const uint64_t count = static_cast<uint64_t>(array.size());
  array.data.resize(count);
  const char* p = bytes.data() + data_start;
  for (uint64_t i = 0; i < count; ++i, p += item) {
    if (kind == 'f' && item == 4) {
      float v;
      std::memcpy(&v, p, 4);
      array.data[i] = v;
    } else if (kind == 'f') {
      double v;
      std::memcpy(&v, p, 8);
      array.data[i] = v;
    } else if (kind == 'i' && item == 4) {
      int32_t v;
      std::memcpy(&v, p, 4);
      array.data[i] = v;
    } else if (kind == 'i') {
      int64_t v;
      std::memcpy(&v, p, 8);
      array.data[i] = static_cast<double>(v);
    } else {
      uint32_t v;
      std::memcpy(&v, p, 4);
      array.data[i] = v;
    }
  }
  return array;
}

NpzArchive NpzArchive::Open(const std::string& path, const NpzReadOptions& options) {
  std::ifstream f(path, std::ios::binary | std::ios::ate);
  if (!f) throw InputError(path, "", "cannot open file");
  const auto size = static_cast<uint64_t>(f.tellg());
  if (size > options.max_file_bytes)
    throw InputError(path, "",
                     "file has " + std::to_string(size) + " bytes, more than the limit of " +
                         std::to_string(options.max_file_bytes) + " (max_file_bytes)");
  f.seekg(0);
  std::ostringstream s;
  s << f.rdbuf();
  if (f.bad()) throw InputError(path, "", "read error");
  return FromBytes(s.str(), path, options);
}

NpzArchive NpzArchive::FromBytes(std::string bytes, const std::string& where,
                                 const NpzReadOptions& options) {
  NpzArchive archive;
  archive.where_ = where;
  archive.options_ = options;
  archive.bytes_ = std::move(bytes);
  const std::string& b = archive.bytes_;
  const uint64_t n = b.size();
  if (n < 22) throw InputError(where, "", "not a zip/.npz archive (file too short)");

  // 1. End of central directory: the last EOCD signature within the final
  // 22 + 65535 bytes (a zip comment may follow it).
  int64_t eocd = -1;
  const uint64_t lowest = n >= 22 + 65535 ? n - 22 - 65535 : 0;
  for (uint64_t p = n - 22 + 1; p-- > lowest;) {
    if (ReadLE(b, p, 4) == kEndOfCentralDirSig) {
      eocd = static_cast<int64_t>(p);
      break;
    }
  }
  if (eocd < 0)
    throw InputError(where, "", "not a zip/.npz archive (no end-of-central-directory record)");
  uint64_t entries = ReadLE(b, eocd + 10, 2);
  uint64_t cd_size = ReadLE(b, eocd + 12, 4);
  uint64_t cd_offset = ReadLE(b, eocd + 16, 4);
  if (entries == 0xFFFF || cd_size == 0xFFFFFFFF || cd_offset == 0xFFFFFFFF) {
    // 2. Zip64: the locator sits right before the EOCD and points at the
    // zip64 end record.
    if (eocd < 20 || ReadLE(b, eocd - 20, 4) != kZip64LocatorSig)
      throw InputError(where, "", "corrupt zip64 archive (no zip64 locator)");
    const uint64_t z64 = ReadLE(b, eocd - 20 + 8, 8);
    if (z64 > n || n - z64 < 56 || ReadLE(b, z64, 4) != kZip64EndSig)
      throw InputError(where, "", "corrupt zip64 archive (bad zip64 end record)");
    entries = ReadLE(b, z64 + 32, 8);
    cd_size = ReadLE(b, z64 + 40, 8);
    cd_offset = ReadLE(b, z64 + 48, 8);
  }
  if (cd_offset > n || cd_size > n - cd_offset)
    throw InputError(where, "", "corrupt archive (central directory outside the file; truncated?)");

  // 3. Central directory entries.
  uint64_t p = cd_offset;
  for (uint64_t e = 0; e < entries; ++e) {
    if (p + 46 > n || ReadLE(b, p, 4) != kCentralHeaderSig)
      throw InputError(where, "",
                       "corrupt archive (bad central directory entry " + std::to_string(e) + ")");
    Member m;
    const uint16_t flags = static_cast<uint16_t>(ReadLE(b, p + 8, 2));
    m.method = static_cast<uint16_t>(ReadLE(b, p + 10, 2));
    m.crc32 = static_cast<uint32_t>(ReadLE(b, p + 16, 4));
    m.compressed_size = ReadLE(b, p + 20, 4);
    m.uncompressed_size = ReadLE(b, p + 24, 4);
    const uint64_t name_len = ReadLE(b, p + 28, 2);
    const uint64_t extra_len = ReadLE(b, p + 30, 2);
    const uint64_t comment_len = ReadLE(b, p + 32, 2);
    m.local_header_offset = ReadLE(b, p + 42, 4);
    if (p + 46 + name_len + extra_len + comment_len > n)
      throw InputError(where, "", "corrupt archive (truncated central directory)");
    const std::string name = b.substr(p + 46, name_len);
    // Zip64 extended information: the 64-bit values, in this order, of the
    // fields whose 32-bit slot is 0xFFFFFFFF.
    uint64_t q = p + 46 + name_len;
    const uint64_t extra_end = q + extra_len;
    while (q + 4 <= extra_end) {
      const uint64_t id = ReadLE(b, q, 2), len = ReadLE(b, q + 2, 2);
      if (q + 4 + len > extra_end) break;
      if (id == 0x0001) {
        uint64_t r = q + 4;
        auto take = [&](uint64_t* field) {
          if (*field == 0xFFFFFFFF && r + 8 <= q + 4 + len) {
            *field = ReadLE(b, r, 8);
            r += 8;
          }
        };
        take(&m.uncompressed_size);
        take(&m.compressed_size);
        take(&m.local_header_offset);
      }
      q += 4 + len;
    }
    if (flags & 0x1) throw InputError(where, name, "encrypted zip members are not supported");
    archive.members_[StripNpy(name)] = m;
    p += 46 + name_len + extra_len + comment_len;
  }
  return archive;
}

std::vector<std::string> NpzArchive::Keys() const {
  std::vector<std::string> keys;
  for (const auto& [k, m] : members_) keys.push_back(k);
  return keys;
}

bool NpzArchive::Has(const std::string& key) const { return members_.count(key) > 0; }

NpyArray NpzArchive::Read(const std::string& key) const {
  const auto it = members_.find(key);
  if (it == members_.end()) {
    std::string have;
    for (const auto& [k, m] : members_) have += (have.empty() ? "" : ", ") + k;
    throw InputError(where_, key,
                     "missing array (archive has: " + (have.empty() ? "nothing" : have) + ")");
  }
  const Member& m = it->second;
  const std::string& b = bytes_;
  const uint64_t n = b.size();
  const uint64_t h = m.local_header_offset;
  if (h > n || n - h < 30 || ReadLE(b, h, 4) != kLocalHeaderSig)
    throw InputError(where_, key, "corrupt archive (bad local header)");
  const uint64_t start = h + 30 + ReadLE(b, h + 26, 2) + ReadLE(b, h + 28, 2);
  if (start > n || m.compressed_size > n - start)
    throw InputError(where_, key, "corrupt archive (member data runs past the end of the file)");

  if (m.uncompressed_size > options_.max_member_bytes)
    throw InputError(where_, key,
                     "member declares " + std::to_string(m.uncompressed_size) +
                         " uncompressed bytes, more than the limit of " +
                         std::to_string(options_.max_member_bytes) + " (max_member_bytes)");
  std::string raw;
  if (m.method == 0) {
    if (m.compressed_size != m.uncompressed_size)
      throw InputError(where_, key, "corrupt archive (stored member with differing sizes)");
    raw = b.substr(start, m.compressed_size);
  } else if (m.method == 8) {
    // Deflate expands at most 1032:1; a larger claim is a lie told to make
    // the reader allocate.
    if (m.uncompressed_size > m.compressed_size * 1032 + 1024)
      throw InputError(where_, key,
                       "member declares " + std::to_string(m.uncompressed_size) +
                           " uncompressed bytes, more than deflate can make of " +
                           std::to_string(m.compressed_size) + " compressed bytes");
    raw.resize(m.uncompressed_size);
    z_stream z{};
    if (inflateInit2(&z, -MAX_WBITS) != Z_OK) throw RuntimeError("zlib inflateInit2 failed");
    // Feed and drain in chunks no larger than uInt can count.
    uint64_t in_done = 0, out_done = 0;
    int rc = Z_OK;
    while (true) {
      const uint64_t in_chunk = std::min<uint64_t>(m.compressed_size - in_done, 1u << 30);
      const uint64_t out_chunk = std::min<uint64_t>(m.uncompressed_size - out_done, 1u << 30);
      z.next_in = reinterpret_cast<Bytef*>(const_cast<char*>(b.data() + start + in_done));
      z.avail_in = static_cast<uInt>(in_chunk);
      z.next_out = reinterpret_cast<Bytef*>(&raw[0] + out_done);
      z.avail_out = static_cast<uInt>(out_chunk);
      rc = inflate(&z, Z_NO_FLUSH);
      const uint64_t consumed = in_chunk - z.avail_in, produced = out_chunk - z.avail_out;
      in_done += consumed;
      out_done += produced;
      if (rc != Z_OK) break;
      if (consumed == 0 && produced == 0) {
        rc = Z_BUF_ERROR;  // no progress: input ended or output is full before the stream end
        break;
      }
    }
    inflateEnd(&z);
    if (rc != Z_STREAM_END || out_done != m.uncompressed_size)
      throw InputError(where_, key,
                       "corrupt archive (deflate stream is invalid or truncated: " +
                           std::string(z.msg ? z.msg : "size mismatch") + ")");
  } else {
    throw InputError(where_, key,
                     "unsupported zip compression method " + std::to_string(m.method) +
                         " (expected stored or deflate)");
  }
  uLong crc = crc32(0L, Z_NULL, 0);
  for (uint64_t off = 0; off < raw.size(); off += (1u << 30)) {
    const uint64_t len = std::min<uint64_t>(raw.size() - off, 1u << 30);
    crc = crc32(crc, reinterpret_cast<const Bytef*>(raw.data() + off), static_cast<uInt>(len));
  }
  if (static_cast<uint32_t>(crc) != m.crc32)
    throw InputError(where_, key, "corrupt archive (CRC-32 mismatch)");
  try {
    return ParseNpy(raw, "");
  } catch (const InputError& e) {
    throw InputError(where_, key, e.what());  // ParseNpy("") gives the bare message
  }
}

}  // namespace oanbv
