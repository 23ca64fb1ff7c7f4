// Writes small Go2 + RealSense-like ROS 2 bags for the importer's tests
// with independent, widely used writers: messages serialized by
// @foxglove/rosmsg2-serialization from definitions parsed by
// @foxglove/rosmsg, files written by @mcap/core's McapWriter (zstd chunks
// via @foxglove/wasm-zstd, lz4 via lz4js).
//
//   node tests/bag/write_import_fixture.mjs OUTDIR
//
// OUTDIR/go2.mcap                chunked zstd, with a summary
// OUTDIR/go2_lz4_nosummary.mcap  chunked lz4, no summary section
// OUTDIR/go2_plain.mcap          uncompressed chunks, with a summary
// OUTDIR/no_tf_static.mcap       as go2.mcap without /tf_static
// OUTDIR/bad_step.mcap           a colour image whose step is shorter than a row
// OUTDIR/distorted.mcap          camera info with a non-zero distortion
// OUTDIR/expected.json           what the importer must find (stamps, poses, K, cells)
import fs from "node:fs";
import path from "node:path";
import { McapWriter } from "@mcap/core";
import { parse } from "@foxglove/rosmsg";
import { MessageWriter } from "@foxglove/rosmsg2-serialization";
import * as zstd from "@foxglove/wasm-zstd";
import lz4 from "lz4js";

const SEP = "=".repeat(80);
const HEADER = `MSG: std_msgs/Header
builtin_interfaces/Time stamp
string frame_id`;
const DEFS = {
  "sensor_msgs/msg/Image": `std_msgs/Header header
uint32 height
uint32 width
string encoding
uint8 is_bigendian
uint32 step
uint8[] data
${SEP}
${HEADER}
`,
  "sensor_msgs/msg/CameraInfo": `std_msgs/Header header
uint32 height
uint32 width
string distortion_model
float64[] d
float64[9] k
float64[9] r
float64[12] p
uint32 binning_x
uint32 binning_y
sensor_msgs/RegionOfInterest roi
${SEP}
${HEADER}
${SEP}
MSG: sensor_msgs/RegionOfInterest
uint32 x_offset
uint32 y_offset
uint32 height
uint32 width
bool do_rectify
`,
  "tf2_msgs/msg/TFMessage": `geometry_msgs/TransformStamped[] transforms
${SEP}
MSG: geometry_msgs/TransformStamped
std_msgs/Header header
string child_frame_id
geometry_msgs/Transform transform
${SEP}
${HEADER}
${SEP}
MSG: geometry_msgs/Transform
geometry_msgs/Vector3 translation
geometry_msgs/Quaternion rotation
${SEP}
MSG: geometry_msgs/Vector3
float64 x
float64 y
float64 z
${SEP}
MSG: geometry_msgs/Quaternion
float64 x
float64 y
float64 z
float64 w
`,
  "unitree_go/msg/HeightMap": `float64 stamp
string frame_id
float32 resolution
uint32 width
uint32 height
float32[2] origin
float32[] data
`,
  "std_msgs/msg/String": `string data
`,
  "vision_msgs/msg/Detection2DArray": `std_msgs/Header header
vision_msgs/Detection2D[] detections
${SEP}
${HEADER}
${SEP}
MSG: vision_msgs/Detection2D
std_msgs/Header header
vision_msgs/ObjectHypothesisWithPose[] results
vision_msgs/BoundingBox2D bbox
string id
${SEP}
MSG: vision_msgs/ObjectHypothesisWithPose
vision_msgs/ObjectHypothesis hypothesis
geometry_msgs/PoseWithCovariance pose
${SEP}
MSG: vision_msgs/ObjectHypothesis
string class_id
float64 score
${SEP}
MSG: geometry_msgs/PoseWithCovariance
geometry_msgs/Pose pose
float64[36] covariance
${SEP}
MSG: geometry_msgs/Pose
geometry_msgs/Point position
geometry_msgs/Quaternion orientation
${SEP}
MSG: geometry_msgs/Point
float64 x
float64 y
float64 z
${SEP}
MSG: geometry_msgs/Quaternion
float64 x
float64 y
float64 z
float64 w
${SEP}
MSG: vision_msgs/BoundingBox2D
vision_msgs/Pose2D center
float64 size_x
float64 size_y
${SEP}
MSG: vision_msgs/Pose2D
vision_msgs/Point2D position
float64 theta
${SEP}
MSG: vision_msgs/Point2D
float64 x
float64 y
`,
};
const writers = Object.fromEntries(
  Object.entries(DEFS).map(([t, d]) => [t, new MessageWriter(parse(d, { ros2: true }))]),
);

