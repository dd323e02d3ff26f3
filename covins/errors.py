"""Errors raised for bad input, each naming where the problem is."""

from __future__ import annotations

__all__ = ["InputError"]


class InputError(ValueError):
    """Bad input: names the file, the place in it, the key and what was expected.

    Parameters
    ----------
    detail : str
        What is wrong and what was expected.
    source : str, optional
        The file (or built-in name) the input came from.
    where : str, optional
        The place in the file, e.g. ``"segment 3"``.
    key : str, optional
        The offending key, e.g. ``"normal_acceleration"``.
    """

    def __init__(self, detail: str, *, source: str | None = None,
                 where: str | None = None, key: str | None = None) -> None:
        self.detail, self.source, self.where, self.key = detail, source, where, key
        super().__init__(self._message())

    def _message(self) -> str:
        parts = [p for p in (self.source, self.where) if p]
        if self.key:
            parts.append(f"key {self.key!r}")
        return ": ".join(parts + [self.detail])

    def located(self, *, source: str | None = None, where: str | None = None) -> "InputError":
        """The same error with the file and place filled in where missing."""
        return InputError(self.detail, source=self.source or source,
                          where=self.where or where, key=self.key)
