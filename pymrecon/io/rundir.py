"""The output folder of a run: checked before the work starts, held by one run at a time.

A run holds an exclusive OS lock on the folder itself (``flock`` on the directory,
released by the kernel whatever ends the process, ``kill -9`` included) for as long as it
writes there, so two runs never write into one folder; a second run is refused in one
line that names the running one (from ``.pymrecon-run.json``, which the holder writes and
removes again). No lock file is left behind. The folder is checked with a real write before
the search starts, and folders the run made are removed again if it leaves nothing there.
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import socket
import sys
import time
from collections.abc import Iterable
from pathlib import Path
from types import TracebackType

from pymrecon.errors import InputError

try:
    import fcntl
except ImportError:  # not a POSIX system: a lock file instead
    fcntl = None  # type: ignore[assignment]

#: Who holds the folder (pid, host, start, command), while they hold it.
OWNER_NAME = ".pymrecon-run.json"
_LOCK_FILE = ".pymrecon.lock"  # only where there is no flock
_PROBE_PREFIX = ".pymrecon-write-check-"
#: Every file a run of pymrecon writes into its folder.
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


def _ours(name: str) -> bool:
    """Bookkeeping of pymrecon's own (the owner file, a write check, a lock file)."""
    return name in (OWNER_NAME, _LOCK_FILE) or name.startswith(_PROBE_PREFIX)


def _stale_temporary(name: str, outputs: Iterable[str] = OUTPUT_NAMES) -> bool:
    """A temporary file an interrupted write of one of the outputs left behind."""
    if not name.startswith("."):
        return False
    return name.endswith(".tmp") or any(name.startswith(f".{Path(out).stem}.") for out in outputs)


class RunDirectory:
    """Exclusive use of an output folder for the length of a run (a context manager).

    A folder that holds anything but pymrecon's bookkeeping is refused unless ``force``
    (replace the earlier run) or ``resume`` (continue it); either way the earlier
    outputs are removed only when :meth:`clear_outputs` is called, once the new run is
    sure to write its own. Files in ``keep`` (the input scenario) are never removed.
    ``outputs`` names what a run writes here (files or folders): a reconstruction's by
    default, a study's (pymrecon.study.runner) for a study.
    """

    def __init__(
        self,
        path: str | Path,
        *,
        force: bool = False,
        resume: bool = False,
        option: str = "--out",
        keep: Iterable[str | Path] = (),
        outputs: Iterable[str] = OUTPUT_NAMES,
    ) -> None:
        self.path = Path(path)
        self.outputs = tuple(outputs)
        self.force = force
        self.resume = resume
        self.option = option
        self.keep = {Path(p).resolve() for p in keep}
        self.created: list[Path] = []  #: folders this run made (removed again if left empty)
        self._fd: int | None = None
        self._lock: object | None = None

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

    # --- taking the folder -------------------------------------------------------------

    def _open(self) -> None:
        if self.path.exists() and not self.path.is_dir():
            raise self.error("exists and is not a directory")
        self._make_folders()
        self._take_lock()
        self._write_owner()
        self._probe()
        others = sorted(p.name for p in self.path.iterdir() if not _ours(p.name))
        if others and not (self.force or self.resume):
            raise self.error(
                f"is not empty ({', '.join(others[:3])}{', ...' if len(others) > 3 else ''}): "
                "choose a new folder, --force to replace the earlier run's outputs, or "
                "--resume to continue it"
            )

    def _make_folders(self) -> None:
        """Make the folder and its missing parents, noting those this run made itself."""
        missing = [p for p in (self.path, *self.path.parents) if not p.exists()]
        for folder in reversed(missing):
            try:
                os.mkdir(folder)
            except FileExistsError:
                continue  # another run made it at the same instant: not ours to remove
            except OSError as exc:
                raise self.error(f"cannot create the folder: {_reason(exc)}") from None
            self.created.append(folder)

    def _take_lock(self) -> None:
        if fcntl is None:
            self._take_lock_file()
            return
        for _ in range(5):
            try:
                fd = os.open(self.path, os.O_RDONLY)
            except OSError as exc:
                raise self.error(f"cannot open the folder: {_reason(exc)}") from None
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                os.close(fd)
                self.created = []  # the holder's folder: never ours to remove
                raise self.error(
                    f"another pymrecon run is writing here ({self._owner()}): wait for it to "
                    "end, or choose another folder"
                ) from None
            # the folder may have been removed (and made anew) between open and lock
            try:
                here, held = os.stat(self.path), os.fstat(fd)
                same = (here.st_dev, here.st_ino) == (held.st_dev, held.st_ino)
            except OSError:
                same = False
            if same:
                self._fd = fd
                return
            os.close(fd)
            self._make_folders()
        raise self.error("the folder keeps being removed and made again by another process")

    def _take_lock_file(self) -> None:
        from filelock import FileLock, Timeout

        lock = FileLock(str(self.path / _LOCK_FILE), timeout=0)
        try:
            lock.acquire()
        except Timeout:
            self.created = []
            raise self.error(
                f"another pymrecon run is writing here ({self._owner()}): wait for it to end, "
                "or choose another folder"
            ) from None
        self._lock = lock

    def _owner(self) -> str:
        try:
            info = json.loads((self.path / OWNER_NAME).read_text(encoding="utf-8"))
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
        with contextlib.suppress(OSError):  # the lock holds without the details
            (self.path / OWNER_NAME).write_text(json.dumps(info), encoding="utf-8")

    def _probe(self) -> None:
        """Write, sync and delete a file of :data:`PROBE_BYTES`: an unwritable, read-only
        or full folder fails here, before any work, with the user's path in the message."""
        probe = self.path / f"{_PROBE_PREFIX}{os.getpid()}"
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
            raise self.error(f"cannot write here: {problem}")

    # --- the earlier run's outputs -----------------------------------------------------

    def clear_outputs(self, keep_checkpoint: bool = False) -> list[Path]:
        """Remove what an earlier run wrote here (and any temporary file it left), but
        the checkpoint with ``keep_checkpoint`` and never a file in ``keep``."""
        removed = []
        for entry in self.path.iterdir():
            name = entry.name
            if not (name in self.outputs or _stale_temporary(name, self.outputs)):
                continue
            if (keep_checkpoint and name == "checkpoint.json") or entry.resolve() in self.keep:
                continue
            try:
                if entry.is_dir() and not entry.is_symlink():
                    shutil.rmtree(entry)
                else:
                    entry.unlink()
            except OSError as exc:
                raise self.error(f"cannot remove {name}: {_reason(exc)}") from None
            removed.append(entry)
        return removed

    # --- letting go --------------------------------------------------------------------

    def _release(self) -> None:
        """Remove the owner file and the folders this run made if it left nothing in
        them, then let go of the lock (in that order: no other run sees a half state)."""
        held = self._fd is not None or self._lock is not None
        if held:
            with contextlib.suppress(OSError):
                (self.path / OWNER_NAME).unlink(missing_ok=True)
            self._remove_created()
        if self._fd is not None:
            os.close(self._fd)
            self._fd = None
        if self._lock is not None:
            self._lock.release()  # type: ignore[attr-defined]
            self._lock = None
        if not held:  # failed before the lock: only folders it made and left empty
            for folder in reversed(self.created):
                try:
                    folder.rmdir()
                except OSError:
                    break
        self.created = []

    def _remove_created(self) -> None:
        for folder in reversed(self.created):
            try:
                entries = list(folder.iterdir())
                if any(e.name != _LOCK_FILE for e in entries):
                    return
                for e in entries:
                    e.unlink()
                folder.rmdir()
            except OSError:
                return
