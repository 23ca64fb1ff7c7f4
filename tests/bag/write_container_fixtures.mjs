// Writes the MCAP fixtures of tests/datasets/bag_container_test.cc with the
// MCAP project's own TypeScript writer (@mcap/core), so the C++ reader is
// tested against files it did not write. Chunks are compressed with
// @foxglove/wasm-zstd (zstd) and lz4js (LZ4 frame format).
//
//   node tests/bag/write_container_fixtures.mjs OUT_DIR
//
// OUT_DIR receives:
//   chunked_zstd.mcap  4 KiB zstd chunks, summary, an attachment and a metadata record
//   chunked_lz4.mcap   4 KiB lz4 chunks, summary
//   unchunked.mcap     messages outside chunks (summary without chunk indexes)
//   no_summary.mcap    zstd chunks, no summary section (Footer.summary_start = 0),
//                      an attachment and a metadata record
//   overlapping.mcap   uncompressed chunks written out of time order, so their
//                      time ranges overlap
//   messages.json      per file, every message in the order it was written:
//                      topic, log_time and publish_time (decimal strings, ns), data (hex)
import fs from "node:fs";
import path from "node:path";
import { McapWriter } from "@mcap/core";
import zstd from "@foxglove/wasm-zstd";
import lz4 from "lz4js";

const outDir = process.argv[2];
if (!outDir) {
  console.error("usage: write_container_fixtures.mjs OUT_DIR");
  process.exit(2);
}
fs.mkdirSync(outDir, { recursive: true });
await zstd.isLoaded;

// Deterministic payloads (mulberry32, seed 7).
let seed = 7;
function random() {
  seed = (seed + 0x6d2b79f5) | 0;
  let t = Math.imul(seed ^ (seed >>> 15), 1 | seed);
  t = (t + Math.imul(t ^ (t >>> 7), 61 | t)) ^ t;
  return ((t ^ (t >>> 14)) >>> 0) / 4294967296;
}

const IMAGE_MSG = "std_msgs/Header header\nuint32 height\nuint32 width\nstring encoding\n" +
  "uint8 is_bigendian\nuint32 step\nuint8[] data\n";
const TF_MSG = "geometry_msgs/TransformStamped[] transforms\n";
const topics = [
  { name: "/camera/color/image_raw", type: "sensor_msgs/msg/Image", encoding: "cdr",
    schemaEncoding: "ros2msg", schema: IMAGE_MSG, minBytes: 800, maxBytes: 3000 },
  { name: "/camera/depth/image_raw", type: "sensor_msgs/msg/Image", encoding: "cdr",
    schemaEncoding: "ros2msg", schema: IMAGE_MSG, minBytes: 600, maxBytes: 2000 },
  { name: "/tf", type: "tf2_msgs/msg/TFMessage", encoding: "cdr",
    schemaEncoding: "ros2msg", schema: TF_MSG, minBytes: 20, maxBytes: 200 },
  { name: "/diagnostics_json", type: "oanbv/Diagnostics", encoding: "json",
    schemaEncoding: "jsonschema", schema: '{"type":"object"}', minBytes: 10, maxBytes: 60 },
];

// 300 messages, 10 ms apart, from 2023-11-14 22:13:20 UTC; every 25th
// shares the previous one's log time (ties keep their stored order).
const base = 1700000000000000000n;
const messages = [];
let logTime = base;
for (let i = 0; i < 300; ++i) {
  if (i % 25 !== 24) logTime += 10000000n;
  const topic = i % 10 === 9 ? 3 : i % 3; // a json message every 10th
  const t = topics[topic];
  let data;
  if (t.encoding === "json") {
    data = Buffer.from(JSON.stringify({ seq: i, level: i % 3 }));
  } else {
    const n = t.minBytes + Math.floor(random() * (t.maxBytes - t.minBytes));
    data = Buffer.alloc(n);
    data.set([0x00, 0x01, 0x00, 0x00]); // CDR little-endian encapsulation header
    // Compressible but not constant: runs of a random byte.
    for (let j = 4; j < n; ++j) data[j] = j % 16 === 4 ? Math.floor(random() * 256) : data[j - 1];
  }
  messages.push({ topic, logTime, publishTime: logTime - BigInt(i) * 1000n, data });
}

