"""Which combinations of genes the evidence determines, in words a reconstructionist reads.

The input is the sensitivity (Jacobian) of the normalised residuals to the genes at a fit:
``jacobian[i, j] = d(residual_i / sigma_i) / d(gene_j)``, in noise sigmas per unit of gene
``j`` in its physical unit (km/h, deg, m, ...). Each column is scaled by the width of the
gene's search range (high - low), so that the genes are comparable: a singular value ``s``
of the scaled matrix means that moving along its direction across the whole search range
changes the fit by ``s`` noise sigmas (to first order). The scaling makes the diagnosis
independent of the units the genes are written in.

A direction is *weak* when ``s`` is below the threshold (default 1: across the whole range
the fit changes by less than one noise sigma) or below a thousandth of the largest singular
value; with more genes than observations, the directions beyond the observations are weak
with ``s = 0``. Each weak direction is written as a trade: "+1 km/h of A's speed is traded
against +0.5 km/h of B's speed" -- moving the genes together so leaves the rest positions
(almost) where they were, so the bounds and the priors, not the evidence, decide where
along it the answer lies.

Within the null space (singular values that are zero to rounding, e.g. more genes than
observations) every basis is as good as any other; the one reported is the most readable:
each of its directions moves one "pivot" gene that the others leave alone.

Pure numpy; the Jacobian is computed elsewhere (finite differences of the forward model).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from pymrecon.model.quantities import BY_NAME

#: A direction whose singular value is below this fraction of the largest one is weak
#: whatever the threshold (numerically undetermined).
RELATIVE_THRESHOLD = 1e-3
#: A speed gene is the reference of a trade if its width-scaled component is at least this
#: fraction of the largest one.
SPEED_REFERENCE_FRACTION = 0.10
#: A gene takes part in a trade if its width-scaled component is at least this fraction of
#: the largest one.
LISTED_FRACTION = 0.05

#: How a quantity is named ("{owner}'s {words}" for a vehicle's) and its unit.
_WORDS: dict[str, tuple[str, str]] = {
    "speed_kmh": ("speed", "km/h"),
    "heading_deg": ("heading", "deg"),
    "part_m": ("collided part (along its outline)", "m"),
    "sideslip_deg": ("side-slip", "deg"),
    "yaw_rate_degps": ("yaw rate", "deg/s"),
    "stiffness_a_npm": ("crush stiffness A", "N/m"),
    "stiffness_b_npm2": ("crush stiffness B", "N/m^2"),
    "x_m": ("position x", "m"),
    "y_m": ("position y", "m"),
    "mass_kg": ("mass", "kg"),
    "mu": ("road friction mu", ""),
    "restitution": ("restitution", ""),
    "impulse_ratio": ("impulse ratio", ""),
}
#: Case quantities (bare gene names).
_CASE_WORDS: dict[str, str] = {
    "collision_x_m": "the collision place's x",
    "collision_y_m": "the collision place's y",
    "restitution": "the restitution",
    "impulse_ratio": "the impulse ratio",
    "mu": "the road friction mu",
}
#: Units guessed from a name's suffix when the quantity is not declared anywhere.
_SUFFIX_UNITS: tuple[tuple[str, str], ...] = (
    ("_kmh", "km/h"),
    ("_degps", "deg/s"),
    ("_deg", "deg"),
    ("_npm2", "N/m^2"),
    ("_npm", "N/m"),
    ("_kg", "kg"),
    ("_m", "m"),
)


def _split(name: str) -> tuple[str, str]:
    owner, _, quantity = name.rpartition(".")
    return owner, quantity


def gene_unit(name: str) -> str:
    """The unit of a gene ("A.speed_kmh" -> "km/h", "restitution" -> "")."""
    _, quantity = _split(name)
    if quantity in BY_NAME:
        return BY_NAME[quantity].unit
    if quantity in _WORDS:
        return _WORDS[quantity][1]
    for suffix, unit in _SUFFIX_UNITS:
        if quantity.endswith(suffix):
            return unit
    return ""


def describe_gene(name: str) -> str:
    """A gene in words: "A.speed_kmh" -> "A's speed", "collision_x_m" -> "the collision
    place's x", "van.x_m" -> "van's position x", "A.part_m" -> "A's collided part (along
    its outline)". Unknown quantities are spelt out from their names."""
    owner, quantity = _split(name)
    if not owner:
        if quantity in _CASE_WORDS:
            return _CASE_WORDS[quantity]
        return "the " + _plain(quantity)
    words = _WORDS[quantity][0] if quantity in _WORDS else _plain(quantity)
    return f"{owner}'s {words}"