// Bag time: T0 plus seconds.
const T0 = 1765580000n * 1000000000n;
const ns = (s) => T0 + BigInt(Math.round(s * 1e9));
const stamp = (s) => {
  const t = ns(s);
  return { sec: Number(t / 1000000000n), nanosec: Number(t % 1000000000n) };
};

// The scene: a 64 x 48 camera; the base drives along x at 0.5 m/s while
// turning at 0.1 rad/s; images at 0.55, 1.05 and 1.55 s (between TF samples).
const W = 64, H = 48;
const K = [50, 0, 31.5, 0, 50, 23.5, 0, 0, 1];
const base = (t) => ({ x: 1.0 + 0.5 * t, y: -0.2, z: 0.3, yaw: 0.1 * t });
const quatZ = (yaw) => ({ x: 0, y: 0, z: Math.sin(yaw / 2), w: Math.cos(yaw / 2) });
// camera_link -> optical: x right, y down, z forward (REP-103).
const OPTICAL = { x: -0.5, y: 0.5, z: -0.5, w: 0.5 };
const IMAGES = [0.55, 1.05, 1.55];
const TF_TIMES = Array.from({ length: 21 }, (_, k) => 0.1 * k);
const MAPS = [0.4, 1.4];

function rgbData(i) {
  const d = new Uint8Array(W * H * 3);
  for (let v = 0; v < H; v++)
    for (let u = 0; u < W; u++) {
      const o = (v * W + u) * 3;
      d[o] = (u * 4 + i) % 256; // R
      d[o + 1] = (v * 5) % 256; // G
      d[o + 2] = (u + v + 40 * i) % 256; // B
    }
  return d;
}
function depthData(i) {
  const d = new Uint8Array(W * H * 2);
  const view = new DataView(d.buffer);
  for (let v = 0; v < H; v++)
    for (let u = 0; u < W; u++) view.setUint16((v * W + u) * 2, u === 0 ? 0 : 1500 + 10 * v + i, true);
  return d;
}
function maskData() {
  const d = new Uint8Array(W * H);
  for (let v = 20; v < 30; v++) for (let u = 25; u < 40; u++) d[v * W + u] = 255;
  return d;
}
const MAP_W = 20, MAP_H = 16, MAP_RES = 0.1, MAP_ORIGIN = [0.5, -0.8];
function mapData(i) {
  const d = [];
  for (let iy = 0; iy < MAP_H; iy++)
    for (let ix = 0; ix < MAP_W; ix++) d.push(ix === 3 && iy === 2 ? 1.0e9 : 0.01 * ix - 0.02 * iy + 0.1 * i);
  return d;
}
const HUMAN = (i) => ({
  frame: "camera",
  smpl: {
    global_orient: [0.1 * i, 0, 0],
    body_pose: new Array(69).fill(0),
    betas: [0.5, 0, 0, 0, 0, 0, 0, 0, 0, 0],
    transl: [0.1, 0.2, 2.0 + 0.1 * i],
  },
  bbox: [25, 20, 40, 30],
  score: 0.8,
  provider: "sat-hmr",
});

