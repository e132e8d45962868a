"""Reading the project's TOML files with errors that name the file and the field, e.g.
``config/robot.toml: motor.ra_ohm must be a positive number, got -3``."""

from __future__ import annotations

import copy
import difflib
import math
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

REPO_ROOT = Path(__file__).resolve().parent.parent


class ConfigError(ValueError):
    """A configuration file is missing, unreadable, malformed or has a bad value."""


_MISSING: Any = object()


def display_path(path: Path) -> str:
    """The path as shown in messages: relative to the repository when inside it."""
    try:
        return path.resolve().relative_to(REPO_ROOT).as_posix()
    except ValueError:
        return str(path)


def read_toml(path: Path) -> dict[str, Any]:
    shown = display_path(path)
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        raise ConfigError(f"{shown}: file not found") from None
    except OSError as exc:
        raise ConfigError(f"{shown}: cannot read: {exc.strerror or exc}") from None
    try:
        return tomllib.loads(data.decode("utf-8"))
    except UnicodeDecodeError as exc:
        raise ConfigError(f"{shown}: not UTF-8 text (byte {exc.start})") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{shown}: TOML syntax error: {exc}") from None


def read_table(path: Path, overrides: tuple[Override, ...] = ()) -> TomlTable:
    """A TOML file's top table, with the overrides put in place."""
    return TomlTable(display_path(path), with_overrides(read_toml(path), overrides), overrides=overrides)


def _kind_of(value: Any) -> str:
    if isinstance(value, dict):
        return "table"
    if isinstance(value, list):
        return "array"
    return type(value).__name__


def did_you_mean(name: str, known) -> str:
    """ "; did you mean 'X'?" for the closest of the known names, or "" when none is close."""
    close = difflib.get_close_matches(name, list(known), n=1)
    return f"; did you mean {close[0]!r}?" if close else ""


@dataclass(frozen=True)
class Override:
    """One `--set section.key=value` of a command line: the value replaces the file's."""

    keys: tuple[str, ...]  # ("proposed", "kv")
    value: Any
    text: str  # as given, for messages and records
    option: str = "--set"  # the option that gave it (--set, --believe), for messages

    @property
    def field(self) -> str:
        return ".".join(self.keys)

    @property
    def named(self) -> str:
        """As messages name it: `--set proposed.kv=2`."""
        return f"{self.option} {self.text}"


def parse_override(text: str, option: str = "--set") -> Override:
    """`section.key=value`, the value written as in TOML (`2.5`, `[1, 2, 3]`, `true`, `"vc"`); a
    bare word that is not TOML (`measured`) is taken as a string. Raises ConfigError."""
    name, sep, raw = text.partition("=")
    keys = tuple(k.strip() for k in name.split("."))
    if not sep or len(keys) < 2 or not all(keys) or not raw.strip():
        raise ConfigError(f"{option} {text!r}: expected section.key=value, for example proposed.kv=2.5")
    try:
        value = tomllib.loads(f"v = {raw.strip()}")["v"]
    except tomllib.TOMLDecodeError:
        value = raw.strip()
    return Override(keys, value, f"{'.'.join(keys)}={raw.strip()}", option)


def parse_overrides(texts, option: str = "--set") -> tuple[Override, ...]:
    return tuple(parse_override(t, option) for t in texts or ())


def split_overrides(
    overrides: tuple[Override, ...], owners: dict[str, tuple[str, ...]]
) -> dict[str, tuple[Override, ...]]:
    """The overrides per owner (a file), by their section: owners maps each owner to the
    sections of its file. Raises ConfigError for a section no owner has."""
    known = [section for sections in owners.values() for section in sections]
    out: dict[str, list[Override]] = {owner: [] for owner in owners}
    for o in overrides:
        owner = next((k for k, sections in owners.items() if o.keys[0] in sections), None)
        if owner is None:
            raise ConfigError(
                f"{o.named}: unknown section {o.keys[0]!r}{did_you_mean(o.keys[0], known)} "
                f"(sections: {', '.join(known)})"
            )
        out[owner].append(o)
    return {owner: tuple(found) for owner, found in out.items()}


def with_overrides(data: dict[str, Any], overrides: tuple[Override, ...]) -> dict[str, Any]:
    """A copy of a file's data with each override's value put in place (the last one wins).
    Raises ConfigError where a key on the way is not a table."""
    data = copy.deepcopy(data)
    for o in overrides:
        table = data
        for depth, key in enumerate(o.keys[:-1]):
            table = table.setdefault(key, {})
            if not isinstance(table, dict):
                shown = ".".join(o.keys[: depth + 1])
                raise ConfigError(f"{o.named}: {shown} is not a table ({_kind_of(table)})")
        table[o.keys[-1]] = o.value
    return data


