"""Every value of a bed file is checked before anything runs: a bad one is
answered on the command line with exit status 2 and one line that names the
file, the line and the column, the value and what is allowed; no run folder
is made (pycoupling.bed.read_bed and check_bed)."""
from __future__ import annotations

import math

import numpy as np
import pytest

from pycoupling.bed import Bed, check_bed, read_bed, write_bed
from pycoupling.cli import main
from pycoupling.scene import SceneError, load_scene

WIDTH = 10.0
# a bottom row of 10 fixed grains and 3 mobile grains on it: lines 3 to 15
GRAINS = ([(k + 0.5, 0.0, 1.0, 1) for k in range(10)]
          + [(2.0, 1.0, 1.0, 0), (5.0, 1.0, 1.0, 0), (8.0, 1.0, 1.0, 0)])
MOBILE_LINE = 14  # the grain at x = 5
SCENE = ["--set", f"box.width={WIDTH}", "--set", "run.duration=0.1", "--set",
         "run.output_interval=0.05"]
# a gas of the 13 grains in a periodic square of side WIDTH
GAS = ["--set", "bed.n_grains=13", "--set", f"bed.area_fraction={13 * math.pi / 4 / WIDTH ** 2!r}"]


def bed_text(edit: dict | None = None, line: int = MOBILE_LINE, three: bool = False) -> str:
    """The bed file's text with the values of `edit` ({column: text}) put
    into the grain of file line `line`."""
    names = ["x", "y", "z", "diameter", "fixed"] if three else ["x", "y", "diameter", "fixed"]
    head = f"# width={WIDTH!r} depth=5.0\n" if three else f"# width={WIDTH!r}\n"
    rows = []
    for number, (x, y, d, fixed) in enumerate(GRAINS, 3):
        values = {"x": repr(x), "y": repr(y), "z": "2.5", "diameter": repr(d),
                  "fixed": str(fixed)}
        if number == line:
            values.update(edit or {})
        rows.append(",".join(values[n] for n in names))
    return head + ",".join(names) + "\n" + "\n".join(rows) + "\n"


def run_cli(tmp_path, capsys, text: str, extra=(), scene="saltation-log") -> str:
    """Run `scene` from the bed file `text`; assert exit 2, one line on
    stderr and nothing written; return that line."""
    path = tmp_path / "bed.csv"
    path.write_text(text)
    before = sorted(p.name for p in tmp_path.rglob("*"))
    options = SCENE if scene == "saltation-log" else GAS
    code = main(["run", scene, "--engine", "edmd", "--bed", str(path),
                 "--out", str(tmp_path / "run"), "--quiet", *options, *extra])
    err = capsys.readouterr().err
    assert code == 2, err
    assert len(err.strip().splitlines()) == 1, err
    assert err.startswith("pycoupling: bad scene: bed file ") and str(path) in err, err
    assert sorted(p.name for p in tmp_path.rglob("*")) == before  # no run folder
    return err


def test_the_unedited_bed_is_allowed(tmp_path):
    path = tmp_path / "bed.csv"
    path.write_text(bed_text())
    bed = read_bed(path)
    check_bed(bed, load_scene("saltation-log", {"box.width": WIDTH}), path)
    assert bed.n == 13 and bed.n_mobile == 3 and bed.x[11] == 5.0


@pytest.mark.parametrize("column, value, allowed", [
    ("y", "nan", "a finite number >= 0"),
    ("x", "inf", "a finite number in [0, 10.0)"),
    ("x", "-inf", "a finite number in [0, 10.0)"),
    ("diameter", "nan", "a finite number > 0"),
    ("diameter", "-1.0", "a finite number > 0"),
    ("diameter", "0", "a finite number > 0"),
    ("x", "12.5", "a finite number in [0, 10.0)"),  # outside the box
    ("x", "-0.5", "a finite number in [0, 10.0)"),
    ("y", "-2.0", "a finite number >= 0"),
    ("fixed", "2", "0 (a mobile grain) or 1 (a fixed one)"),
    ("fixed", "0.5", "0 (a mobile grain) or 1 (a fixed one)"),
    ("fixed", "nan", "0 (a mobile grain) or 1 (a fixed one)"),
])
def test_a_bad_value_names_its_line_and_column(tmp_path, capsys, column, value, allowed):
    err = run_cli(tmp_path, capsys, bed_text({column: value}))
    assert f"line {MOBILE_LINE}, column {column}: {value} is not allowed: {allowed}" in err, err


def test_a_bad_value_in_a_3d_bed(tmp_path, capsys):
    extra = ["--set", "box.dimensions=3", "--set", "box.depth=5"]
    err = run_cli(tmp_path, capsys, bed_text({"z": "5.5"}, three=True), extra)
    assert f"line {MOBILE_LINE}, column z: 5.5 is not allowed: a finite number in [0, 5.0)" in err
    err = run_cli(tmp_path, capsys, bed_text({"z": "nan"}, three=True), extra)
    assert f"line {MOBILE_LINE}, column z: nan is not allowed" in err


