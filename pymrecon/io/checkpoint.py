"""Checkpoints of a reconstruction: the whole search state after every generation, as
JSON written atomically.

Reading one checks that it belongs to this scenario and these search settings (and says
which setting or which gene differs), then that its content is a state the search can
resume: the types, vector lengths against the genes searched, gene values within their
bounds, evaluation records and ranks that are consistent (an impact that is not physical
has no objective and no residuals, a physical one its residuals by name), the counts that
must agree (generation and logbook rows, candidates counted in each row, evaluations and
cache, CMA-ES iterations) and the generators' and CMA-ES's states. Anything else is
refused in one line naming the file and the field.

The state's layout is the reconstruction's (see pymrecon.reconstruction): the GA's
``state_dict`` in the GA phase; in the refinement phase the GA's outcome, every logbook
row so far and the refinement's ``state_dict``.
"""

from __future__ import annotations

import base64
import dataclasses
import hashlib
import json
import math
import random
import threading
from pathlib import Path
from typing import Any, NoReturn

import numpy as np
from deap import cma

from pymrecon import __version__
from pymrecon.algorithms.cmaes import samples_per_iteration
from pymrecon.algorithms.logbook import COUNT_COLUMNS, LOGBOOK_COLUMNS, OBJECTIVE_COLUMNS
from pymrecon.errors import InputError
from pymrecon.inference.evaluation import (
    AT_REST,
    NOT_PHYSICAL,
    STILL_MOVING,
    TIME_LIMIT,
    Rank,
)
from pymrecon.inference.genes import GeneSpace
from pymrecon.inference.problem import ReconstructionProblem
from pymrecon.io.atomic import write_text_atomic
from pymrecon.model.scenario import Scenario
from pymrecon.model.settings import SearchSettings

FORMAT = "pymrecon-checkpoint"
#: 3: candidates carry evaluation records and ranks (objective, violation, time limit)
#: instead of penalised fitness values; 2 (a fingerprint table) and 1 (one hash) held
#: those, which cannot be turned into ranks exactly: they are refused, saying so.
#: 4: evaluation records carry the measurement uncertainty of each residual ("sigmas"),
#: and a run may be in its posterior phase; 3 held records without them: refused.
VERSION = 4
CHECKPOINT_NAME = "checkpoint.json"

_MISSING = object()
#: Larger values are no objective (mm) of a run, and would overflow the population's mean.
_FITNESS_MAX = 1e100
#: Keys of an evaluation record in the cache (pymrecon.inference.evaluation.to_json).
_EVALUATION_KEYS = (
    "objective",
    "violation",
    "reason",
    "time_limit",
    "residuals",
    "moved",
    "sigmas",
)


@dataclasses.dataclass(frozen=True)
class Fingerprint:
    """What a checkpoint belongs to: the scenario's content, the search settings, and the
    genes searched (name, low, high), which the saved vectors must fit; and the residual
    names of the scenario's evaluations (which follow from its content: not written)."""

    #: sha256 of the scenario's content; its [search] settings aside (compared as settings)
    scenario: str
    settings: dict[str, Any]
    genes: tuple[tuple[str, float, float], ...]
    residuals: tuple[str, ...] = ()

    def to_dict(self) -> dict[str, Any]:
        genes = [list(g) for g in self.genes]
        return {"scenario": self.scenario, "settings": self.settings, "genes": genes}


def fingerprint(scenario: Scenario, settings: Any) -> Fingerprint:
    """What a checkpoint belongs to: the scenario's content and the search settings."""
    content = dataclasses.replace(scenario, source=None)
    if content.search is not None:
        content = dataclasses.replace(
            content, search=dataclasses.replace(content.search, settings={})
        )
    genes = tuple(
        (g.name, float(g.low), float(g.high)) for g in GeneSpace.from_scenario(scenario).genes
    )
    residuals = ReconstructionProblem.from_scenario(scenario).residual_names
    return Fingerprint(_sha256(repr(content)), dataclasses.asdict(settings), genes, residuals)


#: Seconds between the checkpoints of a reconstruction run from the command line: at most
#: this much work is lost to a crash (a stop by signal still writes the state it stops at,
#: and a resume continues any checkpoint to the same result). Writing one after every
#: generation and CMA-ES iteration cost 34 to 75 % of a paper case's search, each with its
#: fsync (tools/bench_checkpoint.py).
CHECKPOINT_INTERVAL_S = 1.0


def checkpoint_text(fingerprint_: Fingerprint, state: dict[str, Any]) -> str:
    """The checkpoint file's text for ``state``."""
    data = {
        "format": FORMAT,
        "version": VERSION,
        "pymrecon_version": __version__,
        "fingerprint": fingerprint_.to_dict(),
        "state": state,
    }
    return json.dumps(data, separators=(",", ":"))


def write_checkpoint(path: str | Path, fingerprint_: Fingerprint, state: dict[str, Any]) -> None:
    write_text_atomic(path, checkpoint_text(fingerprint_, state))


