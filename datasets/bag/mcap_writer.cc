#include "datasets/bag/mcap_writer.h"

#include <lz4frame.h>
#include <zlib.h>
#include <zstd.h>

#include <algorithm>
#include <cerrno>
#include <cstring>
#include <stdexcept>

#include "core/geometry/error.h"
#include "datasets/bag/mcap.h"

namespace oanbv::bag {
namespace {

using namespace mcap;

// zstd level 1: rosbag2's "fast" preset; a recording is written as it comes.
constexpr int kZstdLevel = 1;

// Little-endian field appenders (spec: Serialization).
void U8(std::vector<uint8_t>* b, uint8_t v) { b->push_back(v); }
template <typename T>
void Int(std::vector<uint8_t>* b, T v) {
  uint8_t raw[sizeof(T)];
  std::memcpy(raw, &v, sizeof(T));
  b->insert(b->end(), raw, raw + sizeof(T));
}
void Str(std::vector<uint8_t>* b, const std::string& s) {
  Int<uint32_t>(b, static_cast<uint32_t>(s.size()));
  b->insert(b->end(), s.begin(), s.end());
}
// Opcode and length; the length is patched by EndRecord.
size_t BeginRecord(std::vector<uint8_t>* b, uint8_t op) {
  U8(b, op);
  const size_t at = b->size();
  Int<uint64_t>(b, 0);
  return at;
}
void EndRecord(std::vector<uint8_t>* b, size_t at) {
  const uint64_t len = b->size() - at - 8;
  std::memcpy(b->data() + at, &len, 8);
}

}  // namespace

bool McapWriteOptions::IsValid(std::string* error) const {
  auto fail = [&](const std::string& e) {
    if (error) *error = e;
    return false;
  };
  if (compression != "" && compression != "zstd" && compression != "lz4")
    return fail("compression '" + compression + "' (expected \"zstd\", \"lz4\" or \"\")");
  if (chunked && (chunk_size == 0 || chunk_size > (1ull << 31)))
    return fail("chunk_size " + std::to_string(chunk_size) + " (expected 1 B to 2 GiB)");
  return true;
}

McapWriter::McapWriter(const std::string& path, McapWriteOptions options)
    : path_(path), partial_(path + ".partial"), options_(std::move(options)) {
  std::string error;
  if (!options_.IsValid(&error)) throw InputError(path, "McapWriteOptions", error);
  file_ = std::fopen(partial_.c_str(), "wb");
  if (!file_) throw RuntimeError(partial_ + ": cannot create: " + std::strerror(errno));
  std::setvbuf(file_, nullptr, _IOFBF, 1 << 20);
  std::vector<uint8_t> b(kMagic, kMagic + sizeof(kMagic));
  const size_t at = BeginRecord(&b, kHeader);
  Str(&b, options_.profile);
  Str(&b, "oanbv");
  EndRecord(&b, at);
  Put(b.data(), b.size());
}

McapWriter::~McapWriter() {
  if (file_) std::fclose(file_);
  if (!closed_) std::remove(partial_.c_str());
}

void McapWriter::Fail(const std::string& what) {
  const int err = errno;
  if (file_) std::fclose(file_);
  file_ = nullptr;
  std::remove(partial_.c_str());
  failed_ = true;
  throw RuntimeError(partial_ + ": " + what + ": " + std::strerror(err));
}

void McapWriter::Put(const void* p, size_t n) {
  if (!file_) throw std::logic_error("McapWriter: written after Close() or a failure");
  if (n > 0 && std::fwrite(p, 1, n, file_) != n) Fail("write failed");
  data_crc_ = mcap::Crc32(data_crc_, static_cast<const uint8_t*>(p), n);
  position_ += n;
}

uint16_t McapWriter::AddSchema(const std::string& name, const std::string& encoding,
                               const std::string& data) {
  if (schemas_.size() >= 65535) throw std::invalid_argument("McapWriter: more than 65535 schemas");
  schemas_.push_back({name, encoding, data});
  const uint16_t id = static_cast<uint16_t>(schemas_.size());
  const size_t before = schema_records_.size();
  const size_t at = BeginRecord(&schema_records_, kSchema);
  Int<uint16_t>(&schema_records_, id);
  Str(&schema_records_, name);
  Str(&schema_records_, encoding);
  Str(&schema_records_, data);
  EndRecord(&schema_records_, at);
  // Spec: a Schema precedes every Channel that names it; written at once
  // into the data section, and repeated in the summary.
  Put(schema_records_.data() + before, schema_records_.size() - before);
  return id;
}

uint16_t McapWriter::AddChannel(const std::string& topic, uint16_t schema_id,
                                const std::string& message_encoding) {
  if (channels_.size() >= 65536)
    throw std::invalid_argument("McapWriter: more than 65536 channels");
  if (schema_id > schemas_.size())
    throw std::invalid_argument("McapWriter: unknown schema id " + std::to_string(schema_id));
  const uint16_t id = static_cast<uint16_t>(channels_.size());
  channels_.push_back({schema_id, topic, message_encoding});
  const size_t before = channel_records_.size();
  const size_t at = BeginRecord(&channel_records_, kChannel);
  Int<uint16_t>(&channel_records_, id);
  Int<uint16_t>(&channel_records_, schema_id);
  Str(&channel_records_, topic);
  Str(&channel_records_, message_encoding);
  Int<uint32_t>(&channel_records_, 0);  // metadata: an empty map
  EndRecord(&channel_records_, at);
  Put(channel_records_.data() + before, channel_records_.size() - before);
  return id;
}

void McapWriter::Write(uint16_t channel_id, TimeNs log_time, TimeNs publish_time,
                       const uint8_t* data, size_t size) {
  if (channel_id >= channels_.size())
    throw std::invalid_argument("McapWriter: unknown channel id " + std::to_string(channel_id));
  if (log_time < 0 || publish_time < 0)
    throw std::invalid_argument("McapWriter: negative time (MCAP times are unsigned)");
  Channel& c = channels_[channel_id];
  uint8_t head[kRecordPrefix + 22];
  head[0] = kMessage;
  const uint64_t len = 22 + size;
  const uint32_t sequence = c.sequence++;
  const uint64_t log = static_cast<uint64_t>(log_time), pub = static_cast<uint64_t>(publish_time);
  std::memcpy(head + 1, &len, 8);
  std::memcpy(head + 9, &channel_id, 2);
  std::memcpy(head + 11, &sequence, 4);
  std::memcpy(head + 15, &log, 8);
  std::memcpy(head + 23, &pub, 8);

  if (message_count_ == 0 || log_time < start_ns_) start_ns_ = log_time;
  if (message_count_ == 0 || log_time > end_ns_) end_ns_ = log_time;
  ++message_count_;
  ++channel_counts_[channel_id];

  if (!options_.chunked) {
    Put(head, sizeof(head));
    Put(data, size);
    return;
  }
  if (chunk_messages_ == 0 || log_time < chunk_start_) chunk_start_ = log_time;
  if (chunk_messages_ == 0 || log_time > chunk_end_) chunk_end_ = log_time;
  ++chunk_messages_;
  chunk_index_[channel_id].emplace_back(log, chunk_.size());
  chunk_.insert(chunk_.end(), head, head + sizeof(head));
  chunk_.insert(chunk_.end(), data, data + size);
  if (chunk_.size() >= options_.chunk_size) FlushChunk();
}

// Spec: Chunk, Message Index.
void McapWriter::FlushChunk() {
  if (chunk_messages_ == 0) return;
  const uint32_t crc = mcap::Crc32(0, chunk_.data(), chunk_.size());
  const uint8_t* records = chunk_.data();
  size_t records_size = chunk_.size();
  if (options_.compression == "zstd") {
    compressed_.resize(ZSTD_compressBound(chunk_.size()));
    const size_t n = ZSTD_compress(compressed_.data(), compressed_.size(), chunk_.data(),
                                   chunk_.size(), kZstdLevel);
    if (ZSTD_isError(n)) throw RuntimeError(std::string("zstd: ") + ZSTD_getErrorName(n));
    records = compressed_.data();
    records_size = n;
  } else if (options_.compression == "lz4") {
    LZ4F_preferences_t prefs{};
    prefs.frameInfo.contentSize = chunk_.size();
    compressed_.resize(LZ4F_compressFrameBound(chunk_.size(), &prefs));
    const size_t n = LZ4F_compressFrame(compressed_.data(), compressed_.size(), chunk_.data(),
                                        chunk_.size(), &prefs);
    if (LZ4F_isError(n)) throw RuntimeError(std::string("lz4: ") + LZ4F_getErrorName(n));
    records = compressed_.data();
    records_size = n;
  }

  std::vector<uint8_t> head;
  const size_t at = BeginRecord(&head, kChunk);
  Int<uint64_t>(&head, static_cast<uint64_t>(chunk_start_));
  Int<uint64_t>(&head, static_cast<uint64_t>(chunk_end_));
  Int<uint64_t>(&head, chunk_.size());
  Int<uint32_t>(&head, crc);
  Str(&head, options_.compression);
  Int<uint64_t>(&head, records_size);
  const uint64_t record_length = head.size() - at - 8 + records_size;
  std::memcpy(head.data() + at, &record_length, 8);

  ChunkIndexEntry e;
  e.start_ns = chunk_start_;
  e.end_ns = chunk_end_;
  e.offset = position_;
  e.length = head.size() + records_size;
  e.compressed_size = records_size;
  e.uncompressed_size = chunk_.size();
  Put(head.data(), head.size());
  Put(records, records_size);

  const uint64_t index_start = position_;
  std::vector<uint8_t> index;
  for (const auto& [channel, entries] : chunk_index_) {
    e.message_index_offsets[channel] = index_start + index.size();
    const size_t rat = BeginRecord(&index, kMessageIndex);
    Int<uint16_t>(&index, channel);
    Int<uint32_t>(&index, static_cast<uint32_t>(entries.size() * 16));
    for (const auto& [time, offset] : entries) {
      Int<uint64_t>(&index, time);
      Int<uint64_t>(&index, offset);
    }
    EndRecord(&index, rat);
  }
  e.message_index_length = index.size();
  Put(index.data(), index.size());
  chunk_indexes_.push_back(std::move(e));

  chunk_.clear();
  chunk_index_.clear();
  chunk_messages_ = 0;
}

void McapWriter::Close() {
  if (closed_) return;
  if (failed_) throw std::logic_error("McapWriter: Close() after a failed write");
  FlushChunk();
  std::vector<uint8_t> b;
  size_t at = BeginRecord(&b, kDataEnd);
  Int<uint32_t>(&b, data_crc_);  // every byte before this record
  EndRecord(&b, at);
  Put(b.data(), b.size());

  // Spec: Summary Section, Summary Offset, Footer.
  uint64_t summary_start = 0, summary_offset_start = 0;
  std::vector<uint8_t> s;
  if (options_.summary) {
    summary_start = position_;
    struct Group {
      uint8_t op;
      uint64_t start, length;
    };
    std::vector<Group> groups;
    auto group = [&](uint8_t op, size_t begin) {
      if (s.size() > begin) groups.push_back({op, summary_start + begin, s.size() - begin});
    };
    size_t begin = s.size();
    s.insert(s.end(), schema_records_.begin(), schema_records_.end());
    group(kSchema, begin);
    begin = s.size();
    s.insert(s.end(), channel_records_.begin(), channel_records_.end());
    group(kChannel, begin);

    begin = s.size();
    at = BeginRecord(&s, kStatistics);
    Int<uint64_t>(&s, message_count_);
    Int<uint16_t>(&s, static_cast<uint16_t>(schemas_.size()));
    Int<uint32_t>(&s, static_cast<uint32_t>(channels_.size()));
    Int<uint32_t>(&s, 0);  // attachments
    Int<uint32_t>(&s, 0);  // metadata
    Int<uint32_t>(&s, static_cast<uint32_t>(chunk_indexes_.size()));
    Int<uint64_t>(&s, static_cast<uint64_t>(start_ns_));
    Int<uint64_t>(&s, static_cast<uint64_t>(end_ns_));
    Int<uint32_t>(&s, static_cast<uint32_t>(channel_counts_.size() * 10));
    for (const auto& [channel, n] : channel_counts_) {
      Int<uint16_t>(&s, channel);
      Int<uint64_t>(&s, n);
    }
    EndRecord(&s, at);
    group(kStatistics, begin);

    begin = s.size();
    for (const auto& e : chunk_indexes_) {
      at = BeginRecord(&s, kChunkIndex);
      Int<uint64_t>(&s, static_cast<uint64_t>(e.start_ns));
      Int<uint64_t>(&s, static_cast<uint64_t>(e.end_ns));
      Int<uint64_t>(&s, e.offset);
      Int<uint64_t>(&s, e.length);
      Int<uint32_t>(&s, static_cast<uint32_t>(e.message_index_offsets.size() * 10));
      for (const auto& [channel, offset] : e.message_index_offsets) {
        Int<uint16_t>(&s, channel);
        Int<uint64_t>(&s, offset);
      }
      Int<uint64_t>(&s, e.message_index_length);
      Str(&s, options_.compression);
      Int<uint64_t>(&s, e.compressed_size);
      Int<uint64_t>(&s, e.uncompressed_size);
      EndRecord(&s, at);
    }
    group(kChunkIndex, begin);

    summary_offset_start = summary_start + s.size();
    for (const auto& g : groups) {
      at = BeginRecord(&s, kSummaryOffset);
      U8(&s, g.op);
      Int<uint64_t>(&s, g.start);
      Int<uint64_t>(&s, g.length);
      EndRecord(&s, at);
    }
  }
  U8(&s, kFooter);
  Int<uint64_t>(&s, kFooterRecordSize - kRecordPrefix);
  Int<uint64_t>(&s, summary_start);
  Int<uint64_t>(&s, summary_offset_start);
  // summary_crc: the summary section and the footer up to this field.
  const uint32_t summary_crc = options_.summary ? mcap::Crc32(0, s.data(), s.size()) : 0;
  Int<uint32_t>(&s, summary_crc);
  s.insert(s.end(), kMagic, kMagic + sizeof(kMagic));
  Put(s.data(), s.size());

  std::FILE* f = file_;
  file_ = nullptr;
  const bool flushed = std::fflush(f) == 0;
  const int err = errno;
  if (std::fclose(f) != 0 || !flushed) {
    errno = flushed ? errno : err;
    Fail("write failed");
  }
  if (std::rename(partial_.c_str(), path_.c_str()) != 0) Fail("cannot rename to " + path_);
  closed_ = true;
}

}  // namespace oanbv::bag
