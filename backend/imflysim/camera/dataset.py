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
"""

from __future__ import annotations

import enum
import json
from pathlib import Path

import yaml

from imflysim.camera.capture import CameraFrame, ImageKind
from imflysim.schema.camera import CameraKind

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
