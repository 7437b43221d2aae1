"""`pymrecon render`: the format follows --out, refusals are one line and write nothing,
"wrote X" only for a file that exists, and a run directory whose scenario.toml was
edited after the run is refused (issue 12, items 15 and 18)."""

from __future__ import annotations

import hashlib
import json
import shutil

import imageio_ffmpeg
import numpy as np
import pytest
from matplotlib.colors import to_rgb

from pymrecon.cli import main
from pymrecon.inference.genes import GeneSpace
from pymrecon.io.scenario_file import load_scenario
from pymrecon.plot.drawing import vehicle_colours

from .conftest import SCENARIOS

SCENARIO = SCENARIOS / "oblique_rear.toml"
TINY = ["--size", "64x48", "--fps", "4", "--speed", "8", "--quiet"]


def render(capsys, *args):
    code = main(["render", *map(str, args)])
    out, err = capsys.readouterr()
    return code, out, err


def refused(capsys, tmp_path, *args, says):
    code, out, err = render(capsys, *args)
    assert code == 2
    assert out == ""
    assert len(err.splitlines()) == 1 and err.startswith("pymrecon: error: "), err
    assert says in err
    assert "Traceback" not in err and "ffmpeg" not in err.lower()
    return err


def test_gif_with_an_mp4_name_is_refused_and_writes_nothing(capsys, tmp_path):
    refused(capsys, tmp_path, SCENARIO, "--gif", "--out", tmp_path / "y.mp4", *TINY, says="--gif")
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("name", ["video.txt", "video", "clip.mp4.bak"])
def test_an_unknown_extension_is_refused_in_one_line(capsys, tmp_path, name):
    err = refused(capsys, tmp_path, SCENARIO, "--out", tmp_path / name, *TINY, says="--out")
    assert ".mp4" in err and ".gif" in err  # the accepted ones
    assert list(tmp_path.iterdir()) == []


def test_a_directory_or_a_missing_folder_as_out_is_refused(capsys, tmp_path):
    (tmp_path / "dir.mp4").mkdir()
    refused(capsys, tmp_path, SCENARIO, "--out", tmp_path, *TINY, says="is a directory")
    refused(capsys, tmp_path, SCENARIO, "--out", tmp_path / "dir.mp4", *TINY, says="directory")
    refused(capsys, tmp_path, SCENARIO, "--out", tmp_path / "no" / "x.mp4", *TINY, says="not exist")
    assert [p.name for p in tmp_path.iterdir()] == ["dir.mp4"]


def test_the_extension_gives_the_format(capsys, tmp_path, monkeypatch):
    target = tmp_path / "x.gif"
    code, out, err = render(capsys, SCENARIO, "--out", target, *TINY)  # no --gif needed
    assert code == 0, err
    assert target.read_bytes()[:6] == b"GIF89a"
    assert [p.name for p in tmp_path.iterdir()] == ["x.gif"]  # no temporary file left
    assert out.startswith(f"wrote {target} ")
    # --gif alone: the default name as .gif
    monkeypatch.chdir(tmp_path)
    code, out, err = render(capsys, SCENARIO, "--gif", *TINY)
    assert code == 0, err
    assert (tmp_path / "oblique_rear.gif").read_bytes()[:6] == b"GIF89a"
    assert out.startswith("wrote oblique_rear.gif ")
    # .mp4 in any case: H.264
    code, _, err = render(capsys, SCENARIO, "--out", "clip.MP4", *TINY)
    assert code == 0, err
    reader = imageio_ffmpeg.read_frames(str(tmp_path / "clip.MP4"))
    meta = reader.__next__()
    reader.close()
    assert meta["codec"].startswith("h264") and tuple(meta["size"]) == (64, 48)


def test_progress_without_a_terminal_does_not_fill_the_log(capsys, tmp_path):
    code, _, err = render(
        capsys,
        SCENARIO,
        "--out",
        tmp_path / "x.mp4",
        "--size",
        "64x48",
        "--fps",
        "20",
        "--speed",
        "4",
    )
    assert code == 0
    assert "\r" not in err
    assert 1 <= len(err.splitlines()) <= 4


def make_run(directory, with_hash=True):
    """A finished run as `reconstruct` leaves it, for render: scenario.toml and the genes of
    its [pre_impact] in result.json."""
    directory.mkdir()
    copy = directory / "scenario.toml"
    shutil.copyfile(SCENARIOS / "oblique_lateral.toml", copy)
    scenario = load_scenario(copy)
    space = GeneSpace.from_scenario(scenario)
    vector = space.encode(scenario.pre_impact, scenario.impact)
    result = {"genes": {n: {"value": float(v)} for n, v in zip(space.names, vector, strict=True)}}
    if with_hash:
        result["scenario_sha256"] = hashlib.sha256(copy.read_bytes()).hexdigest()
    (directory / "result.json").write_text(json.dumps(result), encoding="utf-8")
    return directory


def test_a_run_whose_scenario_was_edited_is_refused(capsys, tmp_path):
    run = make_run(tmp_path / "run")
    code, out, err = render(capsys, run, *TINY)  # as the run left it: fine, and quiet
    assert code == 0 and err == "", err
    assert (run / "animation.mp4").stat().st_size > 0
    assert out.startswith(f"wrote {run / 'animation.mp4'} ")
    (run / "animation.mp4").unlink()
    copy = run / "scenario.toml"
    copy.write_text(copy.read_text(encoding="utf-8").replace("55.0", "65.0"), encoding="utf-8")
    err = refused(capsys, tmp_path, run, *TINY, says="was edited after the run")
    assert str(copy) in err
    assert sorted(p.name for p in run.iterdir()) == ["result.json", "scenario.toml"]


def test_an_older_run_without_a_hash_renders_with_one_warning(capsys, tmp_path):
    run = make_run(tmp_path / "run", with_hash=False)
    code, _, err = render(capsys, run, "--out", tmp_path / "old.gif", *TINY)
    assert code == 0, err
    lines = err.splitlines()
    assert len(lines) == 1 and lines[0].startswith("pymrecon: warning: ")
    assert "cannot check" in lines[0]
    assert (tmp_path / "old.gif").read_bytes()[:6] == b"GIF89a"


def test_a_three_vehicle_scenario_renders_every_vehicle(capsys, tmp_path):
    """pushed_into_parked: A, B and a parked van, each drawn in its own colour."""
    scenario = load_scenario(SCENARIOS / "pushed_into_parked.toml")
    target = tmp_path / "three.mp4"
    code, out, err = render(
        capsys,
        SCENARIOS / "pushed_into_parked.toml",
        "--out",
        target,
        "--size",
        "320x240",
        "--fps",
        "5",
        "--quiet",
    )
    assert code == 0, err
    assert out.startswith(f"wrote {target} ")
    reader = imageio_ffmpeg.read_frames(str(target))
    assert tuple(reader.__next__()["size"]) == (320, 240)
    first = np.frombuffer(next(reader), dtype=np.uint8).reshape(240, 320, 3).astype(float)
    reader.close()
    # each vehicle's fill colour covers a vehicle's worth of the first frame (a 320 x 240
    # frame shows a car as some 500 pixels)
    for colour in vehicle_colours(scenario.vehicles):
        fill = 255 * np.array(to_rgb(colour.face))
        assert (np.abs(first - fill).max(axis=-1) < 10).sum() > 300, colour.face
