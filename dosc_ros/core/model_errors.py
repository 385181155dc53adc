"""The error a plant model raises where it is not defined."""

from __future__ import annotations


class ModelDomainError(ArithmeticError):
    """A plant's model function evaluated where it is not defined (``cos(inf)`` on a
    diverged state): an ``ArithmeticError`` like an overflow, so a run ends as diverged.

    The built-in functions raise it in place of the ``ValueError`` that ``math`` raises
    for a domain error; a function given to :class:`StrictFeedbackPlant` should raise it
    (or another ``ArithmeticError``) there too: any other exception is a bug and propagates.
    """
