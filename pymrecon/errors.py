"""Errors that reach the user as one line: where, which field, what is wrong."""

from __future__ import annotations


class InputError(ValueError):
    """Bad input. ``str()`` gives ``source: field: problem`` on one line."""

    def __init__(self, field: str, problem: str, source: str | None = None) -> None:
        self.field = field
        self.problem = problem
        self.source = source
        super().__init__(str(self))

    def __str__(self) -> str:
        where = f"{self.source}: " if self.source else ""
        field = f"{self.field}: " if self.field else ""
        return f"{where}{field}{self.problem}"

    def within(self, prefix: str = "", source: str | None = None) -> InputError:
        """The same error with its field nested under ``prefix`` and a source file."""
        field = f"{prefix}.{self.field}" if prefix and self.field else (prefix or self.field)
        return InputError(field, self.problem, source or self.source)


class WorkerError(RuntimeError):
    """Worker processes kept dying: the run stops (its last checkpoint is kept)."""