class CheckpointWriter:
    """Writes a run's checkpoints from a thread of its own, so that the search does not
    wait for the disk: :meth:`write` turns the state into the file's text at once (the
    state is then the writer's, whatever the search changes next) and hands it over; the
    thread writes it atomically, with its fsync. A state handed over while the one before
    is still being written replaces any other that waits: the file always ends as the
    last state given, once :meth:`flush` returns or the ``with`` block ends (at the end
    of a run, and at a stop by signal, before the run says it stopped). What a resume
    guarantees is unchanged: any checkpoint on disk continues to the same result; a crash
    loses at most the state being written and the one waiting. An error writing (a full
    disk) is raised in the run's thread, by the next :meth:`write` or :meth:`flush`."""

    def __init__(self, path: str | Path, fingerprint_: Fingerprint) -> None:
        self.path, self.fingerprint = Path(path), fingerprint_
        self._lock = threading.Condition()
        self._waiting: str | None = None
        self._busy = False
        self._error: BaseException | None = None
        self._closed = False
        self.written = 0  #: checkpoints written to disk
        self._thread = threading.Thread(target=self._run, name="pymrecon-checkpoint", daemon=True)
        self._thread.start()

    def write(self, state: dict[str, Any]) -> None:
        text = checkpoint_text(self.fingerprint, state)
        with self._lock:
            self._raise()
            self._waiting = text
            self._lock.notify_all()

    def flush(self) -> None:
        """Wait until the last state given is on disk (raising any error writing it)."""
        with self._lock:
            while self._waiting is not None or self._busy:
                self._lock.wait()
            self._raise()

    def close(self) -> None:
        try:
            self.flush()
        finally:
            with self._lock:
                self._closed = True
                self._lock.notify_all()
            self._thread.join()

    def __enter__(self) -> CheckpointWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _raise(self) -> None:
        if self._error is not None:
            error, self._error = self._error, None
            raise error

    def _run(self) -> None:
        while True:
            with self._lock:
                while self._waiting is None and not self._closed:
                    self._lock.wait()
                if self._waiting is None:
                    return
                text, self._waiting, self._busy = self._waiting, None, True
            try:
                write_text_atomic(self.path, text)
                error = None
            except BaseException as exc:  # handed to the run's thread
                error = exc
            with self._lock:
                self._busy = False
                if error is not None:
                    self._error = error
                else:
                    self.written += 1
                self._lock.notify_all()


def read_checkpoint(path: str | Path, fingerprint_: Fingerprint) -> dict[str, Any]:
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
    except (ValueError, RecursionError):  # also integers of over 4300 digits, deep nesting
        raise InputError("--resume", "corrupt checkpoint (not valid JSON)", where) from None
    if not isinstance(data, dict) or data.get("format") != FORMAT:
        raise InputError("--resume", "not a pymrecon checkpoint", where)
    version = data.get("version")
    if type(version) is not int or version != VERSION:
        older = (
            ": it holds penalised fitness values, which this version does not resume; "
            "start in a new DIR"
            if type(version) is int and version in (1, 2)
            else ": its evaluations lack the measurement uncertainties this version weighs "
            "the evidence by; start in a new DIR"
            if version == 3
            else ""
        )
        raise InputError(
            "--resume",
            f"checkpoint format version {_show(version)} is not {VERSION} "
            f"(written by pymrecon {_show(data.get('pymrecon_version'))}){older}",
            where,
        )
    try:
        difference = _difference(data.get("fingerprint"), fingerprint_)
        if not difference:
            _State(fingerprint_).check(data.get("state"))
    except _Corrupt as exc:
        raise InputError("--resume", f"corrupt checkpoint ({exc})", where) from None
    if difference:
        raise InputError(
            "--resume",
            f"the checkpoint was written for another scenario or other search settings "
            f"({difference}): resume with the same ones, or start in a new DIR",
            where,
        )
    return data["state"]


def _sha256(text: str) -> str:
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


def _show(value: Any) -> str:
    """A value from the file on one short line."""
    text = json.dumps(value, default=str) if not isinstance(value, float) else _g(value)
    return text if len(text) <= 40 else text[:37] + "..."


def _g(x: float) -> str:
    """A number as short as it can be written without changing it."""
    text = f"{x:g}"
    return text if float(text) == x or not math.isfinite(x) else repr(float(x))


def _difference(stored: Any, now: Fingerprint) -> str:
    """How the checkpoint's scenario or settings differ from these ('' if they do not)."""
    stored = _dict(stored, "fingerprint")
    settings = _dict(stored.get("settings", _MISSING), "fingerprint.settings")
    changed = [
        f"search setting {name} is {_show(settings[name]) if name in settings else 'not given'}"
        f" in the checkpoint, {_show(value)} now"
        for name, value in now.settings.items()
        if settings.get(name, _MISSING) != value
    ] + [
        f"search setting {_show(name)} is in the checkpoint but is no setting now"
        for name in settings
        if name not in now.settings
    ]
    if changed:
        return "; ".join(changed)
    genes = [list(g) for g in now.genes]
    if stored.get("scenario") == now.scenario and stored.get("genes") == genes:
        return ""
    return f"the scenario differs: {_gene_change(stored.get('genes'), now.genes)}"


