"""What a robot installs: the base package runs without the simulator's libraries.

The base install is the controller, the agent and Zenoh; ``[sim]`` adds pybullet,
matplotlib, mcap and rich, ``[mavlink]`` pymavlink and pyserial. Each check runs
in a fresh interpreter in which those libraries cannot be imported at all.
"""

from __future__ import annotations

import ast
import json
import pkgutil
import subprocess
import sys
from pathlib import Path

import coopnav

ROOT = Path(__file__).resolve().parents[1]
SIM_ONLY = [
    "pybullet",
    "pybullet_data",
    "matplotlib",
    "mcap",
    "rich",
    "foxglove",  # also the [live] extra's
    "mcap_protobuf",
    "websockets",
]
MAVLINK_ONLY = ["pymavlink", "serial"]

# A finder that refuses the named top-level packages, as on a robot without them.
_BLOCK = """
import importlib.abc, sys
BLOCKED = set({blocked!r})
class Block(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        if name.split(".")[0] in BLOCKED:
            raise ModuleNotFoundError(f"No module named {{name!r}} (blocked)", name=name)
        return None
sys.meta_path.insert(0, Block())
"""


def _run(code: str, blocked: list[str]) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-c", _BLOCK.format(blocked=blocked) + code],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=ROOT,
    )


def _modules(package: str) -> list[str]:
    pkg = __import__(package, fromlist=["_"])
    found = pkgutil.walk_packages(pkg.__path__, prefix=f"{package}.")
    return [package, *sorted(m.name for m in found)]


# The mavlink backend's modules that import pymavlink (its [mavlink] extra).
NEEDS_PYMAVLINK = {
    "coopnav.hal.mavlink.contract",
    "coopnav.hal.mavlink.contract.encodings",
    "coopnav.hal.mavlink.contract.link",
    "coopnav.hal.mavlink.contract.params",
    "coopnav.hal.mavlink.contract.signing",
    "coopnav.hal.mavlink.arming",
    "coopnav.hal.mavlink.connect",
    "coopnav.hal.mavlink.mavlink",
    "coopnav.hal.mavlink.robot",
    "coopnav.hal.mavlink.streams",
    "coopnav.hal.mavlink.signing_setup",
}

_IMPORT_ALL = """
import importlib, json
failed = {{}}
for m in {mods!r}:
    try:
        importlib.import_module(m)
    except Exception as exc:
        failed[m] = repr(exc)
print(json.dumps(failed))
"""


def _failed_imports(mods: list[str], blocked: list[str]) -> dict[str, str]:
    r = _run(_IMPORT_ALL.format(mods=mods), blocked)
    assert r.returncode == 0, r.stderr
    return json.loads(r.stdout.strip().splitlines()[-1])


def test_every_coopnav_module_imports_without_the_simulator_or_mavlink() -> None:
    """Only the mavlink backend's own modules need pymavlink; nothing needs pybullet."""
    mods = _modules("coopnav")
    assert "coopnav.hal.sim.remote" in mods and "coopnav.agent.cli" in mods
    assert set(mods) >= NEEDS_PYMAVLINK
    failed = _failed_imports(mods, SIM_ONLY + MAVLINK_ONLY)
    assert set(failed) == NEEDS_PYMAVLINK
    assert all("pymavlink" in why for why in failed.values())


def test_a_robot_with_the_mavlink_extra_imports_everything_without_the_simulator() -> None:
    mods = _modules("coopnav") + _modules("firmware_bridge")
    assert _failed_imports(mods, SIM_ONLY) == {}


def test_an_agents_live_view_without_the_sdk_names_the_extra() -> None:
    r = _run(
        "import sys\nfrom coopnav.agent.cli import main\n"
        "sys.exit(main(['--hal', 'fake', '--team', 't', '--robot', '0', '--insecure', '--live']))",
        ["foxglove"],
    )
    assert r.returncode == 2, r.stderr
    assert "--live needs the Foxglove SDK" in r.stderr and "coopnav[live]" in r.stderr


