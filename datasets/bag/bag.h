// ROS 2 bags, read as containers of serialized messages: rosbag2's MCAP
// storage (a `.mcap` file, rosbag2's default since Iron) and its SQLite
// storage (a bag directory with `metadata.yaml` and `.db3` files, or one
// `.db3` file). This layer knows topics, types, stamps and bytes; what the
// bytes mean (CDR, sensor_msgs, tf2_msgs...) is datasets/bag/ros_messages.h.
//
// Errors: a file that is not a bag, is truncated, has a bad magic, a CRC
// mismatch, an unknown compression or a message encoding other than CDR
// throws InputError naming the file and, where there is one, the record or
// topic. Nothing is read half: a reader either opens the whole index or
// throws.
#pragma once

#include <cstdint>
#include <functional>
#include <limits>
#include <memory>
#include <set>
#include <string>
#include <vector>

namespace oanbv::bag {

// Nanoseconds since the UNIX epoch (rosbag2's receive time, MCAP log_time).
using TimeNs = int64_t;
inline constexpr TimeNs kTimeMin = std::numeric_limits<TimeNs>::min();
inline constexpr TimeNs kTimeMax = std::numeric_limits<TimeNs>::max();

struct BagTopic {
  std::string name;              // "/camera/color/image_raw"
  std::string type;              // "sensor_msgs/msg/Image"
  std::string encoding = "cdr";  // message encoding
  std::string schema_encoding;   // "ros2msg", "ros2idl" or "" (SQLite bags)
  std::string schema;            // the message definition text, when stored
  uint64_t message_count = 0;
};

struct BagSummary {
  std::string path;              // as opened
  std::string storage;           // "mcap" | "sqlite3"
  std::string profile;           // MCAP Header.profile ("ros2" from rosbag2); "" for SQLite
  std::vector<BagTopic> topics;  // sorted by name
  uint64_t message_count = 0;
  TimeNs start_ns = 0, end_ns = 0;  // log time of the first and last message (0, 0 when empty)
  uint64_t bytes = 0;               // size on disk (all files)
  // MCAP: the file has a summary section with chunk indexes, so opening it
  // read only the summary and a time window is read by seeking. false:
  // opening scanned the whole file once (counting the messages and building
  // the same chunk index in memory). SQLite bags are always indexed.
  bool indexed = true;
  std::vector<std::string> files;  // the files that make up the bag
  const BagTopic* FindTopic(const std::string& name) const;
};

// One message as stored; `data` is valid only during the callback.
struct BagMessage {
  const BagTopic* topic = nullptr;
  TimeNs log_time_ns = 0;
  TimeNs publish_time_ns = 0;  // MCAP publish_time; SQLite bags: = log time
  const uint8_t* data = nullptr;
  size_t size = 0;  // bytes, CDR encapsulation header included
};

struct ReadFilter {
  // Empty: every topic whose encoding is cdr (topics in another encoding are
  // listed in the summary but have to be asked for by name, which throws).
  // A name the bag does not hold matches nothing.
  std::set<std::string> topics;
  TimeNs start_ns = kTimeMin;  // inclusive
  TimeNs end_ns = kTimeMax;    // inclusive
};

// Return false to stop reading.
using MessageCallback = std::function<bool(const BagMessage&)>;
// Bytes of the bag processed so far, of `total` (a long read reports at
// least every 64 MiB and at the end).
using ProgressCallback = std::function<void(uint64_t done, uint64_t total)>;

struct BagReadOptions {
  bool check_crc = true;  // MCAP: verify chunk, data-section and summary CRCs when non-zero
  uint64_t max_message_bytes = 1ull << 30;  // a record or message larger is refused
  uint64_t max_chunk_bytes = 4ull << 30;    // a chunk's uncompressed_size larger is refused
  ProgressCallback progress;                // opening a bag without a summary scans it
  bool IsValid(std::string* error) const;
};

// Which of summary.topics a read wants, by index: every CDR topic when
// the filter names none, else the named ones, each of which must be CDR
// (InputError "topic /x: unsupported message encoding 'json' (only cdr)").
// A name the bag does not hold matches nothing. Shared by the readers.
std::vector<char> WantedTopics(const BagSummary& summary, const ReadFilter& filter);

class BagReader {
 public:
  virtual ~BagReader() = default;
  virtual const BagSummary& Summary() const = 0;
  // Calls `on_message` for each message matching `filter`, in log-time
  // order (ties in the order they are stored). An indexed MCAP reads only
  // the chunks whose time range meets the window; a SQLite bag queries it.
  virtual void Read(const ReadFilter& filter, const MessageCallback& on_message,
                    const ProgressCallback& progress = {}) = 0;
};

// Opens `path`: a `.mcap` file, a rosbag2 directory (metadata.yaml naming
// its `.db3` or `.mcap` files) or a `.db3` file. Throws InputError.
std::unique_ptr<BagReader> OpenBag(const std::string& path,
                                   const BagReadOptions& options = BagReadOptions());

}  // namespace oanbv::bag
