#include "datasets/bag/mcap.h"

#include <fcntl.h>
#include <lz4frame.h>
#include <sys/mman.h>
#include <sys/stat.h>
#include <unistd.h>
#include <zlib.h>
#include <zstd.h>

#include <algorithm>
#include <cerrno>
#include <cstdio>
#include <cstring>
#include <map>
#include <queue>
#include <string_view>
#include <tuple>

#include "core/geometry/error.h"

static_assert(__BYTE_ORDER__ == __ORDER_LITTLE_ENDIAN__,
              "MCAP is little-endian; this reader loads fields with memcpy");

namespace oanbv::bag {
namespace {

using namespace mcap;

constexpr uint64_t kProgressStep = 64ull << 20;
// Channel ids are uint16: per-file tables indexed by id.
constexpr size_t kChannelIds = 65536;
// Message: channel_id u16, sequence u32, log_time u64, publish_time u64.
constexpr uint64_t kMessagePrefix = 2 + 4 + 8 + 8;

const char* RecordName(uint8_t op) {
  switch (op) {
    case kHeader:
      return "Header";
    case kFooter:
      return "Footer";
    case kSchema:
      return "Schema";
    case kChannel:
      return "Channel";
    case kMessage:
      return "Message";
    case kChunk:
      return "Chunk";
    case kMessageIndex:
      return "MessageIndex";
    case kChunkIndex:
      return "ChunkIndex";
    case kAttachment:
      return "Attachment";
    case kAttachmentIndex:
      return "AttachmentIndex";
    case kStatistics:
      return "Statistics";
    case kMetadata:
      return "Metadata";
    case kMetadataIndex:
      return "MetadataIndex";
    case kSummaryOffset:
      return "SummaryOffset";
    case kDataEnd:
      return "DataEnd";
    default:
      return "unknown record";
  }
}

std::string Hex32(uint32_t v) {
  char s[16];
  std::snprintf(s, sizeof(s), "0x%08x", v);
  return s;
}

template <typename T>
T Load(const uint8_t* p) {
  T v;
  std::memcpy(&v, p, sizeof(T));
  return v;
}

// Where a record sits, for error messages: a file offset, and for records
// inside a chunk also the offset within the chunk's uncompressed records.
struct Where {
  const std::string* path;
  uint64_t offset;
  uint64_t in_chunk = UINT64_MAX;
  std::string Text(const char* record) const {
    std::string s = std::string(record) + " at offset " + std::to_string(offset);
    if (in_chunk != UINT64_MAX)
      s = std::string(record) + " at byte " + std::to_string(in_chunk) +
          " of the records of the chunk at offset " + std::to_string(offset);
    return s;
  }
};

// Bounds-checked reads of one record's fields (spec: Serialization).
class Fields {
 public:
  Fields(const uint8_t* p, uint64_t n, const Where& where, uint8_t op)
      : p_(p), end_(p + n), where_(where), op_(op) {}
  uint8_t U8(const char* f) { return Take<uint8_t>(f); }
  uint16_t U16(const char* f) { return Take<uint16_t>(f); }
  uint32_t U32(const char* f) { return Take<uint32_t>(f); }
  uint64_t U64(const char* f) { return Take<uint64_t>(f); }
  TimeNs Time(const char* f) {
    const uint64_t t = U64(f);
    if (t > static_cast<uint64_t>(kTimeMax)) Fail(f, "time " + std::to_string(t) + " out of range");
    return static_cast<TimeNs>(t);
  }
  std::string_view Bytes(uint64_t n, const char* f) {
    Need(n, f);
    std::string_view v(reinterpret_cast<const char*>(p_), n);
    p_ += n;
    return v;
  }
  std::string String(const char* f) { return std::string(Bytes(U32(f), f)); }
  // Map / Array: a uint32 byte length, then entries of `entry` bytes each.
  Fields Group(uint64_t entry, const char* f) {
    const uint32_t n = U32(f);
    if (n % entry != 0)
      Fail(f,
           "byte length " + std::to_string(n) + " is not a multiple of " + std::to_string(entry));
    std::string_view v = Bytes(n, f);
    return Fields(reinterpret_cast<const uint8_t*>(v.data()), n, where_, op_);
  }
  uint64_t left() const { return static_cast<uint64_t>(end_ - p_); }
  [[noreturn]] void Fail(const char* field, const std::string& what) const {
    throw InputError(*where_.path, std::string(RecordName(op_)) + "." + field,
                     where_.Text(RecordName(op_)) + ": " + what);
  }

 private:
  void Need(uint64_t n, const char* f) const {
    if (n > left())
      Fail(f, "needs " + std::to_string(n) + " bytes, the record has " + std::to_string(left()) +
                  " left");
  }
  template <typename T>
  T Take(const char* f) {
    Need(sizeof(T), f);
    const T v = Load<T>(p_);
    p_ += sizeof(T);
    return v;
  }
  const uint8_t* p_;
  const uint8_t* end_;
  Where where_;
  uint8_t op_;
};

// The whole file, mapped read-only: the summary path touches only the pages
// it reads, and a scan reads at memory speed without copies.
class MappedFile {
 public:
  explicit MappedFile(const std::string& path) : path_(path) {
    const int fd = ::open(path.c_str(), O_RDONLY | O_CLOEXEC);
    if (fd < 0) throw InputError(path, "", std::string("cannot open: ") + std::strerror(errno));
    struct stat st {};
    if (::fstat(fd, &st) != 0 || !S_ISREG(st.st_mode)) {
      ::close(fd);
      throw InputError(path, "", "not a regular file");
    }
    size_ = static_cast<uint64_t>(st.st_size);
    if (size_ > 0) {
      void* p = ::mmap(nullptr, size_, PROT_READ, MAP_PRIVATE, fd, 0);
      if (p == MAP_FAILED) {
        const int err = errno;
        ::close(fd);
        throw RuntimeError(path + ": mmap failed: " + std::strerror(err));
      }
      data_ = static_cast<const uint8_t*>(p);
    }
    ::close(fd);
  }
  ~MappedFile() {
    if (data_) ::munmap(const_cast<uint8_t*>(data_), size_);
  }
  MappedFile(const MappedFile&) = delete;
  MappedFile& operator=(const MappedFile&) = delete;
  const uint8_t* data() const { return data_; }
  uint64_t size() const { return size_; }
  const std::string& path() const { return path_; }
  void Advise(int advice) const {
    if (data_) ::madvise(const_cast<uint8_t*>(data_), size_, advice);
  }
  // Drops the pages of [0, end) from this process (they stay in the page
  // cache), so a scan of a large file does not grow the resident set.
  void Release(uint64_t end) const {
    const uint64_t page = static_cast<uint64_t>(::sysconf(_SC_PAGESIZE));
    end = end / page * page;
    if (data_ && end > 0) ::madvise(const_cast<uint8_t*>(data_), end, MADV_DONTNEED);
  }

