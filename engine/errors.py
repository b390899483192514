"""Typed errors shared by every layer; the CLI maps them to exit statuses in one place."""

from __future__ import annotations


class SketchanimError(Exception):
    """Base of the errors sketchanim reports to its users as one line."""

    exit_status = 1

    def __init__(self, message: str, *, file: str | None = None, where: str | None = None):
        super().__init__(message)
        self.message = message
        self.file = file
        self.where = where

    def located(self, *, file: str | None = None, where: str | None = None) -> SketchanimError:
        """Return this error with the file (and the element within it) filled in if unset."""
        if self.file is None and file is not None:
            self.file = file
        if self.where is None and where is not None:
            self.where = where
        return self

    def __str__(self) -> str:
        parts = [p for p in (self.file, self.where) if p]
        return ": ".join([*parts, self.message])


class InputError(SketchanimError):
    """The input data are invalid: a malformed stroke file, an unknown joint, a rig without a skin.

    Exit status 3.
    """

    exit_status = 3


class OutputError(SketchanimError):
    """The output cannot be written (unwritable path, unknown output format). Exit status 4."""

    exit_status = 4


class UnrepresentableValue(OutputError):
    """The output's format cannot hold a value the conversion made: a USD scale beyond
    half floats, a glTF value beyond float32. The inputs are valid (another format may hold
    it). Exit status 4, as for any output that cannot be written."""


class UsageError(SketchanimError):
    """The command cannot run as asked: an option a file does not allow, or an optional
    package that is not installed. Exit status 2, like click's own usage errors."""

    exit_status = 2