def test_the_mavlink_backend_without_its_extra_says_what_to_install() -> None:
    r = _run(
        "import sys\nfrom coopnav.agent.cli import main\n"
        "sys.exit(main(['--hal', 'mavlink', '--device', 'udpout:127.0.0.1:9', '--team', 't', "
        "'--robot', '0', '--insecure']))",
        SIM_ONLY + MAVLINK_ONLY,
    )
    assert r.returncode == 2, r.stderr
    assert "--hal mavlink needs pymavlink" in r.stderr and "coopnav[mavlink]" in r.stderr


def test_the_block_is_real() -> None:
    """The same check fails for the harness, which does need pybullet."""
    r = _run("import sim_harness.world.physics", SIM_ONLY)
    assert r.returncode != 0 and "pybullet" in r.stderr


def test_coopnav_agent_help_runs_without_the_simulator() -> None:
    r = _run(
        "import sys; sys.argv = ['coopnav-agent', '--help']\n"
        "from coopnav.agent.cli import main\nmain()",
        SIM_ONLY + MAVLINK_ONLY,
    )
    assert r.returncode == 0, r.stderr
    assert "--hal {fake,sim}" in r.stdout or "--hal {" in r.stdout


def test_core_imports_no_io_library() -> None:
    """coopnav/core: its own imports are pure (the standard library's computing modules,
    numpy, pydantic, itself), and importing it loads none of the I/O libraries."""
    allowed = {
        "__future__", "abc", "collections", "dataclasses", "difflib", "enum", "functools",
        "itertools", "json", "logging", "math", "typing", "numpy", "pydantic", "pydantic_core",
        "coopnav",
    }  # fmt: skip
    core = Path(coopnav.__file__).parent / "core"
    seen: dict[str, set[str]] = {}
    for py in sorted(core.glob("*.py")):
        for node in ast.walk(ast.parse(py.read_text())):
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                names = [node.module]
            else:
                continue
            for n in names:
                seen.setdefault(n.split(".")[0], set()).add(py.name)
    assert set(seen) <= allowed, {k: v for k, v in seen.items() if k not in allowed}
    assert {k for k in seen if k == "coopnav"} == {"coopnav"}
    code = """
import sys, json
import coopnav.core, coopnav.core.controller, coopnav.core.estimators
io = ["zenoh", "pybullet", "matplotlib", "mcap", "rich", "pymavlink", "serial", "asyncio",
      "subprocess", "sim_harness", "coopnav.hal", "coopnav.transport", "coopnav.agent"]
print(json.dumps([m for m in io if m in sys.modules]))
"""
    r = _run(code, [])
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout.strip().splitlines()[-1]) == []


def test_nothing_under_coopnav_imports_the_harness_and_transport_not_the_hal() -> None:
    pkg = Path(coopnav.__file__).parent
    offenders = []
    for py in sorted(pkg.rglob("*.py")):
        rel = py.relative_to(pkg.parent).as_posix()
        for node in ast.walk(ast.parse(py.read_text())):
            if isinstance(node, ast.ImportFrom) and node.module:
                mod = node.module
            elif isinstance(node, ast.Import):
                mod = node.names[0].name
            else:
                continue
            if mod.startswith(("sim_harness", "tests", "firmware_bridge")):
                offenders.append((rel, mod))
            if rel.startswith("coopnav/transport/") and mod.startswith(
                ("coopnav.hal", "coopnav.agent")
            ):
                offenders.append((rel, mod))
            if rel.startswith("coopnav/hal/") and mod.startswith("coopnav.agent"):
                offenders.append((rel, mod))
    assert offenders == []


def test_tune_and_the_dask_executor_without_their_extras_say_what_to_install(
    tmp_path: Path,
) -> None:
    for argv, extra in (
        (["tune", "--param", "negotiation.beta=0.01:0.3", "--trials", "1"], "coopnav[tune]"),
        (["bench", "success", "--quick", "--executor", "dask"], "coopnav[cluster]"),
    ):
        r = _run(
            "import sys\nfrom sim_harness.cli import main\n"
            f"sys.exit(main({[*argv, '--out', str(tmp_path / 'o')]!r}))",
            ["optuna", "dask", "distributed"],
        )
        assert r.returncode == 2, r.stderr
        assert extra in r.stderr, r.stderr
