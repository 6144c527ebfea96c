// Reads an MCAP file with @mcap/core, as the Foxglove and Lichtblick apps do, and prints JSON:
//   node read_mcap.cjs FILE [--schemas]
// {"indexed": {...}, "stream": {...}}: per reader whether it read the file, the messages per
// topic, the attachments and metadata names, and the error that stopped it. The indexed reader
// (McapIndexedReader: the summary, chunk and message indexes) reads in log-time order; the
// streaming reader (McapStreamReader) reads records in file order and stops at a cut.
// With --schemas, "schemas" maps each channel's schema name to its encoding and data.
"use strict";
const fs = require("node:fs");
const { McapIndexedReader, McapStreamReader } = require("@mcap/core");
const zstd = require("@foxglove/wasm-zstd");
const lz4 = require("@foxglove/wasm-lz4");

const handlers = {
  zstd: (buf, size) => zstd.decompress(buf, Number(size)),
  lz4: (buf, size) => lz4(buf, Number(size)),
};

function newResult() {
  return { ok: false, messages: 0, topics: {}, attachments: [], metadata: [], error: null,
    ordered: true };
}

async function readIndexed(path) {
  const r = newResult();
  const fd = fs.openSync(path, "r");
  const size = BigInt(fs.fstatSync(fd).size);
  const readable = {
    size: async () => size,
    read: async (offset, length) => {
      const buf = Buffer.alloc(Number(length));
      fs.readSync(fd, buf, 0, Number(length), Number(offset));
      return buf;
    },
  };
  try {
    const reader = await McapIndexedReader.Initialize({ readable, decompressHandlers: handlers });
    let last = -1n;
    for await (const m of reader.readMessages({ validateCrcs: true })) {
      const topic = reader.channelsById.get(m.channelId).topic;
      r.topics[topic] = (r.topics[topic] || 0) + 1;
      r.messages += 1;
      if (m.logTime < last) r.ordered = false;
      last = m.logTime;
    }
    for await (const a of reader.readAttachments()) r.attachments.push(a.name);
    for await (const md of reader.readMetadata()) r.metadata.push(md.name);
    r.ok = true;
  } catch (e) {
    r.error = String(e && e.message ? e.message : e);
  } finally {
    fs.closeSync(fd);
  }
  return r;
}

function readStream(path, wantSchemas) {
  const r = newResult();
  const channels = new Map();
  const schemas = new Map();
  r.schemas = {};
  const reader = new McapStreamReader({ decompressHandlers: handlers, validateCrcs: true });
  try {
    reader.append(fs.readFileSync(path));
    for (let rec; (rec = reader.nextRecord()) !== undefined; ) {
      if (rec.type === "Schema") schemas.set(rec.id, rec);
      else if (rec.type === "Channel") channels.set(rec.id, rec);
      else if (rec.type === "Attachment") r.attachments.push(rec.name);
      else if (rec.type === "Metadata") r.metadata.push(rec.name);
      else if (rec.type === "Message") {
        const ch = channels.get(rec.channelId);
        r.topics[ch.topic] = (r.topics[ch.topic] || 0) + 1;
        r.messages += 1;
        if (wantSchemas && ch.schemaId !== 0 && !(schemas.get(ch.schemaId).name in r.schemas)) {
          const s = schemas.get(ch.schemaId);
          r.schemas[s.name] = { encoding: s.encoding, data: Buffer.from(s.data).toString("utf8") };
        }
      }
    }
    r.ok = reader.done();
    if (!r.ok) r.error = "the file ends inside a record or without its footer";
  } catch (e) {
    r.error = String(e && e.message ? e.message : e);
  }
  return r;
}

async function main() {
  const path = process.argv[2];
  await zstd.isLoaded;
  await lz4.isLoaded;
  const out = { indexed: await readIndexed(path), stream: readStream(path, process.argv.includes("--schemas")) };
  process.stdout.write(JSON.stringify(out));
}

main().catch((e) => {
  process.stderr.write(String(e && e.stack ? e.stack : e) + "\n");
  process.exit(2);
});
