"""Finding and reading input files: a built-in name or a path to a TOML file."""

from __future__ import annotations

import tomllib
from importlib import resources
from pathlib import Path

from covins.errors import InputError
from covins.units import UnitError, parse_quantity

__all__ = ["builtin_files", "read_quantity", "read_toml"]


def builtin_files(kind: str) -> dict[str, Path]:
    """Built-in names and shipped files of a kind (``missions``, ``models``, ``studies``)."""
    folder = resources.files("covins") / "data" / kind
    return {Path(str(p)).stem: Path(str(p)) for p in folder.iterdir()
            if str(p).endswith(".toml")}


def read_toml(name_or_path: str | Path, kind: str) -> tuple[dict, str]:
    """Parse a built-in file by name, or a TOML file by path; returns (data, source).

    Raises
    ------
    InputError
        Naming the file, if it does not exist (listing the built-in names)
        or is not valid TOML.
    """
    builtins = builtin_files(kind)
    path = builtins.get(str(name_or_path), Path(name_or_path))
    singular = kind.rstrip("s").replace("studie", "study")
    if not path.is_file():
        raise InputError(f"no such {singular} file, and not a built-in {singular} "
                         f"({', '.join(sorted(builtins))})", source=str(name_or_path))
    try:
        return tomllib.loads(path.read_text(encoding="utf-8")), str(path)
    except tomllib.TOMLDecodeError as exc:
        raise InputError(f"not valid TOML: {exc}", source=str(path)) from None


def read_quantity(table: dict, key: str, kind, source: str, where: str, default=None) -> float:
    """The SI value of ``table[key]`` (a quantity string of ``kind``), or ``default``.

    Raises
    ------
    InputError
        Naming the file, the place and the key, if the key is missing (and
        there is no default) or its unit does not fit.
    """
    if key not in table:
        if default is None:
            name = kind.replace("_", " ") if isinstance(kind, str) else kind.name
            raise InputError(f"missing; expected {name}", source=source, where=where, key=key)
        return default
    try:
        return parse_quantity(table[key], kind)
    except UnitError as exc:
        raise InputError(str(exc), source=source, where=where, key=key) from None
