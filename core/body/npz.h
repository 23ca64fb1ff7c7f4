// A minimal reader for NumPy .npz archives (a zip of .npy members), enough
// for an SMPL model conversion: members stored or deflate-compressed (zlib),
// zip64 sizes, and .npy v1-v3 headers of little-endian float32, float64,
// int32, int64 or uint32 arrays in C order. Other members may be present
// (strings, pickled objects); they only fail when read.
#pragma once

#include <cstdint>
#include <map>
#include <string>
#include <vector>

namespace oanbv {

// One decoded array. Values are widened to double (exact for every int32 /
// uint32 and for int64 up to 2^53).
struct NpyArray {
  std::string dtype;           // as in the header, e.g. "<f8", "<i4"
  std::vector<int64_t> shape;  // C order; empty for a scalar
  std::vector<double> data;    // prod(shape) values, C order

  int64_t size() const;  // product of the shape (1 for a scalar)
  int ndim() const { return static_cast<int>(shape.size()); }
  // "(6890, 3)" for messages.
  std::string ShapeString() const;
};

// What an archive may declare before anything is allocated for it. Each
// member's declared sizes are checked against these and against the bytes
// that can produce them (deflate expands at most 1032:1) before inflating.
struct NpzReadOptions {
  uint64_t max_file_bytes = 2ull << 30;    // the .npz file itself (SMPL models are 40-250 MB)
  uint64_t max_member_bytes = 1ull << 30;  // one member, uncompressed (1 GiB)
};

// Parses one .npy byte string. `where` names it in errors (InputError). The
// shape is checked against the bytes present before the array is allocated.
NpyArray ParseNpy(const std::string& bytes, const std::string& where);

class NpzArchive {
 public:
  // Reads the archive's directory. Throws InputError(path, "", ...) if the
  // file cannot be read or is not a zip archive.
  static NpzArchive Open(const std::string& path, const NpzReadOptions& options = NpzReadOptions());
  // Same from bytes already in memory; `where` names them in errors.
  static NpzArchive FromBytes(std::string bytes, const std::string& where,
                              const NpzReadOptions& options = NpzReadOptions());

  // Array names (member names without ".npy"), sorted.
  std::vector<std::string> Keys() const;
  bool Has(const std::string& key) const;
  // Decompresses, CRC-checks and parses one member. Throws InputError
  // (where, key, ...) for a missing key or a corrupt/unsupported member.
  NpyArray Read(const std::string& key) const;
  const std::string& where() const { return where_; }

 private:
  struct Member {
    uint16_t method = 0;  // 0 stored, 8 deflate
    uint32_t crc32 = 0;
    uint64_t compressed_size = 0;
    uint64_t uncompressed_size = 0;
    uint64_t local_header_offset = 0;
  };
  std::string where_;
  NpzReadOptions options_;
  std::string bytes_;
  std::map<std::string, Member> members_;
};

}  // namespace oanbv
