"""The posterior sampler: affine-invariant ensemble MCMC as an ask/tell object, and
independent ensembles advanced a round at a time (one task each, for workers).

Each *ensemble* is a set of walkers that moves as emcee's ensemble sampler moves them
(Foreman-Mackey et al. 2013): a step splits the walkers into two halves and updates each
from the other, with emcee's differential-evolution move (``DEMove``: its
autocorrelation times are half the stretch move's on the paper cases; the snooker move's
four sub-ensembles would halve the batches the simulator runs at once, each at a fixed
cost); emcee supplies the proposals, this module the loop.

- :class:`EnsembleSampler` advances E ensembles in lockstep, one random stream for all:
  one ``ask`` holds the proposals of one sub-ensemble of each, for the caller to
  evaluate (any runner), and the whole state can be checkpointed between two batches.
- :class:`Ensembles` holds E *independent* ensembles, each with a random stream of its
  own (from the seed and its index), and advances each a round of ``check_every`` steps
  at a time as one task (:meth:`Ensembles.tasks`; :func:`run_member` runs one, a
  one-ensemble EnsembleSampler evaluating its own batches), so that every ensemble's
  round can run on a worker of its own, with no exchange within a round. An ensemble's
  chain depends on its own stream alone: the same whatever runs it, and in whatever order.

The target is a log-posterior computed by the caller (``log_posterior(vectors,
evaluations)``); a proposal outside the prior's support is rejected without being
simulated. Genes whose range goes all the way round (a heading searched over a full
turn) are not bounded: their values are wrapped into the range when evaluated.

Both stop when the chain is long enough to trust (the kept part, the last three quarters,
is at least :data:`TAU_MULTIPLE` integrated autocorrelation times of every gene in every
ensemble, and the effective sample size of every ``watched`` gene over all ensembles
reaches ``ess_target``), or at the evaluation budget, not converged. Deterministic for a
seed.
"""

from __future__ import annotations

import base64
import time
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
from emcee.autocorr import integrated_time
from emcee.moves import DEMove
from numpy.typing import NDArray

from pymrecon.algorithms.algorithm import AskTellError
from pymrecon.inference.evaluation import Evaluation
from pymrecon.inference.posterior import Support

#: The kept chain must be this many autocorrelation times long before its estimate of tau
#: is trusted (emcee's estimator averages over the walkers; emcee advises 50 for a few
#: walkers, and the effective sample size asked of the speeds needs ~30 with 48 walkers).
TAU_MULTIPLE = 20.0
#: The first part of the chain that is discarded as burn-in.
BURN_FRACTION = 0.25
#: The moves and their weights (emcee's documentation, "Using different moves").
MOVES = ((DEMove, 1.0),)
#: Rounds of redrawing starting walkers whose log-posterior is -inf, each closer to the
#: basin's best (half the spread), before a walker starts at the best itself.
START_ROUNDS = 8

#: Proposals (simulated or not) per evaluation of the budget, at most.
PROPOSALS_PER_EVALUATION = 3

LogPosterior = Callable[[NDArray[np.float64], Sequence[Evaluation]], NDArray[np.float64]]


