"""The output folder of a run: checked before the work starts, held by one run at a time.

A run takes an exclusive lock on ``DIR/.pymrecon.lock`` (``filelock``: an OS lock, released
by the kernel whatever ends the process, ``kill -9`` included) for as long as it writes
there, so two runs never write into one folder; a second run is refused in one line that
names the running one. The folder is checked for writing (with a real write) before the
search starts, and a folder the run created is removed again if the run leaves nothing in it.
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import socket
import sys
import time
from pathlib import Path
from types import TracebackType

from filelock import FileLock, Timeout

from pymrecon.errors import InputError

LOCK_NAME = ".pymrecon.lock"
#: Every file a run of pymrecon writes into its folder (`--force` removes them first).
OUTPUT_NAMES = (
    "result.json",
    "logbook.csv",
    "logbook.json",
    "hall_of_fame.json",
    "convergence.png",
    "rest_overlay.png",
    "scenario.toml",
    "checkpoint.json",
    "animation.mp4",
    "animation.gif",
    "simulation.json",
    "trajectory.csv",
)
#: Bytes written and synced by the check that a folder takes files (a full disk fails it).
PROBE_BYTES = 1 << 20


def _reason(exc: OSError) -> str:
    return exc.strerror or str(exc)


class RunDirectory:
    """Exclusive use of an output folder for the length of a run (a context manager).

    ``force`` removes the outputs of an earlier run (:data:`OUTPUT_NAMES`) before the new
    one writes; ``resume`` keeps them (the checkpoint is read from there); without either a
    folder holding anything is refused.
    """

    def __init__(
        self, path: str | Path, *, force: bool = False, resume: bool = False, option: str = "--out"
    ) -> None:
        self.path = Path(path)
        self.force = force
        self.resume = resume
        self.option = option
        self.created: list[Path] = []  #: folders this run made (removed again if left empty)
        self._lock: FileLock | None = None

    def error(self, problem: str) -> InputError:
        return InputError(self.option, f"{self.path}: {problem}")

    def __enter__(self) -> RunDirectory:
        try:
            self._open()
        except BaseException:
            self._release()
            raise
        return self

    def __exit__(
        self,
        kind: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self._release()

    def _open(self) -> None:
        path = self.path
        if path.exists() and not path.is_dir():
            raise self.error("exists and is not a directory")
        missing = [p for p in (path, *path.parents) if not p.exists()]
        try:
            path.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise self.error(f"cannot create the folder: {_reason(exc)}") from None
        self.created = missing[::-1]
        self._probe()
        lock = FileLock(str(path / LOCK_NAME), timeout=0)
        try:
            lock.acquire()
        except Timeout:
            raise self.error(
                f"another pymrecon run is writing here ({self._owner()}): wait for it to end, "
                "or choose another folder"
            ) from None
        except OSError as exc:
            raise self.error(f"cannot lock the folder: {_reason(exc)}") from None
        self._lock = lock
        self._write_owner()
        others = sorted(p.name for p in path.iterdir() if p.name != LOCK_NAME)
        if others and not (self.force or self.resume):
            raise self.error(
                f"is not empty ({', '.join(others[:3])}{', ...' if len(others) > 3 else ''}): "
                "choose a new folder, --force to replace the earlier run's outputs, or "
                "--resume to continue it"
            )
        if self.force and not self.resume:
            self.remove_outputs()

    def _probe(self) -> None:
        """Write, sync and delete a file of :data:`PROBE_BYTES`: an unwritable, read-only
        or full folder fails here, before any work, with the user's path in the message."""
        probe = self.path / f".pymrecon-write-check-{os.getpid()}"
        problem = None
        try:
            with open(probe, "wb") as fh:
                fh.write(b"\0" * PROBE_BYTES)
                fh.flush()
                os.fsync(fh.fileno())
        except OSError as exc:
            problem = _reason(exc)
        with contextlib.suppress(OSError):
            probe.unlink(missing_ok=True)
        if problem is not None:
            self._remove_created()
            raise self.error(f"cannot write here: {problem}")

    def _owner(self) -> str:
        try:
            info = json.loads((self.path / LOCK_NAME).read_text(encoding="utf-8"))
            started = time.strftime("%Y-%m-%d %H:%M:%S", time.localtime(info["started"]))
            return f"pid {info['pid']} on {info['host']}, started {started}: {info['command']}"
        except (OSError, ValueError, KeyError, TypeError):
            return "its details are not readable"

    def _write_owner(self) -> None:
        info = {
            "pid": os.getpid(),
            "host": socket.gethostname(),
            "started": time.time(),
            "command": " ".join(["pymrecon", *sys.argv[1:]])[:300],
        }
        try:
            with open(self.path / LOCK_NAME, "w", encoding="utf-8") as fh:
                fh.write(json.dumps(info))
        except OSError:  # the lock holds without the details
            pass

    def remove_outputs(self) -> list[Path]:
        """Remove what an earlier run wrote here (and any temporary file it left)."""
        removed = []
        for entry in self.path.iterdir():
            stale_tmp = entry.name.startswith(".") and entry.name.endswith(".tmp")
            if entry.name in OUTPUT_NAMES or stale_tmp:
                try:
                    entry.unlink()
                except IsADirectoryError:
                    shutil.rmtree(entry)
                except OSError as exc:
                    raise self.error(f"cannot remove {entry.name}: {_reason(exc)}") from None
                removed.append(entry)
        return removed

    def _release(self) -> None:
        if self._lock is not None:
            try:
                with open(self.path / LOCK_NAME, "w", encoding="utf-8"):
                    pass  # no stale details
            except OSError:
                pass
            self._lock.release()
            self._lock = None
        self._remove_created()

    def _remove_created(self) -> None:
        """Remove the folders this run created, if nothing but the lock file is in them."""
        for folder in reversed(self.created):
            try:
                entries = list(folder.iterdir())
                if all(e.name == LOCK_NAME for e in entries):
                    for e in entries:
                        e.unlink()
                    folder.rmdir()
            except OSError:
                return
        self.created = []
