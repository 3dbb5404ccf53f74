// The IMFlySim web console: node list, offline map, mission and parameter editors,
// commands, and a result table per node for every fan-out. It speaks only the REST
// API (/api/console/…, types generated from the OpenAPI schema into api.d.ts).

import type { components } from "./api";
import { CameraStream, explainRefusal } from "./camera_stream";
import { campColor } from "./camps";
import { LocalMap, type LatLon, type MapMission, type MapNode, type MapPoint } from "./map";
import "./style.css";

type S = components["schemas"];
type ConsoleNode = S["ConsoleNode"];
type SimStatus = S["SimStatus"];
type MissionItem = S["MissionItemModel"];
type MissionFormat = S["MissionFileRequest"]["format"];
type ParamFormat = S["ParamFileRequest"]["format"];
type HomePosition = S["HomePosition"];
type FormationView = S["FormationView"];
type FormationChangeResult = S["FormationChangeResult"];
/** MAV_PARAM_TYPE (6 INT32, 9 REAL32, …), as a file or a node says. */
type ParamTypeCode = NonNullable<S["ParamFile"]["types"]>[string];
interface Row { node_id: string; status: string; message?: string; }
/** A row of the mission editor: an item, and the DO_CHANGE_SPEED before it folded into the row's speed.
 * Items leave the editor exactly as they came (``speedItem`` too) unless the operator edits them. */
interface EditItem { item: MissionItem; speedItem: MissionItem | null; speed: number | null; speedEdited: boolean; }
/** A node's mission as last downloaded: its positioned items (``seqs``: their item index) and the count then. */
interface NodeMission { points: LatLon[]; seqs: number[]; count: number | null; fetchedAt: number; }

const CHANGE_SPEED = 178;
const DO_JUMP = 177;
/** MAV_CMD names of the mission commands a PX4 mission commonly holds (others show their number). */
const COMMAND_NAMES: Record<number, string> = {
  16: "waypoint", 17: "loiter", 18: "loiter turns", 19: "loiter time", 20: "return", 21: "land", 22: "takeoff",
  84: "VTOL takeoff", 85: "VTOL land", 93: "delay", 112: "wait", 177: "jump", 178: "speed", 189: "land start",
  195: "ROI", 197: "ROI off", 206: "camera distance", 2000: "photo", 2500: "video start", 2501: "video stop",
};
/** Nodes' missions are downloaded again when their mission_count changes, after a push, and at least this often. */
const MISSION_REFRESH_MS = 30_000;
const MISSION_FETCHES_IN_FLIGHT = 4;
/** A mission starting farther than this from the nearest target node gets a warning. */
const MISSION_FAR_M = 20_000;

