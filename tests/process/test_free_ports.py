"""Free loopback ports for the processes a test or a bench starts: outside the kernel's
ephemeral range, so no other process's outgoing connection or port-0 listener takes one
before the process it is for binds it."""

from __future__ import annotations

import socket

from sim_harness.serve.processes import _ephemeral_range, free_tcp_port, free_udp_port


def test_free_ports_are_outside_the_ephemeral_range_bindable_and_not_handed_twice() -> None:
    lo, hi = _ephemeral_range()
    tcp = [free_tcp_port() for _ in range(50)]
    udp = [free_udp_port() for _ in range(50)]
    assert len(set(tcp)) == 50 and len(set(udp)) == 50
    assert not any(lo <= p <= hi for p in tcp + udp), (lo, hi)
    with socket.socket() as s:
        s.bind(("127.0.0.1", tcp[0]))
        s.listen()
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", udp[0]))


def test_a_port_someone_holds_is_passed_over(monkeypatch) -> None:
    """The first candidate is bound by another socket: the next one is handed out."""
    import random

    lo, _ = _ephemeral_range()
    held = socket.socket()
    port = next(p for p in range(lo - 1, 10000, -1) if _binds(held, p))
    held.listen()
    picks = iter([port, port - 1])
    monkeypatch.setattr(random.SystemRandom, "choice", lambda self, pool: next(picks))
    try:
        assert free_tcp_port() == port - 1
    finally:
        held.close()


def _binds(s: socket.socket, port: int) -> bool:
    try:
        s.bind(("127.0.0.1", port))
    except OSError:
        return False
    return True
