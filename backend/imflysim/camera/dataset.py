"""A detection dataset from camera frames: images and their labels, as COCO or YOLO.

:class:`DatasetWriter` takes :class:`~imflysim.camera.capture.CameraFrame` objects and
writes each frame's preview image as PNG (and, with ``radiometric=True``, an IR frame's
16-bit temperatures beside it) plus its labels:

- ``coco``: ``annotations.json`` in the COCO object-detection format (``images``,
  ``annotations`` with ``bbox = [x, y, width, height]`` in pixels and ``area``,
  ``categories``); each annotation also keeps the vehicle's ``node_id``, ``camp`` and
  ``visible_px``, each image its ``node_id``, ``kind``, ``frame`` and ``time_s``;
- ``yolo``: ``labels/<name>.txt`` per image, one ``class x_center y_center width
  height`` line per vehicle (normalised to 0..1), and ``data.yaml`` naming the classes.

The classes are the vehicle types (:data:`CATEGORIES`); camps and ids stay in the COCO
extras, so a detector can be trained on shapes and evaluated per camp.

:func:`export_recorded_frames` makes such a dataset from a recorded run (``imflysim export RUN_DIR --format
coco|yolo``): it renders the chosen nodes' cameras at the recorded snapshots, every ``every_s`` seconds, in this
process (moderngl on EGL), with the run's own scenario (its cameras, light and map).
"""

from __future__ import annotations

import enum
import fnmatch
import json
import math
from dataclasses import dataclass
from pathlib import Path

import yaml

from imflysim.camera.capture import CameraFrame, ImageKind
from imflysim.errors import IMFlySimError
from imflysim.schema.camera import CameraKind, CameraSpec
from imflysim.schema.scenario import Scenario

CATEGORIES = ("fixed_wing", "multicopter")
"""Class names, in class-id order (COCO ids are these indices + 1)."""


class DatasetFormat(enum.StrEnum):
    COCO = "coco"
    YOLO = "yolo"


class DatasetWriter:
    """Writes frames and labels under ``folder`` (``images/``, and ``labels/`` for YOLO); :meth:`close` finishes."""

    def __init__(self, folder: str | Path, fmt: DatasetFormat | str = DatasetFormat.COCO, radiometric: bool = False):
        self.folder = Path(folder)
        self.format = DatasetFormat(fmt)
        self.radiometric = radiometric
        (self.folder / "images").mkdir(parents=True, exist_ok=True)
        if self.format is DatasetFormat.YOLO:
            (self.folder / "labels").mkdir(exist_ok=True)
        self.images: list[dict] = []
        self.annotations: list[dict] = []

    def __enter__(self) -> DatasetWriter:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def add(self, frame: CameraFrame) -> str:
        """Write ``frame``; returns its image's file name."""
        name = f"{frame.node_id}_{frame.kind.value}_{frame.frame:08d}"
        (self.folder / "images" / f"{name}.png").write_bytes(frame.png(ImageKind.PREVIEW))
        if self.radiometric and frame.kind is CameraKind.IR:
            (self.folder / "images" / f"{name}_ck.png").write_bytes(frame.png(ImageKind.RADIOMETRIC))
        image_id = len(self.images) + 1
        self.images.append(
            {
                "id": image_id,
                "file_name": f"images/{name}.png",
                "width": frame.width_px,
                "height": frame.height_px,
                "node_id": frame.node_id,
                "kind": frame.kind.value,
                "frame": frame.frame,
                "time_s": frame.time_s,
            }
        )
        lines = []
        for label in frame.labels:
            x0, y0, x1, y1 = label.bbox_px
            w, h = x1 - x0, y1 - y0
            category = CATEGORIES.index(label.vehicle_type) if label.vehicle_type in CATEGORIES else 0
            self.annotations.append(
                {
                    "id": len(self.annotations) + 1,
                    "image_id": image_id,
                    "category_id": category + 1,
                    "bbox": [x0, y0, w, h],
                    "area": w * h,
                    "iscrowd": 0,
                    "node_id": label.node_id,
                    "camp": label.camp,
                    "visible_px": label.visible_px,
                }
            )
            lines.append(
                f"{category} {(x0 + w / 2) / frame.width_px:.6f} {(y0 + h / 2) / frame.height_px:.6f} "
                f"{w / frame.width_px:.6f} {h / frame.height_px:.6f}"
            )
        if self.format is DatasetFormat.YOLO:
            (self.folder / "labels" / f"{name}.txt").write_text("".join(line + "\n" for line in lines))
        return f"{name}.png"

    def close(self) -> None:
        if self.format is DatasetFormat.COCO:
            body = {
                "info": {"description": "IMFlySim camera frames with ground-truth labels"},
                "images": self.images,
                "annotations": self.annotations,
                "categories": [{"id": k + 1, "name": n, "supercategory": "uav"} for k, n in enumerate(CATEGORIES)],
            }
            (self.folder / "annotations.json").write_text(json.dumps(body, indent=1))
        else:
            (self.folder / "data.yaml").write_text(
                yaml.safe_dump(
                    {
                        "path": str(self.folder.resolve()),
                        "train": "images",
                        "val": "images",
                        "names": {k: n for k, n in enumerate(CATEGORIES)},
                    },
                    sort_keys=False,
                )
            )