class BufferWritable {
  chunks = [];
  size = 0n;
  async write(buffer) {
    this.chunks.push(Buffer.from(buffer));
    this.size += BigInt(buffer.byteLength);
  }
  position() {
    return this.size;
  }
}

const compressors = {
  zstd: (data) => ({ compression: "zstd", compressedData: zstd.compress(data, 3) }),
  lz4: (data) => ({ compression: "lz4", compressedData: lz4.compress(data) }),
};
const noSummary = {
  useStatistics: false, useSummaryOffsets: false, repeatSchemas: false, repeatChannels: false,
  useAttachmentIndex: false, useMetadataIndex: false, useChunkIndex: false,
};

async function writeFile(name, options, order, extras) {
  const writable = new BufferWritable();
  const writer = new McapWriter({ writable, ...options });
  await writer.start({ profile: "ros2", library: "@mcap/core (oanbv test fixture)" });
  const schemaIds = new Map();
  const channelIds = [];
  for (const t of topics) {
    const key = t.type + "\n" + t.schemaEncoding;
    if (!schemaIds.has(key)) {
      schemaIds.set(key, await writer.registerSchema({
        name: t.type, encoding: t.schemaEncoding, data: new TextEncoder().encode(t.schema) }));
    }
    channelIds.push(await writer.registerChannel({
      topic: t.name, schemaId: schemaIds.get(key), messageEncoding: t.encoding,
      metadata: new Map([["offered_qos_profiles", ""]]) }));
  }
  const written = [];
  for (let k = 0; k < order.length; ++k) {
    const m = messages[order[k]];
    if (extras && k === 100) {
      await writer.addAttachment({ name: "calibration.yaml", mediaType: "application/yaml",
        logTime: m.logTime, createTime: m.logTime, data: new TextEncoder().encode("k: [1, 2]\n") });
      await writer.addMetadata({ name: "oanbv", metadata: new Map([["robot", "go2"]]) });
    }
    await writer.addMessage({ channelId: channelIds[m.topic], sequence: k, logTime: m.logTime,
      publishTime: m.publishTime, data: m.data });
    written.push({ topic: topics[m.topic].name, log_time: m.logTime.toString(),
      publish_time: m.publishTime.toString(), data: m.data.toString("hex") });
  }
  await writer.end();
  fs.writeFileSync(path.join(outDir, name), Buffer.concat(writable.chunks));
  return written;
}

const inOrder = messages.map((_, i) => i);
// Each message moved up to ~15 places: 4 KiB chunks (about three messages)
// then cover overlapping stretches of time.
const shuffled = inOrder
  .map((i) => ({ i, key: i + random() * 15 }))
  .sort((a, b) => a.key - b.key)
  .map((e) => e.i);

const result = { topics: topics.map(({ name, type, encoding, schemaEncoding, schema }) =>
  ({ name, type, encoding, schema_encoding: schemaEncoding, schema })), files: {} };
result.files["chunked_zstd.mcap"] = await writeFile("chunked_zstd.mcap",
  { chunkSize: 4096, compressChunk: compressors.zstd }, inOrder, true);
result.files["chunked_lz4.mcap"] = await writeFile("chunked_lz4.mcap",
  { chunkSize: 4096, compressChunk: compressors.lz4 }, inOrder, false);
result.files["unchunked.mcap"] = await writeFile("unchunked.mcap",
  { useChunks: false }, inOrder, false);
result.files["no_summary.mcap"] = await writeFile("no_summary.mcap",
  { chunkSize: 4096, compressChunk: compressors.zstd, ...noSummary }, inOrder, true);
result.files["overlapping.mcap"] = await writeFile("overlapping.mcap",
  { chunkSize: 4096 }, shuffled, false);
fs.writeFileSync(path.join(outDir, "messages.json"), JSON.stringify(result));
console.log(`wrote ${Object.keys(result.files).length} MCAP files to ${outDir}`);