def test_the_first_bad_value_is_named_and_the_others_counted(tmp_path, capsys):
    text = bed_text({"y": "nan"}).replace("\n8.0,1.0,1.0,0\n", "\n8.0,1.0,-1.0,0\n")
    err = run_cli(tmp_path, capsys, text)
    assert f"line {MOBILE_LINE}, column y: nan is not allowed" in err
    assert err.rstrip().endswith("; 2 lines in all have values not allowed")


def test_lines_are_counted_in_the_file(tmp_path, capsys):
    """Blank and comment lines are skipped as before, and still counted."""
    text = bed_text({"diameter": "-1.0"}).replace("\n2.0,", "\n\n# a comment\n2.0,")
    err = run_cli(tmp_path, capsys, text)
    assert f"line {MOBILE_LINE + 2}, column diameter: -1.0 is not allowed" in err


@pytest.mark.parametrize("edit, pieces", [
    ({"y": "one"}, [f"line {MOBILE_LINE}, column y: 'one' is not allowed: a number"]),
    ({"y": ""}, [f"line {MOBILE_LINE}, column y: '' is not allowed: a number"]),
    ({"fixed": "0,7"}, [f"line {MOBILE_LINE}: 5 values are not allowed: 4, the columns "
                        "x,y,diameter,fixed"]),
])
def test_a_line_that_is_not_numbers(tmp_path, capsys, edit, pieces):
    err = run_cli(tmp_path, capsys, bed_text(edit))
    for piece in pieces:
        assert piece in err, err


def test_the_width_in_the_first_line(tmp_path, capsys):
    for width in ("nan", "inf", "-10.0", "0.0"):
        err = run_cli(tmp_path, capsys, bed_text().replace("# width=10.0", f"# width={width}"))
        assert f"line 1: width = {float(width)!r} is not allowed: a finite number > 0" in err


def test_a_bed_file_as_bed_file_of_the_scene_is_checked_before_the_run_folder(tmp_path, capsys):
    """bed.method = 'file': read and checked as a given bed, before anything is written."""
    path = tmp_path / "bed.csv"
    path.write_text(bed_text({"y": "nan"}))
    code = main(["run", "saltation-log", "--out", str(tmp_path / "run"), "--quiet", *SCENE,
                 "--set", "bed.method=file", "--set", f"bed.file={path}"])
    err = capsys.readouterr().err
    assert code == 2 and len(err.strip().splitlines()) == 1
    assert f"line {MOBILE_LINE}, column y: nan is not allowed" in err
    assert not (tmp_path / "run").exists()


def test_a_grain_above_the_box(tmp_path, capsys):
    """y in [0, H) when y is periodic; below the lid with a lid."""
    assert load_scene("hard-disk-gas", [o for o in GAS if o != "--set"]).width == \
        pytest.approx(WIDTH, abs=1e-12)
    err = run_cli(tmp_path, capsys, bed_text({"y": "10.0"}), scene="hard-disk-gas")
    assert f"line {MOBILE_LINE}, column y: 10.0 is not allowed: a finite number in [0, 10.0)" \
        in err, err
    err = run_cli(tmp_path, capsys, bed_text({"y": "5.8"}), ["--set", "box.lid=6"])
    assert f"line {MOBILE_LINE}, column y: 5.8 is not allowed: at most box.lid - diameter/2" \
        in err, err


def test_x_at_the_width_is_the_periodic_image_of_0(tmp_path):
    """np.mod gives x = width for a grain a round-off below 0 (a bed from a
    run's last snapshot): write_bed writes it, read_bed reads it as 0."""
    edge = float(np.mod(-1e-17, WIDTH))
    assert edge == WIDTH
    bed = read_bed(write_bed(Bed(np.array([edge, 5.0]), np.array([0.5, 0.5]), np.ones(2),
                                 np.array([True, False]), WIDTH), tmp_path / "edge.csv"))
    assert bed.x.tolist() == [0.0, 5.0]
    check_bed(bed, load_scene("saltation-log", {"box.width": WIDTH}), tmp_path / "edge.csv")


def test_check_bed_names_the_grain_of_a_bed_without_a_file():
    scene = load_scene("saltation-log", {"box.width": WIDTH})
    bed = Bed(np.array([1.0, 5.0]), np.array([0.5, np.nan]), np.ones(2), np.zeros(2, bool), WIDTH)
    with pytest.raises(SceneError, match=r"^bed grain 1, column y: nan is not allowed"):
        check_bed(bed, scene)


def test_a_bed_file_that_is_not_text_past_its_first_lines(tmp_path, capsys):
    path = tmp_path / "bed.csv"
    head, rows = bed_text().split("fixed\n")
    path.write_bytes((head + "fixed\n" + rows * 200).encode() + b"1.5,0.\xff0,1.0,1\n")
    code = main(["run", "saltation-log", "--bed", str(path), "--out", str(tmp_path / "run"),
                 "--quiet", *SCENE])
    err = capsys.readouterr().err
    assert code == 2 and len(err.strip().splitlines()) == 1 and "cannot be read" in err, err
    assert not (tmp_path / "run").exists()
