// Writes the seed corpus of every fuzz target from the test fixtures:
//   oanbv_fuzz_seeds OUT_DIR   ->  OUT_DIR/<target>/<seed>
// Each seed starts with the selector byte its target reads first. Made by
// code at fuzz time so no binary blobs live in the tree.
#include <zlib.h>

#include <algorithm>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>
#include <tuple>
#include <vector>

#include "core/planning/plan.h"
#include "datasets/bag/bag_import.h"
#include "datasets/bag/ros_messages.h"
#include "datasets/capture.h"
#include "datasets/cloud_io.h"
#include "datasets/fixture_scene.h"
#include "datasets/mesh_io.h"
#include "tests/fuzz/fuzz_util.h"

namespace fs = std::filesystem;
using oanbv::fuzz::ReadBytes;

namespace {

std::string g_out;

void Seed(const std::string& target, const std::string& name, char selector,
          const std::string& bytes) {
  fs::create_directories(g_out + "/" + target);
  oanbv::fuzz::WriteBytes(g_out + "/" + target + "/" + name, std::string(1, selector) + bytes);
}

void PutLE(std::string* out, uint64_t v, int n) {
  for (int i = 0; i < n; ++i) out->push_back(static_cast<char>((v >> (8 * i)) & 0xFF));
}

std::string Npy(const std::string& descr, const std::string& shape, const std::string& data,
                int version = 1) {
  std::string header =
      "{'descr': '" + descr + "', 'fortran_order': False, 'shape': " + shape + ", }";
  const size_t pre = version == 1 ? 10 : 12;
  while ((pre + header.size() + 1) % 64 != 0) header += ' ';
  header += '\n';
  std::string out = "\x93NUMPY";
  out.push_back(static_cast<char>(version));
  out.push_back(0);
  PutLE(&out, header.size(), version == 1 ? 2 : 4);
  return out + header + data;
}

std::string RawDeflate(const std::string& in) {
  z_stream z{};
  deflateInit2(&z, 6, Z_DEFLATED, -MAX_WBITS, 8, Z_DEFAULT_STRATEGY);
  std::string out(deflateBound(&z, in.size()) + 16, '\0');
  z.next_in = reinterpret_cast<Bytef*>(const_cast<char*>(in.data()));
  z.avail_in = static_cast<uInt>(in.size());
  z.next_out = reinterpret_cast<Bytef*>(&out[0]);
  z.avail_out = static_cast<uInt>(out.size());
  deflate(&z, Z_FINISH);
  out.resize(z.total_out);
  deflateEnd(&z);
  return out;
}

// A zip archive of (name, data, deflate) members in the PKWARE layout.
std::string Zip(const std::vector<std::tuple<std::string, std::string, bool>>& members) {
  std::string bytes, central;
  for (const auto& [name, data, deflate] : members) {
    const std::string payload = deflate ? RawDeflate(data) : data;
    const uint32_t crc = static_cast<uint32_t>(
        crc32(0L, reinterpret_cast<const Bytef*>(data.data()), static_cast<uInt>(data.size())));
    const uint64_t offset = bytes.size();
    for (std::string* rec : {&bytes, &central}) {
      const bool local = rec == &bytes;
      PutLE(rec, local ? 0x04034b50 : 0x02014b50, 4);
      if (!local) PutLE(rec, 20, 2);
      PutLE(rec, 20, 2);
      PutLE(rec, 0, 2);
      PutLE(rec, deflate ? 8 : 0, 2);
      PutLE(rec, 0, 4);
      PutLE(rec, crc, 4);
      PutLE(rec, payload.size(), 4);
      PutLE(rec, data.size(), 4);
      PutLE(rec, name.size(), 2);
      PutLE(rec, 0, 2);
      if (!local) {
        PutLE(rec, 0, 2);
        PutLE(rec, 0, 2);
        PutLE(rec, 0, 2);
        PutLE(rec, 0, 4);
        PutLE(rec, offset, 4);
      }
      *rec += name;
      if (local) *rec += payload;
    }
  }
  const uint64_t cd_offset = bytes.size();
  bytes += central;
  PutLE(&bytes, 0x06054b50, 4);
  PutLE(&bytes, 0, 4);
  PutLE(&bytes, members.size(), 2);
  PutLE(&bytes, members.size(), 2);
  PutLE(&bytes, central.size(), 4);
  PutLE(&bytes, cd_offset, 4);
  PutLE(&bytes, 0, 2);
  return bytes;
}

std::string Base64(const std::string& in) {
  static const char* k = "ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
  std::string out;
  for (size_t i = 0; i < in.size(); i += 3) {
    uint32_t v = static_cast<unsigned char>(in[i]) << 16;
    if (i + 1 < in.size()) v |= static_cast<unsigned char>(in[i + 1]) << 8;
    if (i + 2 < in.size()) v |= static_cast<unsigned char>(in[i + 2]);
    out += k[(v >> 18) & 63];
    out += k[(v >> 12) & 63];
    out += i + 1 < in.size() ? k[(v >> 6) & 63] : '=';
    out += i + 2 < in.size() ? k[v & 63] : '=';
  }
  return out;
}

// Bags: a small capture as MCAP, uncompressed (the fuzzer sees the
// records) and zstd; and one CDR message of each type the importer reads.
void BagSeeds(const std::string& tmp) {
  oanbv::FixtureOptions fo;
  fo.width = 16;
  fo.height = 12;
  fo.with_truth = false;
  oanbv::Capture c = oanbv::MakeFixtureCapture(fo);
  c.cloud.reset();  // keeps the seed small; depth carries the scene
  for (const char* compression : {"", "zstd"}) {
    const std::string path = tmp + "/c" + compression + ".mcap";
    oanbv::bag::WriteCaptureBag(c, path, compression);
    Seed("bag", std::string("capture") + compression + ".mcap", 0, ReadBytes(path));
  }
  using namespace oanbv::bag;
  const RosHeader h{1765580000LL * 1000000000LL, "camera_color_optical_frame"};
  auto cdr = [](size_t type, const std::string& name, const std::vector<uint8_t>& bytes) {
    Seed("bag", name, static_cast<char>(2 * type + 1), std::string(bytes.begin(), bytes.end()));
  };
  cdr(0, "image.cdr", EncodeImage(MatToImage(c.mask, h)));
  RosCameraInfo info;
  info.header = h;
  info.width = 16;
  info.height = 12;
  info.k = {20, 0, 7.5, 0, 20, 5.5, 0, 0, 1};
  cdr(2, "camera_info.cdr", EncodeCameraInfo(info));
  RosTransform t;
  t.header = {h.stamp_ns, "odom"};
  t.child_frame_id = "base_link";
  cdr(4, "tf.cdr", EncodeTfMessage({{t, t}}));
  RosHeightMap m;
  m.frame_id = "odom";
  m.resolution = 0.1f;
  m.width = m.height = 3;
  m.data.assign(9, 0.5f);
  cdr(6, "height_map.cdr", EncodeHeightMap(m));
  cdr(7, "string.cdr", EncodeString("{\"frame\": \"camera\"}"));
}

void CaptureSeeds(const std::string& tmp) {
  oanbv::FixtureOptions fo;
  fo.width = 32;
  fo.height = 24;
  fo.with_truth = false;
  const oanbv::Capture c = oanbv::MakeFixtureCapture(fo);
  const std::string dir = tmp + "/capture";
  oanbv::WriteOptions wo;
  wo.overwrite = true;
  oanbv::WriteCapture(c, dir, wo);
  const char* files[] = {"capture.json", "elevation.json", "human.json",
                         "rgb.png",      "depth.png",      "mask.png"};
  for (int i = 0; i < 6; ++i)
    Seed("capture", files[i], static_cast<char>(i), ReadBytes(dir + "/" + files[i]));

  // Clouds: the fixture's own (a few hundred points), binary PCD and PLY,
  // plus ASCII and binary_compressed PCD and ASCII PLY written here.
  oanbv::Cloud small;
  for (size_t i = 0; i < c.cloud->size() && small.size() < 200; i += 7)
    small.push_back((*c.cloud)[i]);
  oanbv::SaveCloudFile(tmp + "/c.pcd", small);
  oanbv::SaveCloudFile(tmp + "/c.ply", small);
  Seed("cloud", "binary.pcd", 0, ReadBytes(tmp + "/c.pcd"));
  Seed("cloud", "binary.ply", 1, ReadBytes(tmp + "/c.ply"));
  Seed("cloud", "ascii.pcd", 0,
       "# .PCD v0.7\nVERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\n"
       "WIDTH 3\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS 3\nDATA ascii\n"
       "0.1 0.2 0.3\n1 2 3\n-1 nan 2\n");
  {
    // binary_compressed: fields one after another, LZF literal runs only.
    std::string raw;
    const float xyz[3][3] = {{0.1f, 0.2f, 0.3f}, {1, 2, 3}, {-1, 0.5f, 2}};
    for (int f = 0; f < 3; ++f)
      for (int p = 0; p < 3; ++p) raw.append(reinterpret_cast<const char*>(&xyz[p][f]), 4);
    std::string lzf;
    for (size_t i = 0; i < raw.size(); i += 32) {
      const size_t n = std::min<size_t>(32, raw.size() - i);
      lzf.push_back(static_cast<char>(n - 1));
      lzf += raw.substr(i, n);
    }
    std::string body;
    PutLE(&body, lzf.size(), 4);
    PutLE(&body, raw.size(), 4);
    Seed("cloud", "compressed.pcd", 0,
         "VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nWIDTH 3\nHEIGHT 1\n"
         "VIEWPOINT 0 0 0 1 0 0 0\nPOINTS 3\nDATA binary_compressed\n" +
             body + lzf);
  }
  Seed("cloud", "ascii.ply", 1,
       "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\n"
       "property float z\nproperty uchar red\nproperty uchar green\nproperty uchar blue\n"
       "end_header\n0 0 0 255 0 0\n1 0 0 0 255 0\n0 1 0 0 0 255\n");
}

void NpzSeeds() {
  std::string f8, i4;
  for (int i = 0; i < 6; ++i) {
    const double d = i * 0.5 - 1;
    f8.append(reinterpret_cast<const char*>(&d), 8);
    const int32_t v = i * 1000 - 7;
    i4.append(reinterpret_cast<const char*>(&v), 4);
  }
  const std::string a = Npy("<f8", "(2, 3)", f8), b = Npy("<i4", "(6,)", i4, 2);
  const std::string s = Npy("<f4", "()", std::string("\0\0\x80\x3f", 4));
  Seed("npz", "f8.npy", 0, a);
  Seed("npz", "i4v2.npy", 0, b);
  Seed("npz", "scalar.npy", 0, s);
  Seed("npz", "stored.npz", 1, Zip({{"a.npy", a, false}, {"s.npy", s, false}}));
  Seed("npz", "deflated.npz", 1, Zip({{"a.npy", a, true}, {"b.npy", b, true}}));
}

void MeshSeeds(const std::string& tmp) {
  oanbv::MeshData m;
  m.vertices.resize(4, 3);
  m.vertices << 0, 0, 0, 1, 0, 0, 0, 1, 0, 0, 0, 1;
  m.faces.resize(4, 3);
  m.faces << 0, 2, 1, 0, 1, 3, 0, 3, 2, 1, 2, 3;
  m.colors.resize(4, 3);
  m.colors << 1, 0, 0, 0, 1, 0, 0, 0, 1, 1, 1, 1;
  oanbv::SaveMesh(tmp + "/m.obj", m);
  oanbv::SaveMesh(tmp + "/m.ply", m);
  oanbv::SaveMesh(tmp + "/m.glb", m);
  Seed("mesh", "tetra.obj", 0, ReadBytes(tmp + "/m.obj"));
  Seed("mesh", "tetra.ply", 1, ReadBytes(tmp + "/m.ply"));
  Seed("mesh", "tetra.glb", 3, ReadBytes(tmp + "/m.glb"));
  // A self-contained glTF: one triangle, the buffer as a data URI.
  std::string buffer;
  const float v[9] = {0, 0, 0, 1, 0, 0, 0, 1, 0};
  buffer.append(reinterpret_cast<const char*>(v), sizeof v);
  const uint16_t idx[4] = {0, 1, 2, 0};
  buffer.append(reinterpret_cast<const char*>(idx), sizeof idx);
  Seed("mesh", "triangle.gltf", 2,
       R"({"asset":{"version":"2.0"},"scene":0,"scenes":[{"nodes":[0]}],"nodes":[{"mesh":0}],)"
       R"("meshes":[{"primitives":[{"attributes":{"POSITION":0},"indices":1}]}],)"
       R"("buffers":[{"byteLength":44,"uri":"data:application/octet-stream;base64,)" +
           Base64(buffer) +
           R"("}],"bufferViews":[{"buffer":0,"byteOffset":0,"byteLength":36},)"
           R"({"buffer":0,"byteOffset":36,"byteLength":6}],)"
           R"("accessors":[{"bufferView":0,"componentType":5126,"count":3,"type":"VEC3",)"
           R"("min":[0,0,0],"max":[1,1,0]},{"bufferView":1,"componentType":5123,"count":3,)"
           R"("type":"SCALAR"}]})");
}

