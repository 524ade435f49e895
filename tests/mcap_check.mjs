// Read an MCAP file with Foxglove's own TypeScript reader (@mcap/core, @mcap/support's
// decompressors) twice: front to back (every record parsed, every CRC checked) and through
// its summary (chunk and message indexes, messages in log-time order).  Prints what it found
// as JSON; exits non-zero (with the reader's error) if either reading fails.
//
//     node mcap_check.mjs FILE.mcap
import { open } from "node:fs/promises";
import { McapIndexedReader, McapStreamReader } from "@mcap/core";
import { loadDecompressHandlers } from "@mcap/support";

const path = process.argv[2];
const decompressHandlers = await loadDecompressHandlers();
const handle = await open(path, "r");
const size = (await handle.stat()).size;

// 1. Front to back.
const stream = new McapStreamReader({ decompressHandlers, validateCrcs: true });
const streamed = { records: {}, messages: 0, outOfOrder: 0, channelOutOfOrder: 0 };
const lastOnChannel = new Map();
let last = -1n;
const block = Buffer.alloc(1 << 20);
for (let position = 0; position < size; ) {
  const { bytesRead } = await handle.read(block, 0, block.length, position);
  position += bytesRead;
  stream.append(new Uint8Array(block.subarray(0, bytesRead)));
  for (let record; (record = stream.nextRecord()); ) {
    streamed.records[record.type] = (streamed.records[record.type] ?? 0) + 1;
    if (record.type === "Message") {
      streamed.messages += 1;
      if (record.logTime < last) streamed.outOfOrder += 1;
      last = record.logTime;
      const previous = lastOnChannel.get(record.channelId) ?? -1n;
      if (record.logTime < previous) streamed.channelOutOfOrder += 1;
      lastOnChannel.set(record.channelId, record.logTime);
    }
  }
}
if (!stream.done()) throw new Error("the stream reader did not reach the end of the file");

// 2. Through the summary.
const readable = {
  size: async () => BigInt(size),
  read: async (offset, length) => {
    const out = Buffer.alloc(Number(length));
    await handle.read(out, 0, Number(length), Number(offset));
    return new Uint8Array(out);
  },
};
const reader = await McapIndexedReader.Initialize({ readable, decompressHandlers });
const channels = {};
for (const channel of reader.channelsById.values()) {
  const schema = reader.schemasById.get(channel.schemaId);
  channels[channel.topic] = {
    schema: schema?.name ?? null,
    schemaEncoding: schema?.encoding ?? null,
    encoding: channel.messageEncoding,
    count: 0,
    first: null,
    last: null,
  };
}
const decoder = new TextDecoder();
let indexed = 0;
let badJson = 0;
let previous = -1n;
let indexedOutOfOrder = 0;
for await (const message of reader.readMessages({ validateCrcs: true })) {
  const channel = reader.channelsById.get(message.channelId);
  const entry = channels[channel.topic];
  entry.count += 1;
  if (message.logTime < previous) indexedOutOfOrder += 1;
  previous = message.logTime;
  if (channel.messageEncoding === "json") {
    try {
      const value = JSON.parse(decoder.decode(message.data));
      if (entry.first === null) entry.first = value;
      entry.last = value;
    } catch {
      badJson += 1;
    }
  }
  indexed += 1;
}
const stats = reader.statistics;
console.log(
  JSON.stringify({
    streamed,
    indexed,
    indexedOutOfOrder,
    badJson,
    channels,
    chunks: reader.chunkIndexes.length,
    metadata: [...reader.metadataIndexes].map((m) => m.name),
    statistics: stats && {
      messageCount: Number(stats.messageCount),
      start: stats.messageStartTime.toString(),
      end: stats.messageEndTime.toString(),
    },
  }),
);
await handle.close();
