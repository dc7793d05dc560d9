// An independent reading of an MCAP file with the TypeScript reference reader
// (@mcap/core, zstd from @mcap/support): every message of every channel, CRCs checked.
// Prints one JSON object: per-topic counts and encodings, the first message of each
// topic decoded (JSON-encoded channels), the summary's statistics and metadata names.
import { open } from "node:fs/promises";
import { McapIndexedReader } from "@mcap/core";
import { loadDecompressHandlers } from "@mcap/support";

const path = process.argv[2];
if (!path) {
  process.stderr.write("usage: node read_mcap.mjs FILE.mcap\n");
  process.exit(2);
}

const handle = await open(path, "r");
try {
  const { size } = await handle.stat();
  const readable = {
    size: async () => BigInt(size),
    read: async (offset, length) => {
      const buf = new Uint8Array(Number(length));
      const { bytesRead } = await handle.read(buf, 0, buf.length, Number(offset));
      if (bytesRead !== buf.length) throw new Error(`short read at ${offset}`);
      return buf;
    },
  };
  const reader = await McapIndexedReader.Initialize({
    readable,
    decompressHandlers: await loadDecompressHandlers(),
  });
  const text = new TextDecoder();
  const channels = {};
  const first = {};
  for (const ch of reader.channelsById.values()) {
    const schema = reader.schemasById.get(ch.schemaId);
    channels[ch.topic] = {
      count: 0,
      messageEncoding: ch.messageEncoding,
      schemaName: schema?.name ?? null,
      schemaEncoding: schema?.encoding ?? null,
    };
  }
  for await (const msg of reader.readMessages({ validateCrcs: true })) {
    const ch = reader.channelsById.get(msg.channelId);
    channels[ch.topic].count += 1;
    if (!(ch.topic in first)) {
      first[ch.topic] = {
        logTime: msg.logTime.toString(),
        sequence: msg.sequence,
        data: ch.messageEncoding === "json" ? JSON.parse(text.decode(msg.data)) : null,
      };
    }
  }
  const metadata = [];
  for (const index of reader.metadataIndexes) metadata.push(index.name);
  const stats = reader.statistics;
  console.log(
    JSON.stringify({
      profile: reader.header.profile,
      library: reader.header.library,
      statistics: stats ? { messageCount: stats.messageCount.toString() } : null,
      metadata,
      channels,
      first,
    }),
  );
} finally {
  await handle.close();
}
