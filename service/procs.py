"""Process care of the dispatcher: stopping a run's process group and reaping
the processes it leaves behind.

A run's child leads its own process group (local ensemble workers included),
so one ``killpg`` stops all of it.  The workers it spawned are then orphans:
the kernel gives them to the nearest subreaper, which is the server itself
when it runs as PID 1 (a container without an init) or has set
``PR_SET_CHILD_SUBREAPER``.  Nobody else waits for them, so without
``reap_orphans`` they stay zombies for the server's lifetime.
"""
from __future__ import annotations

import os
import signal
from typing import Iterable

__all__ = ["kill_group", "reap_orphans", "zombie_children"]


def kill_group(process) -> None:
    """SIGKILL ``process``'s group (it leads one), or the process alone when
    it has not made its group yet."""
    pid = process.pid
    if pid is None or process.exitcode is not None:
        return
    try:
        if hasattr(os, "killpg"):
            os.killpg(pid, signal.SIGKILL)
        else:  # pragma: no cover
            process.kill()
    except (ProcessLookupError, PermissionError):
        try:
            process.kill()
        except (ProcessLookupError, ValueError):
            pass


def _children(state: str | None = None) -> list[int]:
    """Pids of this process's children (in ``state``, e.g. "Z"), from /proc."""
    me = os.getpid()
    found = []
    try:
        entries = os.listdir("/proc")
    except OSError:  # not Linux: nothing to reap this way
        return found
    for name in entries:
        if not name.isdigit():
            continue
        try:
            with open(f"/proc/{name}/stat", "rb") as f:
                fields = f.read().rsplit(b")", 1)[1].split()
        except (OSError, IndexError):
            continue
        if int(fields[1]) == me and (state is None or fields[0].decode() == state):
            found.append(int(name))
    return found


def zombie_children() -> list[int]:
    """Pids of this process's children that exited and were not waited for."""
    return _children("Z")


def reap_orphans(keep: Iterable[int] = ()) -> list[int]:
    """Wait for every exited child of this process except ``keep`` (the
    processes whose owners wait for them: the runs' children); returns the
    reaped pids."""
    keep = set(keep)
    reaped = []
    for pid in zombie_children():
        if pid in keep:
            continue
        try:
            done, _ = os.waitpid(pid, os.WNOHANG)
        except ChildProcessError:
            continue
        if done:
            reaped.append(pid)
    return reaped
