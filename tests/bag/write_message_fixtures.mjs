// Serializes sample ROS 2 messages with an implementation independent of
// ours (@foxglove/rosmsg parses the .msg definitions, @foxglove/rosmsg2-
// serialization's MessageWriter writes the CDR), so the C++ decoders in
// datasets/bag/ros_messages.cc are tested against bytes they did not make.
//
//   node write_message_fixtures.mjs <definitions.json> <out_dir>
//
// definitions.json maps each type ("sensor_msgs/msg/Image") to its full
// ros2msg text (the C++ test writes it from Ros2MsgDefinition). Writes, for
// every sample, <name>.cdr (little-endian, the writer's default) and
// <name>_be.cdr (big-endian), and fixtures.json listing each file with its
// type, endianness and every field value (arrays as plain JSON arrays).
// Every written message is read back with Foxglove's MessageReader and must
// equal the sample; any failure exits non-zero.

import fs from "node:fs";
import path from "node:path";
import { createRequire } from "node:module";

const require = createRequire(import.meta.url);
const { parse } = require("@foxglove/rosmsg");
const serialization = require("@foxglove/rosmsg2-serialization");
const { MessageWriter, MessageReader } = serialization;

// MessageWriter has no endianness option; it constructs @foxglove/cdr's
// CdrWriter, whose `kind` option does (CDR_BE = 0). Substitute a CdrWriter
// that defaults to the kind asked for, in the very module instance the
// MessageWriter uses, so its own field layout writes big-endian bytes.
const serializationRequire = createRequire(require.resolve("@foxglove/rosmsg2-serialization"));
const cdrIndex = serializationRequire.resolve("@foxglove/cdr");
const cdrWriterModule = serializationRequire(path.join(path.dirname(cdrIndex), "CdrWriter.js"));
const { EncapsulationKind } = serializationRequire("@foxglove/cdr");
const OriginalCdrWriter = cdrWriterModule.CdrWriter;
let forcedKind;
class KindCdrWriter extends OriginalCdrWriter {
  constructor(options = {}) {
    super({ ...options, kind: options.kind ?? forcedKind });
  }
}
cdrWriterModule.CdrWriter = KindCdrWriter;

const [definitionsPath, outDir] = process.argv.slice(2);
if (!definitionsPath || !outDir) {
  console.error("usage: node write_message_fixtures.mjs <definitions.json> <out_dir>");
  process.exit(2);
}
const definitions = JSON.parse(fs.readFileSync(definitionsPath, "utf8"));
fs.mkdirSync(outDir, { recursive: true });

const stamp = (sec, nanosec) => ({ sec, nanosec });
const header = (sec, nanosec, frame_id) => ({ stamp: stamp(sec, nanosec), frame_id });
const bytes = (n, f) => Uint8Array.from({ length: n }, (_, i) => f(i) & 0xff);
// float32 values that are exact in binary, so JSON holds what the wire holds.
const f32 = (values) => Float32Array.from(values);
const pose = (x, y, z, qx, qy, qz, qw) => ({
  position: { x, y, z },
  orientation: { x: qx, y: qy, z: qz, w: qw },
});
const dims = (rows, cols) => [
  { label: "column_index", size: cols, stride: rows * cols },
  { label: "row_index", size: rows, stride: rows },
];

// Float32 big-endian bytes of a cloud: x, y, z, intensity per point.
function cloudBytes(points, bigEndian) {
  const view = new DataView(new ArrayBuffer(points.length * 16));
  points.forEach((p, i) => p.forEach((v, j) => view.setFloat32(i * 16 + j * 4, v, !bigEndian)));
  return new Uint8Array(view.buffer);
}

