// Reads an MCAP file with the MCAP project's TypeScript readers (@mcap/core)
// and prints what they found as JSON, so tests can check that files written
// by datasets/bag/mcap_writer.cc are valid MCAP:
//
//   node tests/bag/read_with_mcap_core.mjs FILE.mcap
//
// McapIndexedReader goes through the summary (footer, summary CRC,
// statistics, chunk indexes, message indexes); McapStreamReader reads every
// record linearly and validates the chunk CRCs. Output:
//   {"profile", "statistics": {"message_count", "chunk_count"} | null,
//    "indexed": [messages in log-time order] | null (no summary),
//    "stream": [messages in file order]}
// with each message {"topic", "log_time", "publish_time", "data" (hex)}.
// Exits non-zero (with the reader's error on stderr) if either reader fails.
import fs from "node:fs";
import { McapIndexedReader, McapStreamReader } from "@mcap/core";
import zstd from "@foxglove/wasm-zstd";
import lz4 from "lz4js";

const file = process.argv[2];
if (!file) {
  console.error("usage: read_with_mcap_core.mjs FILE.mcap");
  process.exit(2);
}
await zstd.isLoaded;
const bytes = fs.readFileSync(file);
const decompressHandlers = {
  zstd: (buffer, size) => zstd.decompress(buffer, Number(size)),
  lz4: (buffer, size) => lz4.decompress(buffer, Number(size)),
};

const readable = {
  size: async () => BigInt(bytes.byteLength),
  read: async (offset, size) => bytes.subarray(Number(offset), Number(offset + size)),
};
const out = { profile: null, statistics: null, indexed: null, stream: [] };
const json = (topic, m) => ({ topic, log_time: m.logTime.toString(),
  publish_time: m.publishTime.toString(), data: Buffer.from(m.data).toString("hex") });
// Footer.summary_start, 8 + 29 bytes before the end: 0 when there is no
// summary, which McapIndexedReader refuses ("File is not indexed").
const summaryStart = bytes.readBigUInt64LE(bytes.byteLength - 8 - 29 + 9);
if (summaryStart !== 0n) {
  const indexed = await McapIndexedReader.Initialize({ readable, decompressHandlers });
  out.profile = indexed.header.profile;
  if (indexed.statistics) {
    out.statistics = { message_count: indexed.statistics.messageCount.toString(),
      chunk_count: indexed.statistics.chunkCount };
  }
  out.indexed = [];
  for await (const m of indexed.readMessages({ validateCrcs: true })) {
    out.indexed.push(json(indexed.channelsById.get(m.channelId).topic, m));
  }
}

const stream = new McapStreamReader({ decompressHandlers, validateCrcs: true });
stream.append(bytes);
const channels = new Map();
let sawFooter = false;
for (let record; (record = stream.nextRecord()); ) {
  if (record.type === "Header") out.profile = record.profile;
  if (record.type === "Channel") channels.set(record.id, record.topic);
  if (record.type === "Message") out.stream.push(json(channels.get(record.channelId), record));
  if (record.type === "Footer") sawFooter = true;
}
if (!sawFooter || !stream.done()) {
  console.error(`${file}: the stream reader did not reach the footer`);
  process.exit(1);
}
console.log(JSON.stringify(out));
