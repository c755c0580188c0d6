"""``coopnav-sim animate RECORD --out run.gif|run.mp4|frame.png``: a record as a moving
picture, for a paper or a README.

Each frame shows the arena, the payload, each robot at its mounting with its front
wheels turned by the steering it sent (a failed robot red), the payload's path so far
and the time; ``--rays`` adds each robot's range rays that hit something (from the
record's ``/robots/K/scan`` LaserScans). Frames are ``--fps`` a second of video, each
``--speed`` / ``--fps`` simulated seconds apart. GIF goes through Pillow; MP4 through
ffmpeg, found on the PATH or as the ``imageio-ffmpeg`` package's binary (the ``[video]``
extra); without either, MP4 is refused with what to install. A ``.png`` is the one
frame at ``--at`` seconds (the last by default).
"""

from __future__ import annotations

import bisect
import math
import shutil
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
from matplotlib import animation
from matplotlib.patches import Circle, Polygon, Rectangle

from sim_harness.episode.plot import FAILED_COLOUR, LIVE_COLOUR, box_corners, robot_outlines
from sim_harness.episode.record import load_record, read_scene
from sim_harness.episode.scene import scan_topic

FORMATS = (".gif", ".mp4", ".png")
FFMPEG_HINT = (
    "writing MP4 needs ffmpeg, which is not installed here: install it (apt install ffmpeg, "
    "brew install ffmpeg) or pip install 'coopnav[video]' (imageio-ffmpeg's binary); or "
    "write a .gif instead"
)


class AnimateError(ValueError):
    """An animation that cannot be made (a bad option, a record without steps, no ffmpeg)."""


@dataclass(frozen=True)
class AnimateOptions:
    fps: float = 10.0
    speed: float = 4.0  # simulated seconds per second of video
    rays: bool = False
    follow_m: float | None = None  # a window this wide following the payload; None: arena
    dpi: int = 90
    at_s: float | None = None  # a .png's moment (None: the last step)

    def check(self) -> None:
        if not 0 < self.fps <= 60:
            raise AnimateError(f"--fps must be between 0 and 60, got {self.fps}")
        if self.speed <= 0:
            raise AnimateError(f"--speed must be positive, got {self.speed}")
        if self.follow_m is not None and self.follow_m <= 0:
            raise AnimateError(f"--follow must be positive, got {self.follow_m}")
        if not 30 <= self.dpi <= 300:
            raise AnimateError(f"--dpi must be between 30 and 300, got {self.dpi}")


def ffmpeg_path() -> str | None:
    """ffmpeg on the PATH, else imageio-ffmpeg's bundled binary, else None."""
    found = shutil.which("ffmpeg")
    if found:
        return found
    try:
        import imageio_ffmpeg
    except ImportError:
        return None
    return str(imageio_ffmpeg.get_ffmpeg_exe())


def _scans(path: Path, n: int) -> list[tuple[list[int], list[Any]]]:
    """Each robot's scans: (log times in ns, LaserScans), in time order."""
    out: list[tuple[list[int], list[Any]]] = [([], []) for _ in range(n)]
    topics = {scan_topic(k): k for k in range(n)}
    for topic, _schema, ns, msg in read_scene(path, list(topics)):
        k = topics[topic]
        out[k][0].append(ns)
        out[k][1].append(msg)
    return out


def _ray_segments(row: dict[str, Any], scan: Any) -> list[tuple[tuple[float, float], ...]]:
    """The rays of ``scan`` that hit something, in world coordinates, for the robot at
    ``row``'s pose."""
    x, y, yaw = row["x_m"], row["y_m"], row["yaw_rad"]
    p = scan.pose
    c, s = math.cos(yaw), math.sin(yaw)
    ox, oy = x + c * p.position.x - s * p.position.y, y + s * p.position.x + c * p.position.y
    syaw = yaw + 2 * math.atan2(p.orientation.z, p.orientation.w)
    n = len(scan.ranges)
    step = (scan.end_angle - scan.start_angle) / (n - 1) if n > 1 else 0.0
    segs = []
    for i, r in enumerate(scan.ranges):
        if math.isfinite(r):
            a = syaw + scan.start_angle + i * step
            segs.append(((ox, oy), (ox + r * math.cos(a), oy + r * math.sin(a))))
    return segs


