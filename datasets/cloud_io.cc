#include "datasets/cloud_io.h"

#include <algorithm>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <vector>

#include <pcl/PCLPointCloud2.h>
#include <pcl/conversions.h>
#include <pcl/io/pcd_io.h>
#include <pcl/io/ply_io.h>

#include "core/geometry/error.h"
#include "core/geometry/pcl_quiet.h"

namespace oanbv {
namespace fs = std::filesystem;

namespace {

std::string Lower(std::string s) {
  for (char& c : s) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
  return s;
}

bool HasField(const pcl::PCLPointCloud2& blob, const std::string& name) {
  for (const auto& f : blob.fields)
    if (f.name == name) return true;
  return false;
}

// Headers are text before the body; 1 MiB holds any real one (PLY comments
// included) and bounds what a file without an end marker costs.
constexpr size_t kMaxHeaderBytes = 1 << 20;

std::string ReadPrefix(const std::string& path, size_t max_bytes) {
  std::ifstream in(path, std::ios::binary);
  std::string out(max_bytes, '\0');
  in.read(&out[0], static_cast<std::streamsize>(max_bytes));
  out.resize(static_cast<size_t>(in.gcount()));
  return out;
}

// Splits on the separators PCL's and PLY's readers use (space, tab, CR), so
// that a byte such as \v or \x85 cannot make this parser and PCL's see
// different tokens.
std::vector<std::string> Tokens(const std::string& line) {
  std::vector<std::string> out;
  std::string t;
  for (const char c : line) {
    if (c == ' ' || c == '\t' || c == '\r') {
      if (!t.empty()) out.push_back(t);
      t.clear();
    } else {
      t += c;
    }
  }
  if (!t.empty()) out.push_back(t);
  return out;
}

// A decimal count without sign, exponent or overflow; false otherwise.
bool ParseCount(const std::string& s, uint64_t* out) {
  if (s.empty() || s.size() > 19) return false;
  uint64_t v = 0;
  for (const char c : s) {
    if (c < '0' || c > '9') return false;
    v = v * 10 + static_cast<uint64_t>(c - '0');
  }
  *out = v;
  return true;
}

// The next header line starting at *pos (without '\n' or '\r'); false at the
// end of the prefix.
bool NextLine(const std::string& text, size_t* pos, std::string* line) {
  if (*pos >= text.size()) return false;
  size_t end = text.find('\n', *pos);
  if (end == std::string::npos) return false;  // a header line always ends in '\n'
  *line = text.substr(*pos, end - *pos);
  if (!line->empty() && line->back() == '\r') line->pop_back();
  *pos = end + 1;
  return true;
}

std::string N(uint64_t v) { return std::to_string(v); }

// The declared size of a PCD file, checked against the file size and the
// limit before PCL's readHeader, which resizes the data to POINTS x point
// size before anything is verified.
void CheckPcdHeader(const std::string& path, const std::string& field, uint64_t file_size,
                    const CloudReadOptions& options) {
  const std::string text = ReadPrefix(path, kMaxHeaderBytes);
  size_t pos = 0;
  std::string line;
  std::vector<uint64_t> sizes, counts;
  size_t num_fields = 0;
  bool has_width = false, has_height = false, has_points = false, has_data = false;
  uint64_t width = 0, height = 0, points = 0;
  std::string data;
  std::vector<std::string> types, names;
  auto bad = [&](const std::string& key, const std::string& what) {
    return InputError(path, field, "PCD header " + key + " " + what);
  };
  while (!has_data && NextLine(text, &pos, &line)) {
    const auto t = Tokens(line);
    if (t.empty() || t[0][0] == '#') continue;
    const std::string& key = t[0];
    if (key == "FIELDS" || key == "COLUMNS") {
      num_fields = t.size() - 1;
      names.assign(t.begin() + 1, t.end());
    } else if (key == "SIZE" || key == "COUNT") {
      auto& v = key == "SIZE" ? sizes : counts;
      v.clear();
      for (size_t i = 1; i < t.size(); ++i) {
        uint64_t x = 0;
        if (!ParseCount(t[i], &x)) throw bad(key, "has a non-integer entry '" + t[i] + "'");
        v.push_back(x);
      }
    } else if (key == "WIDTH" || key == "HEIGHT" || key == "POINTS") {
      uint64_t x = 0;
      if (t.size() != 2 || !ParseCount(t[1], &x))
        throw bad(key, "must be one non-negative integer (got '" + line + "')");
      if (x > options.max_points)
        throw bad(key, "declares " + N(x) + " points, more than the limit of " +
                           N(options.max_points) + " (max_points, --max-points)");
      (key == "WIDTH" ? width : key == "HEIGHT" ? height : points) = x;
      (key == "WIDTH" ? has_width : key == "HEIGHT" ? has_height : has_points) = true;
    } else if (key == "DATA") {
      if (t.size() != 2) throw bad("DATA", "must be ascii, binary or binary_compressed");
      data = Lower(t[1]);
      has_data = true;
    } else if (key == "TYPE") {
      // PCL sizes fields by these letters: anything else misleads it.
      types.assign(t.begin() + 1, t.end());
      for (const std::string& type : types)
        if (type != "I" && type != "U" && type != "F")
          throw bad("TYPE", "entry '" + type.substr(0, 20) + "' is not I, U or F");
    } else if (key != "VERSION" && key != "VIEWPOINT") {
      // PCL matches keys by prefix ("POINTSx" is POINTS to it): a line this
      // parser would skip must not be one PCL reads differently.
      throw InputError(path, field, "PCD header has an unknown line '" + line.substr(0, 40) + "'");
    }
  }
  if (!has_data) throw InputError(path, field, "not a valid PCD file (no DATA line in the header)");
  // PCL's header reader does not stop at DATA: it reads on while lines are
  // empty, comments or header keys (matched by prefix), so data that starts
  // with one is read as more header (fuzz_cloud: "COLUMNS" in a binary
  // body redefined the fields). Refuse what PCL would read that way.
  for (size_t at = pos; at < text.size();) {
    size_t end = text.find('\n', at);
    if (end == std::string::npos) end = text.size();
    const std::string data_line = text.substr(at, end - at);
    at = end + 1;
    if (data_line.empty()) continue;  // PCL skips it and reads the next line
    size_t b = 0;
    while (b < data_line.size() && std::strchr(" \t\r\v\f", data_line[b])) ++b;
    const std::string first = data_line.substr(b, data_line.find_first_of(" \t\r\v\f", b) - b);
    if (first.rfind('#', 0) == 0 || first.rfind("VERSION", 0) == 0) continue;  // skipped too
    for (const char* key : {"FIELDS", "COLUMNS", "SIZE", "TYPE", "COUNT", "WIDTH", "HEIGHT",
                            "VIEWPOINT", "POINTS", "DATA"})
      if (first.rfind(key, 0) == 0)
        throw InputError(path, field,
                         "PCD data after the DATA line starts with '" + std::string(key) +
                             "', which PCL would read as more header");
    break;
  }
  if (!has_width || num_fields == 0)
    throw InputError(path, field, "not a valid PCD file (header lacks FIELDS or WIDTH)");
  if (!has_height) height = 1;
  // Both are below max_points, so the product fits in 64 bits.
  const uint64_t wh = width * height;
  if (wh > options.max_points)
    throw bad("WIDTH x HEIGHT", "declares " + N(wh) + " points, more than the limit of " +
                                    N(options.max_points) + " (max_points, --max-points)");
  // PCL sizes the data by one and reads by the other: they must agree.
  if (!has_points) throw InputError(path, field, "PCD header has no POINTS line");
  if (points != wh) throw bad("POINTS", N(points) + " != WIDTH x HEIGHT = " + N(wh));
  if (sizes.size() != num_fields)
    throw bad("SIZE", "has " + N(sizes.size()) + " entries for " + N(num_fields) + " fields");
  if (num_fields > 4096) throw bad("FIELDS", "lists " + N(num_fields) + " fields (at most 4096)");
  // Without TYPE, PCL guesses each field's type, and a 1-byte rgb becomes
  // a 4-byte float read past the end of the data.
  if (types.empty()) throw InputError(path, field, "PCD header has no TYPE line");
  if (types.size() != num_fields)
    throw bad("TYPE", "has " + N(types.size()) + " entries for " + N(num_fields) + " fields");
  if (counts.empty()) counts.assign(num_fields, 1);
  if (counts.size() != num_fields)
    throw bad("COUNT", "has " + N(counts.size()) + " entries for " + N(num_fields) + " fields");
  uint64_t point_step = 0, values = 0;
  for (size_t i = 0; i < num_fields; ++i) {
    if (sizes[i] != 1 && sizes[i] != 2 && sizes[i] != 4 && sizes[i] != 8)
      throw bad("SIZE", "entry " + N(sizes[i]) + " is not 1, 2, 4 or 8 bytes");
    if (counts[i] == 0 || counts[i] > 65536) throw bad("COUNT", "entry must be in 1..65536");
    if (types[i] == "F" && sizes[i] != 4 && sizes[i] != 8)
      throw bad("SIZE", "entry " + N(sizes[i]) + " of float field '" + names[i].substr(0, 20) +
                            "' is not 4 or 8 bytes");
    // PCL copies these into its point types as they are there: a float x,
    // y, z and a 4-byte packed colour, one value each. Anything else would
    // be read as zeros or past the end of the data.
    const std::string& name = names[i];
    if ((name == "x" || name == "y" || name == "z") &&
        (types[i] != "F" || sizes[i] != 4 || counts[i] != 1))
      throw bad("FIELDS", "field '" + name + "' must be TYPE F, SIZE 4, COUNT 1 (got " + types[i] +
                              " " + N(sizes[i]) + " " + N(counts[i]) + ")");
    if ((name == "rgb" || name == "rgba") && (sizes[i] != 4 || counts[i] != 1))
      throw bad("FIELDS", "field '" + name + "' must be SIZE 4, COUNT 1 (got SIZE " + N(sizes[i]) +
                              ", COUNT " + N(counts[i]) + ")");
    point_step += sizes[i] * counts[i];
    values += counts[i];
  }
  if (point_step > (1 << 20)) throw bad("SIZE", "gives points of more than 1 MiB each");
  const uint64_t n = std::max(points, wh);
  const uint64_t body = file_size > pos ? file_size - pos : 0;
  if (data == "ascii") {
    // One value is at least a digit and a separator.
    if (n > 0 && n * values * 2 > body + 1)
      throw bad("POINTS", "declares " + N(n) + " points of " + N(values) + " values (at least " +
                              N(n * values * 2 - 1) + " bytes of text) but the file has " +
                              N(body) + " bytes after the header");
  } else if (data == "binary") {
    if (n * point_step > body)
      throw InputError(path, field,
                       "PCD file is truncated (" + N(file_size) + " bytes, header promises " +
                           N(pos + n * point_step) + ")");
  } else if (data == "binary_compressed") {
    if (body < 8 || text.size() < pos + 8)
      throw InputError(path, field, "PCD file is truncated (no compressed sizes after DATA)");
    uint32_t compressed = 0, uncompressed = 0;
    std::memcpy(&compressed, text.data() + pos, 4);
    std::memcpy(&uncompressed, text.data() + pos + 4, 4);
    if (compressed > body - 8)
      throw bad("DATA binary_compressed", "declares " + N(compressed) +
                                              " compressed bytes but the file has " + N(body - 8) +
                                              " after the header");
    if (uncompressed != n * point_step)
      throw bad("DATA binary_compressed", "declares " + N(uncompressed) +
                                              " uncompressed bytes but " + N(n) + " points of " +
                                              N(point_step) + " bytes are " + N(n * point_step));
    // LZF codes at most 264 bytes in a 3-byte back reference.
    if (uncompressed > uint64_t{compressed} * 88 + 264)
      throw bad("DATA binary_compressed", "declares " + N(uncompressed) +
                                              " uncompressed bytes, more than LZF can make of " +
                                              N(compressed) + " compressed bytes");
  } else {
    throw bad("DATA", "must be ascii, binary or binary_compressed (got '" + data + "')");
  }
}

int PlyTypeSize(const std::string& t) {
  if (t == "char" || t == "uchar" || t == "int8" || t == "uint8") return 1;
  if (t == "short" || t == "ushort" || t == "int16" || t == "uint16") return 2;
  if (t == "int" || t == "uint" || t == "int32" || t == "uint32" || t == "float" || t == "float32")
    return 4;
  if (t == "double" || t == "float64") return 8;
  return 0;
}

// PCL's PLY reader packs red, green and blue into one rgb field as they
// arrive and aborts (assert) when blue comes without a red before it: the
// colour properties must be red, green, blue in this order, alpha after.
void CheckPlyColours(const std::string& path, const std::string& field,
                     const std::vector<std::string>& names) {
  auto index = [&](const std::string& a, const std::string& b) {
    int found = -1, count = 0;
    for (size_t i = 0; i < names.size(); ++i)
      if (names[i] == a || names[i] == b) {
        found = static_cast<int>(i);
        ++count;
      }
    return count > 1 ? -2 : found;
  };
  const int r = index("red", "diffuse_red"), g = index("green", "diffuse_green"),
            b = index("blue", "diffuse_blue"), a = index("alpha", "alpha");
  if (r == -1 && g == -1 && b == -1 && a == -1) return;
  if (r < 0 || g != r + 1 || b != g + 1 || (a != -1 && a != b + 1))
    throw InputError(path, field,
                     "PLY header vertex colours must be the properties red, green, blue (then "
                     "alpha), once each and in this order");
}

}  // namespace

PlyCounts CheckPlyHeader(const std::string& path, const std::string& field, uint64_t max_vertices,
                         uint64_t max_faces, const std::string& vertex_limit_name,
                         const std::string& face_limit_name) {
  std::error_code ec;
  const uint64_t file_size = fs::file_size(path, ec);
  if (ec) throw InputError(path, field, "file does not exist");
  const std::string text = ReadPrefix(path, kMaxHeaderBytes);
  size_t pos = 0;
  std::string line;
  if (!NextLine(text, &pos, &line) || line != "ply")
    throw InputError(path, field, "not a PLY file (first line is not 'ply')");
  struct Element {
    std::string name;
    uint64_t count = 0;
    uint64_t min_bytes = 0;  // fewest bytes one element can take
    uint64_t properties = 0;
  };
  std::vector<Element> elements;
  std::vector<std::string> vertex_properties;
  bool ascii = false, has_format = false, ended = false;
  auto bad = [&](const std::string& what) { return InputError(path, field, "PLY header " + what); };
  while (!ended && NextLine(text, &pos, &line)) {
    const auto t = Tokens(line);
    if (t.empty() || t[0] == "comment" || t[0] == "obj_info") continue;
    if (t[0] == "format") {
      if (t.size() < 2) throw bad("format line is incomplete");
      if (t[1] == "ascii")
        ascii = true;
      else if (t[1] != "binary_little_endian" && t[1] != "binary_big_endian")
        throw bad("format '" + t[1] + "' is not ascii or binary");
      has_format = true;
    } else if (t[0] == "element") {
      Element e;
      if (t.size() != 3 || !ParseCount(t[2], &e.count))
        throw bad("element line must be 'element NAME COUNT' (got '" + line + "')");
      e.name = t[1];
      const uint64_t limit = e.name == "vertex" ? max_vertices
                             : e.name == "face" ? max_faces
                                                : std::max(max_vertices, max_faces);
      if (e.count > limit)
        throw bad("element " + e.name + " declares " + N(e.count) + ", more than the limit of " +
                  N(limit) + " (" + (e.name == "face" ? face_limit_name : vertex_limit_name) + ")");
      elements.push_back(e);
    } else if (t[0] == "property") {
      if (elements.empty()) throw bad("property before any element");
      Element& e = elements.back();
      int size = 0;
      if (t.size() == 5 && t[1] == "list")
        size = PlyTypeSize(t[2]);  // a list holds at least its count
      else if (t.size() == 3)
        size = PlyTypeSize(t[1]);
      if (size == 0) throw bad("property line '" + line + "' has an unknown type");
      e.min_bytes += ascii ? 2 : static_cast<uint64_t>(size);
      ++e.properties;
      if (e.name == "vertex") vertex_properties.push_back(t.back());
    } else if (t[0] == "end_header") {
      ended = true;
    } else {
      throw bad("has an unknown line '" + line.substr(0, 40) + "'");
    }
  }
  if (!ended) throw bad("has no end_header line in its first " + N(kMaxHeaderBytes) + " bytes");
  if (!has_format) throw bad("has no format line");
  const uint64_t body = file_size > pos ? file_size - pos : 0;
  // Counts are below the limits (< 2^32 in practice), element sizes are
  // small: sums of products stay far from 2^64 for any sane limit.
  long double need = 0;
  PlyCounts counts;
  counts.vertex_properties = vertex_properties;
  for (const Element& e : elements) {
    need += static_cast<long double>(e.count) * e.min_bytes;
    if (need > static_cast<long double>(body) + 1)
      throw bad("element " + e.name + " declares " + N(e.count) + " (at least " +
                N(static_cast<uint64_t>(static_cast<long double>(e.count) * e.min_bytes)) +
                " bytes) but the file has " + N(body) + " bytes after the header");
    if (e.name == "vertex") counts.vertices = e.count;
    if (e.name == "face") counts.faces = e.count;
  }
  return counts;
}

Cloud::Ptr LoadCloudFile(const std::string& path, const std::string& field, size_t* dropped,
                         const CloudReadOptions& options) {
  if (!fs::is_regular_file(path)) throw InputError(path, field, "file does not exist");
  const std::string ext = Lower(fs::path(path).extension().string());
  const auto file_size = fs::file_size(path);
  if (file_size == 0) throw InputError(path, field, "file is empty");
  QuietPcl quiet;
  pcl::PCLPointCloud2 blob;
  int rc = -1;
  try {
    if (ext == ".pcd") {
      CheckPcdHeader(path, field, file_size, options);
      pcl::PCDReader reader;
      // Check the header and the body length before PCL touches the body:
      // a truncated binary body must be an error, not a short cloud.
      Eigen::Vector4f origin;
      Eigen::Quaternionf orientation;
      int pcd_version = 0, data_type = 0;
      unsigned int data_idx = 0;
      pcl::PCLPointCloud2 header;
      if (reader.readHeader(path, header, origin, orientation, pcd_version, data_type, data_idx) <
          0)
        throw InputError(path, field, "not a valid PCD file (header could not be parsed)");
      if (data_type == 1) {
        const uint64_t need =
            static_cast<uint64_t>(data_idx) +
            static_cast<uint64_t>(header.width) * header.height * header.point_step;
        if (need > file_size)
          throw InputError(path, field,
                           "PCD file is truncated (" + std::to_string(file_size) +
                               " bytes, header promises " + std::to_string(need) + ")");
      }
      rc = reader.read(path, blob);
      if (rc >= 0 && data_type == 0 && blob.width * blob.height != header.width * header.height)
        throw InputError(path, field, "PCD file is truncated (fewer points than its header says)");
    } else if (ext == ".ply") {
      const PlyCounts ply = CheckPlyHeader(path, field, options.max_points, options.max_points,
                                           "max_points, --max-points", "max_points, --max-points");
      CheckPlyColours(path, field, ply.vertex_properties);
      pcl::PLYReader reader;
      rc = reader.read(path, blob);
    } else {
      throw InputError(path, field,
                       "unsupported cloud file extension '" + ext + "' (expected .pcd or .ply)");
    }
  } catch (const InputError&) {
    throw;
  } catch (const std::exception& e) {
    throw InputError(path, field, std::string("corrupt cloud file: ") + e.what());
  }
  if (rc < 0)
    throw InputError(path, field, "corrupt or truncated cloud file (PCL could not read it)");
  if (!HasField(blob, "x") || !HasField(blob, "y") || !HasField(blob, "z"))
    throw InputError(path, field, "cloud has no x, y, z fields");
  const size_t expected = static_cast<size_t>(blob.width) * blob.height;
  if (blob.data.size() < expected * blob.point_step)
    throw InputError(path, field, "cloud data is shorter than its declared point count");
  // PCL's conversion takes the address of the first point: an empty cloud
  // has none.
  if (expected == 0) throw InputError(path, field, "cloud holds no points");

  auto cloud = std::make_shared<Cloud>();
  const bool has_rgb = HasField(blob, "rgb") || HasField(blob, "rgba");
  if (has_rgb) {
    pcl::fromPCLPointCloud2(blob, *cloud);
  } else {
    pcl::PointCloud<pcl::PointXYZ> xyz;
    pcl::fromPCLPointCloud2(blob, xyz);
    cloud->resize(xyz.size());
    for (size_t i = 0; i < xyz.size(); ++i) {
      PointT& p = (*cloud)[i];
      p.x = xyz[i].x;
      p.y = xyz[i].y;
      p.z = xyz[i].z;
      p.r = p.g = p.b = 128;
    }
  }
  const size_t removed = RemoveNonFinite(cloud.get());
  if (dropped) *dropped = removed;
  if (cloud->empty())
    throw InputError(path, field,
                     removed ? "cloud holds no finite points" : "cloud holds no points");
  cloud->width = static_cast<uint32_t>(cloud->size());
  cloud->height = 1;
  cloud->is_dense = true;
  return cloud;
}

void SaveCloudFile(const std::string& path, const Cloud& cloud_in) {
  const std::string ext = Lower(fs::path(path).extension().string());
  Cloud cloud = cloud_in;
  cloud.width = static_cast<uint32_t>(cloud.size());
  cloud.height = 1;
  QuietPcl quiet;
  int rc = -1;
  if (cloud.empty()) throw RuntimeError(path + ": refusing to write an empty cloud");
  if (ext == ".pcd") {
    rc = pcl::io::savePCDFileBinary(path, cloud);
  } else if (ext == ".ply") {
    rc = pcl::io::savePLYFileBinary(path, cloud);
  } else {
    throw RuntimeError(path + ": unsupported cloud extension (expected .pcd or .ply)");
  }
  if (rc < 0) throw RuntimeError(path + ": could not write the cloud file");
}

}  // namespace oanbv