const samples = [
  {
    name: "image_rgb8",
    type: "sensor_msgs/msg/Image",
    message: {
      header: header(1765580000, 250000000, "camera_color_optical_frame"),
      height: 2,
      width: 3,
      encoding: "rgb8",
      is_bigendian: 0,
      step: 9,
      data: bytes(18, (i) => i * 13 + 1),
    },
  },
  {
    name: "image_16uc1_padded",
    type: "sensor_msgs/msg/Image",
    message: {
      header: header(-5, 7, "d"),
      height: 2,
      width: 3,
      encoding: "16UC1",
      is_bigendian: 1,
      step: 8,
      data: bytes(16, (i) => 255 - i * 7),
    },
  },
  {
    name: "image_empty",
    type: "sensor_msgs/msg/Image",
    message: {
      header: header(0, 0, ""),
      height: 0,
      width: 0,
      encoding: "",
      is_bigendian: 0,
      step: 0,
      data: new Uint8Array(0),
    },
  },
  {
    name: "compressed_image",
    type: "sensor_msgs/msg/CompressedImage",
    message: {
      header: header(1765580001, 999999999, "camera_color_optical_frame"),
      format: "rgb8; jpeg compressed bgr8",
      data: bytes(37, (i) => i * i + 3),
    },
  },
  {
    name: "camera_info",
    type: "sensor_msgs/msg/CameraInfo",
    message: {
      header: header(1765580002, 123456789, "camera_color_optical_frame"),
      height: 480,
      width: 640,
      distortion_model: "plumb_bob",
      d: [0.1, -0.25, 0.001, -0.002, 0.05],
      k: [615.25, 0, 320.5, 0, 614.75, 240.25, 0, 0, 1],
      r: [1, 0, 0, 0, 1, 0, 0, 0, 1],
      p: [615.25, 0, 320.5, 0.125, 0, 614.75, 240.25, -0.5, 0, 0, 1, 0],
      binning_x: 1,
      binning_y: 2,
      roi: { x_offset: 10, y_offset: 20, height: 100, width: 200, do_rectify: true },
    },
  },
  {
    // An empty float64[] d: no alignment before the (absent) elements.
    name: "camera_info_no_distortion",
    type: "sensor_msgs/msg/CameraInfo",
    message: {
      header: header(3, 4, "cam"),
      height: 2,
      width: 3,
      distortion_model: "",
      d: [],
      k: [2, 0, 1, 0, 2, 0.5, 0, 0, 1],
      r: [1, 0, 0, 0, 1, 0, 0, 0, 1],
      p: [2, 0, 1, 0, 0, 2, 0.5, 0, 0, 0, 1, 0],
      binning_x: 0,
      binning_y: 0,
      roi: { x_offset: 0, y_offset: 0, height: 0, width: 0, do_rectify: false },
    },
  },
  {
    name: "point_cloud2",
    type: "sensor_msgs/msg/PointCloud2",
    message: {
      header: header(1765580003, 5, "base_link"),
      height: 1,
      width: 3,
      fields: [
        { name: "x", offset: 0, datatype: 7, count: 1 },
        { name: "y", offset: 4, datatype: 7, count: 1 },
        { name: "z", offset: 8, datatype: 7, count: 1 },
        { name: "intensity", offset: 12, datatype: 7, count: 1 },
      ],
      is_bigendian: true,
      point_step: 16,
      row_step: 48,
      data: cloudBytes(
        [
          [1.5, -2.25, 0.5, 10],
          [NaN, 0, 0, 1],
          [3, 4, -5.75, 0.25],
        ],
        true,
      ),
      is_dense: false,
    },
  },
  {
    name: "tf",
    type: "tf2_msgs/msg/TFMessage",
    message: {
      transforms: [
        {
          header: header(1765580004, 1, "odom"),
          child_frame_id: "base_link",
          transform: {
            translation: { x: 1.25, y: -0.5, z: 0.3 },
            rotation: { x: 0, y: 0, z: 0.3826834323650898, w: 0.9238795325112867 },
          },
        },
        {
          header: header(1765580004, 2, "base_link"),
          child_frame_id: "camera_link",
          transform: {
            translation: { x: 0.3, y: 0, z: 0.05 },
            rotation: { x: 0.1, y: -0.2, z: 0.3, w: 0.9273618495495704 },
          },
        },
      ],
    },
  },
  { name: "tf_empty", type: "tf2_msgs/msg/TFMessage", message: { transforms: [] } },
  {
    name: "grid_map",
    type: "grid_map_msgs/msg/GridMap",
    message: {
      header: header(1765580005, 6, "odom"),
      info: { resolution: 0.5, length_x: 1.5, length_y: 1, pose: pose(2, -1, 0.25, 0, 0, 0, 1) },
      layers: ["elevation", "variance"],
      basic_layers: ["elevation"],
      data: [
        {
          layout: { dim: dims(3, 2), data_offset: 0 },
          data: f32([0.5, -1.25, 3.75, 2, 0.125, -0.0625]),
        },
        {
          layout: { dim: dims(3, 2), data_offset: 0 },
          data: f32([1, 2, 3, 4, 5, 6]),
        },
      ],
      outer_start_index: 1,
      inner_start_index: 1,
    },
  },
  {
    name: "height_map",
    type: "unitree_go/msg/HeightMap",
    message: {
      stamp: 1765580006.125,
      frame_id: "odom",
      resolution: 0.0625,
      width: 3,
      height: 2,
      origin: f32([-1.5, 2.25]),
      data: f32([0.25, 1e9, -0.5, 0.75, 1.5, -2]),
    },
  },
  { name: "string", type: "std_msgs/msg/String", message: { data: "walk to the person" } },
  { name: "string_empty", type: "std_msgs/msg/String", message: { data: "" } },
  {
    name: "detection2d_array",
    type: "vision_msgs/msg/Detection2DArray",
    message: {
      header: header(1765580007, 8, "camera_color_optical_frame"),
      detections: [
        {
          header: header(1765580007, 8, "camera_color_optical_frame"),
          results: [
            {
              hypothesis: { class_id: "person", score: 0.875 },
              pose: {
                pose: pose(0.5, -0.25, 3, 0, 0, 0, 1),
                covariance: Array.from({ length: 36 }, (_, i) => (i % 7 === 0 ? 0.01 * (i + 1) : 0)),
              },
            },
            {
              hypothesis: { class_id: "dog", score: 0.125 },
              pose: {
                pose: pose(0, 0, 0, 0, 0, 0, 1),
                covariance: Array.from({ length: 36 }, () => 0),
              },
            },
          ],
          bbox: { center: { position: { x: 320.5, y: 240.25 }, theta: 0.1 }, size_x: 80, size_y: 200.5 },
          id: "track-7",
        },
        {
          header: header(1765580007, 9, ""),
          results: [],
          bbox: { center: { position: { x: 1, y: 2 }, theta: 0 }, size_x: 3, size_y: 4 },
          id: "",
        },
      ],
    },
  },
];

