"""Checkpoints of a reconstruction: the whole search state after every generation, as
JSON written atomically, refused when corrupt, foreign or of another scenario or settings."""

from __future__ import annotations

import dataclasses
import hashlib
import json
from pathlib import Path
from typing import Any

from pymrecon import __version__
from pymrecon.errors import InputError
from pymrecon.io.atomic import write_text_atomic
from pymrecon.scenario import Scenario

FORMAT = "pymrecon-checkpoint"
VERSION = 1
CHECKPOINT_NAME = "checkpoint.json"


def fingerprint(scenario: Scenario, settings: Any) -> str:
    """What a checkpoint belongs to: the scenario's content and the search settings."""
    text = repr(dataclasses.replace(scenario, source=None)) + repr(settings)
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


def write_checkpoint(path: str | Path, fingerprint_: str, state: dict[str, Any]) -> None:
    data = {
        "format": FORMAT,
        "version": VERSION,
        "pymrecon_version": __version__,
        "fingerprint": fingerprint_,
        "state": state,
    }
    write_text_atomic(path, json.dumps(data, separators=(",", ":")))


def read_checkpoint(path: str | Path, fingerprint_: str) -> dict[str, Any]:
    """The saved state, or an InputError naming the file and what is wrong with it."""
    where = str(path)
    try:
        text = Path(path).read_text(encoding="utf-8")
    except FileNotFoundError:
        raise InputError("--resume", "there is no checkpoint to resume from", where) from None
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError("--resume", f"cannot read the checkpoint: {exc}", where) from None
    try:
        data = json.loads(text)
    except json.JSONDecodeError:
        raise InputError("--resume", "corrupt checkpoint (not valid JSON)", where) from None
    if not isinstance(data, dict) or data.get("format") != FORMAT:
        raise InputError("--resume", "not a pymrecon checkpoint", where)
    if data.get("version") != VERSION:
        raise InputError(
            "--resume",
            f"checkpoint format version {data.get('version')!r} is "
            f"not {VERSION} (written by pymrecon {data.get('pymrecon_version')})",
            where,
        )
    if data.get("fingerprint") != fingerprint_:
        raise InputError(
            "--resume",
            "the checkpoint was written for another scenario or other "
            "search settings: resume with the same ones, or start in a new DIR",
            where,
        )
    state = data.get("state")
    if not isinstance(state, dict) or state.get("phase") not in ("ga", "refine"):
        raise InputError("--resume", "corrupt checkpoint (no search state)", where)
    return state
