"""Processes of a session (Linux /proc): what a command left running."""

from __future__ import annotations

from pathlib import Path


def session_pids(sid: int) -> list[int]:
    """The ids of the live (not zombie) processes of session ``sid``."""
    found = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[3]) == sid and fields[0] != "Z":
            found.append(int(stat.parent.name))
    return found


def end_session(sid: int) -> None:
    """End every process of session ``sid`` (one the caller started with its own session)."""
    import os
    import signal
    import time

    for sig in (signal.SIGTERM, signal.SIGKILL):
        for _ in range(50):
            pids = session_pids(sid)
            if not pids:
                return
            for pid in pids:
                try:
                    os.kill(pid, sig)
                except ProcessLookupError:
                    pass
            time.sleep(0.1)


def session_processes(sid: int) -> list[str]:
    """Command lines of the live (not zombie) processes of session ``sid``."""
    found = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()  # after "(comm)": state, ppid,
            cmdline = (stat.parent / "cmdline").read_bytes()    # pgrp, session, ...
        except OSError:
            continue
        if int(fields[3]) == sid and fields[0] != "Z":
            found.append(cmdline.replace(b"\0", b" ").decode(errors="replace").strip())
    return found


def read_until(proc, pattern: str, timeout: float) -> list[str]:
    """The lines ``proc`` wrote to its stderr pipe up to the first matching ``pattern``.

    Reads as the lines come (the progress lines are the command's readiness signals).

    Raises:
        AssertionError: the process ended, or ``timeout`` [s] passed, before such a line;
            with every line it wrote.
    """
    import os
    import re
    import selectors
    import time

    found = re.compile(pattern)
    deadline = time.monotonic() + timeout
    lines: list[str] = []
    buffer = b""
    fd = proc.stderr.fileno()
    with selectors.DefaultSelector() as sel:
        sel.register(fd, selectors.EVENT_READ)
        while True:
            left = deadline - time.monotonic()
            assert left > 0, f"no line matching {pattern!r} within {timeout:g} s:\n" + \
                "\n".join(lines[-40:])
            if not sel.select(timeout=min(left, 1.0)):
                continue
            chunk = os.read(fd, 65536)
            assert chunk, f"the process ended (exit {proc.wait()}) before a line matching " \
                f"{pattern!r}:\n" + "\n".join(lines[-40:])
            buffer += chunk
            *complete, buffer = buffer.split(b"\n")
            for raw in complete:
                lines.append(raw.decode(errors="replace"))
                if found.search(lines[-1]):
                    return lines