class _Frames:
    """The figure and a function that draws the frame at a simulated time."""

    def __init__(self, path: Path, opts: AnimateOptions) -> None:
        rec = load_record(path)
        if not rec["/run"] or not rec["/robots"]:
            raise AnimateError(f"{path}: the record holds no steps to animate")
        self.rec, self.opts = rec, opts
        run = rec["/run"][0]
        self.run = run
        self.times = [m["t_s"] for m in rec["/robots"]]
        self.scans = _scans(path, run["robots"]) if opts.rays else None
        arena = run["arena"]
        w, h = arena["size_m"]
        span = opts.follow_m
        fig_w = 6.0
        self.fig, self.ax = plt.subplots(
            figsize=(fig_w, fig_w if span else fig_w * h / w if w else fig_w)
        )
        ax = self.ax
        ax.add_patch(Rectangle((0, 0), w, h, fill=False, lw=1.0, ec="0.4"))
        for ob in arena["obstacles"]:
            ax.add_patch(Circle((ob["x_m"], ob["y_m"]), ob["radius_m"], color="black"))
        goal = arena["goals"][run["goal_index"]]
        ax.add_patch(
            Circle(
                (goal["x_m"], goal["y_m"]), arena["goal_radius_m"], color="tab:green", alpha=0.35
            )
        )
        ax.plot(goal["x_m"], goal["y_m"], marker="*", color="gold", ms=14, mec="k")
        ax.set_aspect("equal")
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)")
        ax.set_xlim(0, w)
        ax.set_ylim(0, h)
        lay = run["layout"]
        self.board = (lay["payload_length_m"], lay["payload_width_m"])
        self.payload = Polygon([(0, 0)] * 4, closed=True, fc="tab:orange", ec="k", alpha=0.6)
        ax.add_patch(self.payload)
        self.parts: list[list[Polygon]] = []
        for _k in range(run["robots"]):
            chassis = Polygon([(0, 0)] * 4, closed=True, fc=LIVE_COLOUR, ec="k", lw=0.3)
            wheels = [Polygon([(0, 0)] * 4, closed=True, fc="k", ec="none") for _ in range(2)]
            for p in (chassis, *wheels):
                ax.add_patch(p)
            self.parts.append([chassis, *wheels])
        (self.path,) = ax.plot([], [], color="tab:red", lw=1.2)
        (self.rays,) = ax.plot([], [], color="tab:orange", lw=0.5, alpha=0.8)
        self.clock = ax.text(0.02, 0.97, "", transform=ax.transAxes, va="top", fontsize=9)
        title = f"{arena['name']} — goal {run['goal_index']}, {run['robots']} robots"
        ax.set_title(title, fontsize=10)
        self.fig.tight_layout()

    @property
    def end_s(self) -> float:
        return self.times[-1]

    def draw(self, t_s: float) -> None:
        i = max(0, min(len(self.times) - 1, bisect.bisect_right(self.times, t_s) - 1))
        pay = self.rec["/payload"][min(i, len(self.rec["/payload"]) - 1)]
        rows = self.rec["/robots"][i]["robots"]
        self.payload.set_xy(
            box_corners(
                pay["x_m"], pay["y_m"], pay["yaw_rad"], self.board[0] / 2, self.board[1] / 2
            )
        )
        for row, parts in zip(rows, self.parts, strict=True):
            for patch, pts in zip(parts, robot_outlines(row), strict=True):
                patch.set_xy(pts)
            parts[0].set_facecolor(FAILED_COLOUR if row["failed"] else LIVE_COLOUR)
        path = self.rec["/payload"][: i + 1]
        self.path.set_data([p["x_m"] for p in path], [p["y_m"] for p in path])
        if self.scans is not None:
            xs: list[float] = []
            ys: list[float] = []
            ns = round(self.times[i] * 1e9)
            for row, (stamps, scans) in zip(rows, self.scans, strict=True):
                j = bisect.bisect_right(stamps, ns) - 1
                if j < 0 or row["failed"]:
                    continue
                for (x0, y0), (x1, y1) in _ray_segments(row, scans[j]):
                    xs += [x0, x1, math.nan]
                    ys += [y0, y1, math.nan]
            self.rays.set_data(xs, ys)
        failed = sum(bool(r["failed"]) for r in rows)
        self.clock.set_text(
            f"t = {self.times[i]:5.1f} s" + (f"   {failed} failed" if failed else "")
        )
        if self.opts.follow_m is not None:
            half = self.opts.follow_m / 2
            self.ax.set_xlim(pay["x_m"] - half, pay["x_m"] + half)
            self.ax.set_ylim(pay["y_m"] - half, pay["y_m"] + half)


def animate(
    record: Path,
    out: Path,
    opts: AnimateOptions,
    progress: Callable[[int, int], None] | None = None,
) -> dict[str, Any]:
    """Write ``out`` (.gif, .mp4 or .png) from ``record``; what was written."""
    opts.check()
    suffix = out.suffix.lower()
    if suffix not in FORMATS:
        raise AnimateError(f"--out {out}: give a .gif, .mp4 or .png file")
    writer: Any = None
    if suffix == ".mp4":
        exe = ffmpeg_path()
        if exe is None:
            raise AnimateError(FFMPEG_HINT)
        matplotlib.rcParams["animation.ffmpeg_path"] = exe
        writer = animation.FFMpegWriter(fps=opts.fps, codec="h264", bitrate=1800)
    elif suffix == ".gif":
        writer = animation.PillowWriter(fps=opts.fps)
    frames = _Frames(record, opts)
    out.parent.mkdir(parents=True, exist_ok=True)
    try:
        if suffix == ".png":
            at = frames.end_s if opts.at_s is None else min(max(0.0, opts.at_s), frames.end_s)
            frames.draw(at)
            frames.fig.savefig(out, dpi=opts.dpi)
            return {"out": str(out), "frames": 1, "at_s": at}
        step = opts.speed / opts.fps
        n = int(frames.end_s / step) + 1
        with writer.saving(frames.fig, str(out), opts.dpi):
            for k in range(n):
                frames.draw(min(k * step, frames.end_s))
                writer.grab_frame()
                if progress is not None:
                    progress(k + 1, n)
        return {"out": str(out), "frames": n, "sim_time_s": frames.end_s}
    finally:
        plt.close(frames.fig)
