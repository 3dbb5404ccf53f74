// An outside companion computer for one IMFlySim node, in Node.js: the node's companion WebSocket
// (WS /api/nodes/{id}/companion, docs/swarm.md "From outside") pushes what the data link delivers to the
// node and what its camera detects; this script prints them and, once a second, has the node send a
// message to its group on its radio. It ends after --seconds with a JSON summary on its last line.
//
//   node --experimental-websocket examples/companion_ws.mjs --node quad-2 [--seconds 20]
//        [--server http://127.0.0.1:8000] [--token TOKEN]      (Node 22+: no flag needed)
//
// With tokens configured the WebSocket needs the node's camp operator token (or the admin's).

const args = Object.fromEntries(
  process.argv.slice(2).reduce((pairs, a, i, all) => (a.startsWith("--") ? [...pairs, [a.slice(2), all[i + 1]]] : pairs), []),
);
const server = (args.server ?? "http://127.0.0.1:8000").replace(/\/$/, "");
const node = args.node;
const seconds = Number(args.seconds ?? 20);
const token = args.token ?? process.env.IMFLYSIM_TOKEN;
if (!node) {
  console.error("usage: node --experimental-websocket companion_ws.mjs --node NODE_ID [--seconds S] [--server URL]");
  process.exit(2);
}
if (typeof WebSocket === "undefined") {
  console.error("this Node has no WebSocket: run it with --experimental-websocket (Node 20/21) or on Node 22+");
  process.exit(2);
}

const headers = token ? { Authorization: `Bearer ${token}` } : {};
const info = await (await fetch(`${server}/api/nodes/${node}`, { headers })).json();
const group = info.group;
const ws = new WebSocket(`${server.replace(/^http/, "ws")}/api/nodes/${node}/companion`, { headers });
const summary = { node, sent: 0, acknowledged: 0, heard: 0, heard_from: new Set(), detections: 0, errors: [] };

ws.addEventListener("message", (event) => {
  const frame = JSON.parse(event.data);
  switch (frame.type) {
    case "hello":
      console.log(`${node}: companion link open (camera: ${frame.camera}), group ${group}`);
      break;
    case "messages":
      for (const m of frame.messages) {
        summary.heard += 1;
        summary.heard_from.add(m.sender);
        console.log(`  heard ${m.sender} at ${m.receive_time_s.toFixed(2)} s: ${m.text ?? m.payload_b64}`);
      }
      break;
    case "detections":
      for (const fix of frame.fixes) {
        summary.detections += fix.detections.length;
        for (const d of fix.detections) {
          console.log(`  sees ${d.target_id} (${d.target_camp}) at ${d.bearing_deg.toFixed(1)} deg, ${d.range_m.toFixed(0)} m`);
        }
      }
      break;
    case "sent":
      summary.acknowledged += 1;
      break;
    case "error":
      summary.errors.push(frame.detail);
      console.error(`  refused: ${JSON.stringify(frame.detail)}`);
      break;
  }
});

await new Promise((resolve, reject) => {
  ws.addEventListener("open", resolve, { once: true });
  ws.addEventListener("error", () => reject(new Error(`cannot open the companion WebSocket of ${node}`)), { once: true });
});

const timer = setInterval(() => {
  summary.sent += 1;
  const text = JSON.stringify({ from: node, count: summary.sent, at: new Date().toISOString() });
  ws.send(JSON.stringify({ type: "send", id: summary.sent, text, kind: "group", destination: group }));
}, 1000);

setTimeout(() => {
  clearInterval(timer);
  ws.close();
  console.log(JSON.stringify({ ...summary, heard_from: [...summary.heard_from].sort() }));
}, seconds * 1000);
