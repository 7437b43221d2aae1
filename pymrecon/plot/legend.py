"""The legend of a figure built as it is drawn: entries grouped by vehicle or shared."""

from __future__ import annotations

from typing import Any


class Legend:
    """The overlay's legend entries, each under a vehicle (by index) or shared (None): two
    vehicles keep the order they are drawn in; more are listed vehicle by vehicle."""

    def __init__(self) -> None:
        self.entries: list[tuple[int | None, Any, str]] = []

    def add(self, group: int | None, artist: Any, label: str | None = None) -> Any:
        """Add ``artist`` (or a tuple of artists drawn one over the other) with ``label``
        (default: the artist's own)."""
        self.entries.append((group, artist, artist.get_label() if label is None else label))
        return artist

    def _ordered(self, by_vehicle: bool) -> list[tuple[int | None, Any, str]]:
        if not by_vehicle:
            return list(self.entries)
        last = 1 + max((g for g, _, _ in self.entries if g is not None), default=0)
        ordered = sorted(
            enumerate(self.entries), key=lambda e: (last if e[1][0] is None else e[1][0], e[0])
        )
        return [e for _, e in ordered]

    def handles(self, by_vehicle: bool) -> list[Any]:
        return [a for _, a, _ in self._ordered(by_vehicle)]

    def labels(self, by_vehicle: bool) -> list[str]:
        return [label for _, _, label in self._ordered(by_vehicle)]
