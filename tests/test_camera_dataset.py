"""``imflysim export RUN --format coco|yolo``: a recorded run's camera frames and labels as a detection dataset.

A real run is flown and recorded (JSBSim, the recorder), then exported; the COCO file is read by pycocotools (the
format's reference reader) and evaluated against itself (every label its own detection: AP 1.0), and the YOLO
files are checked field by field against the YOLO spec and against the COCO boxes of the same frames.
"""

from __future__ import annotations

import json
import textwrap
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from imflysim.cli import main
from imflysim.recording.recorder import Recorder
from imflysim.sim.scenarios import parse_scenario
from recording_helpers import fly

CAMERA_RUN_YAML = textwrap.dedent(
    """\
    name: camera-run
    seed: 3
    origin: {lat_deg: 32.5, lon_deg: 116.8, alt_m: 25}
    camps: [{name: blue}, {name: red}]
    groups:
      - name: eye
        count: 2
        model: imfly_quad
        camp: blue
        altitude_m: 30
        layout: {type: line, spacing_m: 6}
        cameras:
          - {kind: eo, width_px: 320, height_px: 240, mount: {gimbal_pitch_deg: 0}}
          - {kind: ir, width_px: 160, height_px: 128, mount: {gimbal_pitch_deg: 0}}
      - {name: wing, model: imfly_fw, camp: red, altitude_m: 30, layout: {center: {north_m: 25}}}
      - {name: quad, model: imfly_quad, camp: red, altitude_m: 32, layout: {center: {north_m: 12, east_m: 2}}}
    """
)


@pytest.fixture(scope="module")
def camera_run(tmp_path_factory) -> Path:
    """A 2.5 s recorded run: two blue quadrotors with cameras looking north at a red fixed wing and quadrotor."""
    recorder = Recorder(tmp_path_factory.mktemp("recordings"))
    fly(parse_scenario(CAMERA_RUN_YAML), 2.5, recorder)
    (path,) = recorder.close()
    return path


def test_a_coco_export_reads_back_in_pycocotools_and_scores_itself_perfectly(camera_run, tmp_path):
    from pycocotools.coco import COCO
    from pycocotools.cocoeval import COCOeval

    out = tmp_path / "coco"
    assert main(["export", str(camera_run), "--format", "coco", "--every-s", "1", "--out", str(out), "--quiet"]) == 0
    coco = COCO(str(out / "annotations.json"))
    images = coco.loadImgs(coco.getImgIds())
    # snapshots at 0, 1 and 2 s, both eyes each time
    assert sorted((im["node_id"], round(im["time_s"], 6)) for im in images) == [
        (n, t) for n in ("eye-1", "eye-2") for t in (0.0, 1.0, 2.0)
    ]
    assert {c["name"] for c in coco.loadCats(coco.getCatIds())} == {"fixed_wing", "multicopter"}
    for im in images:
        with Image.open(out / im["file_name"]) as picture:
            assert picture.size == (im["width"], im["height"]) == (320, 240) and picture.mode == "RGB"
        anns = coco.loadAnns(coco.getAnnIds(imgIds=[im["id"]]))
        seen = {a["node_id"]: coco.loadCats([a["category_id"]])[0]["name"] for a in anns}
        # the red fixed wing 25 m ahead and the red quadrotor 12 m ahead, each of its own class
        assert seen == {"wing": "fixed_wing", "quad": "multicopter"}, (im["file_name"], seen)
        for a in anns:
            x, y, w, h = a["bbox"]
            assert 0 <= x and 0 <= y and x + w <= im["width"] and y + h <= im["height"] and w > 2 and h > 0
            assert a["area"] == w * h and a["camp"] == "red" and a["iscrowd"] == 0
    detections = coco.loadRes([{**a, "score": 1.0} for a in coco.loadAnns(coco.getAnnIds())])
    evaluation = COCOeval(coco, detections, "bbox")
    evaluation.evaluate()
    evaluation.accumulate()
    evaluation.summarize()
    assert evaluation.stats[0] == pytest.approx(1.0)  # AP@[.5:.95]: the reader took every box as we wrote it


def test_a_yolo_export_follows_the_format_and_matches_the_coco_boxes(camera_run, tmp_path):
    yolo, coco = tmp_path / "yolo", tmp_path / "coco"
    common = ["--kind", "ir", "--every-s", "1", "--nodes", "eye-2", "--quiet"]
    assert main(["export", str(camera_run), "--format", "yolo", "--out", str(yolo), "--radiometric", *common]) == 0
    assert main(["export", str(camera_run), "--format", "coco", "--out", str(coco), *common]) == 0
    import yaml

    data = yaml.safe_load((yolo / "data.yaml").read_text())
    assert data["names"] == {0: "fixed_wing", 1: "multicopter"} and (yolo / data["train"]).is_dir()
    body = json.loads((coco / "annotations.json").read_text())
    by_name = {Path(im["file_name"]).stem: im for im in body["images"]}
    labels = sorted((yolo / "labels").glob("*.txt"))
    assert [p.stem for p in labels] == sorted(by_name) and len(labels) == 3
    for path in labels:
        image = by_name[path.stem]
        assert image["node_id"] == "eye-2" and image["kind"] == "ir"
        with Image.open(yolo / "images" / f"{path.stem}.png") as preview:
            assert preview.mode == "L" and preview.size == (160, 128)
        with Image.open(yolo / "images" / f"{path.stem}_ck.png") as radiometric:
            kelvin = np.asarray(radiometric, np.float64) / 100.0
            assert radiometric.mode.startswith("I;16") and 200.0 < np.median(kelvin) < 330.0
        rows = [line.split() for line in path.read_text().splitlines()]
        assert rows and all(len(r) == 5 for r in rows)
        boxes = sorted((int(r[0]), *(float(v) for v in r[1:])) for r in rows)
        expected = []
        for a in (a for a in body["annotations"] if a["image_id"] == image["id"]):
            x, y, w, h = a["bbox"]
            W, H = image["width"], image["height"]
            expected.append((a["category_id"] - 1, (x + w / 2) / W, (y + h / 2) / H, w / W, h / H))
        assert len(boxes) == len(expected) >= 1  # one line per COCO annotation of the frame
        for got, want in zip(boxes, sorted(expected)):
            assert got[0] == want[0] and all(0.0 <= v <= 1.0 for v in got[1:])
            assert np.allclose(got[1:], want[1:], atol=1e-6)


def test_a_dataset_export_refuses_what_it_cannot_do_and_writes_nothing(camera_run, tmp_path, capsys):
    out = tmp_path / "nothing"
    base = ["export", str(camera_run), "--format", "coco", "--out", str(out), "--quiet"]
    assert main([*base, "--nodes", "wing"]) == 2
    assert "'wing' matches no node with an eo camera (those with one: eye-1, eye-2)" in capsys.readouterr().err
    assert main([*base, "--every-s", "0"]) == 2
    assert "every_s must be a positive number" in capsys.readouterr().err
    assert main([*base, "--fields", "lat_deg"]) == 2
    assert "--fields chooses table columns" in capsys.readouterr().err
    assert not out.exists()
    out.mkdir()
    (out / "keep.txt").write_text("mine")
    assert main([*base, "--nodes", "eye-1"]) == 2
    assert "is not empty" in capsys.readouterr().err and sorted(p.name for p in out.iterdir()) == ["keep.txt"]