class TomlTable:
    """One TOML table being read: typed getters that remember which keys were used. A field set
    by an override (`--set`) is named by it in messages instead of the file."""

    def __init__(
        self,
        file: str,
        data: dict[str, Any],
        prefix: str = "",
        schema: tuple[str, ...] | None = None,
        overrides: tuple[Override, ...] = (),
    ) -> None:
        self.file = file
        self.data = data
        self.prefix = prefix
        self.schema = schema  # every key the table may have, when the reader knows them up front
        self.overrides = overrides
        self.used: set[str] = set()

    def field(self, key: str) -> str:
        return f"{self.prefix}.{key}" if self.prefix else key

    def _source(self, field: str) -> str:
        """Where a field's value came from: the last override that set it (or a table holding it), or the file."""
        for o in reversed(self.overrides):
            if field == o.field or field.startswith(o.field + ".") or field.startswith(o.field + "["):
                return o.named
        return self.file

    def error(self, key: str, message: str) -> ConfigError:
        return ConfigError(f"{self._source(self.field(key))}: {self.field(key)} {message}")

    def _get(self, key: str, default: Any) -> Any:
        self.used.add(key)
        if key in self.data:
            return self.data[key]
        if default is _MISSING:
            # a typo is a key outside the schema; without one, a key not read yet may be valid
            known = self.used if self.schema is None else set(self.schema)
            strays = [k for k in self.data if isinstance(k, str) and k not in known]
            close = difflib.get_close_matches(key, strays, n=1)
            hint = f" (there is an unknown key {self.field(close[0])}: a typo?)" if close else ""
            raise self.error(key, f"is missing{hint}")
        return default

    def number(
        self, key: str, *, positive: bool = False, nonnegative: bool = False, default: Any = _MISSING
    ) -> float:
        value = self._get(key, default)
        if value is default and default is not _MISSING:
            return value
        return self._check_number(key, value, positive=positive, nonnegative=nonnegative)

    def _check_number(
        self, key: str, value: Any, *, positive: bool = False, nonnegative: bool = False
    ) -> float:
        what = "a positive number" if positive else "a non-negative number" if nonnegative else "a number"
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise self.error(key, f"must be {what}, got {value!r} ({_kind_of(value)})")
        if not math.isfinite(value):
            raise self.error(key, f"must be a finite number, got {value!r}")
        if (positive and value <= 0) or (nonnegative and value < 0):
            raise self.error(key, f"must be {what}, got {value!r}")
        return float(value)

    def integer(self, key: str, *, minimum: int | None = None, default: Any = _MISSING) -> int:
        value = self._get(key, default)
        if value is default and default is not _MISSING:
            return value
        if isinstance(value, bool) or not isinstance(value, int):
            raise self.error(key, f"must be an integer, got {value!r} ({_kind_of(value)})")
        if minimum is not None and value < minimum:
            raise self.error(key, f"must be an integer >= {minimum}, got {value!r}")
        return value

    def string(self, key: str, *, choices: tuple[str, ...] | None = None) -> str:
        value = self._get(key, _MISSING)
        if not isinstance(value, str):
            raise self.error(key, f"must be a string, got {value!r} ({_kind_of(value)})")
        if choices is not None and value not in choices:
            raise self.error(key, f"must be one of {', '.join(map(repr, choices))}, got {value!r}")
        if not value:
            raise self.error(key, "must not be empty")
        return value

    def boolean(self, key: str, *, default: Any = _MISSING) -> bool:
        value = self._get(key, default)
        if not isinstance(value, bool):
            raise self.error(key, f"must be true or false, got {value!r} ({_kind_of(value)})")
        return value

    def point(self, key: str) -> tuple[float, float]:
        return self._point(key, self._get(key, _MISSING))

    def _point(self, key: str, value: Any) -> tuple[float, float]:
        if not isinstance(value, list) or len(value) != 2:
            raise self.error(key, f"must be a pair of numbers [x, y], got {value!r}")
        x, y = (self._check_number(key, c) for c in value)
        return (x, y)

    def numbers(self, key: str, count: int, *, nonnegative: bool = False) -> tuple[float, ...]:
        """A list of exactly count numbers."""
        value = self._get(key, _MISSING)
        if not isinstance(value, list) or len(value) != count:
            raise self.error(key, f"must be a list of {count} numbers, got {value!r}")
        return tuple(self._check_number(key, v, nonnegative=nonnegative) for v in value)

    def points(self, key: str, *, min_count: int) -> tuple[tuple[float, float], ...]:
        value = self._get(key, _MISSING)
        if not isinstance(value, list) or len(value) < min_count:
            raise self.error(
                key, f"must be a list of at least {min_count} points [[x, y], ...], got {value!r}"
            )
        return tuple(self._point(f"{key}[{i}]", p) for i, p in enumerate(value))

    def table(self, key: str, schema: tuple[str, ...] | None = None) -> TomlTable:
        """The sub-table key; schema, its possible keys, lets a missing key's hint name only a
        key outside it."""
        found = self.optional_table(key, required=True, schema=schema)
        assert found is not None
        return found

    def optional_table(
        self, key: str, *, required: bool = False, schema: tuple[str, ...] | None = None
    ) -> TomlTable | None:
        value = self._get(key, _MISSING if required else None)
        if value is None:
            return None
        if not isinstance(value, dict):
            raise self.error(key, f"must be a table, got {value!r} ({_kind_of(value)})")
        return TomlTable(self.file, value, self.field(key), schema, self.overrides)

    def tables(self, key: str) -> list[TomlTable]:
        """An optional array of tables ([[key]]); empty when absent."""
        value = self._get(key, [])
        if not isinstance(value, list) or not all(isinstance(v, dict) for v in value):
            raise self.error(key, f"must be an array of tables ([[{key}]]), got {value!r}")
        return [
            TomlTable(self.file, v, f"{self.field(key)}[{i}]", overrides=self.overrides)
            for i, v in enumerate(value)
        ]

    def finish(self) -> None:
        """Reject keys that were never asked for (typos)."""
        for key in self.data:
            if key not in self.used:
                hint = did_you_mean(key, sorted(self.used)) or f"; known keys: {', '.join(sorted(self.used))}"
                field = self.field(key)
                raise ConfigError(f"{self._source(field)}: unknown key {field}{hint}")
