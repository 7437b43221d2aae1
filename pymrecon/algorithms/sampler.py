"""The posterior sampler: affine-invariant ensemble MCMC as an ask/tell object.

Each of several *ensembles* (one per basin the search found) is a set of walkers that
moves as emcee's ensemble sampler moves them (Foreman-Mackey et al. 2013): a step splits
the walkers into two halves and updates each from the other, with emcee's
differential-evolution move (``DEMove``: its autocorrelation times are half the stretch
move's on the paper cases; the snooker move's four sub-ensembles would halve the batches
the simulator runs at once, each at a fixed cost); emcee supplies the proposals, this
object the loop, so that every batch of proposals goes through the reconstruction's
runner (any number of workers, the same result) and the whole state can be checkpointed
between two batches. All ensembles advance in lockstep: one ``ask`` holds the proposals of
one sub-ensemble of each.

The target is a log-posterior computed by the caller (``log_posterior(vectors,
evaluations)``); a proposal outside the prior's support is rejected without being
simulated. Genes whose range goes all the way round (a heading searched over a full
turn) are not bounded: their values are wrapped into the range when evaluated.

It stops when the chain is long enough to trust (the kept part, the last three quarters, is
at least :data:`TAU_MULTIPLE` integrated autocorrelation times of every gene, and the
effective sample size of every ``watched`` gene reaches ``ess_target``), or at the
evaluation budget, not converged. Deterministic for a seed.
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


class EnsembleSampler:
    """Ensemble MCMC over a gene space (see the module's docstring).

    ``starts`` (E ensembles, W walkers, d genes): where the walkers start; ``basin`` (E, d):
    each ensemble's basin best, where a walker whose start has no posterior falls back to.
    ``watched``: the genes whose effective sample size must reach ``ess_target`` (the
    speeds). ``max_evaluations``: the budget of simulated candidates; ``check_every``:
    steps between convergence checks (and between rows of the sampler's trace).
    """

    phase = "posterior"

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
        self.max_evaluations = int(max_evaluations)
        self.ess_target = float(ess_target)
        self.watched = tuple(int(i) for i in watched)
        self.check_every = int(check_every)
        self.basin = np.array(basin, dtype=float)
        self.moves = [(cls(), weight) for cls, weight in MOVES]
        self.random = np.random.RandomState(seed)  # emcee's moves draw from a RandomState
        self.coords = starts
        self.log_prob = np.full(starts.shape[:2], np.nan)
        self.chain: list[NDArray[np.float64]] = []  #: one (E, W, d) array a step
        self.log_probs: list[NDArray[np.float64]] = []
        self.accepted = np.zeros(starts.shape[:2], dtype=np.int64)
        self.evaluations = 0
        self.start_round = 0
        self.trace: list[dict[str, Any]] = []  #: one row per convergence check
        self.stop_reason = ""
        self.converged = False
        self._elapsed0 = float(elapsed_s)
        self._clock = time.perf_counter()
        # the step under way: its move, the split of each ensemble, the next sub-ensemble
        self._step: dict[str, Any] | None = None
        self._pending: dict[str, Any] | None = None

    # -- the ask/tell loop ---------------------------------------------------------------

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
        if self.steps % self.check_every == 0 or self._budget_left() <= 0:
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
        for i in range(e):
            x = kept[:, i]  # (steps, W, d)
            for j in range(d):
                moved = np.ptp(x[..., j], axis=0) > 0  # a walker stuck all along: no series
                if np.count_nonzero(moved) < 2:
                    continue  # stuck or fixed: no estimate
                tau = float(integrated_time(x[:, moved, j : j + 1], tol=0, quiet=True)[0])
                # per walker of the ensemble: a walker that never moved adds no sample
                tau *= x.shape[1] / np.count_nonzero(moved)
                out[i, j] = tau if np.isfinite(tau) else np.inf
        return out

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

    # -- state -----------------------------------------------------------------------------

    def state_dict(self) -> dict[str, Any]:
        """The whole state, JSON-ready; arrays as base64 of little-endian float64."""
        if self._pending is not None:
            raise AskTellError("the sampler's state is saved after a tell() only")
        kind, keys, pos, has_gauss, gauss = self.random.get_state()
        step = self._step
        return {
            "coords": _pack(self.coords),
            "log_prob": _pack(self.log_prob),
            "chain": _pack(np.array(self.chain).reshape(-1)),
            "log_probs": _pack(np.array(self.log_probs).reshape(-1)),
            "accepted": self.accepted.tolist(),
            "evaluations": self.evaluations,
            "start_round": self.start_round,
            "trace": [dict(r) for r in self.trace],
            "stop_reason": self.stop_reason,
            "converged": self.converged,
            "random": [kind, [int(k) for k in keys], int(pos), int(has_gauss), float(gauss)],
            "step": None
            if step is None
            else {
                "move": step["move"],
                "nsplits": step["nsplits"],
                "inds": [i.tolist() for i in step["inds"]],
                "next": step["next"],
            },
            "elapsed_s": self.elapsed_s(),
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        e, w, d = self.shape
        self.coords = _unpack(state["coords"]).reshape(e, w, d)
        self.log_prob = _unpack(state["log_prob"]).reshape(e, w)
        chain = _unpack(state["chain"]).reshape(-1, e, w, d)
        self.chain = list(chain)
        self.log_probs = list(_unpack(state["log_probs"]).reshape(-1, e, w))
        self.accepted = np.array(state["accepted"], dtype=np.int64).reshape(e, w)
        self.evaluations = int(state["evaluations"])
        self.start_round = int(state["start_round"])
        self.trace = [dict(r) for r in state["trace"]]
        self.stop_reason = str(state["stop_reason"])
        self.converged = bool(state["converged"])
        kind, keys, pos, has_gauss, gauss = state["random"]
        self.random.set_state((kind, np.array(keys, dtype=np.uint32), pos, has_gauss, gauss))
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
        self._elapsed0 = float(state["elapsed_s"])
        self._clock = time.perf_counter()


def _pack(a: NDArray[np.float64]) -> str:
    return base64.b64encode(np.ascontiguousarray(a, dtype="<f8").tobytes()).decode("ascii")


def _unpack(text: str) -> NDArray[np.float64]:
    return np.frombuffer(base64.b64decode(text.encode("ascii")), dtype="<f8").copy()
