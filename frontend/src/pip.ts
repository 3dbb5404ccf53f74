// The referee's picture-in-picture (docs/referee.md): one node's camera, framed in the referee's panel.
// pip.html?node=<node id>&kind=eo|ir[&hz=5]; the referee changes the frame's address when the selection or
// the kind changes. The stream and its boxes are the console's (camera_stream.ts).

import { CameraStream } from "./camera_stream";
import "./pip.css";

const $ = <T extends HTMLElement>(id: string) => document.getElementById(id) as T;
const query = new URLSearchParams(location.search);
const stream = new CameraStream({
  view: $("camera-view"), img: $("camera-img") as HTMLImageElement, boxes: $("camera-boxes") as unknown as SVGSVGElement,
  labels: $("camera-labels"), status: $("camera-status"),
});
stream.show(query.get("node") || null, query.get("kind") ?? "eo", query.get("hz") ?? "5");
