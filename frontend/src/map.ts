// The offline 2D map: a local tangent plane (east/north metres about a centre) drawn
// as SVG with a grid and a scale bar. It needs no network and works anywhere; online
// XYZ tiles (``tileUrl``) can be laid under the grid when the operator asks. Every
// node marker and mission path is an element (g.node-marker, polyline.mission-path
// with data-node), so the page's test can check what is on screen.

export interface LatLon { lat: number; lon: number; }
export interface MapNode extends LatLon { id: string; color: string; heading: number; selected: boolean; }
export interface MapPoint extends LatLon { index: number; }
/** A node's mission as the node has it; ``current`` is the index in ``points`` of the item being flown. */
export interface MapMission { id: string; color: string; points: LatLon[]; selected: boolean; current: number; }

const R = 6378137;
/** A fit shows at least this much (m) across, so a small group that moves does not leave the frame at once. */
const MIN_SPAN_M = 400;
/** Tiles beyond this many for one view are not drawn (far zoomed out: the grid alone). */
const MAX_TILES = 64;
/** Web Mercator ground resolution at zoom 0 on the equator, m per pixel of a 256-pixel tile. */
const MERCATOR_M_PER_PX = 156543.03392;

const esc = (s: string) => s.replace(/[&<>"']/g, c => ({ "&": "&amp;", "<": "&lt;", ">": "&gt;", '"': "&quot;", "'": "&#39;" })[c] as string);

export class LocalMap {
  readonly el: SVGSVGElement;
  center: LatLon = { lat: 0, lon: 0 };
  metresPerPixel = 2;
  width = 800;
  height = 520;
  /** An XYZ tile template (``{z}/{x}/{y}``) drawn under the grid, or null: the offline grid alone. */
  tileUrl: string | null = null;

  constructor(el: SVGSVGElement) {
    this.el = el;
  }

  /** Track the element's CSS size (the drawing's coordinates are CSS pixels). */
  resize(): void {
    const r = this.el.getBoundingClientRect();
    this.width = Math.max(100, Math.round(r.width));
    this.height = Math.max(100, Math.round(r.height));
  }

  toXY(p: LatLon): [number, number] {
    const north = ((p.lat - this.center.lat) * Math.PI / 180) * R;
    const east = ((p.lon - this.center.lon) * Math.PI / 180) * R * Math.cos(this.center.lat * Math.PI / 180);
    return [this.width / 2 + east / this.metresPerPixel, this.height / 2 - north / this.metresPerPixel];
  }

  toLatLon(x: number, y: number): LatLon {
    const east = (x - this.width / 2) * this.metresPerPixel;
    const north = (this.height / 2 - y) * this.metresPerPixel;
    return {
      lat: this.center.lat + (north / R) * 180 / Math.PI,
      lon: this.center.lon + (east / (R * Math.cos(this.center.lat * Math.PI / 180))) * 180 / Math.PI,
    };
  }

  /** Frame the given points with ``pad`` pixels to spare on every side (labels, markers). */
  fit(points: LatLon[], pad = 48): boolean {
    if (!points.length) return false;
    this.resize();
    const lats = points.map(p => p.lat), lons = points.map(p => p.lon);
    this.center = { lat: (Math.min(...lats) + Math.max(...lats)) / 2, lon: (Math.min(...lons) + Math.max(...lons)) / 2 };
    const k = Math.PI / 180 * R;
    const north = (Math.max(...lats) - Math.min(...lats)) * k;
    const east = (Math.max(...lons) - Math.min(...lons)) * k * Math.cos(this.center.lat * Math.PI / 180);
    const w = Math.max(50, this.width - 2 * pad), h = Math.max(50, this.height - 2 * pad);
    this.metresPerPixel = Math.min(30000, Math.max(0.05, east / w, north / h, MIN_SPAN_M / Math.min(w, h)));
    return true;
  }

  /** Whether ``p`` is drawn at least ``margin`` pixels inside the edges. */
  shows(p: LatLon, margin = 12): boolean {
    const [x, y] = this.toXY(p);
    return x >= margin && y >= margin && x <= this.width - margin && y <= this.height - margin;
  }

  pan(dx: number, dy: number): void {
    this.center = this.toLatLon(this.width / 2 - dx, this.height / 2 - dy);
  }

  zoom(factor: number, x: number, y: number): void {
    const before = this.toLatLon(x, y);
    this.metresPerPixel = Math.min(30000, Math.max(0.05, this.metresPerPixel * factor));
    const after = this.toLatLon(x, y);
    this.center = { lat: this.center.lat + before.lat - after.lat, lon: this.center.lon + before.lon - after.lon };
  }

  draw(nodes: MapNode[], missions: MapMission[], edit: MapPoint[], selectedPoint: number): void {
    this.resize();
    const { width: w, height: h } = this;
    const xy = (p: LatLon) => this.toXY(p).map(v => v.toFixed(1)).join(",");
    const parts: string[] = [this.grid(w, h)];

    // the nodes' own missions: unselected thin and light, selected bolder; selected drawn last (on top)
    parts.push(`<g class="missions">`);
    for (const m of [...missions].sort((a, b) => Number(a.selected) - Number(b.selected))) {
      const cls = `mission-path${m.selected ? " selected" : ""}`;
      const op = m.selected ? 0.85 : 0.4, width = m.selected ? 2 : 1.2;
      parts.push(`<g class="${cls}" data-node="${esc(m.id)}" stroke="${m.color}" fill="${m.color}" opacity="${op}">`);
      if (m.points.length > 1) {
        parts.push(`<polyline class="mission-line" points="${m.points.map(xy).join(" ")}" fill="none" stroke-width="${width}"
          stroke-dasharray="${m.selected ? "6 3" : "4 4"}"/>`);
      }
      m.points.forEach((p, k) => {
        const [x, y] = this.toXY(p);
        parts.push(k === m.current
          ? `<circle cx="${x.toFixed(1)}" cy="${y.toFixed(1)}" r="${m.selected ? 5 : 4}" fill="none" stroke-width="2"/>`
          : `<circle cx="${x.toFixed(1)}" cy="${y.toFixed(1)}" r="${m.selected ? 2.5 : 1.8}" stroke="none"/>`);
      });
      parts.push(`</g>`);
    }
    parts.push(`</g>`);

    // the mission being edited: solid, with a halo, numbered points
    parts.push(`<g class="edit-mission">`);
    if (edit.length > 1) {
      const pts = edit.map(xy).join(" ");
      parts.push(`<polyline points="${pts}" fill="none" stroke="#fff" stroke-width="6" stroke-linejoin="round"/>`);
      parts.push(`<polyline class="edit-line" points="${pts}" fill="none" stroke="#24292f" stroke-width="2.5" stroke-linejoin="round"/>`);
    }
    edit.forEach(p => {
      const [x, y] = this.toXY(p);
      const sel = p.index === selectedPoint;
      parts.push(`<g class="edit-point" data-index="${p.index}"><circle cx="${x.toFixed(1)}" cy="${y.toFixed(1)}" r="${sel ? 8 : 7}"
        fill="${sel ? "#ffb000" : "#24292f"}" stroke="#fff" stroke-width="1.5"/>
        <text x="${x.toFixed(1)}" y="${y.toFixed(1)}" fill="${sel ? "#1b1f24" : "#fff"}" font-size="9" text-anchor="middle"
        dominant-baseline="central">${p.index}</text></g>`);
    });
    parts.push(`</g>`);

    // nodes; a label that would overlap another is left out (the marker keeps its id as a tooltip)
    const labelled = this.labelsThatFit(nodes);
    parts.push(`<g class="nodes">`);
    for (const n of [...nodes].sort((a, b) => Number(a.selected) - Number(b.selected))) {
      const [x, y] = this.toXY(n);
      const label = labelled.has(n)
        ? `<text x="8" y="-6" font-size="10" fill="#1b1f24" ${n.selected ? 'font-weight="bold"' : ""}>${esc(n.id)}</text>` : "";
      parts.push(`<g class="node-marker${n.selected ? " selected" : ""}" data-node="${esc(n.id)}"
        transform="translate(${x.toFixed(1)},${y.toFixed(1)})"><title>${esc(n.id)}</title>
        <path d="M0,-9 L6,7 L0,3 L-6,7 Z" transform="rotate(${n.heading.toFixed(0)})" fill="${n.color}"
          stroke="${n.selected ? "#000" : "#fff"}" stroke-width="${n.selected ? 2 : 1}"/>${label}</g>`);
    }
    parts.push(`</g>`);
    parts.push(this.scale(w, h));
    this.el.innerHTML = parts.join("");
  }

  /** The nodes whose label can be drawn without overlapping another's: selected nodes
   * first, then in list order. Each placed label's box is filed under every cell of a
   * coarse grid it touches, so a new box is checked against those in its own cells only
   * (a swarm of hundreds stays cheap). */
  labelsThatFit(nodes: MapNode[]): Set<MapNode> {
    const CELL = 64, out = new Set<MapNode>();
    const grid = new Map<string, number[][]>();
    const cells = (b: number[]) => {
      const keys: string[] = [];
      for (let i = Math.floor(b[0] / CELL); i <= Math.floor(b[2] / CELL); i++) {
        for (let j = Math.floor(b[1] / CELL); j <= Math.floor(b[3] / CELL); j++) keys.push(`${i},${j}`);
      }
      return keys;
    };
    for (const n of [...nodes].sort((a, b) => Number(b.selected) - Number(a.selected))) {
      const [x, y] = this.toXY(n);
      if (x < -CELL || y < -CELL || x > this.width + CELL || y > this.height + CELL) continue;
      const box = [x + 7, y - 16, x + 9 + 6.2 * n.id.length, y - 3];
      const keys = cells(box);
      const taken = keys.some(k => (grid.get(k) ?? []).some(b => b[0] < box[2] && box[0] < b[2] && b[1] < box[3] && box[1] < b[3]));
      if (taken) continue;
      out.add(n);
      for (const k of keys) {
        const list = grid.get(k);
        if (list) list.push(box); else grid.set(k, [box]);
      }
    }
    return out;
  }

  /** Index (into ``edit``) of the edit point under (x, y), or -1. */
  hit(edit: MapPoint[], x: number, y: number): number {
    for (let k = edit.length - 1; k >= 0; k--) {
      const [px, py] = this.toXY(edit[k]);
      if ((px - x) ** 2 + (py - y) ** 2 <= 64) return k;
    }
    return -1;
  }

  private step(): number {
    const target = this.metresPerPixel * 100;
    const pow = 10 ** Math.floor(Math.log10(target));
    return [1, 2, 5, 10].map(k => k * pow).find(s => s >= target) ?? pow * 10;
  }

  private grid(w: number, h: number): string {
    const stepPx = this.step() / this.metresPerPixel;
    const [cx, cy] = this.toXY(this.center);
    const mod = (a: number) => ((a % stepPx) + stepPx) % stepPx;
    let d = "";
    for (let x = mod(cx); x < w; x += stepPx) d += `M${x.toFixed(1)},0V${h}`;
    for (let y = mod(cy); y < h; y += stepPx) d += `M0,${y.toFixed(1)}H${w}`;
    return `<rect width="${w}" height="${h}" fill="#fbfcfd"/>${this.tiles(w, h)}<path class="grid" d="${d}" stroke="${this.tileUrl ? "#ffffff80" : "#e6e9ed"}" stroke-width="1" fill="none"/>`;
  }

  /** The Web Mercator tiles covering the view at the zoom whose pixels are nearest the
   * map's (each placed by its corners, so it lines up with the local plane), as SVG images. */
  private tiles(w: number, h: number): string {
    if (!this.tileUrl) return "";
    const z = Math.max(0, Math.min(19, Math.round(Math.log2(MERCATOR_M_PER_PX * Math.cos(this.center.lat * Math.PI / 180) / this.metresPerPixel))));
    const n = 2 ** z;
    const tileX = (lon: number) => (lon + 180) / 360 * n;
    const tileY = (lat: number) => {
      const r = Math.max(-85.05, Math.min(85.05, lat)) * Math.PI / 180;
      return (1 - Math.log(Math.tan(r) + 1 / Math.cos(r)) / Math.PI) / 2 * n;
    };
    const corner = (x: number, y: number) => this.toXY({ lat: Math.atan(Math.sinh(Math.PI * (1 - 2 * y / n))) * 180 / Math.PI, lon: x / n * 360 - 180 });
    const nw = this.toLatLon(0, 0), se = this.toLatLon(w, h);
    const x0 = Math.floor(tileX(nw.lon)), x1 = Math.floor(tileX(se.lon));
    const y0 = Math.max(0, Math.floor(tileY(nw.lat))), y1 = Math.min(n - 1, Math.floor(tileY(se.lat)));
    if ((x1 - x0 + 1) * (y1 - y0 + 1) > MAX_TILES) return "";
    const out: string[] = [`<g class="tiles">`];
    for (let x = x0; x <= x1; x++) {
      for (let y = y0; y <= y1; y++) {
        const [ax, ay] = corner(x, y), [bx, by] = corner(x + 1, y + 1);
        const url = this.tileUrl.replace("{z}", String(z)).replace("{x}", String(((x % n) + n) % n)).replace("{y}", String(y));
        out.push(`<image class="tile" href="${esc(url)}" x="${ax.toFixed(1)}" y="${ay.toFixed(1)}" width="${(bx - ax).toFixed(1)}"
          height="${(by - ay).toFixed(1)}" preserveAspectRatio="none"/>`);
      }
    }
    out.push(`</g>`);
    return out.join("");
  }

  private scale(w: number, h: number): string {
    const step = this.step();
    const stepPx = step / this.metresPerPixel;
    const label = step >= 1000 ? `${step / 1000} km` : `${step} m`;
    return `<g class="scale" font-size="11" fill="#1b1f24">
      <path d="M12,${h - 14}H${(12 + stepPx).toFixed(1)}" stroke="#1b1f24" stroke-width="2"/>
      <text x="12" y="${h - 20}">${label}</text><text x="${w - 30}" y="16">N ↑</text></g>`;
  }
}
