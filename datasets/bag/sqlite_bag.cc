#include "datasets/bag/sqlite_bag.h"

#include <sqlite3.h>
#include <sys/stat.h>
#include <zstd.h>

#include <algorithm>
#include <map>
#include <queue>
#include <set>
#include <tuple>

#include "core/geometry/error.h"

namespace oanbv::bag {
namespace {

constexpr uint64_t kProgressStep = 64ull << 20;

// "file:" URI of a path: the characters a URI gives a meaning to are escaped.
std::string FileUri(const std::string& path) {
  std::string uri = "file:";
  for (unsigned char c : path) {
    if (c == '%' || c == '?' || c == '#' || c <= 0x20 || c >= 0x7f) {
      char hex[4];
      std::snprintf(hex, sizeof(hex), "%%%02X", c);
      uri += hex;
    } else {
      uri += static_cast<char>(c);
    }
  }
  // immutable: no locking and no journal look-ups (spec: SQLite URI
  // filenames); mode=ro keeps the open read-only as well.
  return uri + "?mode=ro&immutable=1";
}

class Statement {
 public:
  Statement(sqlite3* db, const std::string& sql, const std::string& path) : path_(path) {
    if (sqlite3_prepare_v2(db, sql.c_str(), -1, &stmt_, nullptr) != SQLITE_OK) {
      const std::string msg = sqlite3_errmsg(db);
      sqlite3_finalize(stmt_);
      throw InputError(path, "", "SQLite: " + msg + " (in: " + sql + ")");
    }
  }
  ~Statement() { sqlite3_finalize(stmt_); }
  Statement(const Statement&) = delete;
  Statement& operator=(const Statement&) = delete;
  // Next row; false at the end.
  bool Step() {
    const int rc = sqlite3_step(stmt_);
    if (rc == SQLITE_ROW) return true;
    if (rc == SQLITE_DONE) return false;
    throw InputError(path_, "", std::string("SQLite: ") + sqlite3_errmsg(sqlite3_db_handle(stmt_)));
  }
  void Bind(int i, int64_t v) { sqlite3_bind_int64(stmt_, i, v); }
  int64_t Int(int col) const { return sqlite3_column_int64(stmt_, col); }
  std::string Text(int col) const {
    const unsigned char* t = sqlite3_column_text(stmt_, col);
    return t ? reinterpret_cast<const char*>(t) : "";
  }
  const uint8_t* Blob(int col, size_t* size) const {
    const void* p = sqlite3_column_blob(stmt_, col);
    *size = static_cast<size_t>(sqlite3_column_bytes(stmt_, col));
    return static_cast<const uint8_t*>(p);
  }

 private:
  std::string path_;
  sqlite3_stmt* stmt_ = nullptr;
};

struct DbFile {
  std::string path;
  sqlite3* db = nullptr;
  std::map<int64_t, int32_t> topic_of_id;  // topics.id -> index into the summary's topics
  ~DbFile() {
    if (db) sqlite3_close(db);
  }
};

struct TopicRow {
  int64_t id;
  BagTopic topic;
};

class SqliteBag : public BagReader {
 public:
  SqliteBag(const std::vector<std::string>& files, const std::string& bag_path,
            SqlitePayload payload, const BagReadOptions& options)
      : payload_(payload), options_(options) {
    summary_.path = bag_path;
    summary_.storage = "sqlite3";
    summary_.files = files;
    summary_.indexed = true;
    std::map<std::string, BagTopic> topics;
    std::vector<std::vector<TopicRow>> rows_of_file;
    bool have_time = false;
    for (size_t i = 0; i < files.size(); ++i) {
      auto f = std::make_unique<DbFile>();
      f->path = files[i];
      struct stat st {};
      if (::stat(f->path.c_str(), &st) != 0 || !S_ISREG(st.st_mode))
        throw InputError(f->path, "", "no such file (a .db3 file of the bag)");
      summary_.bytes += static_cast<uint64_t>(st.st_size);
      if (sqlite3_open_v2(FileUri(f->path).c_str(), &f->db, SQLITE_OPEN_READONLY | SQLITE_OPEN_URI,
                          nullptr) != SQLITE_OK)
        throw InputError(f->path, "",
                         std::string("cannot open as SQLite: ") +
                             (f->db ? sqlite3_errmsg(f->db) : "out of memory"));
      const bool has_definitions = CheckSchema(*f);
      rows_of_file.push_back(ReadTopics(*f, has_definitions));
      // Counts and time range per topic, from the messages themselves.
      Statement counts(f->db,
                       "SELECT topic_id, COUNT(*), MIN(timestamp), MAX(timestamp) FROM messages "
                       "GROUP BY topic_id",
                       f->path);
      std::map<int64_t, uint64_t> count_of_id;
      while (counts.Step()) {
        count_of_id[counts.Int(0)] = static_cast<uint64_t>(counts.Int(1));
        const TimeNs lo = counts.Int(2), hi = counts.Int(3);
        if (!have_time || lo < summary_.start_ns) summary_.start_ns = lo;
        if (!have_time || hi > summary_.end_ns) summary_.end_ns = hi;
        have_time = true;
        summary_.message_count += static_cast<uint64_t>(counts.Int(1));
      }
      for (auto& row : rows_of_file.back()) {
        row.topic.message_count = count_of_id.count(row.id) ? count_of_id[row.id] : 0;
        count_of_id.erase(row.id);
        auto [it, inserted] = topics.emplace(row.topic.name, row.topic);
        if (!inserted) {
          if (it->second.type != row.topic.type || it->second.encoding != row.topic.encoding)
            throw InputError(f->path, "topics",
                             "topic " + row.topic.name + " has type '" + row.topic.type + "' (" +
                                 row.topic.encoding + ") here and '" + it->second.type + "' (" +
                                 it->second.encoding + ") in another file of the bag");
          it->second.message_count += row.topic.message_count;
        }
      }
      if (!count_of_id.empty())
        throw InputError(f->path, "messages.topic_id",
                         std::to_string(count_of_id.begin()->second) + " messages have topic_id " +
                             std::to_string(count_of_id.begin()->first) +
                             ", which the topics table does not list");
      files_.push_back(std::move(f));
    }
    std::map<std::string, int32_t> index;
    for (auto& [name, t] : topics) {
      index[name] = static_cast<int32_t>(summary_.topics.size());
      summary_.topics.push_back(t);
    }
    for (size_t i = 0; i < files_.size(); ++i)
      for (const auto& row : rows_of_file[i])
        files_[i]->topic_of_id[row.id] = index[row.topic.name];
  }

