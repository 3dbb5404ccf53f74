"""Flight logs: a corrupted or truncated log is refused with the file, row and column, and nothing else happens."""

import shutil
from pathlib import Path

import pytest

from imflysim.cli import main
from imflysim.errors import FlightLogError
from imflysim.validation import alfa, nanobench
from imflysim.validation.logs import read_columns
from imflysim.validation.tool import ALFA_DIR, NANOBENCH_DIR

PITCH = alfa.FILES["pitch"]


@pytest.fixture
def alfa_copy(tmp_path) -> Path:
    """A writable copy of the vendored ALFA flight."""
    dst = tmp_path / "alfa"
    shutil.copytree(ALFA_DIR, dst)
    return dst


def _edit_row(path: Path, row: int, edit) -> None:
    """Replace file row ``row`` (1-based, header = 1) by ``edit(line)``."""
    lines = path.read_text().splitlines(keepends=True)
    lines[row - 1] = edit(lines[row - 1])
    path.write_text("".join(lines))


def test_a_value_that_is_not_a_number_names_file_row_and_column(alfa_copy):
    path = alfa_copy / PITCH
    _edit_row(path, 120, lambda line: line.rsplit(",", 1)[0] + ",0.7x2\n")
    with pytest.raises(FlightLogError) as err:
        alfa.load_alfa(alfa_copy)
    assert str(err.value) == f"{path}: row 120, column field.measured: not a number: '0.7x2'"


def test_a_truncated_log_names_its_last_row(alfa_copy):
    path = alfa_copy / alfa.FILES["imu"]
    text = path.read_text()
    rows = text.count("\n")
    path.write_text(text[: text.rindex(",", 0, len(text) - 40)])  # cut inside the last row
    with pytest.raises(FlightLogError) as err:
        alfa.load_alfa(alfa_copy)
    assert str(err.value).startswith(f"{path}: row {rows}: ")
    assert "truncated row" in str(err.value)


def test_a_missing_file_and_a_missing_column_are_named(alfa_copy):
    (alfa_copy / alfa.FILES["wind"]).unlink()
    with pytest.raises(FlightLogError, match=r"mavros-wind_estimation\.csv: cannot read the log"):
        alfa.load_alfa(alfa_copy)
    path = alfa_copy / PITCH
    _edit_row(path, 1, lambda line: line.replace("field.commanded", "field.command"))
    with pytest.raises(FlightLogError) as err:
        read_columns(path, alfa.COLUMNS["pitch"])
    assert str(err.value) == f"{path}: row 1: missing column 'field.commanded'"


def test_time_going_backwards_and_non_finite_values_are_refused(tmp_path):
    path = tmp_path / "log.csv"
    path.write_text("t,x\n0.0,1\n0.1,2\n0.05,3\n")
    with pytest.raises(FlightLogError, match=r"log\.csv: row 4, column t: time goes backwards"):
        read_columns(path, ("t", "x"), time_column="t")
    path.write_text("t,x\n0.0,1\n0.1,nan\n")
    with pytest.raises(FlightLogError, match=r"log\.csv: row 3, column x: not a finite number: 'nan'"):
        read_columns(path, ("t", "x"), time_column="t")
    path.write_text("t,x\n")
    with pytest.raises(FlightLogError, match="0 data rows"):
        read_columns(path, ("t", "x"))


def test_a_corrupted_nanobench_run_names_file_and_row(tmp_path):
    dst = tmp_path / "nb"
    shutil.copytree(NANOBENCH_DIR, dst)
    path = dst / f"{nanobench.REPORTED_RUN}.csv"
    _edit_row(path, 1500, lambda line: line.replace(",", ",,", 1).split(",,")[0] + ",\n")  # keep only the time
    with pytest.raises(FlightLogError) as err:
        nanobench.load_run(path)
    assert str(err.value).startswith(f"{path}: row 1500: 2 fields, the header has")


def test_the_cli_refuses_a_corrupted_log_with_exit_2_and_writes_no_report(alfa_copy, tmp_path, capsys):
    path = alfa_copy / PITCH
    _edit_row(path, 2000, lambda line: line.replace(",", ";"))
    before = {p.name: p.read_bytes() for p in alfa_copy.iterdir()}
    out = tmp_path / "report"
    assert main(["validate", "alfa", "--data", str(alfa_copy), "--out", str(out), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert f"{path}: row 2000" in err and "truncated row" in err
    assert not out.exists()
    assert {p.name: p.read_bytes() for p in alfa_copy.iterdir()} == before


def test_the_cli_refuses_an_unknown_segment(capsys):
    assert main(["validate", "alfa", "--segment", "B3_figure8_fast_rep1", "--quiet"]) == 2
    assert "--segment for alfa must be one of all, tune, test, glide" in capsys.readouterr().err
