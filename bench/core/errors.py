"""Errors that the CLI turns into a one-line message and exit status 2."""

from __future__ import annotations

from pathlib import Path


class BenchError(Exception):
    """A user-facing error: bad input, missing file, unknown name.

    The message always names the dataset (when known), the file (when known) and the problem,
    so that `trajset-bench` can print it on one line without a traceback.
    """

    def __init__(self, problem: str, *, dataset: str | None = None, path: Path | str | None = None):
        self.problem = problem
        self.dataset = dataset
        self.path = None if path is None else str(path)
        super().__init__(self.one_line())

    def one_line(self) -> str:
        """`[dataset] path: problem` on one line (newlines in the problem become spaces)."""
        parts = []
        if self.dataset:
            parts.append(f"[{self.dataset}]")
        if self.path:
            parts.append(f"{self.path}:")
        parts.append(self.problem)
        return " ".join(parts).replace("\n", " ")


class DataFormatError(BenchError):
    """A data file exists but is truncated, malformed or has values of the wrong type."""


class MissingDataError(BenchError):
    """A dataroot, version, split or file that is needed does not exist."""


class MissingMapError(MissingDataError):
    """A map file is needed (raster, DAC, labels) but is absent."""


class UnsafePickleError(DataFormatError):
    """A pickle references something beyond numpy and builtins and was refused unrun."""


class UnknownNameError(BenchError):
    """An unknown method, dataset, split or flavour name."""


class MethodError(BenchError):
    """A method (a registered one of the user's, typically) raised while it was set up or
    while it predicted: the message names the method and the sample, and the method's own
    exception is chained (`trajset-bench --debug` prints its traceback)."""


class SubmissionError(BenchError):
    """A prediction submission has wrong shapes, NaNs or bad probabilities."""


class SetMismatchError(BenchError):
    """A trajectory-set file built for another protocol, or of an unknown version."""


class OutputError(BenchError):
    """An output location that cannot or must not be written: it would replace a folder the
    suite did not create, it overlaps a dataroot, or the file system refuses it."""


class NonFiniteError(DataFormatError):
    """A NaN, an infinity or an absurd magnitude where a coordinate or score input belongs."""