  ~SqliteBag() override {
    if (zstd_) ZSTD_freeDCtx(zstd_);
  }

  const BagSummary& Summary() const override { return summary_; }

  void Read(const ReadFilter& filter, const MessageCallback& on_message,
            const ProgressCallback& progress) override;

 private:
  static std::set<std::string> Columns(const DbFile& f, const std::string& table) {
    Statement s(f.db, "PRAGMA table_info(" + table + ")", f.path);
    std::set<std::string> cols;
    while (s.Step()) cols.insert(s.Text(1));
    return cols;
  }

  // Throws unless `f` is a rosbag2 database; returns whether it has Jazzy's
  // message_definitions table.
  static bool CheckSchema(DbFile& f) {
    std::set<std::string> tables;
    {
      // The first read of the file: a file that is not a database fails here.
      sqlite3_stmt* probe = nullptr;
      int rc = sqlite3_prepare_v2(f.db, "SELECT name FROM sqlite_master WHERE type = 'table'", -1,
                                  &probe, nullptr);
      if (rc == SQLITE_OK) {
        while ((rc = sqlite3_step(probe)) == SQLITE_ROW)
          tables.insert(reinterpret_cast<const char*>(sqlite3_column_text(probe, 0)));
      }
      const std::string msg = sqlite3_errmsg(f.db);
      sqlite3_finalize(probe);
      if (rc != SQLITE_DONE)
        throw InputError(
            f.path, "",
            "not an SQLite database (SQLite: " + msg + "); a rosbag2 sqlite3 bag is a .db3 file");
    }
    const std::pair<const char*, std::vector<const char*>> required[] = {
        {"topics", {"id", "name", "type", "serialization_format"}},
        {"messages", {"id", "topic_id", "timestamp", "data"}}};
    for (const auto& [table, cols] : required) {
      if (!tables.count(table))
        throw InputError(
            f.path, table,
            std::string("no table '") + table + "': an SQLite database, but not a rosbag2 bag");
      const auto have = Columns(f, table);
      for (const char* c : cols)
        if (!have.count(c))
          throw InputError(
              f.path, std::string(table) + "." + c,
              std::string("table '") + table + "' has no column '" + c + "': not a rosbag2 bag");
    }
    return tables.count("message_definitions") > 0 &&
           Columns(f, "message_definitions").count("encoded_message_definition") > 0;
  }

  static std::vector<TopicRow> ReadTopics(const DbFile& f, bool has_definitions) {
    std::map<std::string, std::pair<std::string, std::string>> definitions;
    if (has_definitions) {
      Statement s(f.db,
                  "SELECT topic_type, encoding, encoded_message_definition FROM "
                  "message_definitions",
                  f.path);
      while (s.Step()) definitions[s.Text(0)] = {s.Text(1), s.Text(2)};
    }
    std::vector<TopicRow> rows;
    Statement s(f.db, "SELECT id, name, type, serialization_format FROM topics ORDER BY id",
                f.path);
    while (s.Step()) {
      TopicRow row;
      row.id = s.Int(0);
      row.topic.name = s.Text(1);
      row.topic.type = s.Text(2);
      row.topic.encoding = s.Text(3);
      auto d = definitions.find(row.topic.type);
      if (d != definitions.end()) {
        row.topic.schema_encoding = d->second.first;
        row.topic.schema = d->second.second;
      }
      rows.push_back(std::move(row));
    }
    return rows;
  }