class DatasetError(IMFlySimError):
    """A dataset export that cannot be made as asked (nothing is written)."""


@dataclass(frozen=True)
class DatasetSummary:
    """What :func:`export_recorded_frames` wrote."""

    folder: Path
    images: int
    annotations: int
    nodes: tuple[str, ...]
    times_s: tuple[float, ...]


def cameras_of(scenario: Scenario, node_ids: list[str], groups: list[str], kind: CameraKind) -> dict[str, CameraSpec]:
    """Every node (by id, with its group) whose group carries a ``kind`` camera, and that camera."""
    specs = {g.name: next((c for c in g.cameras if c.kind is kind), None) for g in scenario.groups}
    return {n: spec for n, g in zip(node_ids, groups) if (spec := specs.get(g)) is not None}


def export_recorded_frames(
    run_dir: str | Path,
    out: str | Path,
    fmt: DatasetFormat | str,
    kind: CameraKind | str = CameraKind.EO,
    nodes: list[str] | None = None,
    every_s: float = 1.0,
    radiometric: bool = False,
    overwrite: bool = False,
    progress: bool = True,
) -> DatasetSummary:
    """Render ``nodes``' (ids or shell patterns; default: every node with that camera) ``kind`` cameras at the
    run's snapshots every ``every_s`` simulated seconds and write them with their labels under ``out``.

    A bad ``every_s``, a pattern that matches no node with that camera, or an ``out`` that holds files (without
    ``overwrite``) is a :class:`DatasetError` that says so, and nothing is written."""
    from imflysim.camera.capture import capture
    from imflysim.camera.renderer import Renderer
    from imflysim.camera.scene import SceneSource
    from imflysim.recording.replay import RecordedRun, load_run_scenario

    fmt, kind = DatasetFormat(fmt), CameraKind(kind)
    if isinstance(every_s, bool) or not isinstance(every_s, int | float) or not math.isfinite(every_s) or every_s <= 0:
        raise DatasetError(f"dataset export: every_s must be a positive number of seconds, not {every_s!r}")
    run_dir, out = Path(run_dir), Path(out)
    recorded = RecordedRun(run_dir)
    scenario = load_run_scenario(run_dir)
    first = recorded.snapshot(0)
    ids = [n.node_id for n in first.nodes]
    with_camera = cameras_of(scenario, ids, [n.group for n in first.nodes], kind)
    if not with_camera:
        raise DatasetError(f"run {run_dir.name}: no node carries an {kind.value} camera (scenario groups[].cameras)")
    chosen = list(with_camera)
    if nodes:
        chosen = []
        for pattern in nodes:
            matched = [n for n in with_camera if fnmatch.fnmatchcase(n, pattern)]
            if not matched:
                raise DatasetError(
                    f"run {run_dir.name}: {pattern!r} matches no node with an {kind.value} camera "
                    f"(those with one: {', '.join(with_camera)})"
                )
            chosen += [n for n in matched if n not in chosen]
    if out.exists() and any(out.iterdir()) and not overwrite:
        raise DatasetError(f"{out} exists and is not empty (--overwrite replaces what is there)")
    start_s, end_s = recorded.span_s()
    indices = recorded.indices_between(start_s, end_s, every_s)
    renderer = Renderer()
    times: list[float] = []
    try:
        source = SceneSource(scenario, first.nodes)
        with DatasetWriter(out, fmt, radiometric=radiometric) as writer:
            steps = indices
            if progress:
                from tqdm import tqdm

                steps = tqdm(indices, desc="frames", unit="snapshot", leave=False)
            for k in steps:
                snapshot = recorded.snapshot(k)
                times.append(snapshot.time_s)
                for node_id in chosen:
                    writer.add(capture(renderer, source, snapshot, snapshot.index_of(node_id), with_camera[node_id]))
            images, annotations = len(writer.images), len(writer.annotations)
    finally:
        renderer.close()
    return DatasetSummary(out, images, annotations, tuple(chosen), tuple(times))
