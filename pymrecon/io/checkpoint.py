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
    problem = _structure_problem(state)
    if problem:
        raise InputError("--resume", f"corrupt checkpoint ({problem})", where)
    return state


_GA_KEYS = {
    "gen": int,
    "population": list,
    "hall_of_fame": list,
    "logbook": list,
    "rng": list,
    "cache": list,
    "evaluations": int,
    "elapsed_s": float,
}
_GA_RESULT_KEYS = {
    "hall_of_fame": list,
    "logbook": list,
    "evaluations": int,
    "generations": int,
    "stop_reason": str,
    "elapsed_s": float,
}
_REFINE_KEYS = {
    "strategy": dict,
    "np_random": list,
    "best_vector": list,
    "best_fitness": float,
    "evaluations": int,
    "gen": int,
}


def _missing(node: Any, keys: dict[str, type], where: str) -> str:
    if not isinstance(node, dict):
        return f"{where} is not a table"
    for key, kind in keys.items():
        value = node.get(key)
        ok = isinstance(value, (int, float)) if kind is float else isinstance(value, kind)
        if not ok or isinstance(value, bool):
            return f"{where}.{key} is missing or not a {kind.__name__}"
    return ""


def _structure_problem(state: Any) -> str:
    """What is wrong with a saved search state's structure ('' if nothing)."""
    if not isinstance(state, dict) or state.get("phase") not in ("ga", "refine"):
        return "no search state"
    if state["phase"] == "ga":
        problem = _missing(state.get("ga"), _GA_KEYS, "ga")
        if not problem and not state["ga"]["population"]:
            problem = "ga.population is empty"
        return problem
    return (
        _missing(state.get("ga"), _GA_RESULT_KEYS, "ga")
        or _missing(state.get("refine"), _REFINE_KEYS, "refine")
        or ("" if isinstance(state.get("logbook"), list) else "logbook is missing")
        or ("" if isinstance(state.get("elapsed_s"), (int, float)) else "elapsed_s is missing")
    )
