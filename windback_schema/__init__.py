"""One way to check a YAML file: typed values, unknown and missing keys, ``FILE: KEY: PROBLEM``.

The ground station's missions and the simulator's wind worlds are YAML files checked whole
before anything uses them. ``groundstation`` and ``sitl_vehicle`` never import each other
(DESIGN), so the checks they share live here, in a package that imports neither. Pure: only
:func:`read_yaml` reads a file.

A file is checked by rules. A rule is any callable ``rule(checker, value, key)`` that returns
the checked value or raises the checker's error naming ``key``, the key path in the file
(``return.speed_m_s``, ``wind[0].exit_speed_m_s``). :class:`Number`, :class:`Integer`,
:class:`Text`, :class:`Choice`, :class:`Triple` and :class:`Nullable` are the common ones;
:class:`Record` turns a mapping into an instance of a class (a frozen dataclass, usually)
whose own defaults fill the keys the file leaves out, so that each default is written once,
in the class. Example::

    @dataclass(frozen=True)
    class Leg:
        speed_m_s: float = 0.1

    LEG = Record(Leg, {"speed_m_s": Number(gt=0.0)})
    LEG(Checker("x.yaml"), {"speed_m_s": -1}, "outbound")
    # SchemaError: x.yaml: outbound.speed_m_s: must be > 0, got -1
    LEG(Checker("x.yaml"), None, "outbound")   # Leg(speed_m_s=0.1)
"""

from __future__ import annotations

import argparse
import math
import os
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

__all__ = [
    "FILE_KEY", "add_version_option", "installed_version",
    "SchemaError", "Checker", "Rule", "Number", "Integer", "Text", "Choice", "Triple", "Nullable", "Record",
    "key_path", "kind", "read_yaml",
]

Rule = Callable[["Checker", Any, str], Any]
"""``rule(checker, value, key) -> checked value``; raises ``checker.fail(key, ...)``."""


def installed_version() -> str:
    """The installed windback's version, or ``unknown`` when the package is run from a tree that
    was never installed."""
    from importlib.metadata import PackageNotFoundError, version  # 70 ms: only when asked
    try:
        return version("windback")
    except PackageNotFoundError:
        return "unknown"


class _VersionAction(argparse.Action):
    """``--version`` that looks the version up only when given (:func:`installed_version`)."""

    def __init__(self, option_strings, dest, **kwargs):
        super().__init__(option_strings, dest=argparse.SUPPRESS, default=argparse.SUPPRESS, nargs=0,
                         help="print the version and exit")

    def __call__(self, parser, namespace, values, option_string=None):
        print(f"{parser.prog} (windback) {installed_version()}")
        parser.exit()


def add_version_option(parser: argparse.ArgumentParser) -> None:
    """``--version``: print ``PROG (windback) VERSION`` and exit. Both halves' command lines have
    it, so it lives here beside their other shared code; the version is looked up only when the
    option is given (reading the installed metadata costs some 70 ms, every start would pay it)."""
    parser.add_argument("--version", action=_VersionAction)


FILE_KEY = "<file>"
"""The key of a problem with the whole file (unreadable, empty, not YAML): not printed."""


class SchemaError(ValueError):
    """A file is unreadable or invalid. ``str()`` is ``FILE: KEY: PROBLEM`` (``FILE: PROBLEM``
    when no key applies, or the problem is the whole file's: key :data:`FILE_KEY`). Each file
    type raises its own subclass (``MissionError``, ``WorldError``)."""

    def __init__(self, path: str, key: str | None, problem: str):
        where = f"{path}: {key}: " if key and key != FILE_KEY else f"{path}: "
        super().__init__(where + problem)
        self.path = path
        self.key = key
        self.problem = problem


def key_path(parent: str | None, name: str) -> str:
    """``parent.name``, or ``name`` at the top level (``parent`` None or empty)."""
    return f"{parent}.{name}" if parent else name


def kind(value: Any) -> str:
    """What a value is, for a message: ``a string ('x')``, ``a list of 2``, ``nothing (null)``."""
    if value is None:
        return "nothing (null)"
    if isinstance(value, bool):
        return f"a boolean ({value})"
    if isinstance(value, str):
        return f"a string ({value!r})"
    if isinstance(value, (int, float)):
        return f"a number ({value})"
    if isinstance(value, (list, tuple)):
        return f"a list of {len(value)}"
    if isinstance(value, Mapping):
        return "a mapping"
    return type(value).__name__


