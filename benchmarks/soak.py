"""Soak: many agent processes negotiating over Zenoh for a long time (not in the test run).

N ``coopnav-agent --hal fake`` processes (the kinematic robot on the wall clock, at
the default control rate of 60 Hz), placed 1 m apart in a row so that each has
neighbours in range, all on one machine's loopback with explicit endpoints. After a
warm-up, each agent's resident memory is sampled, again at the end; then every agent
is stopped (SIGTERM) and its final JSON line read: its control-loop period (p50, p99,
max over the whole run), its messages sent and received, and the messages its bus
dropped, by reason.

    python benchmarks/soak.py [--agents 15] [--minutes 10] [--warmup-s 20]

Last line: JSON with the agents, the minutes, loop period p50/p99/max (the worst
agent's), messages sent/received/dropped (all agents), RSS at start and end (MB,
the largest agent's and the sum) and the growth.
"""

from __future__ import annotations

import argparse
import json
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from sim_harness.serve.processes import free_tcp_port, rss_mb

BIN = Path(sys.executable).parent


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--agents", type=int, default=15)
    ap.add_argument("--minutes", type=float, default=10.0)
    ap.add_argument("--warmup-s", type=float, default=20.0)
    args = ap.parse_args()

    from coopnav.transport.zenoh_session import loopback_config_text, open_session

    tmp = Path(tempfile.mkdtemp(prefix="coopnav-soak-"))
    port = free_tcp_port()
    hub_conf = tmp / "hub.json5"
    hub_conf.write_text(loopback_config_text(port, []))
    peer_conf = tmp / "peer.json5"
    peer_conf.write_text(loopback_config_text(0, [port]))
    hub = open_session(str(hub_conf))  # every agent connects here; gossip finds the rest
    procs = []
    try:
        for k in range(args.agents):
            cfg = tmp / f"fake{k}.toml"
            cfg.write_text(
                f"start_x_m = {float(k)}\nstart_y_m = 0.0\nlight_x_m = {float(k)}\n"
                "light_y_m = 100.0\nstart_yaw_deg = 90.0\n"
                f"mounting = [{k - (args.agents - 1) / 2:.1f}, 0.0, {args.agents / 2:.1f}]\n"
            )
            procs.append(
                subprocess.Popen(
                    [str(BIN / "coopnav-agent"), "--hal", "fake", "--team", "soak",
                     "--robot", str(k), "--hal-config", str(cfg),
                     "--zenoh-config", str(peer_conf)],
                    stdout=subprocess.PIPE, stderr=open(tmp / f"agent{k}.err", "w"),  # noqa: SIM115
                    text=True,
                )
            )  # fmt: skip
        time.sleep(args.warmup_s)
        dead = [k for k, p in enumerate(procs) if p.poll() is not None]
        if dead:
            raise SystemExit(f"agents {dead} exited during the warm-up; see {tmp}")
        rss0 = [rss_mb(p.pid) for p in procs]
        t_end = time.monotonic() + args.minutes * 60.0
        while time.monotonic() < t_end:
            time.sleep(min(10.0, max(0.0, t_end - time.monotonic())))
            dead = [k for k, p in enumerate(procs) if p.poll() is not None]
            if dead:
                raise SystemExit(f"agents {dead} exited during the soak; see {tmp}")
        rss1 = [rss_mb(p.pid) for p in procs]
    finally:
        for p in procs:
            if p.poll() is None:
                p.send_signal(signal.SIGTERM)
        statuses = []
        for p in procs:
            out, _ = p.communicate(timeout=30)
            lines = [ln for ln in (out or "").splitlines() if ln.strip()]
            statuses.append(json.loads(lines[-1]) if lines else {})
        hub.close()
    loops = [s["loop"] for s in statuses]
    sent = sum(s["bus"]["sent"] for s in statuses)
    received = sum(s["bus"]["received"] for s in statuses)
    dropped: dict[str, int] = {}
    for s in statuses:
        for reason, n in s["bus"]["dropped"].items():
            dropped[reason] = dropped.get(reason, 0) + n
    summary = {
        "agents": args.agents,
        "minutes": args.minutes,
        "ticks": sum(lp["ticks"] for lp in loops),
        "period_p50_ms": max(lp["period_p50_ms"] for lp in loops),
        "period_p99_ms": max(lp["period_p99_ms"] for lp in loops),
        "period_max_ms": max(lp["period_max_ms"] for lp in loops),
        "sent": sent,
        "received": received,
        "dropped": dropped,
        "rss_start_mb": round(max(rss0), 1),
        "rss_end_mb": round(max(rss1), 1),
        "rss_start_total_mb": round(sum(rss0), 1),
        "rss_end_total_mb": round(sum(rss1), 1),
        "rss_growth_mb": round(max(b - a for a, b in zip(rss0, rss1, strict=True)), 1),
    }
    print(f"{args.agents} agents for {args.minutes:g} min at 60 Hz on one machine")
    print(
        f"control-loop period (worst agent): p50 {summary['period_p50_ms']} ms, "
        f"p99 {summary['period_p99_ms']} ms, max {summary['period_max_ms']} ms"
    )
    print(f"messages: {sent} sent, {received} received, dropped {dropped or 'none'}")
    print(
        f"resident memory per agent: {summary['rss_start_mb']} MB at the start, "
        f"{summary['rss_end_mb']} MB at the end (largest growth {summary['rss_growth_mb']} MB)"
    )
    print(json.dumps(summary))


if __name__ == "__main__":
    main()
