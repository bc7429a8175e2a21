"""The check of a reader's ``markers=`` / ``joints=`` argument, shared by every reader."""

from __future__ import annotations

__all__ = ["chosen_names"]


def chosen_names(value, what: str, kind: str = "") -> list[str] | None:
    """``value`` as a list of distinct names, or None (all); ``what`` names the argument.

    Raises ``ValueError`` for one string (a common slip for a one-name list), an
    empty list or a name given twice.
    """
    if value is None:
        return None
    noun = f"{kind} " if kind else ""
    if isinstance(value, str):
        raise ValueError(f"{what} must be a list of {noun}names, not one string")
    names = list(value)
    if not names:
        raise ValueError(f"{what} must name at least one {kind or 'name'} (or be None for all)")
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise ValueError(f"{what} are named twice: {dup}")
    return names