void PlanSeeds() {
  oanbv::Plan p;
  p.plan_id = p.inputs_hash = "0123456789abcdef";
  p.capture_hash = "fedcba9876543210";
  p.capture_dir = "captures/demo";
  p.capture_stamp = 12.5;
  for (int i = 0; i < 2; ++i) {
    oanbv::RankedCandidate r;
    r.rank = i + 1;
    r.candidate.id = 7 - i;
    r.candidate.position_index = i;
    r.candidate.reachable = i == 0;
    r.candidate.x = 1.0 + i;
    r.candidate.pitch = 0.2;
    r.candidate.world_from_camera = oanbv::Rigid3d::Identity();
    r.score.n_in = 100;
    r.score.n_occ = 20;
    r.score.S_v = 0.5;
    r.score.S_total = 0.4;
    r.unmapped_share = i == 0 ? 0.1 : -1;
    p.ranked.push_back(r);
  }
  p.recommended_id = 7;
  p.notes = {"fallback: none"};
  Seed("plan_json", "plan.json", '{', p.ToJson().dump().substr(1));
}

void OperatorSeeds() {
  Seed("operator_json", "approve.json", 0,
       R"({"operator":"ana","action":"approve","candidate_id":3})");
  Seed("operator_json", "override.json", 0,
       R"({"operator":"ana","action":"override","custom":{"cell":[30,62],"pitch":0.1,"yaw":0.5},)"
       R"("reason":"closer","weights":{"w_v":0.5,"w_a":0.3,"w_o":0.2}})");
  Seed("operator_json", "reject.json", 0,
       R"({"operator":"bo","action":"reject","reason":"unsafe"})");
  Seed("operator_json", "custom.json", 1, R"({"cell":[3,4],"pitch":-0.2})");
  Seed("operator_json", "weights.json", 2, R"({"w_v":0.34,"w_a":0.33,"w_o":0.33})");
}

}  // namespace

int main(int argc, char** argv) {
  if (argc != 2) {
    std::fprintf(stderr, "usage: oanbv_fuzz_seeds OUT_DIR\n");
    return 2;
  }
  g_out = argv[1];
  const std::string tmp = g_out + "/.work";
  fs::create_directories(tmp);
  CaptureSeeds(tmp);
  BagSeeds(tmp);
  NpzSeeds();
  MeshSeeds(tmp);
  PlanSeeds();
  OperatorSeeds();
  fs::remove_all(tmp);
  std::printf("seeds written to %s\n", g_out.c_str());
  return 0;
}