def _gene_change(stored: Any, genes: tuple[tuple[str, float, float], ...]) -> str:
    try:
        then = [(str(name), float(low), float(high)) for name, low, high in stored]
    except (TypeError, ValueError, OverflowError):
        return "its content is not the same"
    names_then, names_now = [g[0] for g in then], [g[0] for g in genes]
    if names_then != names_now:
        added = [_show(n) for n in names_now if n not in names_then]
        gone = [_show(n) for n in names_then if n not in names_now]
        parts = [f"it now searches {', '.join(added)}"] if added else []
        parts += [f"it no longer searches {', '.join(gone)}"] if gone else []
        return ", ".join(parts) or "it searches its genes in another order"
    for (name, low, high), (_, low_now, high_now) in zip(then, genes, strict=True):
        if (low, high) != (low_now, high_now):
            return (
                f"the bounds of {name} are [{_g(low)}, {_g(high)}] in the checkpoint, "
                f"[{_g(low_now)}, {_g(high_now)}] now"
            )
    return "its content is not the same"


class _Corrupt(Exception):
    """What is wrong with the saved state, starting with where (as ``ga.population[3]``)."""


def _fail(where: str, problem: str) -> NoReturn:
    raise _Corrupt(f"{where} {problem}")


def _dict(value: Any, where: str) -> dict[str, Any]:
    if not isinstance(value, dict):
        _fail(where, "is missing or not a dict")
    return value


def _list(value: Any, where: str, length: int | None = None) -> list[Any]:
    if not isinstance(value, list):
        _fail(where, "is missing or not a list")
    if length is not None and len(value) != length:
        _fail(where, f"has {len(value)} entries, not {length}")
    return value


def _limits(low: float, high: float) -> str:
    if high == math.inf:
        return f"must be >= {_g(low)}"
    return f"must be between {_g(low)} and {_g(high)}"


def _int(value: Any, where: str, low: int = 0, high: float = math.inf) -> int:
    if type(value) is not int:
        _fail(where, "is missing or not an integer")
    if not low <= value <= high:
        _fail(where, f"is {_show(value)}, {_limits(low, high)}")
    return value


def _number(value: Any, where: str, low: float = -math.inf, high: float = math.inf) -> float:
    if type(value) not in (int, float):
        _fail(where, "is missing or not a number")
    try:
        x = float(value)
    except OverflowError:
        x = math.inf
    if not math.isfinite(x):
        _fail(where, f"is {_show(value)}, not a finite number")
    if not low <= x <= high:
        _fail(where, f"is {_g(x)}, {_limits(low, high)}")
    return x


def _array(value: Any, where: str, shape: tuple[int, ...]) -> np.ndarray:
    """A finite numeric array of ``shape`` (nested lists)."""
    rows = _list(value, where, shape[0])
    if len(shape) == 1:
        return np.array([_number(v, f"{where}[{i}]") for i, v in enumerate(rows)], dtype=float)
    return np.array([_array(r, f"{where}[{i}]", shape[1:]) for i, r in enumerate(rows)])


def _get(table: dict[str, Any], key: str, where: str, check: Any, *args: Any) -> Any:
    return check(table.get(key, _MISSING), f"{where}.{key}" if where else key, *args)


def _mt_words(words: Any, where: str, length: int) -> list[int]:
    """A Mersenne Twister's state words (unsigned 32-bit)."""
    words = _list(words, where, length)
    for i, word in enumerate(words):
        _int(word, f"{where}[{i}]", 0, 2**32 - 1)
    return words


