// An MCAP writer (https://mcap.dev/spec): what `oanbv simulate --bag` and the
// bag benchmark record. It writes the layout rosbag2's MCAP storage writes:
// Header (profile "ros2"), Schema and Channel records as they are added,
// Message records in compressed chunks each followed by its MessageIndex
// records, DataEnd with the data section CRC, a summary section (schemas,
// channels, Statistics, ChunkIndex records, SummaryOffset records) and a
// Footer with the summary CRC.
//
// The file is written to `path + ".partial"` and renamed to `path` by
// Close(): a writer that fails or is destroyed without Close() leaves
// nothing at `path` (and removes the partial file).
#pragma once

#include <cstdint>
#include <cstdio>
#include <map>
#include <memory>
#include <string>
#include <vector>

#include "datasets/bag/bag.h"

namespace oanbv::bag {

struct McapWriteOptions {
  std::string compression = "zstd";  // chunk compression: "zstd" | "lz4" | "" (none)
  uint64_t chunk_size = 4 << 20;     // bytes of records after which a chunk is closed
  bool chunked = true;               // false: messages go straight into the data section
                                     // (compression is then not used)
  bool summary = true;               // false: Footer.summary_start = 0 (readers must scan)
  std::string profile = "ros2";      // Header.profile
  bool IsValid(std::string* error) const;
};

class McapWriter {
 public:
  // Opens `path + ".partial"`. Throws InputError for invalid options and
  // RuntimeError when the file cannot be created.
  explicit McapWriter(const std::string& path, McapWriteOptions options = {});
  ~McapWriter();
  McapWriter(const McapWriter&) = delete;
  McapWriter& operator=(const McapWriter&) = delete;

  // Returns the new schema's id (1, 2, ...). `encoding` e.g. "ros2msg",
  // `data` the message definition text.
  uint16_t AddSchema(const std::string& name, const std::string& encoding, const std::string& data);
  // Returns the new channel's id (0, 1, ...). `schema_id` 0: no schema.
  uint16_t AddChannel(const std::string& topic, uint16_t schema_id,
                      const std::string& message_encoding = "cdr");
  // One message; `data` is the serialized message (CDR header included).
  // Times need not be increasing. Throws std::invalid_argument for an
  // unknown channel, RuntimeError on a write error.
  void Write(uint16_t channel_id, TimeNs log_time, TimeNs publish_time, const uint8_t* data,
             size_t size);
  // Writes the summary and footer and renames the file to `path`.
  void Close();

 private:
  struct ChunkIndexEntry {
    TimeNs start_ns, end_ns;
    uint64_t offset, length;
    std::map<uint16_t, uint64_t> message_index_offsets;
    uint64_t message_index_length;
    uint64_t compressed_size, uncompressed_size;
  };
  struct Schema {
    std::string name, encoding, data;
  };
  struct Channel {
    uint16_t schema_id;
    std::string topic, encoding;
    uint32_t sequence = 0;
  };

  void Put(const void* p, size_t n);  // to the file, CRC and position updated
  void FlushChunk();
  void Fail(const std::string& what);

  std::string path_, partial_;
  McapWriteOptions options_;
  std::FILE* file_ = nullptr;
  uint64_t position_ = 0;
  uint32_t data_crc_ = 0;
  bool closed_ = false;  // renamed to path_
  bool failed_ = false;  // a write failed; the partial file is gone

  std::vector<Schema> schemas_;    // id = index + 1
  std::vector<Channel> channels_;  // id = index
  std::vector<uint8_t> schema_records_, channel_records_;

  // The open chunk: its records, time range and per-channel message index.
  std::vector<uint8_t> chunk_;
  TimeNs chunk_start_ = 0, chunk_end_ = 0;
  uint64_t chunk_messages_ = 0;
  std::map<uint16_t, std::vector<std::pair<uint64_t, uint64_t>>> chunk_index_;
  std::vector<uint8_t> compressed_;

  std::vector<ChunkIndexEntry> chunk_indexes_;
  std::map<uint16_t, uint64_t> channel_counts_;
  uint64_t message_count_ = 0;
  TimeNs start_ns_ = 0, end_ns_ = 0;
};

}  // namespace oanbv::bag