class _Chains:
    """What both samplers keep and check: the chain of every ensemble step by step, the
    acceptances, the evaluations spent, and the convergence checks (the module's
    docstring), from the arguments both take; a subclass makes its random streams
    (:meth:`_streams`)."""

    coords: NDArray[np.float64]  #: (E, W, d) where the walkers are
    log_prob: NDArray[np.float64]  #: (E, W) their log-posterior
    chain: list[NDArray[np.float64]]  #: one (E, W, d) array a step
    log_probs: list[NDArray[np.float64]]
    accepted: NDArray[np.int64]  #: (E, W) moves accepted
    evaluations: int
    trace: list[dict[str, Any]]  #: one row per convergence check
    stop_reason: str
    converged: bool
    max_evaluations: int
    ess_target: float
    watched: tuple[int, ...]
    check_every: int

    def __init__(
        self,
        starts: NDArray[np.float64],
        basin: NDArray[np.float64],
        support: Support,
        log_posterior: LogPosterior,
        *,
        seed: int,
        max_evaluations: int,
        ess_target: float,
        watched: Sequence[int],
        check_every: int = 50,
        elapsed_s: float = 0.0,
    ) -> None:
        starts = np.array(starts, dtype=float)
        if starts.ndim != 3 or starts.shape[1] < 4:
            raise ValueError("starts must be (ensembles, walkers >= 4, genes)")
        self.support = support
        self.log_posterior = log_posterior
        self.basin = np.array(basin, dtype=float)
        self.max_evaluations = int(max_evaluations)
        self.ess_target = float(ess_target)
        self.watched = tuple(int(i) for i in watched)
        self.check_every = int(check_every)
        self.coords = starts
        self.log_prob = np.full(starts.shape[:2], np.nan)
        self.chain = []
        self.log_probs = []
        self.accepted = np.zeros(starts.shape[:2], dtype=np.int64)
        self.evaluations = 0
        self.trace = []
        self.stop_reason = ""
        self.converged = False
        self._elapsed0 = float(elapsed_s)
        self._clock = time.perf_counter()
        self._streams(seed)

    def _streams(self, seed: int) -> None:
        """The random streams from ``seed`` (and what else a subclass keeps)."""
        raise NotImplementedError

    def _chain_state(self) -> dict[str, Any]:
        """The state both samplers save, JSON-ready; arrays as base64 of little-endian
        float64."""
        return {
            "coords": _pack(self.coords),
            "log_prob": _pack(self.log_prob),
            "chain": _pack(np.array(self.chain).reshape(-1)),
            "log_probs": _pack(np.array(self.log_probs).reshape(-1)),
            "accepted": self.accepted.tolist(),
            "evaluations": self.evaluations,
            "trace": [dict(r) for r in self.trace],
            "stop_reason": self.stop_reason,
            "converged": self.converged,
            "elapsed_s": self.elapsed_s(),
        }

    def _load_chain_state(self, state: dict[str, Any]) -> None:
        e, w, d = self.shape
        self.coords = _unpack(state["coords"]).reshape(e, w, d)
        self.log_prob = _unpack(state["log_prob"]).reshape(e, w)
        self.chain = list(_unpack(state["chain"]).reshape(-1, e, w, d))
        self.log_probs = list(_unpack(state["log_probs"]).reshape(-1, e, w))
        self.accepted = np.array(state["accepted"], dtype=np.int64).reshape(e, w)
        self.evaluations = int(state["evaluations"])
        self.trace = [dict(r) for r in state["trace"]]
        self.stop_reason = str(state["stop_reason"])
        self.converged = bool(state["converged"])
        self._elapsed0 = float(state["elapsed_s"])
        self._clock = time.perf_counter()

    @property
    def done(self) -> bool:
        return bool(self.stop_reason)

    @property
    def steps(self) -> int:
        return len(self.chain)

    @property
    def shape(self) -> tuple[int, int, int]:
        e, w, d = self.coords.shape
        return e, w, d

    def elapsed_s(self) -> float:
        return self._elapsed0 + time.perf_counter() - self._clock

    def _budget_left(self) -> int:
        """Evaluations left for one more step; proposals outside the support cost nothing
        to evaluate, but count a third each, so that a chain pressed against its bounds
        still ends (and its memory stays bounded)."""
        e, w, _ = self.shape
        spent = max(self.evaluations, self.steps * e * w // PROPOSALS_PER_EVALUATION)
        return self.max_evaluations - spent - e * w

    # -- convergence ---------------------------------------------------------------------

    def kept(self) -> NDArray[np.float64]:
        """The chain after burn-in: (steps, E, W, d)."""
        chain = np.array(self.chain)
        return chain[int(BURN_FRACTION * len(chain)) :]

    def autocorrelation(self) -> NDArray[np.float64]:
        """The integrated autocorrelation time (steps) of each gene, per ensemble (E, d),
        over the kept chain (emcee's estimator over the walkers that moved, scaled by the
        share of walkers that did, so that W x steps / tau counts only their samples; inf
        while the chain is too short to say)."""
        kept = self.kept()
        e, _, d = self.shape
        out = np.full((e, d), np.inf)
        if len(kept) < 20:
            return out
        for group in self._pools():
            x = kept[:, group].reshape(len(kept), -1, d)  # (steps, walkers of the pool, d)
            for j in range(d):
                moved = np.ptp(x[..., j], axis=0) > 0  # a walker stuck all along: no series
                if np.count_nonzero(moved) < 2:
                    continue  # stuck or fixed: no estimate
                tau = float(integrated_time(x[:, moved, j : j + 1], tol=0, quiet=True)[0])
                # per walker of the ensemble: a walker that never moved adds no sample
                tau *= x.shape[1] / np.count_nonzero(moved)
                out[group, j] = tau if np.isfinite(tau) else np.inf
        return out

    def _pools(self) -> list[list[int]]:
        """The ensembles whose walkers estimate one autocorrelation time together: each
        alone (ensembles in lockstep need not follow the same dynamics)."""
        return [[i] for i in range(self.shape[0])]

    def effective_samples(self, tau: NDArray[np.float64] | None = None) -> NDArray[np.float64]:
        """The effective sample size of each gene over all ensembles (d,)."""
        tau = self.autocorrelation() if tau is None else tau
        steps = len(self.kept())
        walkers = self.shape[1]
        return np.sum(walkers * steps / tau, axis=0)

    def acceptance(self) -> NDArray[np.float64]:
        """The fraction of accepted moves of each walker (E, W)."""
        return self.accepted / max(self.steps, 1)

    def _check(self) -> dict[str, Any]:
        tau = self.autocorrelation()
        ess = self.effective_samples(tau)
        steps = len(self.kept())
        long_enough = bool(np.all(steps >= TAU_MULTIPLE * tau))
        enough = bool(np.all(ess[list(self.watched)] >= self.ess_target))
        row = {
            "step": self.steps,
            "evaluations": self.evaluations,
            "acceptance": float(self.acceptance().mean()),
            "tau_max": float(np.max(tau)),
            "ess_min": float(np.min(ess[list(self.watched)])) if self.watched else None,
            "elapsed_s": self.elapsed_s(),
        }
        self.trace.append(row)
        if long_enough and enough:
            self.converged = True
            self.stop_reason = "converged"
        elif self._budget_left() <= 0:
            self.stop_reason = "evaluation budget"
        return row


class EnsembleSampler(_Chains):
    """Ensemble MCMC over a gene space (see the module's docstring).

    ``starts`` (E ensembles, W walkers, d genes): where the walkers start; ``basin`` (E, d):
    each ensemble's basin best, where a walker whose start has no posterior falls back to.
    ``watched``: the genes whose effective sample size must reach ``ess_target`` (the
    speeds). ``max_evaluations``: the budget of simulated candidates; ``check_every``:
    steps between convergence checks (and between rows of the sampler's trace); 0: none
    (the caller checks: an ensemble of :class:`Ensembles` on a worker).
    """

    phase = "posterior"

    def _streams(self, seed: int) -> None:
        self.moves = [(cls(), weight) for cls, weight in MOVES]
        self.random = np.random.RandomState(seed)  # emcee's moves draw from a RandomState
        self.start_round = 0
        # the step under way: its move, the split of each ensemble, the next sub-ensemble
        self._step: dict[str, Any] | None = None
        self._pending: dict[str, Any] | None = None

    # -- the ask/tell loop ---------------------------------------------------------------

    def ask(self) -> list[list[float]]:
        if self._pending is not None:
            raise AskTellError("ask() again before tell()")
        if self.done:
            raise AskTellError("ask() after the sampler stopped")
        if not np.all(np.isfinite(self.log_prob)):  # the start: walkers without a value
            where = ~np.isfinite(self.log_prob)
            proposal = self.coords[where]
            self._pending = {"kind": "start", "where": where}
        else:
            if self._step is None:
                self._step = self._new_step()
            step = self._step
            split = step["next"]
            proposal, factors, members = [], [], []
            for e in range(self.shape[0]):
                inds = step["inds"][e]
                sets = [self.coords[e][inds == j] for j in range(step["nsplits"])]
                s = sets[split]
                c = sets[:split] + sets[split + 1 :]
                move = self.moves[step["move"]][0]
                move.setup(self.coords[e])  # as emcee does before each proposal
                q, f = move.get_proposal(s, c, self.random)
                proposal.append(q)
                factors.append(f)
                members.append(np.flatnonzero(inds == split))
            proposal = np.concatenate(proposal)
            self._pending = {
                "kind": "move",
                "factors": np.concatenate(factors),
                "members": members,
            }
        wrapped = self.support.wrap(proposal)
        inside = self.support.inside(wrapped)
        self._pending |= {"proposal": proposal, "wrapped": wrapped, "inside": inside}
        return wrapped[inside].tolist()

    def tell(self, evaluations: Sequence[Evaluation]) -> dict[str, Any] | None:
        """Their evaluations, in the order asked; returns a trace row at a convergence
        check, else None."""
        pending = self._pending
        if pending is None:
            raise AskTellError("tell() without ask()")
        inside = pending["inside"]
        if len(evaluations) != int(inside.sum()):
            raise ValueError(f"{len(evaluations)} evaluations for {int(inside.sum())} asked")
        self._pending = None
        self.evaluations += len(evaluations)
        values = np.full(len(inside), -np.inf)
        if len(evaluations):
            values[inside] = self.log_posterior(pending["wrapped"][inside], evaluations)
        if pending["kind"] == "start":
            return self._tell_start(pending, values)
        return self._tell_move(pending, values)

    def _tell_start(self, pending: dict[str, Any], values: NDArray[np.float64]) -> None:
        where = pending["where"]
        self.log_prob[where] = values
        self.coords[where] = pending["proposal"]
        bad = ~np.isfinite(self.log_prob)
        if not np.any(bad):
            return None
        self.start_round += 1
        shrink = 0.5**self.start_round
        for e, w in zip(*np.nonzero(bad), strict=True):
            best = self.basin[e]
            if self.start_round >= START_ROUNDS:  # at the best, with a jitter to stay distinct
                jitter = 1e-6 * (self.support.high - self.support.low)
                self.coords[e, w] = best + jitter * self.random.standard_normal(len(best))
            else:
                self.coords[e, w] = best + shrink * (self.coords[e, w] - best)
            self.log_prob[e, w] = np.nan  # asked again
        if self.start_round > START_ROUNDS + 2:
            raise RuntimeError("no starting walker has a finite posterior near the basin's best")
        return None

    def _tell_move(self, pending: dict[str, Any], values: NDArray[np.float64]) -> Any:
        step = self._step
        assert step is not None
        factors = pending["factors"]
        at = 0
        for e, members in enumerate(pending["members"]):
            n = len(members)
            new = values[at : at + n]
            diff = factors[at : at + n] + new - self.log_prob[e, members]
            u = np.log(self.random.rand(n))
            ok = diff > u
            self.coords[e, members[ok]] = pending["proposal"][at : at + n][ok]
            self.log_prob[e, members[ok]] = new[ok]
            self.accepted[e, members[ok]] += 1
            at += n
        step["next"] += 1
        if step["next"] < step["nsplits"]:
            return None
        self._step = None
        self.chain.append(self.support.wrap(self.coords.copy()))
        self.log_probs.append(self.log_prob.copy())
        if self.check_every and (self.steps % self.check_every == 0 or self._budget_left() <= 0):
            return self._check()
        return None

    def _new_step(self) -> dict[str, Any]:
        weights = np.array([w for _, w in self.moves])
        move = int(self.random.choice(len(self.moves), p=weights / weights.sum()))
        nsplits = self.moves[move][0].nsplits
        walkers = self.shape[1]
        inds = []
        for _ in range(self.shape[0]):
            i = np.arange(walkers) % nsplits
            self.random.shuffle(i)
            inds.append(i)
        return {"move": move, "nsplits": nsplits, "inds": inds, "next": 0}

    # -- state -----------------------------------------------------------------------------

    def state_dict(self) -> dict[str, Any]:
        """The whole state, JSON-ready; arrays as base64 of little-endian float64."""
        if self._pending is not None:
            raise AskTellError("the sampler's state is saved after a tell() only")
        step = self._step
        return {
            **self._chain_state(),
            "start_round": self.start_round,
            "random": _random_state(self.random),
            "step": None
            if step is None
            else {
                "move": step["move"],
                "nsplits": step["nsplits"],
                "inds": [i.tolist() for i in step["inds"]],
                "next": step["next"],
            },
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self._load_chain_state(state)
        self.start_round = int(state["start_round"])
        _set_random(self.random, state["random"])
        step = state["step"]
        self._step = (
            None
            if step is None
            else {
                "move": int(step["move"]),
                "nsplits": int(step["nsplits"]),
                "inds": [np.array(i, dtype=np.int64) for i in step["inds"]],
                "next": int(step["next"]),
            }
        )


class Ensembles(_Chains):
    """E independent ensembles (the module's docstring), advanced a round at a time.

    ``starts`` (E, W, d), ``basin`` (E, d), ``support``, ``log_posterior``, ``watched``,
    ``max_evaluations``, ``ess_target`` and ``check_every`` as :class:`EnsembleSampler`'s;
    ensemble e draws from a RandomState seeded by (``seed``, e). A round:
    :meth:`tasks` (one for each ensemble, whole: its walkers, its random stream, the steps to
    take), :func:`run_member` of each, anywhere and in any order, then :meth:`absorb` of
    their results in the order of the tasks, which appends the steps to the chain and
    makes the convergence check. A round ends at the next multiple of ``check_every``
    steps, or at the first step that may spend the budget (a step spends at most E x W
    evaluations), so a run ends within its budget as a sampler checking every step does.
    The state is taken between rounds (:meth:`state_dict`)."""

    phase = "posterior"

    def _streams(self, seed: int) -> None:
        if self.check_every < 1:
            raise ValueError("check_every must be at least 1")
        self.members: list[dict[str, Any]] = []  #: each ensemble's stream and counts
        for i in range(self.shape[0]):
            stream = np.random.RandomState(np.random.SeedSequence([seed, i]).generate_state(4))
            self.members.append(
                {"random": _random_state(stream), "evaluations": 0, "start_round": 0}
            )

    def _pools(self) -> list[list[int]]:
        """The ensembles of one basin (the same basin best) estimate their autocorrelation
        time together: independent, they follow the same dynamics, and their pooled
        walkers give a steadier estimate than each ensemble's alone."""
        groups: dict[bytes, list[int]] = {}
        for i, best in enumerate(self.basin):
            groups.setdefault(np.ascontiguousarray(best).tobytes(), []).append(i)
        return list(groups.values())

    def tasks(self) -> list[dict[str, Any]]:
        """The round's work, one task an ensemble (for :func:`run_member`)."""
        if self.done:
            raise AskTellError("tasks() after the sampler stopped")
        e, w, _ = self.shape
        to_check = self.check_every - self.steps % self.check_every
        # no step before the last of these can leave the budget spent: a step spends at
        # most E x W (see _budget_left)
        steps = max(1, min(to_check, -(-self._budget_left() // (e * w))))
        return [
            {
                "coords": self.coords[i].copy(),
                "log_prob": self.log_prob[i].copy(),
                "accepted": self.accepted[i].copy(),
                "basin": self.basin[i].copy(),
                "steps": steps,
                "support": self.support,
                "log_posterior": self.log_posterior,
                **self.members[i],
            }
            for i in range(e)
        ]

    def absorb(self, results: Sequence[dict[str, Any]]) -> dict[str, Any] | None:
        """The results of :func:`run_member` for :meth:`tasks`, in their order; returns a
        trace row at a convergence check, else None."""
        e = self.shape[0]
        if len(results) != e:
            raise ValueError(f"{len(results)} results for {e} ensembles")
        steps = {len(r["chain"]) for r in results}
        if len(steps) != 1:
            raise ValueError("the ensembles' rounds took different numbers of steps")
        for i, r in enumerate(results):
            self.coords[i] = r["coords"]
            self.log_prob[i] = r["log_prob"]
            self.accepted[i] = r["accepted"]
            self.members[i] = {k: r[k] for k in ("random", "evaluations", "start_round")}
        self.evaluations = sum(m["evaluations"] for m in self.members)
        for t in range(steps.pop()):
            self.chain.append(np.stack([r["chain"][t] for r in results]))
            self.log_probs.append(np.stack([r["log_probs"][t] for r in results]))
        if self.steps % self.check_every == 0 or self._budget_left() <= 0:
            return self._check()
        return None

    def state_dict(self) -> dict[str, Any]:
        """The whole state, JSON-ready (between rounds); arrays as base64 of
        little-endian float64."""
        return {**self._chain_state(), "members": [dict(m) for m in self.members]}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self._load_chain_state(state)
        self.members = [
            {
                "random": list(m["random"]),
                "evaluations": int(m["evaluations"]),
                "start_round": int(m["start_round"]),
            }
            for m in state["members"]
        ]


def run_member(
    task: dict[str, Any], evaluate: Callable[[list[list[float]]], Sequence[Evaluation]]
) -> dict[str, Any]:
    """One ensemble's round (a task of :meth:`Ensembles.tasks`): its steps, each batch of
    proposals evaluated by ``evaluate`` (vectors -> evaluations; here one Pymunk space a
    batch). Returns its walkers, stream and counts after the round, and the round's
    chain: what :meth:`Ensembles.absorb` takes."""
    s = EnsembleSampler(
        task["coords"][None],
        task["basin"][None],
        task["support"],
        task["log_posterior"],
        seed=0,  # the stream is the task's
        max_evaluations=0,
        ess_target=np.inf,
        watched=(),
        check_every=0,
    )
    s.log_prob = np.array(task["log_prob"], dtype=float)[None]
    s.accepted = np.array(task["accepted"], dtype=np.int64)[None]
    s.evaluations = int(task["evaluations"])
    s.start_round = int(task["start_round"])
    _set_random(s.random, task["random"])
    while s.steps < task["steps"]:
        asked = s.ask()
        s.tell(evaluate(asked) if asked else [])
    return {
        "coords": s.coords[0],
        "log_prob": s.log_prob[0],
        "accepted": s.accepted[0],
        "random": _random_state(s.random),
        "evaluations": s.evaluations,
        "start_round": s.start_round,
        "chain": [row[0] for row in s.chain],
        "log_probs": [row[0] for row in s.log_probs],
    }


def _random_state(stream: np.random.RandomState) -> list[Any]:
    """A RandomState's state, JSON-ready."""
    kind, keys, pos, has_gauss, gauss = stream.get_state()
    return [kind, [int(k) for k in keys], int(pos), int(has_gauss), float(gauss)]


def _set_random(stream: np.random.RandomState, state: Sequence[Any]) -> None:
    kind, keys, pos, has_gauss, gauss = state
    stream.set_state((kind, np.array(keys, dtype=np.uint32), int(pos), int(has_gauss), gauss))


def _pack(a: NDArray[np.float64]) -> str:
    return base64.b64encode(np.ascontiguousarray(a, dtype="<f8").tobytes()).decode("ascii")


def _unpack(text: str) -> NDArray[np.float64]:
    return np.frombuffer(base64.b64decode(text.encode("ascii")), dtype="<f8").copy()
