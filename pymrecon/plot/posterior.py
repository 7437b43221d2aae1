"""The posterior of a reconstruction (pymrecon.inference.uncertainty.Uncertainty) as a
corner plot: every vehicle's speed and the two genes the evidence tells apart least."""

from __future__ import annotations

import textwrap
from typing import TYPE_CHECKING

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from numpy.typing import NDArray

from pymrecon.plot.drawing import quiet_missing_glyphs

if TYPE_CHECKING:
    from pymrecon.inference.uncertainty import Uncertainty

#: The title's plain statement when the sampler did not converge.
NOT_CONVERGED = "NOT CONVERGED: no interval is reported"
#: The quantiles drawn (dashed) on each histogram and quoted above it.
QUANTILES = (0.05, 0.5, 0.95)
#: Size of one panel of the corner plot and its margins, inches.
_PANEL_IN = 2.0
_MARGIN_LOW_IN = 1.0  # left and bottom: tick and axis labels
_MARGIN_HIGH_IN = 0.4
_GAP = 0.05  # between panels, of a panel
_TITLES_IN = 0.45  # above the top panel: its quantile title
_LINE_IN = 0.24  # per line of the figure's title


def plotted_quantities(uncertainty: Uncertainty) -> list[str]:
    """The names drawn, in order: every ``*.speed_kmh`` of ``uncertainty.names``, then the
    genes of ``identifiability["weakest_pair"]`` not already among them."""
    names = list(uncertainty.names)
    out = [n for n in names if n.endswith(".speed_kmh")]
    weakest = (uncertainty.identifiability or {}).get("weakest_pair") or ()
    out += [n for n in dict.fromkeys(weakest) if n in names and n not in out]
    return out


def quantity_label(name: str, unit: str) -> str:
    """ "A.speed_kmh [km/h]"; the name alone without a unit."""
    return f"{name} [{unit}]" if unit else name


def plot_ranges(data: NDArray[np.float64]) -> list[tuple[float, float]]:
    """Each column's (min, max); a column with no spread (a fixed value) gets a small range
    about its value, which corner needs."""
    out = []
    for column in data.T:
        low, high = float(np.min(column)), float(np.max(column))
        if not high > low:
            half = max(0.5, 1e-3 * abs(low))
            low, high = low - half, high + half
        out.append((low, high))
    return out


def _title_format(name: str) -> str:
    return ".1f" if name.endswith(("_kmh", "_deg")) else ".2f"


def posterior_figure(uncertainty: Uncertainty, title: str = "") -> Figure:
    """The corner plot of the speeds and the weakest pair of ``uncertainty``'s samples
    (every sample: no thinning), labelled by name and unit, the 5, 50 and 95 % quantiles
    dashed on each histogram and quoted above it. When the sampler did not converge the
    title says :data:`NOT_CONVERGED` and no quantile is drawn or quoted (the samples are
    still drawn, for diagnosis). The figure is a bare matplotlib Figure on the Agg canvas
    (no pyplot figure is made)."""
    import corner  # imports pyplot: only when a posterior is drawn

    names = plotted_quantities(uncertainty)
    if not names:
        raise ValueError("the uncertainty has no speed and no weakest pair to plot")
    columns = [uncertainty.names.index(n) for n in names]
    data = np.asarray(uncertainty.samples, dtype=float)[:, columns]
    finite = np.all(np.isfinite(data), axis=1)
    if not finite.all():
        data = data[finite]
    if len(data) == 0:
        raise ValueError("the uncertainty has no finite sample to plot")
    units = [uncertainty.units[i] if i < len(uncertainty.units) else "" for i in columns]
    labels = [quantity_label(n, u) for n, u in zip(names, units, strict=True)]
    converged = bool(uncertainty.converged)

    k = len(names)
    grid = k * _PANEL_IN + (k - 1) * _GAP * _PANEL_IN
    width = _MARGIN_LOW_IN + grid + _MARGIN_HIGH_IN
    heading = _heading_lines(uncertainty, len(data), title, width)
    top = _TITLES_IN + _LINE_IN * len(heading) + 0.2
    height = _MARGIN_LOW_IN + grid + top
    fig = Figure(figsize=(width, height))
    FigureCanvasAgg(fig)
    with quiet_missing_glyphs():
        corner.corner(
            data,
            labels=labels,
            titles=list(names),
            range=plot_ranges(data),
            quantiles=list(QUANTILES) if converged else None,
            title_quantiles=list(QUANTILES),
            show_titles=converged,
            title_fmt=[_title_format(n) for n in names],
            title_kwargs={"fontsize": 8},
            label_kwargs={"fontsize": 9},
            fig=fig,
        )
    fig.subplots_adjust(
        left=_MARGIN_LOW_IN / width,
        right=(_MARGIN_LOW_IN + grid) / width,
        bottom=_MARGIN_LOW_IN / height,
        top=(_MARGIN_LOW_IN + grid) / height,
        wspace=_GAP,
        hspace=_GAP,
    )
    lines = fig.suptitle(
        "\n".join(heading), fontsize=10, y=1.0 - 0.15 / height, va="top", linespacing=1.4
    )
    lines.set_gid("posterior_title")
    if not converged:
        lines.set_color("#b00000")
    return fig


def _heading_lines(uncertainty: Uncertainty, n: int, title: str, width_in: float) -> list[str]:
    """The figure's title, line by line: :data:`NOT_CONVERGED` first if so, ``title``,
    what is drawn, and how many samples."""
    chars = max(40, int(11 * width_in))
    weakest = list((uncertainty.identifiability or {}).get("weakest_pair") or ())
    what = "Posterior of the speeds" + (
        f" and of the weakest pair ({', '.join(weakest)})" if weakest else ""
    )
    lines = [NOT_CONVERGED] if not uncertainty.converged else []
    lines += textwrap.wrap(title, chars) + textwrap.wrap(what, chars)
    lines.append(
        f"{n} samples; dashed: 5, 50 and 95 %" if uncertainty.converged else f"{n} samples"
    )
    return lines