 private:
  std::string path_;
  const uint8_t* data_ = nullptr;
  uint64_t size_ = 0;
};

struct SchemaInfo {
  std::string name, encoding, data;
  bool operator==(const SchemaInfo& o) const {
    return name == o.name && encoding == o.encoding && data == o.data;
  }
};

struct ChannelInfo {
  uint16_t schema_id = 0;
  std::string topic, encoding;
  bool operator==(const ChannelInfo& o) const {
    return schema_id == o.schema_id && topic == o.topic && encoding == o.encoding;
  }
};

// A unit a read decompresses or walks: one chunk, or one run of messages
// stored outside chunks (unchunked files).
struct Block {
  size_t file = 0;
  bool is_chunk = true;
  uint64_t offset = 0;  // the chunk record, or the first record of the run
  uint64_t end = 0;     // one past the chunk record, or the run's last record
  TimeNs start_ns = 0, end_ns = 0;
  bool channels_known = false;
  std::vector<uint16_t> channels;  // sorted, when known
};

struct ChunkHeader {
  TimeNs start_ns = 0, end_ns = 0;
  uint64_t uncompressed_size = 0;
  uint32_t uncompressed_crc = 0;
  std::string compression;
  const uint8_t* records = nullptr;
  uint64_t records_size = 0;
};

struct FileState {
  std::unique_ptr<MappedFile> map;
  std::string profile;
  std::map<uint16_t, SchemaInfo> schemas;
  std::map<uint16_t, ChannelInfo> channels;
  std::vector<uint64_t> channel_counts;  // by channel id
  std::vector<int32_t> channel_topic;    // by channel id: index into topics, -1 none
  TimeNs start_ns = 0, end_ns = 0;
  uint64_t message_count = 0;
  bool indexed = false;
};

// A growable buffer that is not zero-filled (decompression overwrites it).
struct Buffer {
  std::unique_ptr<uint8_t[]> data;
  uint64_t capacity = 0;
  uint8_t* Reserve(uint64_t n) {
    if (n > capacity) {
      data.reset(new uint8_t[n]);
      capacity = n;
    }
    return data.get();
  }
};

// One message of a loaded block.
struct MessageRef {
  TimeNs log_ns, publish_ns;
  const uint8_t* data;
  uint64_t size;
  int32_t topic;
};

// A block being merged: its buffer, its wanted messages in log-time order,
// and the next one to hand out.
struct Loaded {
  Buffer buffer;
  std::vector<MessageRef> messages;
  size_t next = 0;
  size_t file = 0;
  uint64_t offset = 0;
};

class McapReader : public BagReader {
 public:
  McapReader(const std::vector<std::string>& files, const std::string& bag_path,
             const BagReadOptions& options)
      : options_(options) {
    summary_.path = bag_path;
    summary_.storage = "mcap";
    summary_.files = files;
    summary_.indexed = true;
    for (const auto& path : files) {
      files_.emplace_back();
      FileState& f = files_.back();
      f.map = std::make_unique<MappedFile>(path);
      f.channel_counts.assign(kChannelIds, 0);
      summary_.bytes += f.map->size();
      Open(files_.size() - 1);
      summary_.indexed = summary_.indexed && f.indexed;
    }
    if (!files_.empty()) summary_.profile = files_.front().profile;
    BuildTopics();
    std::sort(blocks_.begin(), blocks_.end(), [](const Block& a, const Block& b) {
      return std::tie(a.start_ns, a.file, a.offset) < std::tie(b.start_ns, b.file, b.offset);
    });
  }

  const BagSummary& Summary() const override { return summary_; }

  void Read(const ReadFilter& filter, const MessageCallback& on_message,
            const ProgressCallback& progress) override;

 private:
  // --- opening ---
  void Open(size_t file);
  bool ReadSummarySection(size_t file, uint64_t summary_start, uint64_t footer_offset);
  void Scan(size_t file, uint64_t end);
  void AddSchema(FileState& f, uint16_t id, SchemaInfo s, const Fields& at);
  void AddChannel(FileState& f, uint16_t id, ChannelInfo c, const Fields& at);
  void ParseSchemaOrChannel(FileState& f, uint8_t op, const uint8_t* p, uint64_t n,
                            const Where& where);
  void BuildTopics();

  // --- chunks ---
  ChunkHeader ParseChunk(const FileState& f, uint64_t offset, uint64_t length);
  // The chunk's uncompressed records: in the map, or decompressed into `buf`.
  const uint8_t* DecodeChunk(const FileState& f, uint64_t offset, const ChunkHeader& h,
                             Buffer* buf);

  // Parses a Message record's fixed fields.
  static void ParseMessageHead(const uint8_t* p, uint64_t n, const Fields& at, uint16_t* channel,
                               TimeNs* log_ns, TimeNs* publish_ns);

  void LoadBlock(const Block& b, const ReadFilter& filter, const std::vector<char>& wanted_topic,
                 Loaded* out);
  void CollectMessages(const FileState& f, const uint8_t* p, uint64_t n, const Where& base,
                       bool in_chunk, TimeNs chunk_start, TimeNs chunk_end,
                       const ReadFilter& filter, const std::vector<char>& wanted_topic,
                       Loaded* out);

