// MCAP (https://mcap.dev/spec, format version 0), read as a BagReader: the
// storage of rosbag2 since Iron, and what Foxglove and the MCAP CLI write.
//
// Opening a file with a summary section (Footer.summary_start != 0 and the
// summary holds the channels, a Statistics record and the chunk indexes)
// reads the footer and the summary only. Any other file is scanned once,
// linearly, which checks every chunk and the data section CRC and builds the
// same index in memory (BagSummary::indexed = false). A read then
// decompresses only the chunks whose time range meets the filter's window
// (and, when the index lists the channels of a chunk, only chunks with a
// wanted topic), and merges overlapping chunks so that messages come out in
// log-time order.
#pragma once

#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "datasets/bag/bag.h"

namespace oanbv::bag {

namespace mcap {

// "\x89MCAP0\r\n", at the start and the end of every file (spec: Magic).
inline constexpr uint8_t kMagic[8] = {0x89, 'M', 'C', 'A', 'P', '0', '\r', '\n'};

// Record opcodes (spec: Records).
enum Opcode : uint8_t {
  kHeader = 0x01,
  kFooter = 0x02,
  kSchema = 0x03,
  kChannel = 0x04,
  kMessage = 0x05,
  kChunk = 0x06,
  kMessageIndex = 0x07,
  kChunkIndex = 0x08,
  kAttachment = 0x09,
  kAttachmentIndex = 0x0A,
  kStatistics = 0x0B,
  kMetadata = 0x0C,
  kMetadataIndex = 0x0D,
  kSummaryOffset = 0x0E,
  kDataEnd = 0x0F,
};

// Opcode (1 byte) + record length (8 bytes).
inline constexpr uint64_t kRecordPrefix = 9;
// Footer: prefix + summary_start + summary_offset_start + summary_crc.
inline constexpr uint64_t kFooterRecordSize = kRecordPrefix + 8 + 8 + 4;

// CRC-32 (zlib's, as the spec's CRCs are) continued from `crc` over n bytes,
// for any n (zlib takes a uInt length).
uint32_t Crc32(uint32_t crc, const uint8_t* p, uint64_t n);

}  // namespace mcap

// Opens one `.mcap` file, or the `.mcap` files of one rosbag2 directory
// (`files`, in the order metadata.yaml lists them; their messages are merged
// by log time). `bag_path` is what BagSummary::path reports. Throws
// InputError naming the file and the offset of the offending record.
std::unique_ptr<BagReader> OpenMcap(const std::vector<std::string>& files,
                                    const std::string& bag_path, const BagReadOptions& options);

}  // namespace oanbv::bag