async function writeBag(file, opts) {
  const chunks = [];
  let pos = 0n;
  const writable = {
    write: async (b) => {
      chunks.push(Buffer.from(b));
      pos += BigInt(b.byteLength);
    },
    position: () => pos,
  };
  const w = new McapWriter({
    writable,
    useChunks: true,
    useSummaryOffsets: opts.summary,
    useStatistics: opts.summary,
    useChunkIndex: opts.summary,
    useMessageIndex: true,
    useAttachmentIndex: opts.summary,
    useMetadataIndex: opts.summary,
    repeatSchemas: opts.summary,
    repeatChannels: opts.summary,
    chunkSize: 16 * 1024,
    compressChunk:
      opts.compression === "zstd"
        ? (data) => ({ compression: "zstd", compressedData: zstd.compress(data, 3) })
        : opts.compression === "lz4"
          ? (data) => ({ compression: "lz4", compressedData: lz4.compress(data) })
          : undefined,
  });
  await w.start({ profile: "ros2", library: "write_import_fixture.mjs" });
  const channels = {};
  const channel = async (topic, type) => {
    if (channels[topic]) return channels[topic];
    const schemaId = await w.registerSchema({
      name: type,
      encoding: "ros2msg",
      data: new TextEncoder().encode(DEFS[type]),
    });
    channels[topic] = await w.registerChannel({ topic, schemaId, messageEncoding: "cdr", metadata: new Map() });
    return channels[topic];
  };
  const messages = [];
  const add = (t, topic, type, msg) => messages.push({ t, topic, type, msg });

  if (!opts.noTfStatic)
    add(0.0, "/tf_static", "tf2_msgs/msg/TFMessage", {
      transforms: [
        {
          header: { stamp: stamp(0), frame_id: "base_link" },
          child_frame_id: "camera_link",
          transform: { translation: { x: 0.3, y: 0.0, z: 0.1 }, rotation: { x: 0, y: 0, z: 0, w: 1 } },
        },
        {
          header: { stamp: stamp(0), frame_id: "camera_link" },
          child_frame_id: "camera_color_optical_frame",
          transform: { translation: { x: 0, y: 0, z: 0 }, rotation: OPTICAL },
        },
      ],
    });
  for (const t of TF_TIMES) {
    const b = base(t);
    add(t, "/tf", "tf2_msgs/msg/TFMessage", {
      transforms: [
        {
          header: { stamp: stamp(t), frame_id: "odom" },
          child_frame_id: "base_link",
          transform: { translation: { x: b.x, y: b.y, z: b.z }, rotation: quatZ(b.yaw) },
        },
      ],
    });
  }
  MAPS.forEach((t, i) =>
    add(t, "/utlidar/height_map_array", "unitree_go/msg/HeightMap", {
      stamp: Number(ns(t)) / 1e9,
      frame_id: "odom",
      resolution: MAP_RES,
      width: MAP_W,
      height: MAP_H,
      origin: MAP_ORIGIN,
      data: mapData(i),
    }),
  );
  IMAGES.forEach((t, i) => {
    const header = { stamp: stamp(t), frame_id: "camera_color_optical_frame" };
    add(t, "/camera/camera/color/camera_info", "sensor_msgs/msg/CameraInfo", {
      header,
      height: H,
      width: W,
      distortion_model: "plumb_bob",
      d: opts.distorted ? [0.1, 0, 0, 0, 0] : [0, 0, 0, 0, 0],
      k: K,
      r: [1, 0, 0, 0, 1, 0, 0, 0, 1],
      p: [50, 0, 31.5, 0, 0, 50, 23.5, 0, 0, 0, 1, 0],
      binning_x: 0,
      binning_y: 0,
      roi: { x_offset: 0, y_offset: 0, height: 0, width: 0, do_rectify: false },
    });
    add(t + 0.01, "/camera/camera/aligned_depth_to_color/image_raw", "sensor_msgs/msg/Image", {
      header: { stamp: stamp(t + 0.01), frame_id: "camera_color_optical_frame" },
      height: H,
      width: W,
      encoding: "16UC1",
      is_bigendian: 0,
      step: W * 2,
      data: depthData(i),
    });
    add(t, "/oanbv/human", "std_msgs/msg/String", { data: JSON.stringify(HUMAN(i)) });
    add(t, "/oanbv/person_mask", "sensor_msgs/msg/Image", {
      header,
      height: H,
      width: W,
      encoding: "mono8",
      is_bigendian: 0,
      step: W,
      data: maskData(),
    });
    add(t, "/oanbv/detections", "vision_msgs/msg/Detection2DArray", {
      header,
      detections: [
        {
          header,
          results: [
            {
              hypothesis: { class_id: "person", score: 0.9 },
              pose: {
                pose: { position: { x: 0, y: 0, z: 0 }, orientation: { x: 0, y: 0, z: 0, w: 1 } },
                covariance: new Array(36).fill(0),
              },
            },
          ],
          bbox: { center: { position: { x: 32.5, y: 25 }, theta: 0 }, size_x: 15, size_y: 10 },
          id: "p0",
        },
      ],
    });
    const bad = opts.badStep && i === 2;
    add(t + 0.002, "/camera/camera/color/image_raw", "sensor_msgs/msg/Image", {
      header,
      height: H,
      width: W,
      encoding: "rgb8",
      is_bigendian: 0,
      step: bad ? W * 3 - 1 : W * 3,
      data: rgbData(i),
    });
  });
  messages.sort((a, b) => a.t - b.t);
  let seq = 0;
  for (const m of messages) {
    const channelId = await channel(m.topic, m.type);
    await w.addMessage({
      channelId,
      sequence: seq++,
      logTime: ns(m.t),
      publishTime: ns(m.t),
      data: writers[m.type].writeMessage(m.msg),
    });
  }
  await w.end();
  fs.writeFileSync(file, Buffer.concat(chunks));
}

