"""``coopnav-sim animate`` and ``trajectory.png`` on a real record."""

from __future__ import annotations

import json

import pytest
from PIL import Image

from sim_harness.episode.run import run_team
from sim_harness.episode.spec import RunSpec
from sim_harness.view import animate as an
from tests.sim.conftest import arena
from tests.sim.sim_cli import sim_cli

FAILED, LIVE = (148, 103, 189), (31, 119, 180)  # matplotlib's tab:purple and tab:blue


@pytest.fixture(scope="module")
def record(tmp_path_factory):
    """Six seconds of four robots with robot 1 failed, plot and record written."""
    out = tmp_path_factory.mktemp("animate")
    a = arena(obstacles=[(4.5, 5.3, 0.5)], goal=(12.0, 5.0))
    run_team(RunSpec(arena=a, robots=4, fail=[1], max_time_s=6.0, out_dir=out))
    return out


def test_a_gif_has_a_frame_per_step_of_speed_over_fps(record, tmp_path):
    p = sim_cli(
        "animate", str(record / "record.mcap"), "--out", str(tmp_path / "run.gif"),
        "--fps", "5", "--speed", "2", "--rays", "--json",
    )  # fmt: skip
    assert p.returncode == 0, p.stderr[-2000:]
    done = json.loads(p.stdout.strip().splitlines()[-1])
    # 6 s at 2 simulated seconds per video second, 5 frames a second: a frame each 0.4 s.
    assert done["frames"] == int(done["sim_time_s"] / 0.4) + 1 >= 14
    with Image.open(tmp_path / "run.gif") as gif:
        assert gif.n_frames == done["frames"]
        first = gif.convert("RGB").tobytes()
        gif.seek(gif.n_frames - 1)
        assert gif.convert("RGB").tobytes() != first  # the team moved


def test_a_png_is_one_frame_with_the_failed_robot_in_its_own_colour(record, tmp_path):
    out = tmp_path / "frame.png"
    an.animate(record / "record.mcap", out, an.AnimateOptions(at_s=3.0, follow_m=4.0, dpi=80))
    with Image.open(out) as im:
        colours = {c for _n, c in im.convert("RGB").getcolors(maxcolors=1 << 20)}
    assert FAILED in colours and LIVE in colours


def test_an_mp4_goes_through_ffmpeg_and_without_it_says_what_to_install(
    record, tmp_path, monkeypatch
):
    out = tmp_path / "run.mp4"
    an.animate(record / "record.mcap", out, an.AnimateOptions(fps=5, speed=3))
    assert out.stat().st_size > 1000 and out.read_bytes()[4:8] == b"ftyp"  # an MP4 box
    monkeypatch.setattr(an, "ffmpeg_path", lambda: None)
    with pytest.raises(an.AnimateError, match=r"needs ffmpeg.*coopnav\[video\].*\.gif"):
        an.animate(record / "record.mcap", tmp_path / "again.mp4", an.AnimateOptions())


def test_bad_options_are_named(record, tmp_path):
    p = sim_cli("animate", str(record / "record.mcap"), "--out", str(tmp_path / "run.avi"))
    assert p.returncode == 2 and "give a .gif, .mp4 or .png file" in p.stderr
    p = sim_cli("animate", str(record / "record.mcap"), "--out", "x.gif", "--fps", "0")
    assert p.returncode == 2 and "--fps must be between 0 and 60" in p.stderr
    p = sim_cli("animate", str(tmp_path / "none.mcap"), "--out", "x.gif")
    assert p.returncode == 2 and "no such record" in p.stderr


def test_the_trajectory_picture_draws_each_robot(record):
    with Image.open(record / "trajectory.png") as im:
        colours = {c for _n, c in im.convert("RGB").getcolors(maxcolors=1 << 20)}
    assert FAILED in colours and LIVE in colours
