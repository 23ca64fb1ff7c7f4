// Tests of the .npz reader and the real-SMPL loader, with archives written
// by the test itself (zip container by hand, deflate through zlib).
#include "core/body/npz.h"

#include <gtest/gtest.h>
#include <zlib.h>

#include <Eigen/Geometry>
#include <cstdlib>
#include <cstring>
#include <fstream>
#include <functional>
#include <map>

#include "core/body/body_model.h"
#include "core/geometry/error.h"
#include "tests/test_util.h"

namespace oanbv {
namespace {

using Eigen::Vector3d;

// ---- writers ------------------------------------------------------------------------

void PutLE(std::string* out, uint64_t v, int n) {
  for (int i = 0; i < n; ++i) out->push_back(static_cast<char>((v >> (8 * i)) & 0xFF));
}

// A .npy v1 (or v2) byte string of the values in `data` stored as `descr`.
std::string Npy(const std::string& descr, const std::vector<int64_t>& shape,
                const std::vector<double>& data, int version = 1, bool fortran = false) {
  std::string dict = "{'descr': '" + descr + "', 'fortran_order': " + (fortran ? "True" : "False") +
                     ", 'shape': (";
  for (size_t i = 0; i < shape.size(); ++i)
    dict += std::to_string(shape[i]) + (shape.size() == 1 || i + 1 < shape.size() ? ", " : "");
  dict += "), }";
  const size_t prefix = version == 1 ? 10 : 12;
  while ((prefix + dict.size() + 1) % 64 != 0) dict += ' ';
  dict += '\n';
  std::string out = "\x93NUMPY";
  out.push_back(static_cast<char>(version));
  out.push_back(0);
  PutLE(&out, dict.size(), version == 1 ? 2 : 4);
  out += dict;
  for (const double v : data) {
    if (descr == "<f8") {
      char b[8];
      std::memcpy(b, &v, 8);
      out.append(b, 8);
    } else if (descr == "<f4" || descr == "<f2") {
      const float f = static_cast<float>(v);
      char b[4];
      std::memcpy(b, &f, 4);
      out.append(b, descr == "<f2" ? 2 : 4);
    } else if (descr == "<i4") {
      PutLE(&out, static_cast<uint32_t>(static_cast<int32_t>(v)), 4);
    } else if (descr == "<i8") {
      PutLE(&out, static_cast<uint64_t>(static_cast<int64_t>(v)), 8);
    } else if (descr == "<u4") {
      PutLE(&out, static_cast<uint32_t>(v), 4);
    } else {  // big-endian or other: bytes do not matter for the rejection tests
      out.append(8, '\0');
    }
  }
  return out;
}

std::string RawDeflate(const std::string& in) {
  z_stream z{};
  EXPECT_EQ(deflateInit2(&z, 6, Z_DEFLATED, -MAX_WBITS, 8, Z_DEFAULT_STRATEGY), Z_OK);
  std::string out(deflateBound(&z, in.size()) + 16, '\0');
  z.next_in = reinterpret_cast<Bytef*>(const_cast<char*>(in.data()));
  z.avail_in = static_cast<uInt>(in.size());
  z.next_out = reinterpret_cast<Bytef*>(&out[0]);
  z.avail_out = static_cast<uInt>(out.size());
  EXPECT_EQ(deflate(&z, Z_FINISH), Z_STREAM_END);
  out.resize(z.total_out);
  deflateEnd(&z);
  return out;
}

// A zip archive writer (PKWARE APPNOTE layout). `zip64_local` mimics NumPy's
// savez (force_zip64): 0xFFFFFFFF sizes in the local header plus a zip64
// extra field.
class ZipWriter {
 public:
  void Add(const std::string& name, const std::string& data, bool deflate,
           bool zip64_local = false) {
    const std::string payload = deflate ? RawDeflate(data) : data;
    const uint32_t crc = static_cast<uint32_t>(
        crc32(0L, reinterpret_cast<const Bytef*>(data.data()), static_cast<uInt>(data.size())));
    const uint16_t method = deflate ? 8 : 0;
    const uint64_t offset = bytes_.size();
    std::string extra;
    if (zip64_local) {
      PutLE(&extra, 0x0001, 2);
      PutLE(&extra, 16, 2);
      PutLE(&extra, data.size(), 8);
      PutLE(&extra, payload.size(), 8);
    }
    PutLE(&bytes_, 0x04034b50, 4);
    PutLE(&bytes_, zip64_local ? 45 : 20, 2);  // version needed
    PutLE(&bytes_, 0, 2);                      // flags
    PutLE(&bytes_, method, 2);
    PutLE(&bytes_, 0, 4);  // time, date
    PutLE(&bytes_, crc, 4);
    PutLE(&bytes_, zip64_local ? 0xFFFFFFFFu : payload.size(), 4);
    PutLE(&bytes_, zip64_local ? 0xFFFFFFFFu : data.size(), 4);
    PutLE(&bytes_, name.size(), 2);
    PutLE(&bytes_, extra.size(), 2);
    bytes_ += name + extra + payload;

    PutLE(&central_, 0x02014b50, 4);
    PutLE(&central_, 20, 2);  // made by
    PutLE(&central_, 20, 2);  // needed
    PutLE(&central_, 0, 2);
    PutLE(&central_, method, 2);
    PutLE(&central_, 0, 4);
    PutLE(&central_, crc, 4);
    PutLE(&central_, payload.size(), 4);
    PutLE(&central_, data.size(), 4);
    PutLE(&central_, name.size(), 2);
    PutLE(&central_, 0, 2);  // extra
    PutLE(&central_, 0, 2);  // comment
    PutLE(&central_, 0, 2);  // disk
    PutLE(&central_, 0, 2);  // internal attributes
    PutLE(&central_, 0, 4);  // external attributes
    PutLE(&central_, offset, 4);
    central_ += name;
    ++count_;
  }
  std::string Finish() const {
    std::string out = bytes_ + central_;
    PutLE(&out, 0x06054b50, 4);
    PutLE(&out, 0, 2);
    PutLE(&out, 0, 2);
    PutLE(&out, count_, 2);
    PutLE(&out, count_, 2);
    PutLE(&out, central_.size(), 4);
    PutLE(&out, bytes_.size(), 4);
    PutLE(&out, 0, 2);
    return out;
  }