class _State:
    """Checks a saved search state against the genes and settings it is resumed with."""

    def __init__(self, key: Fingerprint) -> None:
        self.names = [g[0] for g in key.genes]
        self.low = [g[1] for g in key.genes]
        self.high = [g[2] for g in key.genes]
        self.n = len(key.genes)
        self.settings = key.settings
        self.residuals = list(key.residuals)
        # CMA-ES samples per iteration, as the refinement chooses them
        self.lam = samples_per_iteration(key.settings["refine_population"], self.n)

    def check(self, value: Any) -> None:
        state = _dict(value, "state")
        phase = state.get("phase")
        if phase == "ga":
            self.ga(_dict(state.get("ga"), "ga"))
        elif phase == "refine":
            self.refine(state)
        elif phase == "posterior":
            self.posterior(state)
        else:
            _fail("phase", f'is {_show(phase)}, not "ga", "refine" or "posterior"')

    # -- rows of gene vectors and their ranks ------------------------------------------

    def genes(self, values: list[Any], where: str, first: int = 0) -> list[float]:
        out = []
        for i, value in enumerate(values):
            at = f"{where}[{first + i}]"
            x = _number(value, at)
            low, high = self.low[i], self.high[i]
            slack = 1e-9 * (high - low)
            if not low - slack <= x <= high + slack:
                _fail(
                    at,
                    f"is {_g(x)}, outside [{_g(low)}, {_g(high)}], the bounds of {self.names[i]}",
                )
            out.append(x)
        return out

    def fitness(self, value: Any, where: str) -> float:
        return _number(value, where, 0.0, _FITNESS_MAX)

    def rank(self, values: list[Any], at: list[str]) -> Rank:
        """[objective or None, violation, time limit reached], found at ``at``: the
        objective of a physical candidate, none of one that is not (violation > 0)."""
        objective, violation, time_limit = values
        fitness = None if objective is None else self.fitness(objective, at[0])
        violation = _number(violation, at[1], 0.0)
        if type(time_limit) is not bool:
            _fail(at[2], "is missing or not true or false")
        if violation > 0:
            if fitness is not None:
                _fail(at[0], "is given, but the impact is not physical (violation > 0)")
            if time_limit:
                _fail(at[2], "is true, but the impact is not physical (violation > 0)")
            return (NOT_PHYSICAL, violation, math.inf)
        if fitness is None:
            _fail(at[0], "is missing, but the impact is physical (violation 0)")
        return (STILL_MOVING if time_limit else AT_REST, 0.0, fitness)

    def row_rank(self, values: list[Any], where: str, first: int) -> Rank:
        """The rank of a row (see :meth:`rank`) from its entry ``first`` on."""
        what = ("the fitness", "the violation", "time limit reached")
        return self.rank(values, [f"{where}[{first + i}] ({w})" for i, w in enumerate(what)])

    def rows(self, value: Any, where: str, least: int, most: int) -> list[Rank]:
        """Rows of genes then rank (population, hall of fame); their ranks."""
        rows = _list(value, where)
        if not least <= len(rows) <= most:
            _fail(where, f"has {len(rows)} rows, {_limits(least, most)}")
        out = []
        for i, row in enumerate(rows):
            at = f"{where}[{i}]"
            row = _list(row, at)
            if len(row) != self.n + 3:
                _fail(at, f"has {max(len(row) - 3, 0)} genes, the scenario searches {self.n}")
            self.genes(row[: self.n], at)
            out.append(self.row_rank(row[self.n :], at, self.n))
        return out

    def hall_of_fame(self, table: dict[str, Any], where: str) -> list[Rank]:
        at = f"{where}.hall_of_fame"
        best = self.rows(table.get("hall_of_fame"), at, 1, self.settings["hall_of_fame_size"])
        for i in range(1, len(best)):
            if best[i] < best[i - 1]:
                _fail(f"{at}[{i}]", "is fitter than the row before it (the best come first)")
        return best

    # -- logbook -----------------------------------------------------------------------

    def logbook(self, rows: list[Any], where: str, phase: str, first: int, first_gen: int) -> None:
        most = self.settings["population"] if phase == "ga" else self.lam
        for i in range(first, len(rows)):
            at = f"{where}[{i}]"
            row = _dict(rows[i], at)
            for column in LOGBOOK_COLUMNS:
                if column not in row:
                    _fail(f"{at}.{column}", "is missing")
            for column in row:
                if column not in LOGBOOK_COLUMNS:
                    _fail(at, f"has a column {_show(column)}, which a logbook has not")
            gen = first_gen + i - first
            if _int(row["gen"], f"{at}.gen") != gen:
                _fail(f"{at}.gen", f"is {row['gen']}, not {gen} (the rows count generations)")
            nevals = _int(row["nevals"], f"{at}.nevals", 0, most)
            if phase == "refine" and nevals != self.lam:
                _fail(f"{at}.nevals", f"is {nevals}, not the {self.lam} samples of an iteration")
            counts = [_int(row[c], f"{at}.{c}", 0, most) for c in COUNT_COLUMNS]
            if sum(counts) != most:
                _fail(
                    at,
                    f"counts {sum(counts)} candidates ({', '.join(COUNT_COLUMNS)}), not {most}",
                )
            for column in OBJECTIVE_COLUMNS:
                value = row[column]
                if value is not None:
                    self.fitness(value, f"{at}.{column}")
                elif counts[0] and (column != "best" or phase == "ga"):
                    _fail(f"{at}.{column}", "is missing, but candidates came to rest")
                if value is not None and not counts[0] and (column != "best" or phase == "ga"):
                    _fail(f"{at}.{column}", "is given, but no candidate came to rest")
            _number(row["elapsed_s"], f"{at}.elapsed_s", 0.0)
            if row["phase"] != phase:
                _fail(f"{at}.phase", f"is {_show(row['phase'])}, not {_show(phase)}")

    def ga_logbook(self, table: dict[str, Any], where: str, gen_key: str) -> list[Any]:
        """The GA's rows (generation 0 is the initial population's), their count agreeing
        with the generation ``gen_key``, and the evaluations with their sum."""
        rows = _list(table.get("logbook", _MISSING), f"{where}.logbook")
        if not rows:
            _fail(f"{where}.logbook", "is empty")
        self.logbook(rows, f"{where}.logbook", "ga", 0, 0)
        gen = _get(table, gen_key, where, _int)
        if gen != len(rows) - 1:
            _fail(
                f"{where}.{gen_key}",
                f"is {gen}, but {where}.logbook has {len(rows)} rows "
                f"(generations 0 to {len(rows) - 1})",
            )
        if gen > self.settings["generations"]:
            _fail(f"{where}.{gen_key}", f"is {gen}, beyond the generations of the settings")
        evaluations = _get(table, "evaluations", where, _int)
        if evaluations != sum(row["nevals"] for row in rows):
            _fail(
                f"{where}.evaluations",
                f"is {evaluations}, but {where}.logbook counts "
                f"{sum(row['nevals'] for row in rows)}",
            )
        if "feasibility_checks" in table:
            _get(table, "feasibility_checks", where, _int)
        _get(table, "elapsed_s", where, _number, 0.0)
        return rows

    # -- the GA's state ----------------------------------------------------------------

    def ga(self, ga: dict[str, Any]) -> None:
        size = self.settings["population"]
        population = self.rows(ga.get("population"), "ga.population", size, size)
        self.hall_of_fame(ga, "ga")
        rows = self.ga_logbook(ga, "ga", "gen")
        at_rest = [r[2] for r in population if r[0] == AT_REST]
        best = min(at_rest) if at_rest else None
        if rows[-1]["best"] != best:
            _fail(
                f"ga.logbook[{len(rows) - 1}].best",
                f"is {_show(rows[-1]['best'])}, but the best of ga.population that came to "
                f"rest is {_show(best)}",
            )
        self.rng(ga.get("rng"), "ga.rng")
        names = _list(ga.get("residual_names", _MISSING), "ga.residual_names")
        if names not in ([], self.residuals):
            _fail("ga.residual_names", f"are not this scenario's ({', '.join(self.residuals)})")
        self.cache(_list(ga.get("cache", _MISSING), "ga.cache"), ga["evaluations"], bool(names))

    def rng(self, value: Any, where: str) -> None:
        version, words, gauss = _list(value, where, 3)
        if version != 3 or type(version) is not int:
            _fail(f"{where}[0]", f"is {_show(version)}, not 3 (the version of the state)")
        _mt_words(words, f"{where}[1]", 625)
        if gauss is not None:
            _number(gauss, f"{where}[2]")
        try:
            random.Random().setstate((version, tuple(words), gauss))
        except (TypeError, ValueError, OverflowError) as exc:
            _fail(where, f"is not a state of Python's generator ({exc})")

    def cache(self, rows: list[Any], evaluations: int, named: bool) -> None:
        n, seen = self.n, set()
        for i, row in enumerate(rows):
            at = f"ga.cache[{i}]"
            row = _list(row, at)
            if len(row) != n + 1:
                _fail(at, f"has {len(row)} values, not {n} genes and their evaluation ({n + 1})")
            key = tuple(self.genes(row[:n], at))
            if self.evaluation(_dict(row[n], f"{at}[{n}]"), f"{at}[{n}]") and not named:
                _fail("ga.residual_names", "are missing, but ga.cache holds physical candidates")
            if key in seen:
                _fail(at, "repeats the genes of an earlier row")
            seen.add(key)
        if len(rows) != evaluations:
            _fail("ga.cache", f"has {len(rows)} rows, but ga.evaluations is {evaluations}")

    def evaluation(self, record: dict[str, Any], where: str) -> bool:
        """An evaluation record (Evaluation.to_json); whether its impact is physical."""
        for key in _EVALUATION_KEYS:
            if key not in record:
                _fail(f"{where}.{key}", "is missing")
        for key in record:
            if key not in _EVALUATION_KEYS:
                _fail(where, f"has {_show(key)}, which an evaluation has not")
        keys = ("objective", "violation", "time_limit")
        rank = self.rank([record[k] for k in keys], [f"{where}.{k}" for k in keys])
        reason = record["reason"]
        if not isinstance(reason, str):
            _fail(f"{where}.reason", "is missing or not a string")
        residuals = _list(record["residuals"], f"{where}.residuals")
        sigmas = _list(record["sigmas"], f"{where}.sigmas")
        moved = record["moved"]
        if rank[0] == NOT_PHYSICAL:
            if not reason or reason == TIME_LIMIT or residuals or sigmas or moved is not None:
                _fail(
                    where,
                    "is not physical, but has no reason, or residuals, sigmas or moved genes",
                )
            return False
        if reason != (TIME_LIMIT if rank[0] == STILL_MOVING else ""):
            _fail(f"{where}.reason", f"is {_show(reason)}, not that of a physical candidate")
        _array(residuals, f"{where}.residuals", (len(self.residuals),))
        if np.any(_array(sigmas, f"{where}.sigmas", (len(self.residuals),)) <= 0):
            _fail(f"{where}.sigmas", "must all be > 0")
        if moved is not None:
            self.genes(_list(moved, f"{where}.moved", self.n), f"{where}.moved")
        return True

    # -- the posterior's state ---------------------------------------------------------

    def posterior(self, state: dict[str, Any]) -> None:
        s = self.settings
        if not s.get("posterior", False):
            _fail("phase", 'is "posterior", but the settings switch the posterior off')
        ga = _dict(state.get("ga"), "ga")
        self.hall_of_fame(ga, "ga")
        self.ga_logbook(ga, "ga", "generations")
        found = _dict(state.get("search"), "search")
        for key in _SEARCH_KEYS:
            if key not in found:
                _fail(f"search.{key}", "is missing")
        for key in found:
            if key not in _SEARCH_KEYS:
                _fail("search", f"has {_show(key)}, which a finished search has not")
        rows = _list(found["logbook"], "search.logbook")
        for i, row in enumerate(rows):
            _dict(row, f"search.logbook[{i}]")
        vectors = _list(found["vectors"], "search.vectors")
        if not vectors:
            _fail("search.vectors", "is empty: the search found no candidate")
        for i, v in enumerate(vectors):
            self.genes(_list(v, f"search.vectors[{i}]", self.n), f"search.vectors[{i}]")
        _int(found["evaluations"], "search.evaluations", 1)
        reason = found["stop_reason"]
        if not isinstance(reason, str) or "interrupted" in reason:
            _fail("search.stop_reason", f"is {_show(reason)}, not that of a finished search")
        _check_posterior(
            _dict(state.get("posterior"), "posterior"),
            SearchSettings(**s).walkers_for(self.n),
            self.n,
            SearchSettings(**s).ensembles_for(self.n),
            s["posterior_modes"],
            s["posterior_evaluations"],
        )

    # -- the refinement's state --------------------------------------------------------

    def refine(self, state: dict[str, Any]) -> None:
        s = self.settings
        if s["refine_evaluations"] == 0:
            _fail("phase", 'is "refine", but the settings switch the refinement off')
        ga = _dict(state.get("ga"), "ga")
        start = self.hall_of_fame(ga, "ga")[0]
        ga_rows = self.ga_logbook(ga, "ga", "generations")
        reason = ga.get("stop_reason", _MISSING)
        if reason not in ("generation limit", "threshold"):
            _fail("ga.stop_reason", f"is {_show(reason)}, not a reason to go on to refine")
        if start[0] == AT_REST and start[2] < s["refine_target_mm"]:
            _fail("ga.hall_of_fame[0]", "is below the refinement target: it was not refined")
        rows = _list(state.get("logbook", _MISSING), "logbook")
        if rows[: len(ga_rows)] != ga_rows:
            _fail("logbook", "does not start with the GA's rows (ga.logbook)")
        first_gen = ga["generations"] + 1
        self.logbook(rows, "logbook", "refine", len(ga_rows), first_gen)
        iterations = len(rows) - len(ga_rows)

        refine = _dict(state.get("refine"), "refine")
        for key in refine:
            if key not in _REFINE_KEYS:
                _fail("refine", f"has {_show(key)}, which a refinement's state has not")
        gen = _get(refine, "gen", "refine", _int)
        if gen != first_gen + iterations:
            _fail(
                "refine.gen",
                f"is {gen}, but the logbook has {iterations} refinement rows "
                f"from generation {first_gen} (next: {first_gen + iterations})",
            )
        evaluations = _get(refine, "evaluations", "refine", _int, 0, s["refine_evaluations"])
        if evaluations != iterations * self.lam:
            _fail(
                "refine.evaluations",
                f"is {evaluations}, but the logbook counts {iterations * self.lam}",
            )
        best = self.row_rank(
            _list(refine.get("best", _MISSING), "refine.best", 3), "refine.best", 0
        )
        shown = best[2] if best[0] == AT_REST else None
        if best > start or (iterations and shown != rows[-1]["best"]):
            _fail("refine.best", f"is {_show(shown)}, not the best of the logbook")
        self.genes(
            _list(refine.get("best_vector", _MISSING), "refine.best_vector", self.n),
            "refine.best_vector",
        )
        _get(refine, "elapsed_s", "refine", _number, 0.0)
        self.strategy(_dict(refine.get("strategy", _MISSING), "refine.strategy"), iterations)
        self.np_random(refine.get("np_random", _MISSING), "refine.np_random")

    def strategy(self, saved: dict[str, Any], iterations: int) -> None:
        """The CMA-ES state the refinement restores: its attributes, the constants of its
        size, and the arrays (see _cma_arrays)."""
        where, n, lam = "refine.strategy", self.n, self.lam
        fresh = vars(cma.Strategy(centroid=[0.5] * n, sigma=1.0, lambda_=lam))
        for name in saved:
            if name not in fresh:
                _fail(where, f"has {_show(name)}, which is no part of a CMA-ES state")
        for name in fresh:
            if name not in saved:
                _fail(f"{where}.{name}", "is missing")
        for name in _CMA_CONSTANTS:
            expected, value = fresh[name], saved[name]
            if isinstance(expected, int):
                same = type(value) is int and value == expected
            elif np.shape(expected) == ():
                same = math.isclose(_number(value, f"{where}.{name}"), expected, rel_tol=1e-12)
            else:
                values = _array(value, f"{where}.{name}", np.shape(expected))
                same = np.allclose(values, expected, rtol=1e-12, atol=0)
            if not same:
                _fail(
                    f"{where}.{name}",
                    f"is {_show(value)}, not the value of CMA-ES with {n} genes and {lam} samples",
                )
        params = _dict(saved["params"], f"{where}.params")
        if set(params) - {"lambda_", "cmatrix"} or params.get("lambda_") != lam:
            _fail(f"{where}.params", f"is not {{lambda_: {lam}}}, perhaps with a cmatrix")
        if "cmatrix" in params:
            _array(params["cmatrix"], f"{where}.params.cmatrix", (n, n))
        with np.errstate(all="ignore"):  # an overflow is refused below, not warned about
            _cma_arrays(saved, where, n, fresh["chiN"])
        _number(saved["cond"], f"{where}.cond")
        if _int(saved["update_count"], f"{where}.update_count") != iterations:
            _fail(
                f"{where}.update_count",
                f"is {saved['update_count']}, but the logbook has {iterations} refinement rows",
            )

    def np_random(self, value: Any, where: str) -> None:
        kind, words, pos, has_gauss, cached = _list(value, where, 5)
        if kind != "MT19937":
            _fail(f"{where}[0]", f'is {_show(kind)}, not "MT19937"')
        words = _mt_words(words, f"{where}[1]", 624)
        _int(pos, f"{where}[2]", 0, 624)
        _int(has_gauss, f"{where}[3]", 0, 1)
        _number(cached, f"{where}[4]")
        try:
            np.random.RandomState().set_state(
                (kind, np.array(words, dtype=np.uint32), pos, has_gauss, cached)
            )
        except (TypeError, ValueError, OverflowError) as exc:
            _fail(where, f"is not a state of numpy's generator ({exc})")