const $ = <T extends HTMLElement>(id: string) => document.getElementById(id) as T;
const state = {
  nodes: [] as ConsoleNode[],
  selected: new Set<string>(),
  focus: null as string | null,
  mission: [] as EditItem[],
  /** The edited mission's planned home: the loaded file's or the node's it came from (written on save). */
  missionHome: null as HomePosition | null,
  /** MAV_PARAM_TYPE per parameter name, from the loaded file or a read: kept through edit, save and push. */
  paramTypes: new Map<string, ParamTypeCode>(),
  selectedPoint: -1,
  nodeMissions: new Map<string, NodeMission>(),
  missionFetching: new Set<string>(),
  missionDue: new Set<string>(),
  nodeKey: "",
  /** The run the nodes belong to: the scenario's name, and a count of resets seen (the frame counter went back). */
  run: { scenario: "", frame: 0, resets: 0 },
  /** Frame the swarm whenever what there is to show changes or a node leaves the frame, until the operator pans or zooms. */
  autoFit: true,
  fitKey: "",
  busy: false,
};
const map = new LocalMap(document.getElementById("map") as unknown as SVGSVGElement);
const esc = (s: string) => s.replace(/[&<>"']/g, c => ({ "&": "&amp;", "<": "&lt;", ">": "&gt;", '"': "&quot;", "'": "&#39;" })[c] as string);

// -- REST ------------------------------------------------------------------------------
function token(): string { return ($("token") as HTMLInputElement).value.trim(); }

async function api<T>(method: string, path: string, body?: unknown): Promise<T> {
  const headers: Record<string, string> = {};
  if (token()) headers["Authorization"] = `Bearer ${token()}`;
  if (body !== undefined) headers["Content-Type"] = "application/json";
  const res = await fetch(path, { method, headers, body: body === undefined ? undefined : JSON.stringify(body) });
  const text = await res.text();
  if (!res.ok) throw new Error(describeError(res.status, text));
  const type = res.headers.get("content-type") ?? "";
  return (type.includes("json") ? JSON.parse(text) : text) as T;
}

function describeError(status: number, text: string): string {
  try {
    const detail = JSON.parse(text).detail;
    if (detail && detail.problems) {
      return `${status}: ${detail.source}\n` + detail.problems.map((p: { path: string; message: string }) =>
        `  ${p.path ? p.path + ": " : ""}${p.message}`).join("\n");
    }
    if (Array.isArray(detail)) return `${status}: ` + detail.map((d: { loc: unknown[]; msg: string }) => `${d.loc.join(".")}: ${d.msg}`).join("; ");
    return `${status}: ${typeof detail === "string" ? detail : JSON.stringify(detail)}`;
  } catch { return `${status}: ${text}`; }
}

function showError(e: unknown): void { $("error").textContent = e instanceof Error ? e.message : String(e); }
function clearError(): void { $("error").textContent = ""; }

// -- node list ---------------------------------------------------------------------------
const LINK_LABEL: Record<string, string> = { connected: "ok", waiting: "wait", lost: "LOST" };
const fmt = (v: number | null | undefined, digits = 1) => (v === null || v === undefined ? "–" : v.toFixed(digits));

type RadioInfo = S["RadioInfo"];

/** The ground link's quality cell: the weaker direction's margin over the noise (SiK RADIO_STATUS). */
function radioCell(radio: RadioInfo | null | undefined): string {
  if (!radio) return `<td class="radio" title="no telemetry radio reports (an ideal link)">–</td>`;
  const grade = radio.margin_db >= 20 ? "good" : radio.margin_db >= 10 ? "fair" : "poor";
  const title = `RSSI ${radio.rssi_dbm} dBm (node → ground), ${radio.remote_rssi_dbm} dBm (ground → node); ` +
    `noise ${radio.noise_dbm} / ${radio.remote_noise_dbm} dBm; txbuf ${radio.txbuf_pct} %; rx errors ${radio.rxerrors}`;
  return `<td class="radio radio-${grade}" title="${esc(title)}">${radio.margin_db.toFixed(0)} dB</td>`;
}

function renderNodes(): void {
  const byCamp = new Map<string, ConsoleNode[]>();
  for (const n of state.nodes) byCamp.set(n.camp, [...(byCamp.get(n.camp) ?? []), n]);
  const root = $("node-list");
  root.replaceChildren();
  for (const [camp, nodes] of byCamp) {
    const box = document.createElement("div");
    box.className = "camp";
    const all = nodes.every(n => state.selected.has(n.node_id));
    box.innerHTML = `<h4><input type="checkbox" class="camp-select" data-camp="${esc(camp)}" ${all ? "checked" : ""}>
      <span style="color:${campColor(camp)}">■</span> ${esc(camp)} <span class="muted">(${nodes.length})</span></h4>`;
    const table = document.createElement("table");
    table.className = "grid nodes";
    table.innerHTML = `<thead><tr><th></th><th>node</th><th>mode</th><th title="armed">arm</th><th title="altitude above home, m">alt</th>
      <th title="ground speed, m/s">spd</th><th title="battery, %">bat</th><th>link</th>
      <th title="ground link: the weaker direction's signal above the noise, dB (the telemetry radio's RADIO_STATUS)">radio</th><th>GPS</th></tr></thead>`;
    const body = document.createElement("tbody");
    for (const n of nodes) {
      const t = n.telemetry;
      const tr = document.createElement("tr");
      tr.className = "node" + (state.focus === n.node_id ? " focus" : "");
      tr.dataset.node = n.node_id;
      tr.innerHTML = `<td><input type="checkbox" class="node-select" data-node="${esc(n.node_id)}" ${state.selected.has(n.node_id) ? "checked" : ""}></td>
        <td>${esc(n.node_id)}</td><td>${esc(t.mode ?? "–")}</td><td>${t.armed === null || t.armed === undefined ? "–" : t.armed ? "yes" : "no"}</td>
        <td>${fmt(t.alt_rel_m)}</td><td>${fmt(t.groundspeed_mps)}</td><td>${fmt(t.battery_pct, 0)}</td>
        <td class="link-${esc(n.link.state)}" title="${n.link.heartbeat_age_s === null ? "no heartbeat yet" : `last heartbeat ${n.link.heartbeat_age_s.toFixed(1)} s ago`}">${esc(LINK_LABEL[n.link.state] ?? n.link.state)}</td>
        ${radioCell(n.link.radio)}
        <td>${t.gps_fix_type === null || t.gps_fix_type === undefined ? "–" : `${t.gps_fix_type >= 3 ? "3D" : t.gps_fix_type === 2 ? "2D" : "none"} ${t.satellites ?? ""}`}</td>`;
      body.appendChild(tr);
    }
    table.appendChild(body);
    box.appendChild(table);
    root.appendChild(box);
  }
  $("sel-count").textContent = `${state.selected.size} selected of ${state.nodes.length}`;
  missionWarning();
  renderDetail();
}

/** Where the simulation runs a node (its shard and machine) and its MAVLink ports, on a line of its own. */
function placement(n: S["ConsoleNode"]): string {
  if (n.shard == null) return "";
  const m = n.mavlink;
  const ports = m ? ` · GCS ${m.gcs_local_port}→${m.gcs_remote_port} · offboard ${m.offboard_local_port}→${m.offboard_remote_port}` : "";
  return `\nshard ${n.shard} on ${esc(n.shard_host ?? "?")}${ports}`;
}

function renderDetail(): void {
  const n = state.nodes.find(x => x.node_id === state.focus);
  const box = $("detail");
  if (!n) { box.replaceChildren(); return; }
  const t = n.telemetry;
  box.innerHTML = `<h3>${esc(n.node_id)} <span class="muted">${esc(n.camp)}${n.external ? ", external" : ""}</span></h3>
    <div class="buttons"><button data-dl="mission">mission (.${($("mission-format") as HTMLSelectElement).value})</button>
    <button data-dl="params">params (.params)</button>${n.external ? `<button data-remove="${esc(n.node_id)}">remove</button>` : ""}</div>
    <pre>link ${esc(n.link.state)} · ${esc(n.link.address)} · sysid ${n.link.system_id ?? "?"} · rx ${n.link.rx_messages} tx ${n.link.tx_messages}${placement(n)}
position ${fmt(t.lat_deg, 6)}, ${fmt(t.lon_deg, 6)} · ${fmt(t.alt_amsl_m)} m AMSL · ${fmt(t.alt_rel_m)} m rel
heading ${fmt(t.heading_deg, 0)}° · ground ${fmt(t.groundspeed_mps)} m/s · air ${fmt(t.airspeed_mps)} m/s · climb ${fmt(t.climb_mps)} m/s
mode ${esc(t.mode ?? "–")} · ${t.armed ? "armed" : "disarmed"} · ${esc(t.landed ?? "–")} · ${esc(t.system_status ?? "–")}
battery ${fmt(t.battery_pct, 0)} % ${fmt(t.battery_v, 2)} V · mission item ${t.mission_current ?? "–"}${t.mission_count ? ` of ${t.mission_count}` : ""}
${esc((t.messages ?? []).join("\n"))}</pre>`;
}

// -- the focused node's camera (camera_stream.ts: the stream, its frames and their boxes) --------------------
const camera = new CameraStream(
  { view: $("camera-view"), img: $("camera-img") as HTMLImageElement, boxes: $("camera-boxes") as unknown as SVGSVGElement,
    labels: $("camera-labels"), status: $("camera-status") },
  (node, kind) => explainRefusal(node, kind, token() ? { Authorization: `Bearer ${token()}` } : {}),
);

/** Open (or close) the stream for the focused node and the chosen kind; nothing streams while the pane says off. */
function syncCamera(): void {
  camera.show(state.focus, ($("camera-kind") as HTMLSelectElement).value, ($("camera-hz") as HTMLSelectElement).value);
}

// -- optional online tiles -----------------------------------------------------------------------
let tileConfig: S["MapConfig"] | null = null;

/** The server's tile settings: with a template the map offers a tiles switch (off at first;
 * the operator's choice is remembered in this browser). */
async function mapConfig(): Promise<void> {
  try { tileConfig = await api<S["MapConfig"]>("GET", "/api/console/map"); } catch { tileConfig = null; }
  $("tiles-switch").hidden = !tileConfig?.tiles_url;
  ($("tiles") as HTMLInputElement).checked = !!tileConfig?.tiles_url && localStorage.getItem("imflysim-console-tiles") === "on";
  applyTiles(); draw();
}

function applyTiles(): void {
  const on = ($("tiles") as HTMLInputElement).checked && !!tileConfig?.tiles_url;
  if (tileConfig?.tiles_url) localStorage.setItem("imflysim-console-tiles", on ? "on" : "off");
  map.tileUrl = on ? tileConfig?.tiles_url ?? null : null;
  $("attribution").hidden = !on;
  $("attribution").textContent = on ? `map tiles ${tileConfig?.attribution ?? ""}` : "";
}

/** Add an external MAVLink endpoint (a PX4 SITL instance, a vehicle) by address (admin). */
async function addNode(): Promise<void> {
  clearError();
  const value = (id: string) => ($(id) as HTMLInputElement).value.trim();
  const body: S["ExternalNodeRequest"] = { node_id: value("add-id"), host: value("add-host") || "127.0.0.1",
    port: Number(value("add-port")), camp: value("add-camp") || "external" };
  if (value("add-sysid")) body.system_id = Number(value("add-sysid"));
  try {
    const node = await api<ConsoleNode>("POST", "/api/console/nodes", body);
    $("result-title").textContent = `added ${node.node_id} at ${node.link.address} (link ${node.link.state})`;
    state.focus = node.node_id;
    ($("add-id") as HTMLInputElement).value = "";
    await refreshNodes();
  } catch (e) { showError(e); }
}

async function removeNode(id: string): Promise<void> {
  clearError();
  try {
    await api<ConsoleNode>("DELETE", `/api/console/nodes/${encodeURIComponent(id)}`);
    state.selected.delete(id);
    if (state.focus === id) state.focus = null;
    $("result-title").textContent = `removed ${id}`;
    await refreshNodes();
  } catch (e) { showError(e); }
}

async function refreshNodes(): Promise<void> {
  try {
    const [nodes, sim] = await Promise.all([api<ConsoleNode[]>("GET", "/api/console/nodes"),
                                            api<SimStatus>("GET", "/api/sim")]);
    state.nodes = nodes;
    const run = state.run;
    if (sim.frame < run.frame) run.resets += 1;  // a reset: the same nodes, flown afresh
    run.frame = sim.frame;
    run.scenario = sim.scenario;
    $("sim-status").textContent = `${sim.scenario} · ${sim.state} · t ${sim.time_s.toFixed(1)} s`
      + (run.resets ? ` · reset ${run.resets}×` : "");
    const ids = new Set(state.nodes.map(n => n.node_id));
    for (const id of [...state.selected]) if (!ids.has(id)) state.selected.delete(id);
    const key = [...ids].sort().join("\n") + `\n@${run.scenario}#${run.resets}`;
    if (key !== state.nodeKey) {  // first data, another scenario or run, another token: frame the new swarm
      state.nodeKey = key;
      state.nodeMissions.clear();
      state.autoFit = true;
    }
    renderNodes();
    syncCamera();
    syncMissions();
    autoFit();
    draw();
  } catch (e) { showError(e); }
}

// -- the nodes' own missions (drawn on the map; downloaded in the background, a few at a time) ------------
function syncMissions(): void {
  const now = Date.now();
  const due = state.nodes.filter(n => {
    if (n.link.state !== "connected" || state.missionFetching.has(n.node_id)) return false;
    const have = state.nodeMissions.get(n.node_id);
    const count = n.telemetry.mission_count;
    return !have || state.missionDue.has(n.node_id) || (count !== null && count !== undefined && count !== have.count)
      || now - have.fetchedAt > MISSION_REFRESH_MS;
  }).sort((a, b) => (state.nodeMissions.get(a.node_id)?.fetchedAt ?? 0) - (state.nodeMissions.get(b.node_id)?.fetchedAt ?? 0));
  for (const n of due.slice(0, Math.max(0, MISSION_FETCHES_IN_FLIGHT - state.missionFetching.size))) void fetchMission(n);
}

async function fetchMission(n: ConsoleNode): Promise<void> {
  const id = n.node_id, key = state.nodeKey;
  const count = n.telemetry.mission_count ?? null;
  state.missionFetching.add(id);
  state.missionDue.delete(id);
  try {
    const res = await api<S["NodeMission"]>("GET", `/api/console/nodes/${encodeURIComponent(id)}/mission?format=json`);
    if (key !== state.nodeKey) return;
    const points: LatLon[] = [], seqs: number[] = [];
    res.items.forEach((it, k) => { if (positioned(it)) { points.push({ lat: it.lat_deg as number, lon: it.lon_deg as number }); seqs.push(k); } });
    state.nodeMissions.set(id, { points, seqs, count, fetchedAt: Date.now() });
  } catch {
    // a silent node keeps the path it had; try again at the next refresh
    const old = state.nodeMissions.get(id);
    if (key === state.nodeKey) state.nodeMissions.set(id, { points: old?.points ?? [], seqs: old?.seqs ?? [], count, fetchedAt: Date.now() });
  } finally {
    state.missionFetching.delete(id);
  }
  autoFit();
  draw();
  syncMissions();
}

function located(): ConsoleNode[] {
  return state.nodes.filter(n => n.telemetry.lat_deg !== null && n.telemetry.lat_deg !== undefined);
}

/** Every node and every node's mission (and the mission being edited). */
function everything(): LatLon[] {
  const pts: LatLon[] = located().map(n => ({ lat: n.telemetry.lat_deg as number, lon: n.telemetry.lon_deg as number }));
  for (const m of state.nodeMissions.values()) pts.push(...m.points);
  return [...pts, ...editPoints()];
}

function autoFit(): void {
  if (!state.autoFit) return;
  const key = located().map(n => n.node_id).join(",") + "|" + [...state.nodeMissions].map(([id, m]) => `${id}:${m.points.length}`).join(",");
  // refit when there is something new to show, or a node has flown out of the frame
  if (key === state.fitKey && located().every(n => map.shows({ lat: n.telemetry.lat_deg as number, lon: n.telemetry.lon_deg as number }))) return;
  if (map.fit(everything())) state.fitKey = key;
}

async function whoami(): Promise<void> {
  try {
    const me = await api<S["WhoAmI"]>("GET", "/api/console/whoami");
    $("whoami").textContent = me.auth ? `${me.role}${me.camp ? " of " + me.camp : ""}` : "open console (loopback, no tokens)";
    $("add-node").hidden = me.role !== "admin";  // adding endpoints is the referee's/admin's
  } catch (e) { $("whoami").textContent = "not signed in"; $("add-node").hidden = true; showError(e); }
}

// -- results ------------------------------------------------------------------------------
/** The per-node result table; ``describe`` words a row's message (default: the server's). */
function showResults(title: string, rows: Row[], describe?: (r: Row) => string): void {
  $("result-title").textContent = title;
  const body = $("results").querySelector("tbody") as HTMLTableSectionElement;
  body.replaceChildren();
  body.classList.remove("stale");
  for (const r of rows) {
    const tr = document.createElement("tr");
    tr.dataset.node = r.node_id;
    tr.innerHTML = `<td>${esc(r.node_id)}</td><td class="status-${esc(r.status)}">${esc(r.status)}</td><td></td>`;
    (tr.lastElementChild as HTMLElement).textContent = describe ? describe(r) : r.message ?? "";
    body.appendChild(tr);
  }
  $("results").scrollIntoView({ block: "nearest" });
}

/** Run a fan-out with the page saying so: buttons that start one are disabled, the title counts seconds. */
async function inFlight(what: string, fn: () => Promise<void>): Promise<void> {
  if (state.busy) { showError("wait: a push is still in flight"); return; }
  state.busy = true;
  const title = $("result-title"), body = $("results").querySelector("tbody") as HTMLTableSectionElement;
  const buttons = [...document.querySelectorAll<HTMLButtonElement>("#ops-panel button.fanout")];
  buttons.forEach(b => { b.disabled = true; });
  body.classList.add("stale");
  title.classList.add("busy");
  const t0 = performance.now();
  const tick = () => { title.textContent = `${what}… ${((performance.now() - t0) / 1000).toFixed(1)} s`; };
  tick();
  const timer = setInterval(tick, 100);
  try {
    await fn();
  } catch (e) {
    title.textContent = `${what}: failed`;
    showError(e);
  } finally {
    clearInterval(timer);
    title.classList.remove("busy");
    body.classList.remove("stale");
    buttons.forEach(b => { b.disabled = false; });
    state.busy = false;
  }
}

const nodesText = (ids: string[]) => `${ids.length} node${ids.length === 1 ? "" : "s"}`;

function selection(): string[] {
  const ids = state.nodes.map(n => n.node_id).filter(id => state.selected.has(id));
  if (!ids.length) throw new Error("select one or more nodes first");
  return ids;
}

// -- commands -------------------------------------------------------------------------------
async function command(name: string, args: Record<string, unknown> = {}): Promise<void> {
  clearError();
  let nodes: string[];
  try { nodes = selection(); } catch (e) { showError(e); return; }
  await inFlight(`${name} → ${nodesText(nodes)}`, async () => {
    const res = await api<S["CommandResponse"]>("POST", "/api/console/command", { nodes, command: name, args });
    showResults(`${name}: ${res.ok_count}/${res.results.length} accepted in ${res.elapsed_s.toFixed(2)} s`, res.results);
    void refreshNodes();
  });
}

// -- mission editor ----------------------------------------------------------------------------
function positioned(it: MissionItem): boolean {
  return (it.command ?? 16) < 95 && !((it.lat_deg ?? 0) === 0 && (it.lon_deg ?? 0) === 0);
}

function editPoints(): MapPoint[] {
  const out: MapPoint[] = [];
  state.mission.forEach((e, k) => { if (positioned(e.item)) out.push({ lat: e.item.lat_deg as number, lon: e.item.lon_deg as number, index: k }); });
  return out;
}

/** Rows for the editor: a DO_CHANGE_SPEED right before a positioned item becomes that row's speed (the
 * item itself is kept); any other one stays a row of its own. */
function fromItems(items: MissionItem[]): EditItem[] {
  const out: EditItem[] = [];
  for (let k = 0; k < items.length; k++) {
    const it = items[k], next = items[k + 1];
    if (it.command === CHANGE_SPEED && next !== undefined && next.command !== CHANGE_SPEED && positioned(next)) {
      out.push({ item: next, speedItem: it, speed: it.param2 ?? null, speedEdited: false });
      k++;
    } else {
      out.push({ item: it, speedItem: null, speed: null, speedEdited: false });
    }
  }
  return out;
}

/** The items as they came in; only a speed the operator changed is written anew (its item's other fields kept). */
function toItems(): MissionItem[] {
  const out: MissionItem[] = [];
  for (const e of state.mission) {
    if (!e.speedEdited) {
      if (e.speedItem) out.push(e.speedItem);
    } else if (e.speed !== null && e.speed > 0) {
      out.push(e.speedItem ? { ...e.speedItem, param2: e.speed }
        : { command: CHANGE_SPEED, frame: 2, param1: 1, param2: e.speed, param3: -1 });
    }
    out.push(e.item);
  }
  return out;
}

/** The home a saved WPL / .plan carries: the mission's own, else the focused or first selected node's. */
function missionHome(): HomePosition | null {
  if (state.missionHome) return state.missionHome;
  const id = state.focus ?? state.nodes.map(n => n.node_id).find(n => state.selected.has(n));
  const t = state.nodes.find(n => n.node_id === id)?.telemetry;
  if (!t || t.home_lat_deg === null || t.home_lat_deg === undefined || t.home_lon_deg === null || t.home_lon_deg === undefined
      || t.home_alt_amsl_m === null || t.home_alt_amsl_m === undefined) return null;
  return { lat_deg: t.home_lat_deg, lon_deg: t.home_lon_deg, alt_amsl_m: t.home_alt_amsl_m };
}

function showMissionHome(): void {
  const h = state.missionHome;
  $("mission-home").textContent = h ? `home ${h.lat_deg.toFixed(7)}, ${h.lon_deg.toFixed(7)}, ${h.alt_amsl_m.toFixed(1)} m AMSL` : "";
}

function renderMission(): void {
  const body = $("mission-table").querySelector("tbody") as HTMLTableSectionElement;
  body.replaceChildren();
  state.mission.forEach((e, k) => {
    const it = e.item;
    const tr = document.createElement("tr");
    if (k === state.selectedPoint) tr.className = "focus";
    const pos = positioned(it);
    const cmd = it.command ?? 16;
    const name = `<span title="MAV_CMD ${cmd}">${COMMAND_NAMES[cmd] ?? cmd}</span>`;
    const where = pos ? `<td>${(it.lat_deg as number).toFixed(6)}</td><td>${(it.lon_deg as number).toFixed(6)}</td>`
      : cmd === DO_JUMP ? `<td colspan="2">to #${it.param1 ?? 0}, ${(it.param2 ?? -1) < 0 ? "for ever" : `${it.param2}×`}</td>`
      : `<td></td><td></td>`;
    const alt = pos || cmd === 22 || cmd === 84 ? `<input type="number" step="1" data-k="${k}" data-f="alt" value="${it.alt_m ?? ""}">` : "";
    tr.innerHTML = `<td>${k}</td><td>${name}</td>${where}
      <td>${alt}</td>
      <td>${pos ? `<input type="number" step="0.5" min="0" data-k="${k}" data-f="speed" value="${e.speed ?? ""}">` : ""}</td>
      <td><button data-del="${k}" title="delete">✕</button></td>`;
    body.appendChild(tr);
  });
  missionWarning();
  draw();
}

/** Metres between two points (haversine). */
function distance(a: LatLon, b: LatLon): number {
  const r = Math.PI / 180, dLat = (b.lat - a.lat) * r, dLon = (b.lon - a.lon) * r;
  const h = Math.sin(dLat / 2) ** 2 + Math.cos(a.lat * r) * Math.cos(b.lat * r) * Math.sin(dLon / 2) ** 2;
  return 2 * 6371000 * Math.asin(Math.min(1, Math.sqrt(h)));
}

/** Say so when the mission being edited is far from the nodes it would go to (a file for another site). */
function missionWarning(): void {
  const first = editPoints()[0];
  const targets = located().filter(n => !state.selected.size || state.selected.has(n.node_id));
  let text = "";
  if (first && targets.length) {
    const far = Math.min(...targets.map(n => distance(first, { lat: n.telemetry.lat_deg as number, lon: n.telemetry.lon_deg as number })));
    if (far > MISSION_FAR_M) text = `the mission starts ${(far / 1000).toFixed(far < 100_000 ? 1 : 0)} km from the nearest ${state.selected.size ? "selected " : ""}node`;
  }
  if ($("mission-warning").textContent !== text) $("mission-warning").textContent = text;
}

async function loadMissionFile(file: File): Promise<void> {
  clearError();
  const ext = file.name.split(".").pop()?.toLowerCase() ?? "";
  const format: MissionFormat = ext === "plan" || ext === "mission" ? "plan" : ext === "csv" ? "csv" : "wpl";
  ($("mission-format") as HTMLSelectElement).value = format;
  try {
    const res = await api<S["MissionFile"]>("POST", "/api/console/files/mission", { format, content: await file.text(), filename: file.name });
    state.mission = fromItems(res.items);
    state.missionHome = res.home ?? null;
    state.selectedPoint = -1;
    showMissionHome();
    $("mission-ignored").textContent = (res.ignored ?? []).join("; ");
    if (map.fit(editPoints())) state.autoFit = false;
    renderMission();
  } catch (e) { showError(e); }
}

function download(name: string, text: string): void {
  const a = document.createElement("a");
  a.href = URL.createObjectURL(new Blob([text], { type: "text/plain" }));
  a.download = name;
  a.click();
  setTimeout(() => URL.revokeObjectURL(a.href), 1000);
}

async function saveMission(): Promise<void> {
  clearError();
  try {
    const format = ($("mission-format") as HTMLSelectElement).value as MissionFormat;
    const body: S["MissionExportRequest"] = { format, items: toItems() };
    const home = missionHome();
    if (home) body.home = home;
    const res = await api<S["FileText"]>("POST", "/api/console/files/mission/export", body);
    download(res.filename, res.content);
  } catch (e) { showError(e); }
}

async function pushMission(): Promise<void> {
  clearError();
  let body: S["MissionPushRequest"];
  try {
    if (!state.mission.length) throw new Error("the mission is empty: load a file or click on the map in edit mode");
    const pattern = ($("formation") as HTMLSelectElement).value;
    body = {
      nodes: selection(), items: toItems(),
      altitude_separation_m: Number(($("alt-sep") as HTMLInputElement).value) || 0,
    };
    if (pattern) body.formation = { type: "pattern", pattern: pattern as "line", spacing_m: Number(($("spacing") as HTMLInputElement).value) || 30 };
  } catch (e) { showError(e); return; }
  await inFlight(`pushing mission to ${nodesText(body.nodes as string[])}`, async () => {
    const res = await api<S["MissionPushResponse"]>("POST", "/api/console/mission", body);
    showResults(`mission (${res.item_count} items): ${res.ok_count}/${res.results.length} ok in ${res.elapsed_s.toFixed(2)} s`, res.results);
    for (const r of res.results) state.missionDue.add(r.node_id);  // show what each node now has
    syncMissions();
  });
}

async function missionFromNode(): Promise<void> {
  clearError();
  try {
    const id = state.focus ?? selection()[0];
    const res = await api<S["NodeMission"]>("GET", `/api/console/nodes/${encodeURIComponent(id)}/mission?format=json`);
    state.mission = fromItems(res.items);
    state.missionHome = res.home ?? null;
    showMissionHome();
    if (map.fit(editPoints())) state.autoFit = false;
    renderMission();
  } catch (e) { showError(e); }
}

// -- parameter editor ---------------------------------------------------------------------------
/** The editor's NAME=value lines, parsed by the server's parser (one parser, one set of
 * messages naming the line and field, as for a loaded file). */
async function paramSet(): Promise<Record<string, number>> {
  const content = ($("param-text") as HTMLTextAreaElement).value;
  const res = await api<S["ParamFile"]>("POST", "/api/console/files/params", { format: "txt", content, filename: "parameter editor" });
  return res.params;
}

async function loadParamFile(file: File): Promise<void> {
  clearError();
  const ext = file.name.split(".").pop()?.toLowerCase() ?? "";
  const format: ParamFormat = ext === "params" ? "params" : ext === "parm" || ext === "param" ? "parm"
    : ext === "yaml" || ext === "yml" ? "yaml" : "txt";
  try {
    const res = await api<S["ParamFile"]>("POST", "/api/console/files/params", { format, content: await file.text(), filename: file.name });
    ($("param-text") as HTMLTextAreaElement).value = Object.entries(res.params).map(([n, v]) => `${n}=${v}`).join("\n");
    state.paramTypes = new Map(Object.entries(res.types ?? {}));
  } catch (e) { showError(e); }
}

/** The known MAV_PARAM_TYPE of each parameter of a set (the file's, or a node's from a read). */
function paramTypes(set: Record<string, number>): Record<string, ParamTypeCode> {
  const out: Record<string, ParamTypeCode> = {};
  for (const name of Object.keys(set)) {
    const t = state.paramTypes.get(name);
    if (t !== undefined) out[name] = t;
  }
  return out;
}

async function diffParams(): Promise<void> {
  clearError();
  let set: Record<string, number>, nodes: string[];
  try { nodes = selection(); set = await paramSet(); } catch (e) { showError(e); return; }
  await inFlight(`reading parameters of ${nodesText(nodes)}`, async () => {
    const res = await api<S["ParamReadResponse"]>("POST", "/api/console/params/read", { nodes, names: Object.keys(set) });
    for (const r of res.results) {  // what the nodes say a parameter's type is, for the ones no file said
      for (const [name, v] of Object.entries(r.values ?? {})) {
        if (!state.paramTypes.has(name)) state.paramTypes.set(name, v.mav_type as ParamTypeCode);
      }
    }
    const same = (v: number, want: number) => Math.abs(v - want) <= 1e-6 * Math.max(1, Math.abs(want));
    // per parameter, the nodes grouped by what they have (a hundred nodes stay one line each)
    const differing = new Set<string>();
    const rows = Object.entries(set).map(([name, want]) => {
      const groups = new Map<string, string[]>();
      for (const r of res.results) {
        const v = r.values?.[name];
        const key = v ? (same(v.value, want) ? "as set" : String(+v.value.toPrecision(7)))
          : r.status === "no_answer" ? "no answer" : "no such parameter";
        if (key !== "as set") differing.add(r.node_id);
        const ids = groups.get(key);
        if (ids) ids.push(r.node_id); else groups.set(key, [r.node_id]);
      }
      const parts = [...groups].sort(([a], [b]) => Number(b === "as set") - Number(a === "as set")).map(([key, ids]) =>
        `<div class="value-group${key === "as set" ? "" : " differs"}" title="${esc(ids.join(", "))}"><b>${esc(key)}</b>: ${esc(ids.length > 4 ? `${ids.length} nodes (${ids.slice(0, 3).join(", ")}, …)` : ids.join(", "))}</div>`);
      return `<tr><td>${esc(name)}</td><td>${esc(String(want))}</td><td class="groups">${parts.join("")}</td></tr>`;
    });
    $("param-diff").innerHTML = `<p class="muted">${differing.size} of ${res.results.length} nodes differ from the set</p>
      <table class="grid"><thead><tr><th>param</th><th>set</th><th>nodes</th></tr></thead><tbody>${rows.join("")}</tbody></table>`;
    $("result-title").textContent = `parameters read from ${nodesText(nodes)}: ${differing.size} differ`;
  });
}

async function pushParams(): Promise<void> {
  clearError();
  let params: Record<string, number>, nodes: string[];
  try { nodes = selection(); params = await paramSet(); } catch (e) { showError(e); return; }
  await inFlight(`pushing ${Object.keys(params).length} parameters to ${nodesText(nodes)}`, async () => {
    const res = await api<S["ParamPushResponse"]>("POST", "/api/console/params", { nodes, params, types: paramTypes(params) });
    showResults(`parameters: ${res.ok_count}/${res.results.length} ok in ${res.elapsed_s.toFixed(2)} s`, res.results,
      r => {
        const p = (r as S["NodeParamResult"]).params ?? [];
        if (!p.length) return r.message ?? "";
        const bad = p.filter(o => o.status !== "ok").map(o => `${o.name} ${o.status}${o.value !== null && o.value !== undefined ? ` (node: ${o.value})` : ""}`);
        const verified = `${p.length - bad.length} verified`;
        return bad.length ? `${bad.join(", ")}; ${verified}` : verified;
      });
  });
}

async function saveParams(): Promise<void> {
  clearError();
  try {
    const params = await paramSet();
    const res = await api<S["FileText"]>("POST", "/api/console/files/params/export", { format: "params", params, types: paramTypes(params) });
    download(res.filename, res.content);
  } catch (e) { showError(e); }
}

async function downloadFromNode(kind: string): Promise<void> {
  clearError();
  try {
    const id = state.focus as string;
    const format = kind === "mission" ? ($("mission-format") as HTMLSelectElement).value : "params";
    const text = await api<string>("GET", `/api/console/nodes/${encodeURIComponent(id)}/${kind}?format=${format}`);
    const ext = kind === "mission" ? ({ wpl: "waypoints", plan: "plan", csv: "csv" } as Record<string, string>)[format] : "params";
    download(`${id}.${ext}`, typeof text === "string" ? text : JSON.stringify(text));
  } catch (e) { showError(e); }
}

// -- map ------------------------------------------------------------------------------------------
// -- formations (the swarm layer: POST /api/swarm/formation reaches the onboard computers) --------
let formations: FormationView[] = [];

async function refreshFormations(): Promise<void> {
  try { formations = await api<FormationView[]>("GET", "/api/swarm/formations"); } catch { formations = []; }
  $("formation-panel").hidden = formations.length === 0;
  const select = $("fm-group") as HTMLSelectElement;
  const chosen = select.value;
  const names = formations.map(f => f.group);
  if (select.options.length !== names.length || names.some((n, k) => select.options[k].value !== n)) {
    select.innerHTML = names.map(n => `<option>${esc(n)}</option>`).join("");
    if (names.includes(chosen)) select.value = chosen;
    fillFormationForm();
  }
  const fmt = (v: number | null | undefined) => (v === null || v === undefined ? "—" : v.toFixed(2));
  ($("fm-table").querySelector("tbody") as HTMLElement).innerHTML = formations.map(f => {
    const worst = Object.entries(f.errors_m).filter(([, e]) => e !== null).sort((a, b) => (b[1] as number) - (a[1] as number))[0];
    return `<tr data-group="${esc(f.group)}"><td>${esc(f.group)}</td><td>${esc(f.shape)}</td><td>${f.spacing_m}</td>` +
      `<td class="fm-rms">${fmt(f.rms_m)}</td><td>${worst ? `${esc(worst[0])} ${fmt(worst[1])}` : "—"}</td></tr>`;
  }).join("");
}

function fillFormationForm(): void {
  const f = formations.find(f => f.group === ($("fm-group") as HTMLSelectElement).value);
  if (!f) return;
  ($("fm-shape") as HTMLSelectElement).value = f.shape;
  ($("fm-spacing") as HTMLInputElement).value = String(f.spacing_m);
  ($("fm-vsep") as HTMLInputElement).value = String(f.vertical_separation_m);
}

async function changeFormation(): Promise<void> {
  clearError();
  const body = {
    group: ($("fm-group") as HTMLSelectElement).value,
    shape: ($("fm-shape") as HTMLSelectElement).value,
    spacing_m: Number(($("fm-spacing") as HTMLInputElement).value),
    vertical_separation_m: Number(($("fm-vsep") as HTMLInputElement).value),
  };
  try {
    const r = await api<FormationChangeResult>("POST", "/api/swarm/formation", body);
    showResults(`formation ${r.group}`, [{ node_id: r.group, status: "accepted", message: `${r.shape}, ${r.spacing_m} m at ${r.time_s.toFixed(1)} s` }]);
    await refreshFormations();
  } catch (e) { showError(e); }
}

function tool(): string { return (document.querySelector("input[name=tool]:checked") as HTMLInputElement).value; }

function draw(): void {
  const nodes: MapNode[] = state.nodes.filter(n => n.telemetry.lat_deg !== null && n.telemetry.lat_deg !== undefined).map(n => ({
    id: n.node_id, lat: n.telemetry.lat_deg as number, lon: n.telemetry.lon_deg as number,
    heading: n.telemetry.heading_deg ?? 0, color: campColor(n.camp), selected: state.selected.has(n.node_id),
  }));
  const missions: MapMission[] = [];
  for (const n of state.nodes) {
    const m = state.nodeMissions.get(n.node_id);
    if (!m || !m.points.length) continue;
    missions.push({ id: n.node_id, color: campColor(n.camp), points: m.points, selected: state.selected.has(n.node_id),
                    current: m.seqs.indexOf(n.telemetry.mission_current ?? -1) });
  }
  map.draw(nodes, missions, editPoints(), state.selectedPoint);
}

function setupMap(): void {
  const canvas = map.el;
  let drag: { kind: "pan" | "point"; x: number; y: number; k: number } | null = null;
  const pos = (ev: MouseEvent) => { const r = canvas.getBoundingClientRect(); return [ev.clientX - r.left, ev.clientY - r.top]; };
  canvas.addEventListener("mousedown", ev => {
    const [x, y] = pos(ev);
    const mode = tool();
    if (mode === "edit") {
      const hit = map.hit(editPoints(), x, y);
      if (hit >= 0) {
        state.selectedPoint = editPoints()[hit].index;
        drag = { kind: "point", x, y, k: state.selectedPoint };
        renderMission();
        return;
      }
      const p = map.toLatLon(x, y);
      const prev = state.mission.length ? state.mission[state.mission.length - 1].item.alt_m ?? 30 : 30;
      state.mission.push({ item: { command: 16, frame: 3, lat_deg: +p.lat.toFixed(7), lon_deg: +p.lon.toFixed(7), alt_m: prev },
                           speedItem: null, speed: null, speedEdited: false });
      state.selectedPoint = state.mission.length - 1;
      renderMission();
      return;
    }
    if (mode === "goto") {
      const p = map.toLatLon(x, y);
      void command("goto", { lat_deg: p.lat, lon_deg: p.lon });
      return;
    }
    drag = { kind: "pan", x, y, k: -1 };
  });
  window.addEventListener("mousemove", ev => {
    const [x, y] = pos(ev);
    const p = map.toLatLon(x, y);
    $("cursor").textContent = `${p.lat.toFixed(6)}, ${p.lon.toFixed(6)}`;
    if (!drag) return;
    if (drag.kind === "pan") { map.pan(x - drag.x, y - drag.y); drag.x = x; drag.y = y; state.autoFit = false; draw(); return; }
    const it = state.mission[drag.k].item;
    it.lat_deg = +p.lat.toFixed(7); it.lon_deg = +p.lon.toFixed(7);
    draw();
  });
  window.addEventListener("mouseup", () => { if (drag?.kind === "point") renderMission(); drag = null; });
  canvas.addEventListener("wheel", ev => { ev.preventDefault(); const [x, y] = pos(ev); map.zoom(ev.deltaY > 0 ? 1.2 : 1 / 1.2, x, y); state.autoFit = false; draw(); }, { passive: false });
  window.addEventListener("keydown", ev => {
    if ((ev.key === "Delete" || ev.key === "Backspace") && state.selectedPoint >= 0 && !(ev.target instanceof HTMLInputElement || ev.target instanceof HTMLTextAreaElement)) {
      state.mission.splice(state.selectedPoint, 1); state.selectedPoint = -1; renderMission();
    }
  });
  window.addEventListener("resize", () => { if (state.autoFit) state.fitKey = ""; autoFit(); draw(); });
}

// -- wiring ----------------------------------------------------------------------------------------
function setup(): void {
  const saved = sessionStorage.getItem("imflysim-console-token");
  if (saved) ($("token") as HTMLInputElement).value = saved;
  $("token").addEventListener("change", () => { sessionStorage.setItem("imflysim-console-token", token()); void whoami(); void refreshNodes(); });
  $("node-list").addEventListener("click", ev => {
    const t = ev.target as HTMLElement;
    if (t.classList.contains("node-select")) {
      const id = t.dataset.node as string;
      if ((t as HTMLInputElement).checked) state.selected.add(id); else state.selected.delete(id);
      renderNodes(); draw(); return;
    }
    if (t.classList.contains("camp-select")) {
      for (const n of state.nodes.filter(n => n.camp === t.dataset.camp)) {
        if ((t as HTMLInputElement).checked) state.selected.add(n.node_id); else state.selected.delete(n.node_id);
      }
      renderNodes(); draw(); return;
    }
    const tr = t.closest("tr.node") as HTMLElement | null;
    if (tr) { state.focus = tr.dataset.node ?? null; renderNodes(); syncCamera(); }
  });
  $("detail").addEventListener("click", ev => {
    const t = ev.target as HTMLElement;
    if (t.dataset.dl) void downloadFromNode(t.dataset.dl);
    if (t.dataset.remove) void removeNode(t.dataset.remove);
  });
  $("add-node-form").addEventListener("submit", ev => { ev.preventDefault(); void addNode(); });
  $("commands").addEventListener("click", ev => {
    const name = (ev.target as HTMLElement).dataset.cmd;
    if (!name) return;
    if (name === "takeoff") void command(name, { alt_rel_m: Number(($("takeoff-alt") as HTMLInputElement).value) || 30 });
    else if (name === "set_mode") void command(name, { mode: ($("mode-select") as HTMLSelectElement).value });
    else void command(name);
  });
  $("mission-file").addEventListener("change", ev => { const f = (ev.target as HTMLInputElement).files?.[0]; if (f) void loadMissionFile(f); });
  $("param-file").addEventListener("change", ev => { const f = (ev.target as HTMLInputElement).files?.[0]; if (f) void loadParamFile(f); });
  $("mission-save").addEventListener("click", () => void saveMission());
  $("mission-clear").addEventListener("click", () => {
    state.mission = []; state.missionHome = null; state.selectedPoint = -1; showMissionHome(); renderMission();
  });
  $("mission-download").addEventListener("click", () => void missionFromNode());
  $("mission-push").addEventListener("click", () => void pushMission());
  $("mission-table").addEventListener("click", ev => {
    const k = (ev.target as HTMLElement).dataset.del;
    if (k !== undefined) { state.mission.splice(Number(k), 1); state.selectedPoint = -1; renderMission(); }
  });
  $("mission-table").addEventListener("change", ev => {
    const t = ev.target as HTMLInputElement;
    const k = Number(t.dataset.k);
    if (!state.mission[k]) return;
    if (t.dataset.f === "alt") state.mission[k].item.alt_m = Number(t.value);
    if (t.dataset.f === "speed") { state.mission[k].speed = t.value === "" ? null : Number(t.value); state.mission[k].speedEdited = true; }
  });
  $("param-read").addEventListener("click", () => void diffParams());
  $("param-push").addEventListener("click", () => void pushParams());
  $("param-save").addEventListener("click", () => void saveParams());
  $("fit").addEventListener("click", () => { state.autoFit = true; state.fitKey = ""; autoFit(); draw(); });
  $("tiles").addEventListener("change", () => { applyTiles(); draw(); });
  $("fm-group").addEventListener("change", () => fillFormationForm());
  $("camera-kind").addEventListener("change", () => syncCamera());
  $("camera-hz").addEventListener("change", () => syncCamera());
  $("fm-apply").addEventListener("click", () => void changeFormation());
  setupMap();
  void mapConfig();
  void whoami();
  void refreshNodes();
  void refreshFormations();
  setInterval(() => void refreshNodes(), 1000);
  setInterval(() => void refreshFormations(), 1000);
}

setup();
