// A node's camera in a page: WS /api/nodes/{id}/camera/stream (a labels JSON, then a JPEG per frame) into an
// <img>, the labels' boxes over it in an <svg> in the camps' colours, a line per vehicle, and a status line.
// One implementation for every view of a camera: the console's camera pane (main.ts) and the referee's
// picture-in-picture (pip.ts, docs/referee.md).

import { campColor } from "./camps";

/** A frame's header as the stream sends it (docs/camera.md, "Over a WebSocket"). */
export interface CameraHeader {
  camera_frame: number; time_s: number; width_px: number; height_px: number;
  labels: { node_id: string; camp: string; bbox_px: number[]; range_m: number }[];
}

/** The elements a view shows a camera in. */
export interface CameraElements {
  /** Shown once a frame arrived, hidden while there is none. */
  view: HTMLElement;
  img: HTMLImageElement;
  boxes: SVGSVGElement;
  labels: HTMLElement;
  status: HTMLElement;
}

const esc = (s: string) => s.replace(/[&<>"']/g, c => ({ "&": "&amp;", "<": "&lt;", ">": "&gt;", '"': "&quot;", "'": "&#39;" })[c] as string);

/** Why the stream of ``node``'s ``kind`` camera was refused, in the REST route's words (a refused websocket
 * handshake says nothing to a browser): ``GET …/camera/labels`` answers 404 "has no eo camera …", 403, 503. */
export async function explainRefusal(node: string, kind: string, headers: Record<string, string> = {}): Promise<string> {
  try {
    const res = await fetch(`/api/nodes/${encodeURIComponent(node)}/camera/labels?kind=${kind}`, { headers });
    if (res.ok) return `${node}: the stream was refused (a websocket carries the sign-in cookie, not the token field: sign in at /signin)`;
    const text = await res.text();
    let detail = text;
    try { const d = JSON.parse(text).detail; detail = typeof d === "string" ? d : JSON.stringify(d); } catch { /* plain text */ }
    return `${node}: ${res.status}: ${detail}`;
  } catch (e) { return `${node}: the stream was refused (${e instanceof Error ? e.message : String(e)})`; }
}

/** One view's camera stream: :meth:`show` opens the stream for a node and a kind (or closes it), and the frames
 * land in the view's elements; the image carries ``data-camera-frame`` and ``data-frames`` (frames shown). */
export class CameraStream {
  private socket: WebSocket | null = null;
  private key = "";
  private header: CameraHeader | null = null;
  private frames = 0;
  private url = "";

  constructor(private readonly el: CameraElements,
              private readonly explain: (node: string, kind: string) => Promise<string> = explainRefusal) {}

  /** Stream ``node``'s ``kind`` camera ("" or a null node: nothing streams) at ``hz``; the same again does nothing. */
  show(node: string | null, kind: string, hz: string | number): void {
    const key = node && kind ? `${node}\n${kind}\n${hz}` : "";
    if (key === this.key) {
      if (!key) this.el.status.textContent = node ? "off" : "select a node";
      return;
    }
    this.key = key;
    this.socket?.close();
    this.socket = null; this.header = null; this.frames = 0;
    if (this.url) URL.revokeObjectURL(this.url);
    this.url = "";
    this.el.view.hidden = true;
    this.el.labels.textContent = "";
    this.el.img.dataset.frames = "0";
    this.el.boxes.innerHTML = "";
    this.el.status.textContent = !node ? "select a node" : kind ? `${node}: connecting…` : "off";
    if (!node || !kind) return;
    const scheme = location.protocol === "https:" ? "wss" : "ws";
    const ws = new WebSocket(`${scheme}://${location.host}/api/nodes/${encodeURIComponent(node)}/camera/stream`
      + `?kind=${kind}&hz=${hz}&encoding=jpeg`);
    this.socket = ws;
    ws.onmessage = ev => {
      if (ws !== this.socket) return;
      if (typeof ev.data === "string") { this.header = JSON.parse(ev.data) as CameraHeader; return; }
      const header = this.header;
      if (!header) return;
      this.frames += 1;
      if (this.url) URL.revokeObjectURL(this.url);
      this.url = URL.createObjectURL(ev.data as Blob);
      this.el.img.src = this.url;
      this.el.img.dataset.cameraFrame = String(header.camera_frame);
      this.el.img.dataset.frames = String(this.frames);
      this.el.img.dataset.node = node;
      this.el.view.hidden = false;
      this.drawLabels(header);
      this.el.status.textContent = `${node} ${kind} · t ${header.time_s.toFixed(1)} s · frame ${header.camera_frame}`;
    };
    ws.onclose = ev => {
      if (ws !== this.socket) return;
      this.socket = null;
      if (this.frames) {  // it ran (then the server restarted, the scenario changed…): the next show opens it again
        this.key = "";
        this.el.status.textContent = `${node}: stream closed${ev.reason ? ` (${ev.reason})` : ""}`;
      } else {  // refused: say why, and wait for another node or kind
        void this.explain(node, kind).then(text => {
          if (this.key === key && !this.socket) this.el.status.textContent = text;
        });
      }
    };
  }

  /** Boxes over the picture (the labels' pixel boxes in the image's own coordinates) and a line per vehicle. */
  private drawLabels(header: CameraHeader): void {
    const svg = this.el.boxes;
    svg.setAttribute("viewBox", `0 0 ${header.width_px} ${header.height_px}`);
    svg.innerHTML = header.labels.map(l => {
      const [x0, y0, x1, y1] = l.bbox_px;
      return `<rect data-node="${esc(l.node_id)}" x="${x0}" y="${y0}" width="${x1 - x0}" height="${y1 - y0}" stroke="${campColor(l.camp)}"></rect>`;
    }).join("");
    this.el.labels.textContent = header.labels.length
      ? header.labels.map(l => `${l.node_id} (${l.camp}) ${l.range_m.toFixed(0)} m`).join(" · ")
      : "no vehicle in view";
  }
}
