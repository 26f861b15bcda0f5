"""Supervision of a run's helper processes: a lost participant never hangs a run.

Two sides:
- the parent (`Supervisor`) holds each child's process and its end of a pipe, and
  `check()` raises `ParticipantLost` as soon as a child has exited (its `Process.sentinel`
  is ready) or its pipe reached EOF, naming the child, its pid and how it ended. Waits on the
  children run through `Supervisor.wait`, which also stops on a stop request (SIGINT/SIGTERM)
  and on a wall-clock deadline, so a silent child is an error too.
- a child calls `exit_with(pid)` first thing, with the pid of the process that started it:
  it exits as soon as that process is gone (a daemon thread blocks on its pidfd), so
  killing it with SIGKILL leaves no orphan running, whether the child is its own or a fork
  server's.

The parent closes its copy of the child's pipe end after `start`, so the child's death is
EOF on the parent's end (otherwise the parent's own copy keeps the pipe open forever).
"""

from __future__ import annotations

import multiprocessing.connection as mpc
import os
import select
import signal
import threading
from collections.abc import Callable

from bridge.clock import Stopwatch, poll_until

CHECK_EVERY_S = 0.05  # how often a wait looks at the children (a select call per look)


class RunStopped(Exception):
    """The run ended before its duration; `status` is "interrupted" or "failed"."""

    status = "failed"


class Interrupted(RunStopped):
    """A stop was requested (SIGINT/SIGTERM)."""

    status = "interrupted"


class ParticipantLost(RunStopped):
    """A child process exited, closed its pipe or reported an error."""


class Silent(RunStopped):
    """A participant said nothing within its wall-clock deadline."""


def _describe_exit(code: int | None) -> str:
    if code is None:
        return "closed its pipe"
    if code < 0:
        try:
            return f"was killed by {signal.Signals(-code).name}"
        except ValueError:
            return f"was killed by signal {-code}"
    return f"exited with code {code}"


class Supervisor:
    """The children of a run, by name: `add` after `start`, `check` or `wait` while the run
    goes on, `collect` their last messages, `close` to end the survivors."""

    def __init__(self, should_stop: Callable[[], bool] = lambda: False) -> None:
        self.should_stop = should_stop
        self.children: list[tuple[str, object, mpc.Connection]] = []
        self._since_check = Stopwatch()

    def add(self, name: str, process, conn: mpc.Connection, child_end: mpc.Connection) -> None:
        """Watch a started `process` talking on `conn`; closes the parent's copy of
        `child_end` so the child's death shows as EOF."""
        child_end.close()
        self.children.append((name, process, conn))

    def _lost(self, name: str, process, conn: mpc.Connection) -> ParticipantLost:
        """Why `name` is gone: the error it reported over its pipe, else how it exited."""
        error = None
        try:
            while conn.poll():
                msg = conn.recv()
                if isinstance(msg, dict) and "error" in msg:
                    error = msg["error"]
        except (EOFError, OSError):
            pass
        process.join(timeout=0.5)
        how = f"failed: {error}" if error else _describe_exit(process.exitcode)
        return ParticipantLost(f"{name} (pid {process.pid}) {how}")

    def check(self) -> None:
        """Raise `Interrupted` on a stop request, `ParticipantLost` if a child has exited or
        closed its pipe; cheap enough to call in a spin loop (it looks every CHECK_EVERY_S)."""
        if self.should_stop():
            raise Interrupted("stopped by a signal (SIGINT/SIGTERM)")
        if self._since_check.elapsed_s < CHECK_EVERY_S:
            return
        self._since_check = Stopwatch()
        ready = set(mpc.wait([p.sentinel for _, p, _ in self.children], timeout=0))
        for name, process, conn in self.children:
            if process.sentinel in ready:
                raise self._lost(name, process, conn)

    def wait(self, cond: Callable[[], bool], what: str, timeout_s: float,
             wake: Callable[[float], object] | None = None) -> None:
        """Poll until `cond()` (`poll_until`, woken by `wake` if given); raises
        `Interrupted`, `ParticipantLost`, or `Silent` after `timeout_s` of wall time."""
        if not poll_until(cond, timeout_s, self.check, wake):
            raise Silent(f"nothing from the planner processes for {timeout_s:g} s while waiting for {what}")

    def collect(self, timeout_s: float, started: set[str] | None = None) -> tuple[dict[str, object], list[str]]:
        """Each child's next message within `timeout_s` (wall time, for all together), from
        the `started` children only (None: all; the others cannot answer yet):
        (messages by name, why each missing one is missing)."""
        got: dict[str, object] = {}
        missing = {name: f"{name} (pid {process.pid}) had not started" for name, process, _ in self.children
                   if started is not None and name not in started}
        watch = Stopwatch()
        waiting = {conn: (name, process) for name, process, conn in self.children if name not in missing}
        while waiting and (left := timeout_s - watch.elapsed_s) > 0:
            for conn in mpc.wait(list(waiting), timeout=left):
                name, process = waiting.pop(conn)
                try:
                    msg = conn.recv()
                except (EOFError, OSError):
                    missing[name] = str(self._lost(name, process, conn))
                    continue
                if isinstance(msg, dict) and "error" in msg:
                    missing[name] = f"{name} (pid {process.pid}) failed: {msg['error']}"
                else:
                    got[name] = msg
        for name, process in waiting.values():
            missing[name] = f"{name} (pid {process.pid}) sent no report within {timeout_s:g} s"
        return got, [missing[name] for name, _, _ in self.children if name in missing]

    def close(self, timeout_s: float = 1.0) -> None:
        """Join the children for up to `timeout_s`, then kill those still running."""
        watch = Stopwatch()
        for _, process, _conn in self.children:
            process.join(timeout=max(0.0, timeout_s - watch.elapsed_s))
        for _, process, conn in self.children:
            if process.is_alive():
                process.kill()
                process.join(timeout=5)
            conn.close()


def exit_with(pid: int) -> threading.Thread:
    """Exit this process (status 1, no cleanup) as soon as process `pid` has ended:
    a daemon thread blocks on a pidfd of it, which becomes readable when that process
    exits. The process watched need not be this one's parent (a planner forked by a fork
    server watches its coordinator). Call first thing in a child; returns the thread."""
    try:
        fd = os.pidfd_open(pid)
    except ProcessLookupError:  # already gone
        os._exit(1)

    def watch() -> None:
        select.select([fd], [], [])
        os._exit(1)

    thread = threading.Thread(target=watch, name="exit-with-parent", daemon=True)
    thread.start()
    return thread
