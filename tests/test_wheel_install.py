"""An installed wheel works without a checkout: built from this tree, installed with its
``[sim]`` extra into a fresh environment (the versions of uv.lock), and run from
another folder, ``coopnav-sim bench success --quick`` finds the paper's configuration
(package data) and writes its summary beside the defaults'."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _uv() -> str:
    here = Path(sys.executable).parent / "uv"  # the dev environment has it (make setup)
    found = str(here) if here.exists() else shutil.which("uv")
    assert found, "uv not found: `make setup` installs it into the environment"
    return found


def _run(*argv: str | Path, cwd: Path, timeout: float = 300) -> subprocess.CompletedProcess:
    env = {**os.environ, "UV_PYTHON_DOWNLOADS": "never"}
    env.pop("VIRTUAL_ENV", None)
    env.pop("UV_PROJECT_ENVIRONMENT", None)
    p = subprocess.run(
        [str(a) for a in argv], cwd=cwd, capture_output=True, text=True, timeout=timeout, env=env
    )
    assert p.returncode == 0, f"{argv}: {p.stderr[-3000:]}"
    return p


def test_the_wheel_runs_a_bench_from_another_folder(tmp_path: Path) -> None:
    uv = _uv()
    dist, venv, elsewhere = tmp_path / "dist", tmp_path / "venv", tmp_path / "elsewhere"
    elsewhere.mkdir()
    # Built from a copy: setuptools keeps a build/ folder beside the sources, whose stale
    # files would go into later wheels.
    src = tmp_path / "src"
    ignore = shutil.ignore_patterns(".*", "build", "dist", "out", "__pycache__", "*.egg-info")
    shutil.copytree(ROOT, src, symlinks=True, ignore=ignore)
    _run(uv, "build", "--wheel", "--out-dir", dist, src, cwd=tmp_path)
    (wheel,) = dist.glob("coopnav-*.whl")
    constraints = tmp_path / "constraints.txt"
    _run(uv, "export", "--frozen", "--no-emit-project", "--no-hashes", "--extra", "sim",
         "--output-file", constraints, cwd=ROOT)  # fmt: skip
    _run(uv, "venv", "--quiet", "--python", sys.executable, venv, cwd=tmp_path)
    python = venv / "bin" / "python"
    _run(uv, "pip", "install", "--quiet", "--python", python, "--constraint", constraints,
         f"{wheel}[sim]", cwd=tmp_path)  # fmt: skip
    where = _run(
        python, "-c", "import coopnav, sim_harness; print(coopnav.__file__)", cwd=elsewhere
    )
    assert Path(where.stdout.strip()).is_relative_to(venv), where.stdout  # not this checkout
    out = elsewhere / "bench"
    p = _run(venv / "bin" / "coopnav-sim", "bench", "success", "--quick", "--jobs", "2",
             "--out", out, "--json", cwd=elsewhere)  # fmt: skip
    summary = json.loads(p.stdout.strip().splitlines()[-1])
    assert set(summary["by_column"]) == {"configs/paper.toml", "defaults"}
    paper = summary["meta"]["columns"]["configs/paper.toml"]["config"]
    assert Path(paper).is_relative_to(venv) and Path(paper).name == "paper.toml"
    assert summary["by_column"]["configs/paper.toml"]["success"]["runs"] == 2
    assert (out / "results.json").exists() and (out / "summary.md").exists()