#: What a refinement's state holds (CMAESRefinement.state_dict; its logbook rows are the
#: state's "logbook").
_POSTERIOR_KEYS = (
    "coords",
    "log_prob",
    "chain",
    "log_probs",
    "accepted",
    "evaluations",
    "members",
    "trace",
    "stop_reason",
    "converged",
    "elapsed_s",
)
_MEMBER_KEYS = ("random", "evaluations", "start_round")
_SEARCH_KEYS = ("logbook", "vectors", "evaluations", "stop_reason")


def _packed(value: Any, where: str, per: int) -> np.ndarray:
    """An array written by the sampler's state_dict (base64 of little-endian float64),
    of a length that is a whole multiple of ``per``."""
    if not isinstance(value, str):
        _fail(where, "is missing or not a string")
    try:
        raw = base64.b64decode(value.encode("ascii"), validate=True)
    except (ValueError, UnicodeEncodeError):
        _fail(where, "is not base64")
    if len(raw) % (8 * per):
        _fail(where, f"holds {len(raw) // 8} numbers, not a multiple of {per}")
    return np.frombuffer(raw, dtype="<f8")


def _check_posterior(
    state: dict[str, Any], walkers: int, genes: int, ensembles_a_basin: int, most_basins: int,
    budget: int,
) -> None:  # fmt: skip
    """The posterior sampler's state between two rounds
    (pymrecon.algorithms.sampler.Ensembles)."""
    for key in state:
        if key not in _POSTERIOR_KEYS:
            _fail("posterior", f"has {_show(key)}, which the sampler's state has not")
    for key in _POSTERIOR_KEYS:
        if key not in state:
            _fail(f"posterior.{key}", "is missing")
    coords = _packed(state["coords"], "posterior.coords", walkers * genes)
    ensembles = len(coords) // (walkers * genes)
    basins = ensembles // ensembles_a_basin
    if ensembles % ensembles_a_basin or not 1 <= basins <= most_basins:
        _fail(
            "posterior.coords",
            f"holds {ensembles} ensembles, not {ensembles_a_basin} for each of 1 to "
            f"{most_basins} basins",
        )
    if not np.all(np.isfinite(coords)):
        _fail("posterior.coords", "holds a number that is not finite")
    log_prob = _packed(state["log_prob"], "posterior.log_prob", ensembles * walkers)
    if len(log_prob) != ensembles * walkers or np.any(np.isposinf(log_prob)):
        _fail("posterior.log_prob", f"must hold {ensembles * walkers} values below +inf")
    chain = _packed(state["chain"], "posterior.chain", ensembles * walkers * genes)
    steps = len(chain) // (ensembles * walkers * genes)
    if not np.all(np.isfinite(chain)):
        _fail("posterior.chain", "holds a number that is not finite")
    log_probs = _packed(state["log_probs"], "posterior.log_probs", ensembles * walkers)
    if len(log_probs) != steps * ensembles * walkers:
        _fail("posterior.log_probs", f"does not hold one value per walker of {steps} steps")
    accepted = _array(state["accepted"], "posterior.accepted", (ensembles, walkers))
    if np.any(accepted < 0) or np.any(accepted > steps) or np.any(accepted % 1):
        _fail("posterior.accepted", f"must be whole numbers within [0, {steps}]")
    # the starting rounds may pass the budget before the first step (ensembles x walkers
    # each, START_ROUNDS + 2 at most), and the last step by one step
    most = budget + 12 * ensembles * walkers
    evaluations = _int(state["evaluations"], "posterior.evaluations", 0, most)
    members = _list(state["members"], "posterior.members", ensembles)
    total = 0
    for i, member in enumerate(members):
        where = f"posterior.members[{i}]"
        member = _dict(member, where)
        for key in member:
            if key not in _MEMBER_KEYS:
                _fail(where, f"has {_show(key)}, which an ensemble's state has not")
        total += _int(member.get("evaluations", _MISSING), f"{where}.evaluations", 0, most)
        _int(member.get("start_round", _MISSING), f"{where}.start_round", 0, 100)
        random = member.get("random", _MISSING)
        kind, words, pos, has_gauss, gauss = _list(random, f"{where}.random", 5)
        if kind != "MT19937":
            _fail(f"{where}.random[0]", f"is {_show(kind)}, not MT19937")
        _mt_words(words, f"{where}.random[1]", 624)
        _int(pos, f"{where}.random[2]", 0, 624)
        _int(has_gauss, f"{where}.random[3]", 0, 1)
        _number(gauss, f"{where}.random[4]")
    if total != evaluations:
        _fail("posterior.evaluations", f"is {evaluations}, but its ensembles count {total}")
    for i, row in enumerate(_list(state["trace"], "posterior.trace")):
        _dict(row, f"posterior.trace[{i}]")
    if state["stop_reason"] not in ("", "converged", "evaluation budget"):
        _fail("posterior.stop_reason", f"is {_show(state['stop_reason'])}")
    if type(state["converged"]) is not bool:
        _fail("posterior.converged", "is missing or not true/false")
    _number(state["elapsed_s"], "posterior.elapsed_s", 0.0)


