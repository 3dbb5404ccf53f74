"""``imflysim validate``: what it prints, the report it writes, and its exit code when a replay diverges."""

import re
import shutil

import pytest

from imflysim.cli import main
from imflysim.validation import alfa
from imflysim.validation import nanobench_replay as NR
from imflysim.validation.nanobench import REPORTED_RUN, TUNING_RUN, load_run, run_path
from imflysim.validation.report import write_nanobench_report
from imflysim.validation.tool import ALFA_DIR, NANOBENCH_DIR


@pytest.mark.slow
def test_validate_alfa_prints_the_papers_statistics_and_writes_the_report(tmp_path, capsys):
    out = tmp_path / "report"
    # every segment, the engine-cut glide too, keeps the aircraft in the air (docs/validation.md): exit 0
    assert main(["validate", "alfa", "--out", str(out), "--quiet"]) == 0
    text = capsys.readouterr().out
    assert "diverged" not in text
    # the reported (held-out) segment comes first, with the line the issue asks for
    blocks = text.split("[")
    assert blocks[1].startswith("test] held-out second half")
    assert re.search(
        r"^pitch error min: -?\d+\.\d\d deg, max: -?\d+\.\d\d deg, mean: [+-]\d\.\d{3} deg$", blocks[1], re.M
    )
    assert re.search(r"^pitch error variance: \d+\.\d{3} deg²$", blocks[1], re.M)
    assert "inputs at 19.1 Hz" in text and "measured attitude at 2.47 Hz" in text
    assert "glide sink rate: simulated" in text
    report = (out / "report.md").read_text()
    assert "| the paper (Figs. 7–8) | – | -2.85 | 3.11 | -0.035 | 0.476 |" in report
    for name in ("alfa_test_pitch.png", "alfa_test_pitch_error.png", "alfa_glide_height.png"):
        assert (out / name).stat().st_size > 10_000  # a real figure


def test_validate_exits_1_when_a_replay_diverges(tmp_path, capsys):
    data = tmp_path / "alfa"
    shutil.copytree(ALFA_DIR, data)
    path = data / alfa.FILES["pitch"]
    lines = path.read_text().splitlines(keepends=True)
    header = lines[0].rstrip("\n").split(",")
    col = header.index("field.commanded")
    for i in range(len(lines) * 2 // 3, len(lines)):  # the last third: a pitch demand no aircraft follows
        fields = lines[i].rstrip("\n").split(",")
        fields[col] = "70.0"
        lines[i] = ",".join(fields) + "\n"
    path.write_text("".join(lines))
    out = tmp_path / "report"
    assert main(["validate", "alfa", "--segment", "test", "--data", str(data), "--out", str(out), "--quiet"]) == 1
    text = capsys.readouterr().out
    assert "error: the replay diverged: test: " in text
    assert (out / "report.md").is_file()  # the report still says what happened


@pytest.mark.slow
def test_the_nanobench_report_has_the_horizon_table_and_its_figures(tmp_path):
    runs = {name: load_run(run_path(NANOBENCH_DIR, name)) for name in (REPORTED_RUN, TUNING_RUN)}
    horizons = [NR.horizon_replay(run, mode, max_starts=4) for run in runs.values() for mode in NR.ReplayMode]
    follows = [NR.follow(runs[REPORTED_RUN], max_duration_s=2.0)]
    path = write_nanobench_report(runs, horizons, follows, tmp_path, "imflysim validate nanobench", ["settings"])
    text = path.read_text()
    assert "| B3_figure8_fast_rep1 | open-loop | 4 | 0.5 s |" in text
    assert "| B2_circle_slow_rep1 | closed-loop | 4 | 0.1 s |" in text
    assert "100.0 Hz" in text and "14.6°" in text
    for name in (
        "nanobench_open-loop_attitude.png",
        "nanobench_closed-loop_attitude.png",
        f"nanobench_{REPORTED_RUN}_follow.png",
    ):
        assert (tmp_path / name).stat().st_size > 10_000
