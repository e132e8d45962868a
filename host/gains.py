"""Loads and checks the host controller's settings (config/controller.toml): the loop's period
and watchdog, and the gains of every controller. Errors are ConfigErrors naming the field."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from .kinematic import KinematicGains
from .neuron import NeuronGains
from .params import REPO_ROOT, TomlTable, display_path, read_toml

DEFAULT_SETTINGS = REPO_ROOT / "config" / "controller.toml"


@dataclass(frozen=True)
class LoopSettings:
    period_ms: int = 16
    watchdog_periods: int = 6

    @property
    def period_s(self) -> float:
        return self.period_ms / 1000.0


@dataclass(frozen=True)
class Settings:
    loop: LoopSettings
    kinematic: KinematicGains
    proposed: NeuronGains
    source: str = ""


def load_settings(path: str | Path = DEFAULT_SETTINGS) -> Settings:
    path = Path(path)
    top = TomlTable(display_path(path), read_toml(path))
    loop_t = top.table("loop")
    loop = LoopSettings(
        period_ms=_bounded_int(loop_t, "period_ms", 1, 255),
        watchdog_periods=_bounded_int(loop_t, "watchdog_periods", 1, 255),
    )
    kin_t = top.table("kinematic")
    kinematic = KinematicGains(*(kin_t.number(k, positive=True) for k in ("k1", "k2", "k3")))
    prop_t = top.table("proposed")
    proposed = NeuronGains(
        kv=prop_t.number("kv", nonnegative=True),
        delta=prop_t.number("delta", positive=True),
        a=prop_t.number("a", positive=True),
        k=prop_t.number("k", positive=True),
        gamma=prop_t.numbers("gamma", 3, nonnegative=True),
        kappa=prop_t.number("kappa", nonnegative=True),
        initial_weights=prop_t.numbers("initial_weights", 3),
    )
    for table in (loop_t, kin_t, prop_t, top):
        table.finish()
    return Settings(loop, kinematic, proposed, top.file)


def _bounded_int(table: TomlTable, key: str, lo: int, hi: int) -> int:
    value = table.integer(key, minimum=lo)
    if value > hi:
        raise table.error(key, f"must be an integer {lo}..{hi} (one byte in CONFIG), got {value!r}")
    return value

