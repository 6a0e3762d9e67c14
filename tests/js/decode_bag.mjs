// Decode every message of a ROS 2 MCAP file with the libraries Foxglove opens such files
// with: @mcap/core (indexed reader), @foxglove/rosmsg (ros2msg schema text) and
// @foxglove/rosmsg2-serialization (CDR). Prints one JSON document on stdout:
//
//   node decode_bag.mjs FILE.mcap [--topic T]...
//
//   { profile, library, messageCount, topics: {name: {schema, schemaEncoding,
//     messageEncoding, count}}, decoded: {topic: [ {logTime, message}, ... ]} }
//
// `decoded` holds the decoded messages of the --topic topics only (int64 fields and
// times as numbers, byte arrays as lengths). Exit 1 with the error on stderr if any
// schema does not parse or any message does not decode.
import { open } from "node:fs/promises";

import { parse } from "@foxglove/rosmsg";
import { MessageReader } from "@foxglove/rosmsg2-serialization";
import { McapIndexedReader } from "@mcap/core";

class FileReadable {
  constructor(handle, size) {
    this.handle = handle;
    this.fileSize = size;
  }
  async size() {
    return BigInt(this.fileSize);
  }
  async read(offset, length) {
    const buffer = new Uint8Array(Number(length));
    const { bytesRead } = await this.handle.read(buffer, 0, buffer.length, Number(offset));
    if (bytesRead !== buffer.length) {
      throw new Error(`short read at ${offset}: ${bytesRead} of ${length} bytes`);
    }
    return buffer;
  }
}

function plain(value) {
  if (typeof value === "bigint") {
    return Number(value);
  }
  if (value instanceof Uint8Array || value instanceof Int8Array) {
    return { bytes: value.length };
  }
  if (ArrayBuffer.isView(value)) {
    return Array.from(value);
  }
  if (Array.isArray(value)) {
    return value.map(plain);
  }
  if (value !== null && typeof value === "object") {
    const out = {};
    for (const [key, item] of Object.entries(value)) {
      out[key] = plain(item);
    }
    return out;
  }
  return value;
}

async function main(argv) {
  const file = argv[0];
  const wanted = new Set();
  for (let i = 1; i < argv.length; i += 2) {
    if (argv[i] !== "--topic" || argv[i + 1] === undefined) {
      throw new Error(`usage: decode_bag.mjs FILE.mcap [--topic T]... (got ${argv[i]})`);
    }
    wanted.add(argv[i + 1]);
  }
  const handle = await open(file, "r");
  try {
    const { size } = await handle.stat();
    const reader = await McapIndexedReader.Initialize({
      readable: new FileReadable(handle, size),
    });
    const readers = new Map();
    for (const [id, schema] of reader.schemasById) {
      if (schema.encoding !== "ros2msg") {
        throw new Error(`schema ${schema.name}: encoding ${schema.encoding}, not ros2msg`);
      }
      const text = new TextDecoder().decode(schema.data);
      readers.set(id, new MessageReader(parse(text, { ros2: true })));
    }
    const topics = {};
    for (const channel of reader.channelsById.values()) {
      const schema = reader.schemasById.get(channel.schemaId);
      topics[channel.topic] = {
        schema: schema.name,
        schemaEncoding: schema.encoding,
        messageEncoding: channel.messageEncoding,
        count: 0,
      };
    }
    const decoded = {};
    let messageCount = 0;
    for await (const message of reader.readMessages()) {
      const channel = reader.channelsById.get(message.channelId);
      const schema = reader.schemasById.get(channel.schemaId);
      let value;
      try {
        value = readers.get(channel.schemaId).readMessage(message.data);
      } catch (error) {
        throw new Error(`${channel.topic} (${schema.name}) at log time ${message.logTime}: ` +
          `${error.message}`);
      }
      topics[channel.topic].count += 1;
      messageCount += 1;
      if (wanted.has(channel.topic)) {
        (decoded[channel.topic] ??= []).push({
          logTime: Number(message.logTime),
          message: plain(value),
        });
      }
    }
    process.stdout.write(JSON.stringify({
      profile: reader.header.profile,
      library: reader.header.library,
      messageCount,
      topics,
      decoded,
    }));
  } finally {
    await handle.close();
  }
}

main(process.argv.slice(2)).catch((error) => {
  process.stderr.write(`decode_bag: ${error.stack ?? error}\n`);
  process.exit(1);
});