def _plain(quantity: str) -> str:
    for suffix, _ in _SUFFIX_UNITS:
        if quantity.endswith(suffix):
            quantity = quantity[: -len(suffix)]
            break
    return quantity.replace("_", " ")


def format_number(value: float, digits: int = 2) -> str:
    """A signed number to ``digits`` significant digits, without an exponent between 1e-3
    and 1e6 and without trailing zeros: 0.2718 -> "+0.27", -2.24 -> "-2.2", 0.5 -> "+0.5",
    1234 -> "+1200"."""
    value = float(value)
    if value == 0.0:
        return "0"
    rounded = float(f"{value:.{digits}g}")
    magnitude = abs(rounded)
    if not 1e-3 <= magnitude < 1e6:
        return f"{rounded:+.{digits - 1}e}"
    decimals = max(0, digits - 1 - math.floor(math.log10(magnitude)))
    text = f"{rounded:+.{decimals}f}"
    if "." in text:
        text = text.rstrip("0").rstrip(".")
    return text


def format_change(value: float, unit: str, digits: int = 2) -> str:
    """A signed change with its unit: "+0.27 m", "-2.2 deg", "+0.1" (dimensionless)."""
    number = format_number(value, digits)
    return f"{number} {unit}" if unit else number


def _validated(
    jacobian: ArrayLike, genes: Sequence[str], widths: ArrayLike
) -> tuple[NDArray[np.float64], tuple[str, ...], NDArray[np.float64]]:
    names = tuple(str(g) for g in genes)
    if not names:
        raise ValueError("identifiability needs at least one gene")
    if len(set(names)) != len(names):
        raise ValueError(f"the gene names are not unique: {list(names)}")
    w = np.asarray(widths, dtype=float)
    if w.shape != (len(names),):
        raise ValueError(f"{w.size} widths for {len(names)} genes")
    for name, width in zip(names, w, strict=True):
        if not (np.isfinite(width) and width > 0.0):
            raise ValueError(f"the search width of {name} is {width}: it must be finite and > 0")
    j = np.asarray(jacobian, dtype=float)
    if j.ndim == 1 and len(names) == 1:
        j = j.reshape(-1, 1)
    if j.ndim != 2 or j.shape[1] != len(names):
        raise ValueError(f"the Jacobian has shape {j.shape}: it needs (observations, {len(names)})")
    bad = ~np.isfinite(j)
    if bad.any():
        rows, cols = np.nonzero(bad)
        where = ", ".join(
            f"observation {r} / {names[c]} ({j[r, c]})"
            for r, c in zip(rows[:5], cols[:5], strict=True)
        )
        more = f" and {len(rows) - 5} more" if len(rows) > 5 else ""
        raise ValueError(
            f"the Jacobian has {len(rows)} non-finite entries (NaN or inf): {where}{more}"
        )
    return j, names, w


def _readable_basis(rows: NDArray[np.float64]) -> NDArray[np.float64]:
    """Another basis of the span of ``rows`` (k, n), each vector of unit length, in which
    each vector has a pivot component that the others do not have (Gauss-Jordan with full
    pivoting), ordered by pivot."""
    r = rows.copy()
    k = r.shape[0]
    pivots: list[int] = []
    free = np.ones(r.shape[1], dtype=bool)
    for i in range(k):
        sub = np.abs(r[i:, :]) * free
        at, col = np.unravel_index(int(np.argmax(sub)), sub.shape)
        r[[i, i + at]] = r[[i + at, i]]
        r[i] /= r[i, col]
        for other in range(k):
            if other != i:
                r[other] -= r[other, col] * r[i]
        r[:, col] = 0.0
        r[i, col] = 1.0
        free[col] = False
        pivots.append(int(col))
    r /= np.linalg.norm(r, axis=1, keepdims=True)
    return r[np.argsort(pivots)]


