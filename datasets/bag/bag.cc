#include "datasets/bag/bag.h"

#include <yaml.h>

#include <algorithm>
#include <cctype>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <sstream>

#include "core/geometry/error.h"
#include "datasets/bag/mcap.h"
#include "datasets/bag/sqlite_bag.h"

namespace oanbv::bag {

namespace fs = std::filesystem;

const BagTopic* BagSummary::FindTopic(const std::string& name) const {
  auto it = std::lower_bound(topics.begin(), topics.end(), name,
                             [](const BagTopic& t, const std::string& n) { return t.name < n; });
  return it != topics.end() && it->name == name ? &*it : nullptr;
}

bool BagReadOptions::IsValid(std::string* error) const {
  auto fail = [&](const std::string& e) {
    if (error) *error = e;
    return false;
  };
  if (max_message_bytes == 0) return fail("max_message_bytes must be > 0");
  if (max_chunk_bytes == 0) return fail("max_chunk_bytes must be > 0");
  return true;
}

namespace {

// What OpenBag needs of rosbag2's metadata.yaml.
struct Rosbag2Metadata {
  std::string storage_identifier;
  std::vector<std::string> relative_file_paths;
  std::string compression_format, compression_mode;
};

class YamlDocument {
 public:
  YamlDocument(const std::string& text, const std::string& path) {
    yaml_parser_initialize(&parser_);
    yaml_parser_set_input_string(&parser_, reinterpret_cast<const unsigned char*>(text.data()),
                                 text.size());
    if (!yaml_parser_load(&parser_, &doc_)) {
      const std::string problem = parser_.problem ? parser_.problem : "syntax error";
      const size_t line = parser_.problem_mark.line + 1;
      yaml_parser_delete(&parser_);
      throw InputError(path, "", "YAML: " + problem + " at line " + std::to_string(line));
    }
    loaded_ = true;
  }
  ~YamlDocument() {
    if (loaded_) {
      yaml_document_delete(&doc_);
      yaml_parser_delete(&parser_);
    }
  }
  YamlDocument(const YamlDocument&) = delete;
  YamlDocument& operator=(const YamlDocument&) = delete;
  yaml_node_t* Root() { return yaml_document_get_root_node(&doc_); }
  yaml_node_t* Node(int id) { return yaml_document_get_node(&doc_, id); }
  // The value under `key` in mapping `map`, or null.
  yaml_node_t* Get(yaml_node_t* map, const char* key) {
    if (!map || map->type != YAML_MAPPING_NODE) return nullptr;
    for (auto* p = map->data.mapping.pairs.start; p < map->data.mapping.pairs.top; ++p) {
      yaml_node_t* k = Node(p->key);
      if (k && k->type == YAML_SCALAR_NODE &&
          std::string(reinterpret_cast<const char*>(k->data.scalar.value), k->data.scalar.length) ==
              key)
        return Node(p->value);
    }
    return nullptr;
  }
  static bool Scalar(const yaml_node_t* n, std::string* out) {
    if (!n || n->type != YAML_SCALAR_NODE) return false;
    out->assign(reinterpret_cast<const char*>(n->data.scalar.value), n->data.scalar.length);
    return true;
  }