// Typed arrays become plain arrays; NaN (only inside byte payloads here) never reaches JSON.
function toPlain(value) {
  if (ArrayBuffer.isView(value)) return Array.from(value);
  if (Array.isArray(value)) return value.map(toPlain);
  if (value !== null && typeof value === "object") {
    return Object.fromEntries(Object.entries(value).map(([k, v]) => [k, toPlain(v)]));
  }
  return value;
}

function sameValue(a, b) {
  return JSON.stringify(toPlain(a)) === JSON.stringify(toPlain(b));
}

const writers = new Map();
function parsed(type) {
  if (!writers.has(type)) {
    const text = definitions[type];
    if (text === undefined) throw new Error(`definitions.json has no type ${type}`);
    const defs = parse(text, { ros2: true });
    writers.set(type, { writer: new MessageWriter(defs), reader: new MessageReader(defs) });
  }
  return writers.get(type);
}

const fixtures = [];
for (const sample of samples) {
  const { writer, reader } = parsed(sample.type);
  for (const [endian, kind, suffix] of [
    ["le", undefined, ""],
    ["be", EncapsulationKind.CDR_BE, "_be"],
  ]) {
    forcedKind = kind;
    const data = writer.writeMessage(sample.message);
    forcedKind = undefined;
    const expectedKind = endian === "le" ? 0x01 : 0x00;
    if (data[0] !== 0 || data[1] !== expectedKind) {
      throw new Error(`${sample.name}: wrote encapsulation ${data[0]} ${data[1]}, not ${expectedKind}`);
    }
    const back = reader.readMessage(data);
    // NaN inside the cloud's byte payload compares as bytes, so JSON equality holds.
    if (!sameValue(back, sample.message)) {
      throw new Error(`${sample.name} (${endian}): Foxglove's reader does not read back the message`);
    }
    const file = `${sample.name}${suffix}.cdr`;
    fs.writeFileSync(path.join(outDir, file), data);
    fixtures.push({ name: sample.name, type: sample.type, endian, file, message: toPlain(sample.message) });
  }
}
fs.writeFileSync(path.join(outDir, "fixtures.json"), JSON.stringify({ fixtures }, null, 1));
console.log(`wrote ${fixtures.length} fixtures to ${outDir}`);