def _trade(
    genes: Sequence[str], scaled: ArrayLike, widths: ArrayLike
) -> tuple[int, NDArray[np.float64], NDArray[np.float64], list[int]]:
    """The reference gene of a direction (width-scaled components ``scaled``), the physical
    direction scaled so the reference changes by +1 unit, the width-scaled direction of unit
    length with the reference positive, and the other genes that take part (largest first)."""
    v = np.asarray(scaled, dtype=float)
    w = np.asarray(widths, dtype=float)
    size = np.abs(v)
    largest = float(size.max())
    if not (np.isfinite(largest) and largest > 0.0):
        raise ValueError("a direction needs a finite, nonzero component")
    speeds = [
        i
        for i, g in enumerate(genes)
        if _split(g)[1] == "speed_kmh" and size[i] >= SPEED_REFERENCE_FRACTION * largest
    ]
    ref = max(speeds, key=lambda i: (size[i], -i)) if speeds else int(np.argmax(size))
    v = np.where(size < 1e-12 * largest, 0.0, v)
    v = v * np.sign(v[ref]) / np.linalg.norm(v)
    physical = v * w / (v[ref] * w[ref]) + 0.0  # + 0.0: no -0.0 in the output
    v = v + 0.0
    listed = [i for i in range(len(v)) if i != ref and size[i] >= LISTED_FRACTION * largest]
    listed.sort(key=lambda i: (-size[i], i))
    return ref, physical, v, listed


def _join(parts: Sequence[str]) -> str:
    if len(parts) <= 1:
        return "".join(parts)
    return ", ".join(parts[:-1]) + " and " + parts[-1]


def trade_sentence(genes: Sequence[str], direction: ArrayLike, widths: ArrayLike) -> str:
    """A direction in words: "+1 km/h of A's speed is traded against +0.5 km/h of B's speed".

    ``direction`` is in width-scaled space (component ``j`` times ``widths[j]`` is the change
    of gene ``j`` in its unit; any length and sign). The reference gene changes by +1 unit:
    the speed gene with the largest component if it has at least 10 % of the largest
    component, else the gene with the largest component. The others listed are those with
    at least 5 % of the largest component, largest first, to 2 significant digits.
    """
    ref, physical, _, listed = _trade(genes, direction, widths)
    head = f"{format_change(1.0, gene_unit(genes[ref]))} of {describe_gene(genes[ref])}"
    if not listed:
        return f"{head} is traded against no other gene"
    others = [
        f"{format_change(physical[i], gene_unit(genes[i]))} of {describe_gene(genes[i])}"
        for i in listed
    ]
    return f"{head} is traded against {_join(others)}"


def _sigmas(threshold: float) -> str:
    return "one noise sigma" if threshold == 1.0 else f"{format_number(threshold)[1:]} noise sigmas"