  BagReadOptions options_;
  BagSummary summary_;
  std::vector<FileState> files_;
  std::vector<Block> blocks_;  // sorted by (start_ns, file, offset)
  Buffer scan_buffer_;
  // Owned by unique_ptrs so that a constructor that throws frees them too.
  struct FreeZstd {
    void operator()(ZSTD_DCtx* c) const { ZSTD_freeDCtx(c); }
  };
  struct FreeLz4 {
    void operator()(LZ4F_dctx* c) const { LZ4F_freeDecompressionContext(c); }
  };
  std::unique_ptr<ZSTD_DCtx, FreeZstd> zstd_;
  std::unique_ptr<LZ4F_dctx, FreeLz4> lz4_;
  std::vector<std::unique_ptr<Loaded>> pool_;
};

// Spec: Magic, Header, Footer. The footer is the fixed-size record before
// the closing magic.
void McapReader::Open(size_t file) {
  FileState& f = files_[file];
  const std::string& path = f.map->path();
  const uint8_t* d = f.map->data();
  const uint64_t size = f.map->size();
  if (size < sizeof(kMagic) || std::memcmp(d, kMagic, sizeof(kMagic)) != 0)
    throw InputError(path, "magic",
                     "bad magic at offset 0: not an MCAP file (expected \\x89MCAP0\\r\\n)");
  const uint64_t min_size = 2 * sizeof(kMagic) + kRecordPrefix + kFooterRecordSize;
  if (size < min_size)
    throw InputError(path, "",
                     "truncated: " + std::to_string(size) + " bytes, an MCAP file has at least " +
                         std::to_string(min_size) + " (offset " + std::to_string(size) + ")");
  if (std::memcmp(d + size - sizeof(kMagic), kMagic, sizeof(kMagic)) != 0)
    throw InputError(path, "magic",
                     "no MCAP magic at the end (offset " + std::to_string(size - sizeof(kMagic)) +
                         "): the file is truncated or was not closed by its writer");

  // Header: the first record.
  {
    const uint64_t at = sizeof(kMagic);
    const uint8_t op = d[at];
    const uint64_t len = Load<uint64_t>(d + at + 1);
    if (op != kHeader)
      throw InputError(
          path, "Header",
          "the first record (offset 8) is " + std::string(RecordName(op)) + ", expected Header");
    if (len > size - at - kRecordPrefix)
      throw InputError(
          path, "Header",
          "Header at offset 8: length " + std::to_string(len) + " runs past the end of the file");
    Fields h(d + at + kRecordPrefix, len, Where{&path, at}, kHeader);
    f.profile = h.String("profile");
  }

  const uint64_t footer_offset = size - sizeof(kMagic) - kFooterRecordSize;
  if (d[footer_offset] != kFooter || Load<uint64_t>(d + footer_offset + 1) != 20)
    throw InputError(path, "Footer",
                     "no Footer record at offset " + std::to_string(footer_offset) +
                         " (before the closing magic): the file is truncated or corrupt");
  Fields footer(d + footer_offset + kRecordPrefix, 20, Where{&path, footer_offset}, kFooter);
  const uint64_t summary_start = footer.U64("summary_start");
  footer.U64("summary_offset_start");
  const uint32_t summary_crc = footer.U32("summary_crc");

  if (summary_start != 0) {
    if (summary_start < sizeof(kMagic) + kRecordPrefix || summary_start > footer_offset)
      footer.Fail("summary_start", "summary_start " + std::to_string(summary_start) +
                                       " is outside the file's records [8, " +
                                       std::to_string(footer_offset) + "]");
    // Spec: Footer. summary_crc covers the summary section up to and
    // including the footer's summary_offset_start field.
    if (options_.check_crc && summary_crc != 0) {
      const uint64_t crc_end = footer_offset + kRecordPrefix + 16;
      const uint32_t crc = mcap::Crc32(0, d + summary_start, crc_end - summary_start);
      if (crc != summary_crc)
        throw InputError(path, "Footer.summary_crc",
                         "summary CRC mismatch (summary at offset " +
                             std::to_string(summary_start) + ", footer at offset " +
                             std::to_string(footer_offset) + "): stored " + Hex32(summary_crc) +
                             ", computed " + Hex32(crc));
    }
    if (ReadSummarySection(file, summary_start, footer_offset)) {
      f.indexed = true;
      return;
    }
  }
  Scan(file, summary_start != 0 ? summary_start : footer_offset);
}

void McapReader::AddSchema(FileState& f, uint16_t id, SchemaInfo s, const Fields& at) {
  if (id == 0) at.Fail("id", "schema id 0 is reserved for channels without a schema");
  auto [it, inserted] = f.schemas.emplace(id, std::move(s));
  if (!inserted && !(it->second == s))
    at.Fail("id", "schema " + std::to_string(id) + " is defined twice, differently");
}

void McapReader::AddChannel(FileState& f, uint16_t id, ChannelInfo c, const Fields& at) {
  auto [it, inserted] = f.channels.emplace(id, std::move(c));
  if (!inserted && !(it->second == c))
    at.Fail("id", "channel " + std::to_string(id) + " is defined twice, differently");
}

void McapReader::ParseSchemaOrChannel(FileState& f, uint8_t op, const uint8_t* p, uint64_t n,
                                      const Where& where) {
  Fields r(p, n, where, op);
  if (op == kSchema) {
    const uint16_t id = r.U16("id");
    SchemaInfo s;
    s.name = r.String("name");
    s.encoding = r.String("encoding");
    s.data = r.String("data");
    AddSchema(f, id, std::move(s), r);
  } else {
    const uint16_t id = r.U16("id");
    ChannelInfo c;
    c.schema_id = r.U16("schema_id");
    c.topic = r.String("topic");
    c.encoding = r.String("message_encoding");
    r.Group(1, "metadata");
    AddChannel(f, id, std::move(c), r);
  }
}

// Spec: Summary Section. Returns false when the summary cannot stand in for
// a scan (no Statistics, no chunk indexes while there are messages, or a
// counted channel it does not define); the caller then scans.
bool McapReader::ReadSummarySection(size_t file, uint64_t summary_start, uint64_t footer_offset) {
  FileState& f = files_[file];
  const std::string& path = f.map->path();
  const uint8_t* d = f.map->data();
  std::vector<Block> chunks;
  bool have_statistics = false;
  uint64_t message_count = 0;
  TimeNs start_ns = 0, end_ns = 0;
  std::vector<std::pair<uint16_t, uint64_t>> counts;

  uint64_t pos = summary_start;
  while (pos < footer_offset) {
    if (footer_offset - pos < kRecordPrefix)
      throw InputError(path, "summary",
                       "record at offset " + std::to_string(pos) + " runs into the footer");
    const uint8_t op = d[pos];
    const uint64_t len = Load<uint64_t>(d + pos + 1);
    if (len > footer_offset - pos - kRecordPrefix)
      throw InputError(path, RecordName(op),
                       std::string(RecordName(op)) + " at offset " + std::to_string(pos) +
                           ": length " + std::to_string(len) + " runs past the summary section");
    if (len > options_.max_message_bytes)
      throw InputError(path, RecordName(op),
                       std::string(RecordName(op)) + " at offset " + std::to_string(pos) + ": " +
                           std::to_string(len) + " bytes, more than the limit " +
                           std::to_string(options_.max_message_bytes) +
                           " (BagReadOptions::max_message_bytes)");
    const uint8_t* body = d + pos + kRecordPrefix;
    const Where where{&path, pos};
    if (op == kSchema || op == kChannel) {
      ParseSchemaOrChannel(f, op, body, len, where);
    } else if (op == kStatistics) {
      Fields r(body, len, where, op);
      message_count = r.U64("message_count");
      r.U16("schema_count");
      r.U32("channel_count");
      r.U32("attachment_count");
      r.U32("metadata_count");
      r.U32("chunk_count");
      start_ns = r.Time("message_start_time");
      end_ns = r.Time("message_end_time");
      Fields m = r.Group(10, "channel_message_counts");
      while (m.left() > 0) {
        const uint16_t id = m.U16("channel_message_counts");
        counts.emplace_back(id, m.U64("channel_message_counts"));
      }
      have_statistics = true;
    } else if (op == kChunkIndex) {
      Fields r(body, len, where, op);
      Block b;
      b.file = file;
      b.start_ns = r.Time("message_start_time");
      b.end_ns = r.Time("message_end_time");
      b.offset = r.U64("chunk_start_offset");
      const uint64_t chunk_length = r.U64("chunk_length");
      if (b.offset < sizeof(kMagic) || b.offset > summary_start ||
          chunk_length > summary_start - b.offset || chunk_length < kRecordPrefix)
        r.Fail("chunk_start_offset", "chunk [" + std::to_string(b.offset) + ", +" +
                                         std::to_string(chunk_length) +
                                         ") is outside the data section");
      b.end = b.offset + chunk_length;
      Fields m = r.Group(10, "message_index_offsets");
      while (m.left() > 0) {
        b.channels.push_back(m.U16("message_index_offsets"));
        m.U64("message_index_offsets");
      }
      std::sort(b.channels.begin(), b.channels.end());
      b.channels_known = !b.channels.empty();
      r.U64("message_index_length");
      r.String("compression");
      r.U64("compressed_size");
      const uint64_t uncompressed = r.U64("uncompressed_size");
      if (uncompressed > options_.max_chunk_bytes)
        r.Fail("uncompressed_size",
               "chunk at offset " + std::to_string(b.offset) + " declares " +
                   std::to_string(uncompressed) + " bytes uncompressed, more than the limit " +
                   std::to_string(options_.max_chunk_bytes) + " (BagReadOptions::max_chunk_bytes)");
      if (b.start_ns > b.end_ns)
        r.Fail("message_start_time", "message_start_time is after message_end_time");
      chunks.push_back(std::move(b));
    }
    // SummaryOffset, AttachmentIndex, MetadataIndex and records this reader
    // does not know (spec: readers skip unknown opcodes) carry nothing it uses.
    pos += kRecordPrefix + len;
  }

  if (!have_statistics) return false;
  if (message_count > 0 && chunks.empty()) return false;
  for (const auto& [id, n] : counts)
    if (n > 0 && f.channels.count(id) == 0) return false;

  for (const auto& [id, n] : counts) f.channel_counts[id] += n;
  f.message_count = message_count;
  if (message_count > 0) {
    f.start_ns = start_ns;
    f.end_ns = end_ns;
  }
  for (auto& b : chunks) blocks_.push_back(std::move(b));
  return true;
}

// Spec: Chunk.
ChunkHeader McapReader::ParseChunk(const FileState& f, uint64_t offset, uint64_t length) {
  const std::string& path = f.map->path();
  Fields r(f.map->data() + offset + kRecordPrefix, length, Where{&path, offset}, kChunk);
  ChunkHeader h;
  h.start_ns = r.Time("message_start_time");
  h.end_ns = r.Time("message_end_time");
  h.uncompressed_size = r.U64("uncompressed_size");
  h.uncompressed_crc = r.U32("uncompressed_crc");
  h.compression = r.String("compression");
  h.records_size = r.U64("records");
  h.records = reinterpret_cast<const uint8_t*>(r.Bytes(h.records_size, "records").data());
  if (h.compression != "" && h.compression != "zstd" && h.compression != "lz4")
    throw InputError(path, "Chunk.compression",
                     "unknown compression '" + h.compression + "' in chunk at offset " +
                         std::to_string(offset) + " (this reader knows '', 'zstd' and 'lz4')");
  if (h.uncompressed_size > options_.max_chunk_bytes)
    r.Fail("uncompressed_size",
           "chunk at offset " + std::to_string(offset) + " declares " +
               std::to_string(h.uncompressed_size) + " bytes uncompressed, more than the limit " +
               std::to_string(options_.max_chunk_bytes) + " (BagReadOptions::max_chunk_bytes)");
  if (h.compression.empty() && h.uncompressed_size != h.records_size)
    r.Fail("uncompressed_size", "uncompressed chunk holds " + std::to_string(h.records_size) +
                                    " bytes of records but declares " +
                                    std::to_string(h.uncompressed_size));
  if (h.start_ns > h.end_ns)
    r.Fail("message_start_time", "message_start_time is after message_end_time");
  return h;
}

const uint8_t* McapReader::DecodeChunk(const FileState& f, uint64_t offset, const ChunkHeader& h,
                                       Buffer* buf) {
  const std::string& path = f.map->path();
  const std::string where = "chunk at offset " + std::to_string(offset);
  const uint8_t* out = h.records;
  if (h.compression == "zstd") {
    // A frame that states its size must state the chunk's (checked before
    // the buffer is allocated).
    const unsigned long long stated = ZSTD_getFrameContentSize(h.records, h.records_size);
    if (stated == ZSTD_CONTENTSIZE_ERROR)
      throw InputError(path, "Chunk.records", where + ": not a zstd frame");
    if (stated != ZSTD_CONTENTSIZE_UNKNOWN && stated != h.uncompressed_size)
      throw InputError(path, "Chunk.uncompressed_size",
                       where + ": the zstd frame holds " + std::to_string(stated) +
                           " bytes, the chunk declares " + std::to_string(h.uncompressed_size));
    if (!zstd_) zstd_.reset(ZSTD_createDCtx());
    uint8_t* dst = buf->Reserve(std::max<uint64_t>(h.uncompressed_size, 1));
    const size_t n =
        ZSTD_decompressDCtx(zstd_.get(), dst, h.uncompressed_size, h.records, h.records_size);
    if (ZSTD_isError(n))
      throw InputError(path, "Chunk.records",
                       where + ": zstd: " + ZSTD_getErrorName(n) +
                           " (a corrupt chunk, or one larger than its uncompressed_size " +
                           std::to_string(h.uncompressed_size) + ")");
    if (n != h.uncompressed_size)
      throw InputError(path, "Chunk.uncompressed_size",
                       where + ": decompresses to " + std::to_string(n) + " bytes, declares " +
                           std::to_string(h.uncompressed_size));
    out = dst;
  } else if (h.compression == "lz4") {
    if (!lz4_) {
      LZ4F_dctx* ctx = nullptr;
      if (LZ4F_isError(LZ4F_createDecompressionContext(&ctx, LZ4F_VERSION)))
        throw RuntimeError("lz4: cannot create a decompression context");
      lz4_.reset(ctx);
    }
    LZ4F_resetDecompressionContext(lz4_.get());
    uint8_t* dst = buf->Reserve(std::max<uint64_t>(h.uncompressed_size, 1));
    uint64_t produced = 0, consumed = 0;
    while (true) {
      size_t dst_size = h.uncompressed_size - produced;
      size_t src_size = h.records_size - consumed;
      const size_t hint = LZ4F_decompress(lz4_.get(), dst + produced, &dst_size,
                                          h.records + consumed, &src_size, nullptr);
      if (LZ4F_isError(hint))
        throw InputError(path, "Chunk.records",
                         where + ": lz4: " + LZ4F_getErrorName(hint) + " (a corrupt chunk)");
      produced += dst_size;
      consumed += src_size;
      if (hint == 0) break;  // end of frame
      if (dst_size == 0 && src_size == 0)
        throw InputError(
            path, "Chunk.records",
            where + ": lz4 frame " +
                (consumed == h.records_size ? std::string("ends early")
                                            : "decompresses to more than its uncompressed_size " +
                                                  std::to_string(h.uncompressed_size)));
    }
    if (produced != h.uncompressed_size || consumed != h.records_size)
      throw InputError(path, "Chunk.uncompressed_size",
                       where + ": lz4 frame decompresses to " + std::to_string(produced) +
                           " bytes from " + std::to_string(consumed) + " of " +
                           std::to_string(h.records_size) + ", declares " +
                           std::to_string(h.uncompressed_size));
    out = dst;
  }
  if (options_.check_crc && h.uncompressed_crc != 0) {
    const uint32_t crc = mcap::Crc32(0, out, h.uncompressed_size);
    if (crc != h.uncompressed_crc)
      throw InputError(path, "Chunk.uncompressed_crc",
                       "CRC mismatch in " + where + ": uncompressed_crc is " +
                           Hex32(h.uncompressed_crc) + ", the records' CRC-32 is " + Hex32(crc));
  }
  return out;
}

void McapReader::ParseMessageHead(const uint8_t* p, uint64_t n, const Fields& at, uint16_t* channel,
                                  TimeNs* log_ns, TimeNs* publish_ns) {
  if (n < kMessagePrefix)
    at.Fail("data", std::to_string(n) + " bytes, shorter than a message's fixed fields (22)");
  *channel = Load<uint16_t>(p);
  const uint64_t log = Load<uint64_t>(p + 6), pub = Load<uint64_t>(p + 14);
  if (log > static_cast<uint64_t>(kTimeMax) || pub > static_cast<uint64_t>(kTimeMax))
    at.Fail("log_time", "time out of range");
  *log_ns = static_cast<TimeNs>(log);
  *publish_ns = static_cast<TimeNs>(pub);
}

// Spec: Data Section. One pass over the records before the summary (or the
// footer): every chunk is decompressed and checked, the channels are
// collected, messages counted, and each chunk (or run of messages outside
// chunks) becomes a block of the in-memory index.
void McapReader::Scan(size_t file, uint64_t end) {
  FileState& f = files_[file];
  const std::string& path = f.map->path();
  const uint8_t* d = f.map->data();
  const uint64_t size = f.map->size();
  f.map->Advise(MADV_SEQUENTIAL);
  uint32_t data_crc = mcap::Crc32(0, d, sizeof(kMagic));
  uint64_t pos = sizeof(kMagic), last_progress = 0;
  bool have_time = false;
  constexpr size_t kNoRun = SIZE_MAX;
  size_t run = kNoRun;  // blocks_ index of the open run of messages outside chunks
  std::vector<char> seen(kChannelIds);

  auto count = [&](uint16_t channel, TimeNs log_ns) {
    ++f.channel_counts[channel];
    ++f.message_count;
    if (!have_time || log_ns < f.start_ns) f.start_ns = log_ns;
    if (!have_time || log_ns > f.end_ns) f.end_ns = log_ns;
    have_time = true;
  };
  auto note_channel = [&](Block& b, uint16_t channel) {
    if (!seen[channel]) {
      seen[channel] = 1;
      b.channels.push_back(channel);
    }
  };
  auto close_block = [&](Block& b) {
    for (uint16_t c : b.channels) seen[c] = 0;
    std::sort(b.channels.begin(), b.channels.end());
    b.channels_known = true;
  };

  while (pos < end) {
    if (end - pos < kRecordPrefix)
      throw InputError(path, "",
                       "record at offset " + std::to_string(pos) +
                           " runs past the end of the data section (" + std::to_string(end - pos) +
                           " bytes left)");
    const uint8_t op = d[pos];
    const uint64_t len = Load<uint64_t>(d + pos + 1);
    if (len > end - pos - kRecordPrefix)
      throw InputError(path, RecordName(op),
                       std::string(RecordName(op)) + " at offset " + std::to_string(pos) +
                           ": length " + std::to_string(len) +
                           " runs past the end of the data section (" +
                           std::to_string(end - pos - kRecordPrefix) + " bytes left)");
    const uint64_t limit = op == kChunk ? options_.max_chunk_bytes : options_.max_message_bytes;
    if (len > limit)
      throw InputError(path, RecordName(op),
                       std::string(RecordName(op)) + " at offset " + std::to_string(pos) + ": " +
                           std::to_string(len) + " bytes, more than the limit " +
                           std::to_string(limit) +
                           (op == kChunk ? " (BagReadOptions::max_chunk_bytes)"
                                         : " (BagReadOptions::max_message_bytes)"));
    const uint8_t* body = d + pos + kRecordPrefix;
    const Where where{&path, pos};
    if (op == kDataEnd) {
      Fields r(body, len, where, op);
      const uint32_t stored = r.U32("data_section_crc");
      // Spec: DataEnd. The CRC covers every byte before the DataEnd record.
      if (options_.check_crc && stored != 0 && stored != data_crc)
        throw InputError(path, "DataEnd.data_section_crc",
                         "data section CRC mismatch (DataEnd at offset " + std::to_string(pos) +
                             "): stored " + Hex32(stored) + ", computed " + Hex32(data_crc));
      break;
    }
    if (op == kFooter) break;
    if (options_.check_crc) data_crc = mcap::Crc32(data_crc, d + pos, kRecordPrefix + len);

    if (op == kSchema || op == kChannel) {
      ParseSchemaOrChannel(f, op, body, len, where);
    } else if (op == kMessage) {
      uint16_t channel;
      TimeNs log_ns, publish_ns;
      ParseMessageHead(body, len, Fields(body, len, where, op), &channel, &log_ns, &publish_ns);
      if (run == kNoRun) {
        run = blocks_.size();
        blocks_.emplace_back();
        blocks_[run].file = file;
        blocks_[run].is_chunk = false;
        blocks_[run].offset = pos;
        blocks_[run].start_ns = blocks_[run].end_ns = log_ns;
      }
      Block& r = blocks_[run];
      r.end = pos + kRecordPrefix + len;
      r.start_ns = std::min(r.start_ns, log_ns);
      r.end_ns = std::max(r.end_ns, log_ns);
      note_channel(r, channel);
      count(channel, log_ns);
    } else if (op == kChunk) {
      if (run != kNoRun) close_block(blocks_[run]);
      run = kNoRun;
      const ChunkHeader h = ParseChunk(f, pos, len);
      const uint8_t* records = DecodeChunk(f, pos, h, &scan_buffer_);
      Block b;
      b.file = file;
      b.offset = pos;
      b.end = pos + kRecordPrefix + len;
      b.start_ns = h.start_ns;
      b.end_ns = h.end_ns;
      uint64_t at = 0;
      while (at < h.uncompressed_size) {
        const Where inner{&path, pos, at};
        if (h.uncompressed_size - at < kRecordPrefix)
          throw InputError(path, "Chunk.records", inner.Text("record") + " runs past the chunk");
        const uint8_t iop = records[at];
        const uint64_t ilen = Load<uint64_t>(records + at + 1);
        if (ilen > h.uncompressed_size - at - kRecordPrefix)
          throw InputError(path, "Chunk.records",
                           inner.Text(RecordName(iop)) + ": length " + std::to_string(ilen) +
                               " runs past the end of the chunk");
        const uint8_t* ibody = records + at + kRecordPrefix;
        if (iop == kMessage) {
          const Fields at_msg(ibody, ilen, inner, iop);
          if (ilen > options_.max_message_bytes)
            at_msg.Fail("data", std::to_string(ilen) + " bytes, more than the limit " +
                                    std::to_string(options_.max_message_bytes) +
                                    " (BagReadOptions::max_message_bytes)");
          uint16_t channel;
          TimeNs log_ns, publish_ns;
          ParseMessageHead(ibody, ilen, at_msg, &channel, &log_ns, &publish_ns);
          if (log_ns < h.start_ns || log_ns > h.end_ns)
            at_msg.Fail("log_time",
                        "log_time " + std::to_string(log_ns) + " is outside its chunk's range [" +
                            std::to_string(h.start_ns) + ", " + std::to_string(h.end_ns) + "]");
          note_channel(b, channel);
          count(channel, log_ns);
        } else if (iop == kSchema || iop == kChannel) {
          ParseSchemaOrChannel(f, iop, ibody, ilen, inner);
        }
        at += kRecordPrefix + ilen;
      }
      close_block(b);
      if (!b.channels.empty()) blocks_.push_back(std::move(b));
    }
    // MessageIndex, Attachment, Metadata, index records and unknown opcodes
    // are skipped (spec: readers skip records they do not use).
    pos += kRecordPrefix + len;
    if (pos - last_progress >= kProgressStep) {
      f.map->Release(pos);
      last_progress = pos;
      if (options_.progress) options_.progress(pos, size);
    }
  }
  if (run != kNoRun) close_block(blocks_[run]);
  for (size_t id = 0; id < kChannelIds; ++id)
    if (f.channel_counts[id] > 0 && f.channels.count(static_cast<uint16_t>(id)) == 0)
      throw InputError(path, "Message.channel_id",
                       std::to_string(f.channel_counts[id]) + " messages on channel " +
                           std::to_string(id) + ", which no Channel record defines");
  f.map->Release(size);
  f.map->Advise(MADV_RANDOM);
  if (options_.progress) options_.progress(size, size);
}

// One BagTopic per topic name; the channels of every file that carry it
// must agree on type and encoding.
void McapReader::BuildTopics() {
  struct Source {
    std::string file;
    uint16_t channel;
  };
  std::map<std::string, std::pair<BagTopic, Source>> by_name;
  for (auto& f : files_) {
    for (const auto& [id, c] : f.channels) {
      BagTopic t;
      t.name = c.topic;
      t.encoding = c.encoding;
      if (c.schema_id != 0) {
        auto s = f.schemas.find(c.schema_id);
        if (s == f.schemas.end())
          throw InputError(f.map->path(), "Channel.schema_id",
                           "channel " + std::to_string(id) + " (" + c.topic + ") names schema " +
                               std::to_string(c.schema_id) + ", which no Schema record defines");
        t.type = s->second.name;
        t.schema_encoding = s->second.encoding;
        t.schema = s->second.data;
      }
      t.message_count = f.channel_counts[id];
      auto [it, inserted] = by_name.emplace(t.name, std::make_pair(t, Source{f.map->path(), id}));
      if (!inserted) {
        BagTopic& have = it->second.first;
        if (have.type != t.type || have.encoding != t.encoding)
          throw InputError(f.map->path(), "Channel",
                           "topic " + t.name + " is stored with two types: '" + have.type + "' (" +
                               have.encoding + ", channel " +
                               std::to_string(it->second.second.channel) + " of " +
                               it->second.second.file + ") and '" + t.type + "' (" + t.encoding +
                               ", channel " + std::to_string(id) + ")");
        have.message_count += t.message_count;
      }
    }
  }
  std::map<std::string, int32_t> index;
  for (auto& [name, entry] : by_name) {
    index[name] = static_cast<int32_t>(summary_.topics.size());
    summary_.topics.push_back(entry.first);
  }
  bool have_time = false;
  for (auto& f : files_) {
    f.channel_topic.assign(kChannelIds, -1);
    for (const auto& [id, c] : f.channels) f.channel_topic[id] = index[c.topic];
    summary_.message_count += f.message_count;
    if (f.message_count == 0) continue;
    if (!have_time || f.start_ns < summary_.start_ns) summary_.start_ns = f.start_ns;
    if (!have_time || f.end_ns > summary_.end_ns) summary_.end_ns = f.end_ns;
    have_time = true;
  }
}

void McapReader::CollectMessages(const FileState& f, const uint8_t* p, uint64_t n,
                                 const Where& base, bool in_chunk, TimeNs chunk_start,
                                 TimeNs chunk_end, const ReadFilter& filter,
                                 const std::vector<char>& wanted_topic, Loaded* out) {
  const std::string& path = f.map->path();
  uint64_t at = 0;
  while (at < n) {
    Where where = base;
    if (in_chunk)
      where.in_chunk = at;
    else
      where.offset = base.offset + at;
    if (n - at < kRecordPrefix)
      throw InputError(path, "", where.Text("record") + " runs past its block");
    const uint8_t op = p[at];
    const uint64_t len = Load<uint64_t>(p + at + 1);
    if (len > n - at - kRecordPrefix)
      throw InputError(path, RecordName(op),
                       where.Text(RecordName(op)) + ": length " + std::to_string(len) +
                           " runs past the end of its " + (in_chunk ? "chunk" : "block"));
    if (op == kMessage) {
      const uint8_t* body = p + at + kRecordPrefix;
      if (len > options_.max_message_bytes)
        Fields(body, len, where, op)
            .Fail("data", std::to_string(len) + " bytes, more than the limit " +
                              std::to_string(options_.max_message_bytes) +
                              " (BagReadOptions::max_message_bytes)");
      if (len < kMessagePrefix)
        Fields(body, len, where, op).Fail("data", "shorter than a message's fixed fields");
      const uint16_t channel = Load<uint16_t>(body);
      const uint64_t log = Load<uint64_t>(body + 6);
      const uint64_t pub = Load<uint64_t>(body + 14);
      if (log > static_cast<uint64_t>(kTimeMax) || pub > static_cast<uint64_t>(kTimeMax))
        Fields(body, len, where, op).Fail("log_time", "time out of range");
      const TimeNs log_ns = static_cast<TimeNs>(log);
      if (in_chunk && (log_ns < chunk_start || log_ns > chunk_end))
        Fields(body, len, where, op)
            .Fail("log_time", "log_time " + std::to_string(log_ns) +
                                  " is outside its chunk's range [" + std::to_string(chunk_start) +
                                  ", " + std::to_string(chunk_end) + "]");
      const int32_t topic = f.channel_topic[channel];
      if (topic < 0)
        Fields(body, len, where, op)
            .Fail("channel_id",
                  "channel " + std::to_string(channel) + " is not defined by any Channel record");
      if (wanted_topic[topic] && log_ns >= filter.start_ns && log_ns <= filter.end_ns)
        out->messages.push_back(MessageRef{log_ns, static_cast<TimeNs>(pub), body + kMessagePrefix,
                                           len - kMessagePrefix, topic});
    }
    at += kRecordPrefix + len;
  }
}

void McapReader::LoadBlock(const Block& b, const ReadFilter& filter,
                           const std::vector<char>& wanted_topic, Loaded* out) {
  const FileState& f = files_[b.file];
  out->messages.clear();
  out->next = 0;
  out->file = b.file;
  out->offset = b.offset;
  const Where base{&f.map->path(), b.offset};
  if (b.is_chunk) {
    const uint8_t* d = f.map->data();
    const uint64_t size = f.map->size();
    if (b.offset > size - kRecordPrefix || d[b.offset] != kChunk)
      throw InputError(f.map->path(), "ChunkIndex.chunk_start_offset",
                       "no Chunk record at offset " + std::to_string(b.offset) +
                           ", where the chunk index points");
    const uint64_t len = Load<uint64_t>(d + b.offset + 1);
    if (len > b.end - b.offset - kRecordPrefix)
      throw InputError(f.map->path(), "Chunk",
                       "Chunk at offset " + std::to_string(b.offset) + ": length " +
                           std::to_string(len) + " runs past the chunk_length of its index");
    const ChunkHeader h = ParseChunk(f, b.offset, len);
    const uint8_t* records = DecodeChunk(f, b.offset, h, &out->buffer);
    CollectMessages(f, records, h.uncompressed_size, base, true, h.start_ns, h.end_ns, filter,
                    wanted_topic, out);
  } else {
    CollectMessages(f, f.map->data() + b.offset, b.end - b.offset, base, false, 0, 0, filter,
                    wanted_topic, out);
  }
  auto by_time = [](const MessageRef& a, const MessageRef& c) { return a.log_ns < c.log_ns; };
  if (!std::is_sorted(out->messages.begin(), out->messages.end(), by_time))
    std::stable_sort(out->messages.begin(), out->messages.end(), by_time);
}

void McapReader::Read(const ReadFilter& filter, const MessageCallback& on_message,
                      const ProgressCallback& progress) {
  // 1. The wanted topics (WantedTopics, bag.h).
  const std::vector<char> wanted_topic = WantedTopics(summary_, filter);
  if (filter.start_ns > filter.end_ns) return;

  // 2. The blocks that meet the window and may hold a wanted topic.
  std::vector<const Block*> selected;
  uint64_t total = 0;
  for (const Block& b : blocks_) {
    if (b.end_ns < filter.start_ns || b.start_ns > filter.end_ns) continue;
    if (b.channels_known) {
      const auto& topic_of = files_[b.file].channel_topic;
      bool any = false;
      for (uint16_t c : b.channels) any = any || (topic_of[c] >= 0 && wanted_topic[topic_of[c]]);
      if (!any) continue;
    }
    selected.push_back(&b);
    total += b.end - b.offset;
  }

  // 3. Merge (spec: Chunk Index, "chunks may overlap in time"): before a
  // message at time t is handed out, every block that starts at or before t
  // is loaded, so nothing earlier can follow. Ties go in stored order: file,
  // then offset in the file, then position in the block.
  auto later = [](const Loaded* a, const Loaded* b) {
    const MessageRef& x = a->messages[a->next];
    const MessageRef& y = b->messages[b->next];
    return std::tie(x.log_ns, a->file, a->offset) > std::tie(y.log_ns, b->file, b->offset);
  };
  std::priority_queue<Loaded*, std::vector<Loaded*>, decltype(later)> heap(later);
  std::vector<std::unique_ptr<Loaded>> active;
  auto release = [&](Loaded* l) {
    for (auto& a : active)
      if (a.get() == l) {
        pool_.push_back(std::move(a));
        a = std::move(active.back());
        active.pop_back();
        return;
      }
  };
  uint64_t done = 0, reported = 0;
  size_t next_block = 0;
  while (true) {
    while (next_block < selected.size() &&
           (heap.empty() ||
            selected[next_block]->start_ns <= heap.top()->messages[heap.top()->next].log_ns)) {
      const Block& b = *selected[next_block++];
      std::unique_ptr<Loaded> l;
      if (!pool_.empty()) {
        l = std::move(pool_.back());
        pool_.pop_back();
      } else {
        l = std::make_unique<Loaded>();
      }
      LoadBlock(b, filter, wanted_topic, l.get());
      done += b.end - b.offset;
      if (progress && (done - reported >= kProgressStep || done == total)) {
        progress(done, total);
        reported = done;
      }
      if (l->messages.empty()) {
        pool_.push_back(std::move(l));
        continue;
      }
      heap.push(l.get());
      active.push_back(std::move(l));
    }
    if (heap.empty()) break;
    Loaded* top = heap.top();
    heap.pop();
    const MessageRef& m = top->messages[top->next++];
    BagMessage msg;
    msg.topic = &summary_.topics[m.topic];
    msg.log_time_ns = m.log_ns;
    msg.publish_time_ns = m.publish_ns;
    msg.data = m.data;
    msg.size = m.size;
    if (!on_message(msg)) break;
    if (top->next < top->messages.size())
      heap.push(top);
    else
      release(top);
  }
  for (auto& a : active) pool_.push_back(std::move(a));
  // Keep at most a few buffers between reads.
  if (pool_.size() > 4) pool_.resize(4);
}

}  // namespace

std::unique_ptr<BagReader> OpenMcap(const std::vector<std::string>& files,
                                    const std::string& bag_path, const BagReadOptions& options) {
  return std::make_unique<McapReader>(files, bag_path, options);
}

namespace mcap {

uint32_t Crc32(uint32_t crc, const uint8_t* p, uint64_t n) {
  while (n > 0) {
    const uInt step = static_cast<uInt>(std::min<uint64_t>(n, 1u << 30));
    crc = static_cast<uint32_t>(::crc32(crc, p, step));
    p += step;
    n -= step;
  }
  return crc;
}

}  // namespace mcap

}  // namespace oanbv::bag