_REFINE_KEYS = ("strategy", "np_random", "best_vector", "best", "evaluations", "gen", "elapsed_s")


#: CMA-ES's constants, which follow from the number of genes and samples.
_CMA_CONSTANTS = (
    "dim",
    "lambda_",
    "mu",
    "weights",
    "mueff",
    "chiN",
    "cc",
    "cs",
    "ccov1",
    "ccovmu",
    "damps",
)


def _cma_arrays(saved: dict[str, Any], where: str, n: int, chi_n: float) -> None:
    """CMA-ES's arrays of the right shapes, the centroid inside the scaled bounds, C
    consistent with its eigen decomposition (B, diagD, BD), and no step size or evolution
    path from which the next iterations would overflow (a run keeps them far below)."""
    centroid = _array(saved["centroid"], f"{where}.centroid", (n,))
    if np.any(centroid < -1e-9) or np.any(centroid > 1 + 1e-9):
        _fail(f"{where}.centroid", "lies outside [0, 1], the bounds scaled")
    c = _array(saved["C"], f"{where}.C", (n, n))
    b = _array(saved["B"], f"{where}.B", (n, n))
    diag_d = _array(saved["diagD"], f"{where}.diagD", (n,))
    bd = _array(saved["BD"], f"{where}.BD", (n, n))
    scale = float(np.abs(c).max())
    if not 0 < scale < math.inf or not np.allclose(c, c.T, rtol=0, atol=1e-9 * scale):
        _fail(f"{where}.C", "is not a symmetric covariance matrix")
    if np.any(diag_d <= 0) or np.any(np.diff(diag_d) < 0):
        _fail(f"{where}.diagD", "is not ascending and > 0 (roots of the eigenvalues of C)")
    if not np.allclose(b.T @ b, np.eye(n), rtol=0, atol=1e-8):
        _fail(f"{where}.B", "is not orthonormal (the eigenvectors of C)")
    if not np.allclose(bd, b * diag_d, rtol=1e-9, atol=1e-12 * diag_d[-1]):
        _fail(f"{where}.BD", "is not B scaled by diagD")
    if not np.allclose(bd @ bd.T, c, rtol=0, atol=1e-8 * scale):
        _fail(f"{where}.C", "does not match its eigen decomposition (B, diagD)")
    sigma = _number(saved["sigma"], f"{where}.sigma", 0.0)
    if sigma == 0:
        _fail(f"{where}.sigma", "is 0, must be > 0")
    if sigma * diag_d[-1] > 1e3:
        spread = _g(sigma * diag_d[-1])
        _fail(f"{where}.sigma", f"is {_g(sigma)}: samples would spread {spread} bound widths")
    if np.linalg.norm(_array(saved["ps"], f"{where}.ps", (n,))) > 100 * chi_n:
        _fail(f"{where}.ps", "is longer than a CMA-ES path becomes (100 x chiN)")
    if sigma * np.linalg.norm(_array(saved["pc"], f"{where}.pc", (n,))) > 1e6:
        _fail(f"{where}.pc", "is longer than a CMA-ES path becomes (1e6 widths / sigma)")
