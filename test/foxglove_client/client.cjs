// A scripted session of the Foxglove WebSocket protocol's reference client
// (@foxglove/ws-protocol), for heli's bridge tests and `make bench`. Messages are decoded
// with the schema each channel advertises, by the parser and CDR reader the Foxglove app
// uses (@foxglove/rosmsg, @foxglove/rosmsg2-serialization). Prints one JSON object a line:
//   {"event": "serverInfo" | "channels" | "message" | "parameters" | "status" | "counts" | "closed", ...}
//
// node client.cjs URL [--all] [--subscribe TOPIC]... [--decode TOPIC]... [--get]
//   [--set NAME=JSON]... [--seconds S] [--messages N] [--answered] [--insecure]
//
// --set requests go one at a time, each after the answer to the one before; --seconds
// bounds the session (default 10), --messages ends it after N decoded messages;
// --answered ends it once the --get and every --set are answered (and, with --messages,
// N messages decoded).
"use strict";

const { FoxgloveClient } = require("@foxglove/ws-protocol");
const { parse } = require("@foxglove/rosmsg");
const { MessageReader } = require("@foxglove/rosmsg2-serialization");
const WebSocket = require("ws");

// The SDK's server speaks the protocol under its current subprotocol name; the client
// package still names the older one. Offer both, as the Foxglove app does.
const SUBPROTOCOLS = ["foxglove.sdk.v1", FoxgloveClient.SUPPORTED_SUBPROTOCOL];

function options(argv) {
  const o = { url: argv[0], subscribe: [], decode: [], set: [], all: false, get: false,
              seconds: 10, messages: Infinity, answered: false, insecure: false };
  for (let i = 1; i < argv.length; i++) {
    const a = argv[i];
    if (a === "--all") o.all = true;
    else if (a === "--get") o.get = true;
    else if (a === "--insecure") o.insecure = true;
    else if (a === "--answered") o.answered = true;
    else if (a === "--subscribe") o.subscribe.push(argv[++i]);
    else if (a === "--decode") o.decode.push(argv[++i]);
    else if (a === "--set") o.set.push(argv[++i]);
    else if (a === "--seconds") o.seconds = Number(argv[++i]);
    else if (a === "--messages") o.messages = Number(argv[++i]);
    else throw new Error(`unknown argument ${a}`);
  }
  return o;
}

function print(event, body) {
  const text = JSON.stringify({ event, ...body }, (_key, value) => {
    if (typeof value === "bigint") {
      return Number.isSafeInteger(Number(value)) ? Number(value) : String(value);
    }
    return ArrayBuffer.isView(value) ? Array.from(value) : value;  // float64[] and friends
  });
  process.stdout.write(text + "\n");
}

const o = options(process.argv.slice(2));
const ws = new WebSocket(o.url, SUBPROTOCOLS, { rejectUnauthorized: !o.insecure });
const client = new FoxgloveClient({ ws });
const channels = new Map();      // channel id -> channel
const bySubscription = new Map(); // subscription id -> { topic, reader }
const counts = {};
let decoded = 0;
let closing = false;
let started = false;

function finish() {
  if (closing) return;
  closing = true;
  print("counts", { counts });
  client.close();
}

const pendingSets = o.set.map((item, i) => {
  const eq = item.indexOf("=");
  return { id: `set-${i}`, name: item.slice(0, eq), value: JSON.parse(item.slice(eq + 1)) };
});

let unanswered = o.set.length + (o.get ? 1 : 0);

function nextSet() {
  const next = pendingSets.shift();
  if (next) client.setParameters([{ name: next.name, value: next.value }], next.id);
}

function done() {
  return o.answered ? unanswered === 0 && (o.messages === Infinity || decoded >= o.messages)
    : decoded >= o.messages;
}

client.on("serverInfo", (info) => print("serverInfo", { info }));
client.on("status", (status) => print("status", { level: status.level, message: status.message }));
client.on("error", (err) => print("error", { message: String(err && err.message || err) }));
// No process.exit: node then drops what it has not yet written to a full pipe.
client.on("close", () => { print("closed", {}); clearTimeout(timer); });
client.on("advertise", (advertised) => {
  for (const ch of advertised) channels.set(ch.id, ch);
  print("channels", { channels: advertised });
  for (const ch of advertised) {
    const wanted = o.all || o.subscribe.includes(ch.topic) || o.decode.includes(ch.topic);
    if (!wanted) continue;
    const reader = o.decode.includes(ch.topic)
      ? new MessageReader(parse(ch.schema, { ros2: true })) : null;
    bySubscription.set(client.subscribe(ch.id), { topic: ch.topic, reader });
    counts[ch.topic] = 0;
  }
  if (started) return;  // channels that appear later are advertised on their own
  started = true;
  if (o.get) client.getParameters([], "get");
  else nextSet();
});
client.on("message", ({ subscriptionId, timestamp, data }) => {
  const sub = bySubscription.get(subscriptionId);
  if (!sub || closing) return;
  counts[sub.topic] += 1;
  if (!sub.reader) return;
  const bytes = new Uint8Array(data.buffer, data.byteOffset, data.byteLength);
  print("message", { topic: sub.topic, logTime: timestamp, data: sub.reader.readMessage(bytes) });
  decoded += 1;
  if (done()) finish();
});
client.on("parameterValues", ({ parameters, id }) => {
  print("parameters", { id: id ?? null, parameters });
  if (id === "get" || (id && id.startsWith("set-"))) {
    unanswered -= 1;
    nextSet();
    if (done()) finish();
  }
});

const timer = setTimeout(finish, o.seconds * 1000);
process.once("SIGINT", finish);
process.once("SIGTERM", finish);