class Checker:
    """Checks one file: every problem is raised as ``error(path, key, problem)``.

    Parameters
    ----------
    path : str
        The file, as the messages name it.
    error : type
        The exception to raise, :class:`SchemaError` or a subclass with its signature.
    """

    def __init__(self, path: str, error: type[SchemaError] = SchemaError):
        self.path = path
        self.error = error

    def fail(self, key: str | None, problem: str) -> SchemaError:
        """The error for ``key`` (None: the file as a whole), to raise."""
        return self.error(self.path, key, problem)

    def mapping(self, value: Any, key: str | None) -> Mapping:
        """A mapping of keys; an absent or empty (null) section counts as an empty mapping."""
        if value is None:
            return {}
        if not isinstance(value, Mapping):
            raise self.fail(key, f"must be a mapping, got {kind(value)}")
        return value

    def only(self, data: Mapping, key: str | None, allowed: tuple[str, ...]) -> None:
        """Refuse a key not in ``allowed`` (the message lists them in that order)."""
        for k in data:
            if not isinstance(k, str):
                raise self.fail(key, f"keys must be strings, got {k!r}")
            if k not in allowed:
                raise self.fail(key_path(key, k), f"unknown key (expected one of: {', '.join(allowed)})")

    def require(self, data: Mapping, key: str | None, names: tuple[str, ...]) -> None:
        """Refuse a mapping that lacks one of ``names`` (the first missing one is named)."""
        for name in names:
            if name not in data:
                raise self.fail(key_path(key, name), "missing")

    def fields(self, value: Any, key: str | None, rules: Mapping[str, Rule], *, required: tuple[str, ...] = (),
               allowed: tuple[str, ...] | None = None) -> dict[str, Any]:
        """Check the mapping ``value`` at ``key``: unknown keys (anything not in ``allowed``,
        default the keys of ``rules``), then missing ones (``required``), then each present key
        by its rule, in the order of ``rules``. Returns the checked values of the keys present
        (a key the file leaves out is left out here too)."""
        data = self.mapping(value, key)
        self.only(data, key, tuple(rules) if allowed is None else allowed)
        self.require(data, key, required)
        return {name: rule(self, data[name], key_path(key, name)) for name, rule in rules.items() if name in data}


# -- rules ---------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Number:
    """A finite number (a boolean is not one) within the bounds given -> float."""

    gt: float | None = None
    ge: float | None = None
    lt: float | None = None
    le: float | None = None

    def __call__(self, c: Checker, value: Any, key: str) -> float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise c.fail(key, f"must be a number, got {kind(value)}")
        x = float(value)
        if not math.isfinite(x):
            raise c.fail(key, f"must be a finite number, got {value}")
        if self.gt is not None and not x > self.gt:
            raise c.fail(key, f"must be > {self.gt:g}, got {value}")
        if self.ge is not None and not x >= self.ge:
            raise c.fail(key, f"must be >= {self.ge:g}, got {value}")
        if self.lt is not None and not x < self.lt:
            raise c.fail(key, f"must be < {self.lt:g}, got {value}")
        if self.le is not None and not x <= self.le:
            raise c.fail(key, f"must be <= {self.le:g}, got {value}")
        return x


@dataclass(frozen=True)
class Integer:
    """An integer (not a boolean, not 2.0), at least ``ge`` if given -> int."""

    ge: int | None = None

    def __call__(self, c: Checker, value: Any, key: str) -> int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise c.fail(key, f"must be an integer, got {kind(value)}")
        if self.ge is not None and value < self.ge:
            raise c.fail(key, f"must be >= {self.ge}, got {value}")
        return int(value)


@dataclass(frozen=True)
class Text:
    """A string -> str; one that is empty or only blanks is refused unless ``empty``."""

    empty: bool = False

    def __call__(self, c: Checker, value: Any, key: str) -> str:
        if self.empty:
            if not isinstance(value, str):
                raise c.fail(key, f"must be a string, got {kind(value)}")
        elif not isinstance(value, str) or not value.strip():
            raise c.fail(key, f"must be a non-empty string, got {kind(value)}")
        return value