  SqlitePayload payload_;
  BagReadOptions options_;
  BagSummary summary_;
  std::vector<std::unique_ptr<DbFile>> files_;
  std::vector<uint8_t> inflated_;
  ZSTD_DCtx* zstd_ = nullptr;
};

void SqliteBag::Read(const ReadFilter& filter, const MessageCallback& on_message,
                     const ProgressCallback& progress) {
  // 1. The wanted topics (WantedTopics, bag.h).
  const std::vector<char> wanted = WantedTopics(summary_, filter);
  if (filter.start_ns > filter.end_ns) return;

  // 2. One query per file, each ordered by (timestamp, id): stored order for ties.
  std::vector<std::unique_ptr<Statement>> queries;
  for (const auto& f : files_) {
    std::string ids;
    for (const auto& [id, topic] : f->topic_of_id)
      if (wanted[topic]) ids += (ids.empty() ? "" : ",") + std::to_string(id);
    if (ids.empty()) {
      queries.push_back(nullptr);
      continue;
    }
    auto q = std::make_unique<Statement>(
        f->db,
        "SELECT topic_id, timestamp, data FROM messages WHERE timestamp BETWEEN ?1 AND ?2 AND "
        "topic_id IN (" +
            ids + ") ORDER BY timestamp, id",
        f->path);
    q->Bind(1, filter.start_ns);
    q->Bind(2, filter.end_ns);
    queries.push_back(std::move(q));
  }

  // 3. Merge the files by (timestamp, file index).
  using Head = std::pair<TimeNs, size_t>;
  std::priority_queue<Head, std::vector<Head>, std::greater<Head>> heap;
  for (size_t i = 0; i < queries.size(); ++i)
    if (queries[i] && queries[i]->Step()) heap.push({queries[i]->Int(1), i});
  uint64_t done = 0, reported = 0;
  while (!heap.empty()) {
    const size_t i = heap.top().second;
    heap.pop();
    Statement& q = *queries[i];
    const DbFile& f = *files_[i];
    BagMessage m;
    m.topic = &summary_.topics[f.topic_of_id.at(q.Int(0))];
    m.log_time_ns = m.publish_time_ns = q.Int(1);
    m.data = q.Blob(2, &m.size);
    if (m.size > options_.max_message_bytes)
      throw InputError(f.path, "messages.data",
                       "a message on " + m.topic->name + " at " + std::to_string(m.log_time_ns) +
                           " has " + std::to_string(m.size) + " bytes, more than the limit " +
                           std::to_string(options_.max_message_bytes) +
                           " (BagReadOptions::max_message_bytes)");
    if (payload_ == SqlitePayload::kZstdPerMessage) {
      const unsigned long long n = ZSTD_getFrameContentSize(m.data, m.size);
      if (n == ZSTD_CONTENTSIZE_ERROR || n == ZSTD_CONTENTSIZE_UNKNOWN)
        throw InputError(f.path, "messages.data",
                         "a message on " + m.topic->name + " at " + std::to_string(m.log_time_ns) +
                             " is not a zstd frame with its size (compression_mode MESSAGE)");
      if (n > options_.max_message_bytes)
        throw InputError(f.path, "messages.data",
                         "a message on " + m.topic->name + " decompresses to " + std::to_string(n) +
                             " bytes, more than the limit " +
                             std::to_string(options_.max_message_bytes) +
                             " (BagReadOptions::max_message_bytes)");
      if (!zstd_) zstd_ = ZSTD_createDCtx();
      inflated_.resize(std::max<size_t>(n, 1));
      const size_t got = ZSTD_decompressDCtx(zstd_, inflated_.data(), n, m.data, m.size);
      if (ZSTD_isError(got) || got != n)
        throw InputError(
            f.path, "messages.data",
            "a message on " + m.topic->name + " at " + std::to_string(m.log_time_ns) +
                ": zstd: " + (ZSTD_isError(got) ? ZSTD_getErrorName(got) : "short frame"));
      m.data = inflated_.data();
      m.size = n;
    }
    done += m.size;
    if (!on_message(m)) return;
    if (progress && done - reported >= kProgressStep) {
      progress(std::min(done, summary_.bytes), summary_.bytes);
      reported = done;
    }
    if (q.Step()) heap.push({q.Int(1), i});
  }
  if (progress) progress(summary_.bytes, summary_.bytes);
}

}  // namespace

std::unique_ptr<BagReader> OpenSqliteBag(const std::vector<std::string>& files,
                                         const std::string& bag_path, SqlitePayload payload,
                                         const BagReadOptions& options) {
  return std::make_unique<SqliteBag>(files, bag_path, payload, options);
}

}  // namespace oanbv::bag