const out = process.argv[2];
if (!out) {
  console.error("usage: node write_import_fixture.mjs OUTDIR");
  process.exit(2);
}
fs.mkdirSync(out, { recursive: true });
await zstd.isLoaded;
await writeBag(path.join(out, "go2.mcap"), { compression: "zstd", summary: true });
await writeBag(path.join(out, "go2_lz4_nosummary.mcap"), { compression: "lz4", summary: false });
await writeBag(path.join(out, "go2_plain.mcap"), { compression: "", summary: true });
await writeBag(path.join(out, "no_tf_static.mcap"), { compression: "zstd", summary: true, noTfStatic: true });
await writeBag(path.join(out, "bad_step.mcap"), { compression: "zstd", summary: true, badStep: true });
await writeBag(path.join(out, "distorted.mcap"), { compression: "zstd", summary: true, distorted: true });
const expected = {
  t0_ns: T0.toString(),
  width: W,
  height: H,
  K,
  images: IMAGES.map((t, i) => ({
    stamp: Number(ns(t)) / 1e9,
    offset: t,
    base: base(t),
    depth_stamp: Number(ns(t + 0.01)) / 1e9,
    map_index: MAPS.filter((m) => m <= t).length - 1,
    human: HUMAN(i),
    rgb_pixel_5_7: [(5 * 4 + i) % 256, (7 * 5) % 256, (5 + 7 + 40 * i) % 256],
    depth_pixel_5_7: 1500 + 10 * 7 + i,
  })),
  camera_in_base: { translation: [0.3, 0, 0.1], optical: OPTICAL },
  map: {
    width: MAP_W,
    height: MAP_H,
    resolution: MAP_RES,
    origin_corner: MAP_ORIGIN,
    invalid_cell: [3, 2],
    height_of: "0.01 * ix - 0.02 * iy + 0.1 * map_index",
  },
  detection_bbox: [25, 20, 40, 30],
};
fs.writeFileSync(path.join(out, "expected.json"), JSON.stringify(expected, null, 2));
console.log(`wrote the import fixtures to ${out}`);
