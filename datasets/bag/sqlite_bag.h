// rosbag2's SQLite storage (storage_identifier "sqlite3", the default before
// Iron): one or more `.db3` files with the tables
//   topics(id, name, type, serialization_format, offered_qos_profiles, ...)
//   messages(id, topic_id, timestamp, data)
// and, from Jazzy, message_definitions(topic_type, encoding,
// encoded_message_definition, ...). Extra tables and columns are ignored.
//
// The files are opened read-only and immutable (no locks, no -wal or -shm
// files are created next to a bag that may sit on a read-only medium).
// Opening counts the messages per topic with one aggregate query per file; a
// read queries `timestamp BETWEEN start AND end` (and the wanted topic ids)
// ordered by timestamp and merges the files.
#pragma once

#include <memory>
#include <string>
#include <vector>

#include "datasets/bag/bag.h"

namespace oanbv::bag {

// How the message payloads of a bag are stored (metadata.yaml
// compression_mode MESSAGE with compression_format zstd: each `data` blob is
// one zstd frame).
enum class SqlitePayload { kPlain, kZstdPerMessage };

// Opens the `.db3` files of one bag (`files`, in metadata.yaml's order).
// `bag_path` is what BagSummary::path reports. Throws InputError naming the
// file: not an SQLite database, no `topics` or `messages` table, a column
// missing.
std::unique_ptr<BagReader> OpenSqliteBag(const std::vector<std::string>& files,
                                         const std::string& bag_path, SqlitePayload payload,
                                         const BagReadOptions& options);

}  // namespace oanbv::bag
