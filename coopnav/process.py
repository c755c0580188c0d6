"""What every long-running coopnav command does when told to stop.

Two kinds of command share it:

- A robot-side process (``coopnav-agent``, ``firmware-bridge``) runs one robot until
  SIGINT, SIGTERM, the end of the run or a failure, then stops the robot, releases
  what it opened and prints one JSON status line (:class:`RobotShell`).
- A batch command (``coopnav-sim``'s runs, world server, hardware in the loop, bench,
  sweep, tune) stops on SIGTERM as on Ctrl-C, keeping what it finished
  (:func:`stop_on_sigterm`): a scheduler, ``timeout`` and systemd send SIGTERM.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import logging
import os
import signal
import sys
import threading
from collections.abc import Callable
from types import FrameType
from typing import Any, NoReturn


class Shutdown(BaseException):
    """SIGINT or SIGTERM arrived.

    A BaseException, like KeyboardInterrupt: the signal can land anywhere in a tick,
    and "the controller failed" handling (``except Exception``) must not take it for
    a fault."""


def _raise_shutdown(signum: int, _frame: FrameType | None) -> None:
    raise Shutdown(signal.Signals(signum).name)


def _raise_interrupt(signum: int, _frame: FrameType | None) -> None:
    raise KeyboardInterrupt(signal.Signals(signum).name)


def stop_on_sigterm() -> None:
    """SIGTERM raises KeyboardInterrupt in the main thread, as Ctrl-C does (nothing off
    the main thread, where Python takes no signal handler)."""
    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGTERM, _raise_interrupt)


def end_now(code: int) -> NoReturn:
    """End the process with ``code`` at once, without the interpreter's own teardown.

    For a command that was told to stop and has finished what it keeps (its files
    closed, its workers stopped, its last lines printed): the logs and both standard
    streams are flushed, and nothing else runs. The teardown that is skipped is the
    native libraries' (a Zenoh session's objects, the Foxglove writer's context,
    pybullet's client), which can wait forever on a thread of theirs that calls back
    into an interpreter that is finalizing: once in CI, a world server that had closed
    its record and printed its last line was still alive 30 s after SIGTERM."""
    logging.shutdown()
    for stream in (sys.stdout, sys.stderr):
        with contextlib.suppress(OSError, ValueError):  # closed or gone: nothing to say
            stream.flush()
    os._exit(code)


class RobotShell:
    """The shell of a robot-side process. ``run(body)`` calls ``body`` with SIGINT and
    SIGTERM raising :class:`Shutdown`; then, whatever happened, ignores both signals,
    calls each ``on_close`` function (latest first), prints ``status`` as one JSON
    line and calls ``on_exit`` (a Zenoh session's close, which may wait). Returns
    the exit status: 0 when stopped by a signal or when the run ended, 1 when the
    robot, its link or a bug stopped it (``error: robot N: ...`` on stderr).

    ``user_errors`` pass through (the command reports them, exit status 2);
    ``end_of_run(exc)`` gives why the run ended for an exception that is the run's
    normal end, else None; ``expected`` are failures logged without a traceback."""

    def __init__(
        self,
        robot: int,
        log: logging.Logger,
        user_errors: tuple[type[BaseException], ...],
        end_of_run: Callable[[BaseException], str | None],
        expected: tuple[type[BaseException], ...] = (),
    ) -> None:
        self.robot = robot
        self.log = log
        self.user_errors = user_errors
        self.end_of_run = end_of_run
        self.expected = expected
        self.status: dict[str, Any] = {}
        self._on_close: list[Callable[[], None]] = []
        self._on_exit: list[Callable[[], None]] = []

    def on_close(self, fn: Callable[[], None]) -> None:
        self._on_close.append(fn)

    def on_exit(self, fn: Callable[[], None]) -> None:
        self._on_exit.append(fn)

    def run(self, body: Callable[[], str | None]) -> int:
        code = 0
        signal.signal(signal.SIGINT, _raise_shutdown)
        signal.signal(signal.SIGTERM, _raise_shutdown)
        try:
            stopped = body()
            if stopped is not None:
                self.status["stopped"] = stopped
        except Shutdown as exc:
            self.status["stopped"] = f"signal {exc}"
        except self.user_errors:
            raise
        except Exception as exc:
            ended = self.end_of_run(exc)
            if ended is not None:
                self.status["stopped"] = ended
            else:
                if not isinstance(exc, self.expected):
                    self.log.exception("robot %d failed", self.robot)
                text = str(exc)
                if not text.startswith(f"robot {self.robot}:"):
                    text = f"robot {self.robot}: {text}; robot stopped safely"
                print(f"error: {text}", file=sys.stderr)
                self.status["stopped"] = str(exc)
                code = 1
        finally:
            signal.signal(signal.SIGINT, signal.SIG_IGN)
            signal.signal(signal.SIGTERM, signal.SIG_IGN)
            for fn in reversed(self._on_close):
                fn()
            print(json.dumps(self.status), flush=True)
            for fn in self._on_exit:
                fn()
        return code


def robot_main(
    parser: argparse.ArgumentParser,
    run: Callable[[argparse.Namespace], int],
    argv: list[str] | None = None,
) -> int:
    """A robot-side command's ``main``: parse, log at ``--log-level``, run; a user error
    (a bad option or file, a team key or Zenoh configuration that cannot be used) is
    one ``error:`` line and exit status 2."""
    from coopnav.core.model import ConfigError
    from coopnav.transport.auth import TeamKeyError
    from coopnav.transport.zenoh_session import ZenohConfigError

    args = parser.parse_args(argv)
    logging.basicConfig(level=args.log_level, format="%(levelname)s %(name)s: %(message)s")
    try:
        return run(args)
    except (ConfigError, TeamKeyError, ZenohConfigError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