def identifiability(
    jacobian: ArrayLike, genes: Sequence[str], widths: ArrayLike, threshold: float = 1.0
) -> dict[str, Any]:
    """The identifiability diagnosis of a fit, JSON-ready (plain floats, strings, lists).

    ``jacobian`` (n_obs, n_genes): d(residual_i / sigma_i) / d(gene_j) in noise sigmas per
    unit of each gene; ``genes``: their names ("A.speed_kmh", "collision_x_m", ...);
    ``widths``: each gene's search range width (high - low) in its unit; ``threshold``: the
    singular value (noise sigmas across the whole range) below which a direction is weak.

    Returns a dict with:

    - ``"genes"``, ``"widths"``, ``"threshold"``, ``"observations"``: the input;
    - ``"singular_values"``: n_genes values of the width-scaled Jacobian, largest first
      (zero beyond the observations and for directions the evidence does not see at all);
    - ``"rank"``: how many directions the evidence determines (s >= threshold and
      s >= 1e-3 s_max);
    - ``"weak"``: one dict per weak direction, weakest first: ``"singular_value"``,
      ``"reference"`` (the gene that changes by +1 unit), ``"direction"`` ({gene: change in
      its unit}, the reference +1), ``"scaled_direction"`` ({gene: width-scaled component},
      unit length, the reference positive), ``"trade"`` (see ``trade_sentence``),
      ``"genes"`` (the genes of the trade: the reference, then the others listed);
    - ``"weakest_pair"``: the two genes with the largest width-scaled components of the
      least determined direction (weak or not; one gene if there is only one), for a 2-D
      corner plot;
    - ``"text"``: one sentence per weak direction and a summary line.

    Raises ValueError on non-finite entries of the Jacobian (naming them), on widths that
    are not positive and finite, on mismatched shapes and on ``threshold <= 0``.
    """
    j, names, w = _validated(jacobian, genes, widths)
    if not (np.isfinite(threshold) and threshold > 0.0):
        raise ValueError(f"the threshold is {threshold}: it must be finite and > 0")
    scaled = j * w
    if not np.isfinite(scaled).all():
        raise ValueError("the Jacobian times the search widths overflows: rescale the genes")
    n_obs, n = scaled.shape
    _, s_min, vt = np.linalg.svd(scaled, full_matrices=True)
    s = np.zeros(n)
    s[: s_min.size] = s_min
    s_max = float(s[0])
    s[s <= s_max * max(n_obs, n) * np.finfo(float).eps] = 0.0
    weak_mask = (s < threshold) | (s < RELATIVE_THRESHOLD * s_max)
    rank = int(np.count_nonzero(~weak_mask))

    # Directions: the SVD's, but a readable basis of the null space.
    directions = vt.copy()
    null = np.flatnonzero(s == 0.0)
    if null.size > 1:
        directions[null] = _readable_basis(vt[null])

    # Weakest first: the null space (in order of pivot), then by increasing singular value.
    positive = [int(i) for i in np.flatnonzero(weak_mask & (s > 0.0))]
    weak_rows = [int(i) for i in null] + positive[::-1]
    weak: list[dict[str, Any]] = []
    text: list[str] = []
    for number, row in enumerate(weak_rows, start=1):
        ref, physical, unit_v, listed = _trade(names, directions[row], w)
        trade = trade_sentence(names, directions[row], w)
        value = float(s[row])
        weak.append(
            {
                "singular_value": value,
                "reference": names[ref],
                "direction": {g: float(x) for g, x in zip(names, physical, strict=True)},
                "scaled_direction": {g: float(x) for g, x in zip(names, unit_v, strict=True)},
                "trade": trade,
                "genes": [names[ref]] + [names[i] for i in listed],
            }
        )
        if value == 0.0:
            effect = "this leaves the rest positions where they are (to first order)"
        else:
            effect = (
                "across the whole search range this changes the predicted evidence by only "
                f"{format_number(value)[1:]} noise sigma{'' if value == 1.0 else 's'}"
            )
        text.append(f"Weak direction {number} (s = {_plain_number(value)}): {trade}; {effect}.")

    least = directions[weak_rows[0]] if weak_rows else directions[n - 1]
    order = sorted(range(n), key=lambda i: (-abs(least[i]), i))
    weakest_pair = [names[i] for i in order[:2]]

    text.append(
        _summary(rank, n, n_obs, len(weak), threshold, bool((s[weak_mask] >= threshold).any()))
    )
    return {
        "genes": list(names),
        "widths": [float(x) for x in w],
        "threshold": float(threshold),
        "observations": int(n_obs),
        "singular_values": [float(x) for x in s],
        "rank": rank,
        "weak": weak,
        "weakest_pair": weakest_pair,
        "text": text,
    }


def _plain_number(value: float) -> str:
    return "0" if value == 0.0 else format_number(value)[1:]


def _summary(rank: int, n: int, n_obs: int, n_weak: int, threshold: float, relative: bool) -> str:
    sigma = _sigmas(threshold)
    if n_weak == 0 and n == 1:
        return (
            "The evidence determines the one direction of the search: along it, the "
            f"predicted evidence changes by at least {sigma} across the whole search range."
        )
    if n_weak == 0:
        return (
            f"The evidence determines all {n} direction{'s' if n != 1 else ''} of the search: "
            f"along each, the predicted evidence changes by at least {sigma} across the whole "
            "search range."
        )
    are, them, along = ("is", "it", "along it") if n_weak == 1 else ("are", "them", "along them")
    why = (
        f"{along} the predicted evidence changes by less than {sigma} across the whole search range"
    )
    if relative:
        why += ", or by less than a thousandth of what the best-determined direction changes them"
    line = (
        f"The evidence determines {rank} of {n} directions of the search; {n_weak} {are} weak: "
        f"{why}, so the bounds and the priors, not the evidence, decide {them}."
    )
    if n_obs < n:
        line += (
            f" There {'is' if n_obs == 1 else 'are'} only {n_obs} observation"
            f"{'' if n_obs == 1 else 's'} for {n} genes, so at least {n - n_obs} "
            f"direction{'' if n - n_obs == 1 else 's'} cannot be determined whatever the "
            "evidence."
        )
    return line