 private:
  yaml_parser_t parser_{};
  yaml_document_t doc_{};
  bool loaded_ = false;
};

Rosbag2Metadata ReadMetadata(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw InputError(path, "", "cannot read");
  std::stringstream ss;
  ss << in.rdbuf();
  YamlDocument doc(ss.str(), path);
  yaml_node_t* info = doc.Get(doc.Root(), "rosbag2_bagfile_information");
  if (!info || info->type != YAML_MAPPING_NODE)
    throw InputError(path, "rosbag2_bagfile_information", "missing: not a rosbag2 metadata.yaml");
  Rosbag2Metadata m;
  if (!YamlDocument::Scalar(doc.Get(info, "storage_identifier"), &m.storage_identifier))
    throw InputError(path, "rosbag2_bagfile_information.storage_identifier",
                     "missing (expected sqlite3 or mcap)");
  YamlDocument::Scalar(doc.Get(info, "compression_format"), &m.compression_format);
  YamlDocument::Scalar(doc.Get(info, "compression_mode"), &m.compression_mode);
  yaml_node_t* files = doc.Get(info, "relative_file_paths");
  if (!files || files->type != YAML_SEQUENCE_NODE)
    throw InputError(path, "rosbag2_bagfile_information.relative_file_paths",
                     "missing or not a list");
  for (auto* it = files->data.sequence.items.start; it < files->data.sequence.items.top; ++it) {
    std::string f;
    if (!YamlDocument::Scalar(doc.Node(*it), &f))
      throw InputError(path, "rosbag2_bagfile_information.relative_file_paths",
                       "an entry is not a string");
    m.relative_file_paths.push_back(f);
  }
  if (m.relative_file_paths.empty())
    throw InputError(path, "rosbag2_bagfile_information.relative_file_paths",
                     "empty: the bag lists no files");
  return m;
}

std::unique_ptr<BagReader> OpenDirectory(const std::string& path, const BagReadOptions& options) {
  const fs::path dir(path);
  const std::string meta_path = (dir / "metadata.yaml").string();
  if (!fs::is_regular_file(meta_path))
    throw InputError(path, "metadata.yaml", "not a rosbag2 bag directory: it has no metadata.yaml");
  const Rosbag2Metadata m = ReadMetadata(meta_path);
  const std::string& storage = m.storage_identifier;
  if (storage != "sqlite3" && storage != "mcap")
    throw InputError(meta_path, "rosbag2_bagfile_information.storage_identifier",
                     "'" + storage + "' (this reader knows sqlite3 and mcap)");
  const bool compressed =
      !m.compression_mode.empty() && m.compression_mode != "NONE" && !m.compression_format.empty();
  bool zstd_messages = false;
  if (compressed) {
    if (storage == "sqlite3" && m.compression_mode == "MESSAGE" && m.compression_format == "zstd") {
      zstd_messages = true;
    } else {
      throw InputError(meta_path, "rosbag2_bagfile_information.compression_mode",
                       "compressed bag (compression_mode " + m.compression_mode +
                           ", compression_format " + m.compression_format +
                           ") is not supported; `ros2 bag convert` it to an uncompressed bag (zstd "
                           "MESSAGE mode of sqlite3 bags is read)");
    }
  }
  std::vector<std::string> files;
  for (const auto& rel : m.relative_file_paths) {
    // rosbag2 before Foxy wrote the bag directory's name into the path.
    fs::path p = dir / rel;
    if (!fs::is_regular_file(p)) p = dir / fs::path(rel).filename();
    if (!fs::is_regular_file(p))
      throw InputError(meta_path, "rosbag2_bagfile_information.relative_file_paths",
                       "'" + rel + "' does not exist in " + path);
    files.push_back(p.string());
  }
  if (storage == "mcap") return OpenMcap(files, path, options);
  return OpenSqliteBag(
      files, path, zstd_messages ? SqlitePayload::kZstdPerMessage : SqlitePayload::kPlain, options);
}

}  // namespace

std::unique_ptr<BagReader> OpenBag(const std::string& path, const BagReadOptions& options) {
  std::string error;
  if (!options.IsValid(&error)) throw InputError(path, "BagReadOptions", error);
  std::error_code ec;
  const fs::file_status st = fs::status(path, ec);
  if (ec || !fs::exists(st)) throw InputError(path, "", "no such file or directory");
  if (fs::is_directory(st)) return OpenDirectory(path, options);
  if (!fs::is_regular_file(st)) throw InputError(path, "", "not a regular file or a bag directory");
  const fs::path p(path);
  if (p.filename() == "metadata.yaml") return OpenDirectory(p.parent_path().string(), options);
  std::string ext = p.extension().string();
  std::transform(ext.begin(), ext.end(), ext.begin(),
                 [](unsigned char c) { return std::tolower(c); });
  if (ext == ".mcap") return OpenMcap({path}, path, options);
  if (ext == ".db3") return OpenSqliteBag({path}, path, SqlitePayload::kPlain, options);
  // Another name: the first bytes tell.
  char head[16] = {};
  std::ifstream in(path, std::ios::binary);
  in.read(head, sizeof(head));
  if (in.gcount() >= 8 && std::memcmp(head, mcap::kMagic, 8) == 0)
    return OpenMcap({path}, path, options);
  if (in.gcount() == 16 && std::memcmp(head, "SQLite format 3", 16) == 0)
    return OpenSqliteBag({path}, path, SqlitePayload::kPlain, options);
  throw InputError(path, "",
                   "not a ROS 2 bag: expected a .mcap file, a .db3 file or a rosbag2 directory "
                   "with metadata.yaml");
}

std::vector<char> WantedTopics(const BagSummary& summary, const ReadFilter& filter) {
  std::vector<char> wanted(summary.topics.size(), 0);
  for (size_t i = 0; i < summary.topics.size(); ++i) {
    const BagTopic& t = summary.topics[i];
    if (filter.topics.empty()) {
      wanted[i] = t.encoding == "cdr";
    } else if (filter.topics.count(t.name)) {
      if (t.encoding != "cdr")
        throw InputError(
            summary.path, "",
            "topic " + t.name + ": unsupported message encoding '" + t.encoding + "' (only cdr)");
      wanted[i] = 1;
    }
  }
  return wanted;
}

}  // namespace oanbv::bag