 private:
  std::string bytes_, central_;
  int count_ = 0;
};

std::string WriteFile(const std::string& name, const std::string& bytes) {
  const std::string path = test::TempDir() + "/" + name;
  test::WriteText(path, bytes);
  return path;
}

// ---- a tiny synthetic SMPL model -------------------------------------------------------

// Vertices 0..23 sit on the rest joints (the regressor picks them), vertex
// 24 is skinned half to the pelvis and half to the left hip, vertex 25 fully
// to the left knee and has a pose corrective on (R_left_hip - I)(0, 0).
constexpr int kN = 26;

std::array<Vector3d, kNumBodyJoints> SyntheticJoints() {
  std::array<Vector3d, kNumBodyJoints> J;
  for (int k = 0; k < kNumBodyJoints; ++k) J[k] = Vector3d(0.01 * k, 0.1 * k - 1.0, 0.02 * (k % 3));
  return J;
}
const Vector3d kV24(0.05, -0.2, 0.03);
const Vector3d kV25(0.2, -0.7, 0.01);
constexpr double kShapeY = 0.1;    // shapedirs: every vertex +0.1 m in y per unit beta_0
constexpr double kPoseCorr = 0.2;  // posedirs[25, x, feature 0]

struct SyntheticArrays {
  std::map<std::string, std::string> npy;
};

SyntheticArrays MakeSynthetic() {
  SyntheticArrays s;
  const auto J = SyntheticJoints();
  std::vector<double> v, shapedirs(kN * 3, 0.0), posedirs(kN * 3 * kNumPoseBlend, 0.0),
      jreg(kNumBodyJoints * kN, 0.0), weights(kN * kNumBodyJoints, 0.0), kintree, faces;
  for (int k = 0; k < kNumBodyJoints; ++k) v.insert(v.end(), {J[k].x(), J[k].y(), J[k].z()});
  v.insert(v.end(), {kV24.x(), kV24.y(), kV24.z()});
  v.insert(v.end(), {kV25.x(), kV25.y(), kV25.z()});
  for (int i = 0; i < kN; ++i) shapedirs[(i * 3 + 1) * 1] = kShapeY;
  posedirs[(25 * 3 + 0) * kNumPoseBlend + 0] = kPoseCorr;
  for (int k = 0; k < kNumBodyJoints; ++k) {
    jreg[k * kN + k] = 1.0;
    weights[k * kNumBodyJoints + k] = 1.0;
  }
  weights[24 * kNumBodyJoints + 0] = 0.5;
  weights[24 * kNumBodyJoints + 1] = 0.5;
  weights[25 * kNumBodyJoints + 4] = 1.0;
  for (int k = 0; k < kNumBodyJoints; ++k)
    kintree.push_back(k == 0 ? 4294967295.0 : BodyJointParents()[k]);
  for (int k = 0; k < kNumBodyJoints; ++k) kintree.push_back(k);
  faces = {0, 1, 24, 1, 4, 25};
  s.npy["v_template"] = Npy("<f8", {kN, 3}, v);
  s.npy["shapedirs"] = Npy("<f8", {kN, 3, 1}, shapedirs);
  s.npy["posedirs"] = Npy("<f4", {kN, 3, kNumPoseBlend}, posedirs);
  s.npy["J_regressor"] = Npy("<f8", {kNumBodyJoints, kN}, jreg);
  s.npy["weights"] = Npy("<f4", {kN, kNumBodyJoints}, weights);
  s.npy["kintree_table"] = Npy("<u4", {2, kNumBodyJoints}, kintree);
  s.npy["f"] = Npy("<i4", {2, 3}, faces);
  return s;
}

std::string WriteSynthetic(const std::string& name, const SyntheticArrays& s, bool deflate) {
  ZipWriter zip;
  bool first = true;
  for (const auto& [key, bytes] : s.npy) {
    zip.Add(key + ".npy", bytes, deflate, /*zip64_local=*/first);
    first = false;
  }
  return WriteFile(name, zip.Finish());
}

std::string ErrorOf(const std::function<void()>& f) {
  try {
    f();
  } catch (const InputError& e) {
    return e.what();
  }
  return "(no InputError)";
}

// ---- tests -------------------------------------------------------------------------

TEST(Npz, ReadsStoredAndDeflatedMembersOfEveryDtype) {
  ZipWriter zip;
  zip.Add("a.npy", Npy("<f8", {2, 2}, {1.5, -2.25, 1e300, 0.1}), false);
  zip.Add("b.npy", Npy("<f4", {3}, {0.5, -1.0, 3.25}), true);
  zip.Add("c.npy", Npy("<i4", {2}, {-7, 2147483647}), true, true);
  zip.Add("d.npy", Npy("<i8", {1, 1, 2}, {-9007199254740992.0, 42}), false);
  zip.Add("e.npy", Npy("<u4", {2}, {4294967295.0, 3}, /*version=*/2), true);
  zip.Add("s.npy", Npy("<f8", {}, {2.5}), false);
  const NpzArchive npz = NpzArchive::FromBytes(zip.Finish(), "mem.npz");
  EXPECT_EQ(npz.Keys(), (std::vector<std::string>{"a", "b", "c", "d", "e", "s"}));
  const NpyArray a = npz.Read("a");
  EXPECT_EQ(a.dtype, "<f8");
  EXPECT_EQ(a.shape, (std::vector<int64_t>{2, 2}));
  EXPECT_EQ(a.data, (std::vector<double>{1.5, -2.25, 1e300, 0.1}));
  EXPECT_EQ(npz.Read("b").data, (std::vector<double>{0.5, -1.0, 3.25}));
  EXPECT_EQ(npz.Read("c").data, (std::vector<double>{-7, 2147483647}));
  EXPECT_EQ(npz.Read("d").data, (std::vector<double>{-9007199254740992.0, 42}));
  EXPECT_EQ(npz.Read("d").ShapeString(), "(1, 1, 2)");
  EXPECT_EQ(npz.Read("e").data, (std::vector<double>{4294967295.0, 3}));
  const NpyArray s = npz.Read("s");
  EXPECT_EQ(s.ndim(), 0);
  EXPECT_EQ(s.size(), 1);
  EXPECT_EQ(s.data, std::vector<double>{2.5});
}

TEST(Npz, LargeDeflatedMemberRoundTrips) {
  std::vector<double> big(200000);
  for (size_t i = 0; i < big.size(); ++i) big[i] = std::sin(0.001 * i);
  ZipWriter zip;
  zip.Add("big.npy", Npy("<f8", {100000, 2}, big), true);
  const std::string path = WriteFile("big.npz", zip.Finish());
  EXPECT_EQ(NpzArchive::Open(path).Read("big").data, big);
}

TEST(Npz, CorruptArchivesGiveClearErrors) {
  ZipWriter zip;
  zip.Add("x.npy", Npy("<f8", {4}, {1, 2, 3, 4}), true);
  const std::string good = zip.Finish();

  EXPECT_NE(ErrorOf([] { NpzArchive::Open("/nonexistent/model.npz"); }).find("cannot open"),
            std::string::npos);
  EXPECT_NE(ErrorOf([] {
              NpzArchive::FromBytes("hello, this is not a zip file at all", "t.npz");
            }).find("not a zip/.npz archive"),
            std::string::npos);
  // Truncated: the end record is gone.
  EXPECT_NE(ErrorOf([&] {
              NpzArchive::FromBytes(good.substr(0, good.size() - 30), "t.npz");
            }).find("t.npz"),
            std::string::npos);
  // A flipped byte inside the deflate stream: inflate error or CRC mismatch.
  std::string flipped = good;
  flipped[30 + 5 + 20] ^= 0x5A;
  const std::string e1 = ErrorOf([&] { NpzArchive::FromBytes(flipped, "t.npz").Read("x"); });
  EXPECT_TRUE(e1.find("CRC-32") != std::string::npos || e1.find("deflate") != std::string::npos)
      << e1;
  EXPECT_NE(e1.find("field 'x'"), std::string::npos) << e1;
  // Missing key lists what is there.
  const std::string e2 = ErrorOf([&] { NpzArchive::FromBytes(good, "t.npz").Read("y"); });
  EXPECT_NE(e2.find("missing array (archive has: x)"), std::string::npos) << e2;

  // Bad .npy members.
  auto read_member = [](const std::string& npy) {
    ZipWriter z;
    z.Add("m.npy", npy, false);
    return ErrorOf([&] { NpzArchive::FromBytes(z.Finish(), "t.npz").Read("m"); });
  };
  EXPECT_NE(read_member("NOTNUMPYDATA").find("bad magic"), std::string::npos);
  EXPECT_NE(read_member(Npy("<f2", {2}, {1, 2})).find("unsupported dtype '<f2'"),
            std::string::npos);
  EXPECT_NE(read_member(Npy(">f8", {1}, {1})).find("unsupported dtype '>f8'"), std::string::npos);
  EXPECT_NE(read_member(Npy("<f8", {2, 2}, {1, 2, 3, 4}, 1, true)).find("Fortran order"),
            std::string::npos);
  const std::string truncated = Npy("<f8", {3}, {1, 2, 3});
  EXPECT_NE(read_member(truncated.substr(0, truncated.size() - 4)).find("truncated array data"),
            std::string::npos);
}

// Size claims are checked before anything is allocated for them.
TEST(Npz, HugeShapesAndSizeClaimsAreRefusedBeforeAllocating) {
  // A shape of 10^10 values over 40 bytes of data, and one of 10^18.
  const std::string huge = Npy("<f8", {100000, 100000}, {1, 2, 3, 4, 5});
  const std::string e1 = ErrorOf([&] { ParseNpy(huge, "huge.npy"); });
  EXPECT_NE(
      e1.find("huge.npy: truncated array data: shape (100000, 100000) needs 80000000000 bytes"),
      std::string::npos)
      << e1;
  const std::string e0 = ErrorOf([&] {
    ParseNpy(Npy("<f8", {1000000000, 1000000000}, {1}), "huger.npy");
  });
  EXPECT_NE(e0.find("huger.npy: npy header 'shape' (1000000000, 1000000000) declares more than "
                    "2^53 values"),
            std::string::npos)
      << e0;
  // A zero dimension makes the array empty, but the others must still be
  // a count (their product overflowed int64 before).
  const std::string e2 = ErrorOf([&] {
    ParseNpy(Npy("<f8", {1ll << 40, 1ll << 40, 0}, {}), "zero.npy");
  });
  EXPECT_NE(e2.find("declares more than 2^53 values"), std::string::npos) << e2;
  EXPECT_EQ(ParseNpy(Npy("<f8", {1000, 0}, {}), "empty.npy").size(), 0);

  // A deflated member whose directory claims 4 GB uncompressed.
  ZipWriter zip;
  zip.Add("x.npy", Npy("<f8", {4}, {1, 2, 3, 4}), true);
  std::string bomb = zip.Finish();
  const size_t cd = bomb.find(std::string("PK\x01\x02", 4));
  ASSERT_NE(cd, std::string::npos);
  const uint32_t claim = 4'000'000'000u;
  std::memcpy(&bomb[cd + 24], &claim, 4);
  const std::string e3 = ErrorOf([&] { NpzArchive::FromBytes(bomb, "bomb.npz").Read("x"); });
  EXPECT_NE(e3.find("bomb.npz: field 'x': member declares 4000000000 uncompressed bytes, more "
                    "than the limit of 1073741824 (max_member_bytes)"),
            std::string::npos)
      << e3;
  NpzReadOptions wide;
  wide.max_member_bytes = 8ull << 30;
  const std::string e4 = ErrorOf([&] { NpzArchive::FromBytes(bomb, "bomb.npz", wide).Read("x"); });
  EXPECT_NE(e4.find("more than deflate can make of"), std::string::npos) << e4;

  // A file over the size limit is refused before it is read.
  const std::string path = WriteFile("big.npz", std::string(4096, '\0'));
  NpzReadOptions small;
  small.max_file_bytes = 1024;
  const std::string e5 = ErrorOf([&] { NpzArchive::Open(path, small); });
  EXPECT_NE(e5.find("4096 bytes, more than the limit of 1024 (max_file_bytes)"), std::string::npos)
      << e5;
}

// Offsets near 2^64 must not wrap past the bounds checks.
TEST(Npz, OffsetsThatWrapAroundAreRefused) {
  ZipWriter zip;
  zip.Add("x.npy", Npy("<f8", {1}, {1}), false);
  const std::string good = zip.Finish();
  // A zip64 locator pointing just below 2^64, in front of a forced-zip64 EOCD.
  std::string z64 = good;
  const size_t eocd = z64.size() - 22;
  std::string locator;
  PutLE(&locator, 0x07064b50, 4);
  PutLE(&locator, 0, 4);
  PutLE(&locator, 0xFFFFFFFFFFFFFFF0ull, 8);
  PutLE(&locator, 1, 4);
  z64.insert(eocd, locator);
  std::memset(&z64[z64.size() - 22 + 16], 0xFF, 4);  // central directory offset 0xFFFFFFFF
  EXPECT_NE(ErrorOf([&] { NpzArchive::FromBytes(z64, "z64.npz"); }).find("bad zip64 end record"),
            std::string::npos);
  // A zip64 extra field giving a local header offset near 2^64.
  ZipWriter wrap;
  wrap.Add("x.npy", Npy("<f8", {1}, {1}), false);
  std::string bytes = wrap.Finish();
  const size_t cd = bytes.find(std::string("PK\x01\x02", 4));
  ASSERT_NE(cd, std::string::npos);
  std::memset(&bytes[cd + 42], 0xFF, 4);  // local header offset: see the zip64 extra field
  std::string extra;
  PutLE(&extra, 0x0001, 2);
  PutLE(&extra, 8, 2);
  PutLE(&extra, 0xFFFFFFFFFFFFFFF0ull, 8);
  const uint64_t name_len = 5;
  bytes.insert(cd + 46 + name_len, extra);
  bytes[cd + 30] = static_cast<char>(extra.size());
  // The end record's central directory size grows by the extra field.
  const size_t end = bytes.size() - 22;
  uint32_t cd_size = 0;
  std::memcpy(&cd_size, &bytes[end + 12], 4);
  cd_size += static_cast<uint32_t>(extra.size());
  std::memcpy(&bytes[end + 12], &cd_size, 4);
  const std::string e = ErrorOf([&] { NpzArchive::FromBytes(bytes, "wrap.npz").Read("x"); });
  EXPECT_NE(e.find("bad local header"), std::string::npos) << e;
}

TEST(NpzSmpl, SyntheticModelMatchesHandComputedSkinning) {
  const SyntheticArrays arrays = MakeSynthetic();
  for (const bool deflate : {false, true}) {
    const std::string path =
        WriteSynthetic(deflate ? "deflate.npz" : "stored.npz", arrays, deflate);
    const BodyModel model = LoadSmplNpz(path);
    ASSERT_EQ(model.num_vertices(), kN);
    ASSERT_EQ(model.num_faces(), 2);
    EXPECT_EQ(model.num_betas(), 1);
    EXPECT_TRUE(model.has_pose_blend());
    EXPECT_EQ(model.part_of_vertex[25], 4);
    EXPECT_EQ(model.source, path);

    // Known pose: beta_0 = 1, left hip rotated 90 deg about z, a translation.
    BodyParams params;
    params.betas = {1.0};
    params.pose[1] = Vector3d(0, 0, M_PI / 2);
    params.transl = Vector3d(0.5, 0.0, -1.0);
    const PosedBody posed = PoseBody(model, params);

    const auto J = SyntheticJoints();
    const Vector3d shape(0, kShapeY, 0);
    Eigen::Matrix3d R;
    R << 0, -1, 0, 1, 0, 0, 0, 0, 1;  // Rz(90 deg)
    const Vector3d J1 = J[1] + shape;
    auto about_hip = [&](const Vector3d& x) { return Vector3d(R * (x - J1) + J1); };
    // Vertex 25: fully on the knee (a child of the hip), with its pose
    // corrective kPoseCorr * (R(0,0) - 1) = -0.2 in x.
    const Vector3d v25_posed = kV25 + shape + Vector3d(kPoseCorr * (R(0, 0) - 1.0), 0, 0);
    EXPECT_LE((posed.vertices.row(25).transpose() - (about_hip(v25_posed) + params.transl)).norm(),
              1e-6);
    // Vertex 24: half pelvis (not rotated), half hip.
    const Vector3d v24 = kV24 + shape;
    EXPECT_LE(
        (posed.vertices.row(24).transpose() - (0.5 * v24 + 0.5 * about_hip(v24) + params.transl))
            .norm(),
        1e-6);
    // Joints: the hip's subtree turns about the hip, the rest only shifts.
    for (int k = 0; k < kNumBodyJoints; ++k) {
      const Vector3d rest = J[k] + shape;
      const Vector3d expected = (IsJointInSubtree(k, 1) ? about_hip(rest) : rest) + params.transl;
      EXPECT_LE((posed.joints[k] - expected).norm(), 1e-9) << k;
      EXPECT_LE((posed.vertices.row(k).transpose() - expected).norm(), 1e-6)
          << k;  // vertex k sits on joint k
    }
    // Global orientation rotates everything about the pelvis joint.
    BodyParams turned;
    turned.pose[0] = Vector3d(0, M_PI, 0);
    const PosedBody t = PoseBody(model, turned);
    const Eigen::Matrix3d Ry = AxisAngleToRotation(turned.pose[0]);
    EXPECT_LE((t.vertices.row(24).transpose() - (Ry * (kV24 - J[0]) + J[0])).norm(), 1e-6);
  }
}

TEST(NpzSmpl, MissingKeysWrongShapesAndBadIndicesAreRejected) {
  const SyntheticArrays good = MakeSynthetic();
  auto load = [](const SyntheticArrays& s) {
    const std::string path = WriteSynthetic("bad.npz", s, true);
    return ErrorOf([&] { LoadSmplNpz(path); });
  };
  {
    SyntheticArrays s = good;
    s.npy.erase("posedirs");
    s.npy.erase("f");
    const std::string e = load(s);
    EXPECT_NE(e.find("field 'posedirs, f'"), std::string::npos) << e;
    EXPECT_NE(e.find("missing"), std::string::npos) << e;
  }
  {
    SyntheticArrays s = good;
    s.npy["weights"] = Npy("<f8", {kN, 23}, std::vector<double>(kN * 23, 1.0 / 23));
    const std::string e = load(s);
    EXPECT_NE(e.find("field 'weights': has shape (26, 23), expected (26, 24)"), std::string::npos)
        << e;
  }
  {
    SyntheticArrays s = good;
    s.npy["v_template"] = Npy("<f8", {kN, 2}, std::vector<double>(kN * 2, 0.0));
    EXPECT_NE(load(s).find("field 'v_template': has shape (26, 2), expected (N, 3)"),
              std::string::npos);
  }
  {
    SyntheticArrays s = good;
    s.npy["f"] = Npy("<i8", {1, 3}, {0, 1, 26});
    EXPECT_NE(load(s).find("vertex index 26 outside [0, 26)"), std::string::npos);
  }
  {
    SyntheticArrays s = good;
    std::vector<double> kintree;
    for (int k = 0; k < kNumBodyJoints; ++k)
      kintree.push_back(k == 0 ? -1 : (k == 15 ? 9 : BodyJointParents()[k]));
    for (int k = 0; k < kNumBodyJoints; ++k) kintree.push_back(k);
    s.npy["kintree_table"] = Npy("<i8", {2, kNumBodyJoints}, kintree);
    EXPECT_NE(load(s).find("parent of joint 15 (head) is 9, SMPL's is 12"), std::string::npos);
  }
  {
    SyntheticArrays s = good;
    s.npy["weights"] =
        Npy("<f8", {kN, kNumBodyJoints}, std::vector<double>(kN * kNumBodyJoints, 0.5));
    EXPECT_NE(load(s).find("row 0 sums to 12"), std::string::npos);
  }
  {
    SyntheticArrays s = good;
    s.npy["J_regressor"] =
        Npy("<f8", {kNumBodyJoints, kN + 1}, std::vector<double>(kNumBodyJoints * (kN + 1), 0.0));
    EXPECT_NE(load(s).find("field 'J_regressor': has shape (24, 27), expected (24, 26)"),
              std::string::npos);
  }
  // A corrupt file: truncated in the middle.
  const std::string path = WriteSynthetic("whole.npz", good, true);
  const std::string bytes = test::ReadText(path);
  const std::string cut = WriteFile("cut.npz", bytes.substr(0, bytes.size() / 2));
  EXPECT_NE(ErrorOf([&] { LoadSmplNpz(cut); }).find("cut.npz"), std::string::npos);
}

TEST(NpzSmpl, SelectBodyModelByFlagOrEnvironment) {
  const std::string path = WriteSynthetic("select.npz", MakeSynthetic(), true);
  unsetenv("OANBV_BODY_MODEL");
  EXPECT_EQ(SelectBodyModel("").name, "oanbv-open-v1");
  EXPECT_EQ(SelectBodyModel(path).num_vertices(), kN);
  setenv("OANBV_BODY_MODEL", path.c_str(), 1);
  EXPECT_EQ(SelectBodyModel("").num_vertices(), kN);
  setenv("OANBV_BODY_MODEL", "/nonexistent.npz", 1);
  EXPECT_NE(ErrorOf([] { SelectBodyModel(""); }).find("OANBV_BODY_MODEL"), std::string::npos);
  EXPECT_NE(ErrorOf([] { SelectBodyModel("/nope.npz"); }).find("--body-model"), std::string::npos);
  unsetenv("OANBV_BODY_MODEL");
}

}  // namespace
}  // namespace oanbv