@dataclass(frozen=True)
class Choice:
    """One of the given strings -> str."""

    choices: tuple[str, ...]

    def __call__(self, c: Checker, value: Any, key: str) -> str:
        if not isinstance(value, str) or value not in self.choices:
            raise c.fail(key, f"must be one of {', '.join(self.choices)}, got {value!r}")
        return value


@dataclass(frozen=True)
class Triple:
    """A list of 3 numbers -> a tuple of 3 floats, each checked by ``item`` as ``KEY[i]``."""

    item: Number = Number()

    def __call__(self, c: Checker, value: Any, key: str) -> tuple[float, float, float]:
        if not isinstance(value, (list, tuple)):
            raise c.fail(key, f"must be a list of 3 numbers, got {kind(value)}")
        if len(value) != 3:
            raise c.fail(key, f"must have 3 components, got {len(value)}")
        x, y, z = (self.item(c, v, f"{key}[{i}]") for i, v in enumerate(value))
        return (x, y, z)


@dataclass(frozen=True)
class Nullable:
    """null -> None; anything else is checked by ``rule``."""

    rule: Rule

    def __call__(self, c: Checker, value: Any, key: str) -> Any:
        return None if value is None else self.rule(c, value, key)


@dataclass(frozen=True)
class Record:
    """A mapping -> ``cls(**given, **checked)``, checked by :meth:`Checker.fields`.

    A key the file leaves out is not passed to ``cls``, so ``cls``'s own default fills it (an
    absent or null section gives ``cls(**given)``); ``given`` (call arguments) supplies what
    the file does not hold or a default that depends on other keys.

    Parameters
    ----------
    cls : type
        What to build.
    rules : mapping of str to rule
        Each accepted key and its rule, in the order they are checked.
    required : tuple of str
        Keys that must be present.
    names : mapping of str to str
        Parameter of ``cls`` for a key where the two differ (``{"kp": "kp_1_s2"}``).
    allowed : tuple of str, optional
        Keys accepted (default: those of ``rules``); one not in ``rules`` is the caller's to
        read, e.g. the tag that chose this record.
    """

    cls: type
    rules: Mapping[str, Rule]
    required: tuple[str, ...] = ()
    names: Mapping[str, str] = field(default_factory=dict)
    allowed: tuple[str, ...] | None = None

    def __call__(self, c: Checker, value: Any, key: str | None, **given: Any) -> Any:
        checked = c.fields(value, key, self.rules, required=self.required, allowed=self.allowed)
        kwargs = dict(given)
        kwargs.update((self.names.get(k, k), v) for k, v in checked.items())
        return self.cls(**kwargs)


# -- reading -------------------------------------------------------------------------------------
MAX_YAML_BYTES = 1 << 20
"""Largest YAML file read (1 MiB). The packaged worlds and missions are under 3 kB; parsing a
file of tens of megabytes takes PyYAML minutes, so a wrong file is refused at once instead."""


def read_yaml(path: str | os.PathLike, error: type[SchemaError] = SchemaError, *, key: str | None = None,
              what: str = "YAML file", loader: type = yaml.SafeLoader) -> Any:
    """Parse the YAML file ``path`` with ``loader``.

    A missing, unreadable or invalid file raises ``error(str(path), key, problem)``, the
    problem on one line (YAML's own line and column, 1-based); ``what`` names the file type
    in the message for a directory.
    """
    path_s = str(path)
    try:
        size = os.stat(path).st_size
    except OSError:
        size = 0   # the read below names the problem
    if size > MAX_YAML_BYTES:
        raise error(path_s, key, f"is {size} bytes, more than the {MAX_YAML_BYTES} a {what} may have")
    try:
        text = Path(path).read_text(encoding="utf-8")
    except FileNotFoundError:
        raise error(path_s, key, "no such file") from None
    except IsADirectoryError:
        raise error(path_s, key, f"is a directory, expected a {what}") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise error(path_s, key, f"cannot read ({exc})") from None
    try:
        return yaml.load(text, Loader=loader)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f"line {mark.line + 1}, column {mark.column + 1}: " if mark is not None else ""
        problem = getattr(exc, "problem", None) or str(exc)
        raise error(path_s, key, f"not valid YAML ({where}{problem})") from None
