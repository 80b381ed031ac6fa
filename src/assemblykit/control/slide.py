"""Sliding-window collection for the learned search-and-insert (seed 001 §3.2; our addition).

Seed 001's search-and-insert asks its model every 20 ms cycle while the pressed peg slides
toward the hole; the paper's collection (§4.2, ``assemblykit simulate peg``) records static
30 N holds only. A model trained on the holds reads the sliding windows badly: on the twin
its median prediction error while sliding was 14-21 mm from ±20 mm starts (4-6 mm at rest),
and ``assemblykit faults --strategy search-and-insert`` succeeded in 0.20 of the unfaulted
trials (benchmarks/faults/README.md).

This collection records what the strategy's predictor sees at run time. On the peg twin
(:class:`~assemblykit.control.twin_robot.PegTwinRobot`, the robot the strategies run on),
from starts drawn uniformly within ``±error_mm``, the search-and-insert strategy itself
presses and slides the peg, steered by a noisy oracle: the peg's true error rotated by an
angle drawn uniformly in ``±max_turn_deg`` and redrawn every ``turn_cycles`` cycles, so the
slides run toward, past and across the hole, with the friction in every direction relative
to the error. Every predictor call is one sample: the window the predictor was given (the
last ``window`` samples of the 20 Eq. 1 channels, exactly as a deployed predictor cuts it)
labelled with the peg's true error at that cycle (``targets`` error_x, error_y in mm; ``y``
the error-area class of :func:`assemblykit.sim.peg.error_area`), grouped by trial. The
dataset's ``meta["config"]`` is the twin's :class:`~assemblykit.sim.peg.PegConfig`, so a
model trained on it (``tune --per-episode 1``/``train``) runs on the same twin.

Example
-------
>>> ds = simulate_peg_slide(SlideConfig.quick(), "data/peg_slide.h5")   # doctest: +SKIP
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar

import numpy as np

from assemblykit.config import Config
from assemblykit.errors import ConfigError

__all__ = ["SlideConfig", "simulate_peg_slide", "slide_episode"]

#: twin episodes of the collection (the trials of ``assemble peg``, ``faults`` use others)
_EPISODE_BASE = 7_000_000


@dataclass
class SlideConfig(Config):
    """The sliding collection (``type = "peg-slide"`` in TOML).

    Parameters
    ----------
    trials : int, default 200
        Pressed slides (one twin episode each).
    error_mm : float, default 20
        Starts are drawn uniformly in ``±error_mm`` in x and y (seed 001's ±20 mm region).
    time_limit_s : float, default 10
        Longest trial; a trial also ends when the peg is inserted or the safety layer stops.
    window : int, default 10
        Samples per window (10 = 20 ms at 500 Hz: one cycle, the peg predictor's window).
    turn_cycles : int, default 40
        Cycles between two draws of the oracle's rotation.
    max_turn_deg : float, default 108
        The oracle's rotation is uniform in ``±max_turn_deg``: under 90° the slide still
        closes on the hole on average, so a trial passes the hole and then turns past it.
    contact_force_n : float, default 30
    max_force_n : float, default 40
        The safety layer's force limit during the collection.
    seed : int, default 0
    scene : dict
        :class:`~assemblykit.sim.peg.PegConfig` fields of the twin (default: PegConfig()).
    """

    config_type: ClassVar[str] = "peg-slide"

    trials: int = 200
    error_mm: float = 20.0
    time_limit_s: float = 10.0
    window: int = 10
    turn_cycles: int = 40
    max_turn_deg: float = 108.0
    contact_force_n: float = 30.0
    max_force_n: float = 40.0
    seed: int = 0
    scene: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        from assemblykit.control.strategies import _positive
        from assemblykit.sim.peg import PegConfig

        for name in ("trials", "window", "turn_cycles", "seed"):
            v = getattr(self, name)
            low = 0 if name == "seed" else 1
            if isinstance(v, bool) or not isinstance(v, int) or v < low:
                raise ConfigError(f"SlideConfig.{name} must be an int >= {low}, got {v!r}")
        names = ("error_mm", "time_limit_s", "contact_force_n", "max_force_n")
        _positive("SlideConfig", **{n: getattr(self, n) for n in names})
        for name in names:
            setattr(self, name, float(getattr(self, name)))
        v = self.max_turn_deg
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not 0 <= v <= 180:
            raise ConfigError(f"SlideConfig.max_turn_deg must be in [0, 180], got {v!r}")
        self.max_turn_deg = float(v)
        if self.contact_force_n >= self.max_force_n:
            raise ConfigError(
                f"SlideConfig: contact_force_n ({self.contact_force_n}) must be under "
                f"max_force_n ({self.max_force_n})"
            )
        if not isinstance(self.scene, dict):
            raise ConfigError(
                f"SlideConfig.scene must be a table of PegConfig fields, got {self.scene!r}"
            )
        self.scene = PegConfig.from_dict(self.scene).to_dict()  # checked, resolved

    def peg_config(self) -> Any:
        from assemblykit.sim.peg import PegConfig

        return PegConfig.from_dict(self.scene)

    @classmethod
    def quick(cls, **overrides: Any) -> SlideConfig:
        """A small run: 12 trials of at most 4 s."""
        kw: dict[str, Any] = dict(trials=12, time_limit_s=4.0)
        kw.update(overrides)
        return cls(**kw)


class _NoisyOracle:
    """The collection's predictor: the twin's true error, rotated (see the module docstring).

    It records every window it is given, with the true error of that cycle, as a predictor
    sees them."""

    kind = "regressor"

    def __init__(self, twin: Any, cfg: SlideConfig, rng: np.random.Generator):
        self.twin, self.cfg, self.rng = twin, cfg, rng
        self.window = cfg.window
        self.windows: list[np.ndarray] = []
        self.errors: list[np.ndarray] = []
        self._k = 0
        self._rot = np.eye(2)

    def __call__(self, history: Any, channel_names: Any) -> Any:
        from assemblykit.control.predictor import Prediction

        e = np.asarray(self.twin.true_error_mm(), dtype=float)
        self.windows.append(np.asarray(history, dtype=np.float32)[:, -self.window :].copy())
        self.errors.append(e.copy())
        if self._k % self.cfg.turn_cycles == 0:
            a = math.radians(self.rng.uniform(-self.cfg.max_turn_deg, self.cfg.max_turn_deg))
            self._rot = np.array([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]])
        self._k += 1
        return Prediction("regressor", error_mm=self._rot @ e)


def slide_episode(params: dict[str, Any]) -> Any:
    """One pressed slide on the twin; its windows as a :class:`~assemblykit.data.Dataset`."""
    from assemblykit.control._loop import run_strategy
    from assemblykit.control.safety import SafetyLimits
    from assemblykit.control.twin_robot import PegTwinRobot
    from assemblykit.registry import STRATEGIES

    cfg = SlideConfig.from_dict(params["config"])
    pcfg = cfg.peg_config()
    twin = PegTwinRobot(
        pcfg, episode=params["episode"], start_mm=tuple(params["start_mm"]),
        max_seconds=cfg.time_limit_s + 2.0, history_samples=max(512, cfg.window),
    )  # fmt: skip
    rng = np.random.default_rng(np.random.SeedSequence([cfg.seed, 6, params["trial"]]))
    oracle = _NoisyOracle(twin, cfg, rng)
    strategy = STRATEGIES.create(
        "search-and-insert", contact_force_n=cfg.contact_force_n, predictor=oracle
    )
    run_strategy(
        twin, strategy, limits=SafetyLimits(max_force_n=cfg.max_force_n),
        time_limit_s=cfg.time_limit_s,
    )  # fmt: skip
    return _windows(cfg, oracle.windows, oracle.errors, params["trial"])


def _windows(cfg: SlideConfig, windows: list, errors: list, trial: int) -> Any:
    """The collection's Dataset of ``windows`` (each (20, window)) and their true errors."""
    from assemblykit.data import Dataset
    from assemblykit.sim.peg import AREA_NAMES, EQ1_CHANNELS, EQ1_UNITS, error_area

    pcfg = cfg.peg_config()
    k = len(windows)
    X = np.stack(windows) if k else np.zeros((0, len(EQ1_CHANNELS), cfg.window), np.float32)
    err = np.asarray(errors, dtype=np.float32).reshape(k, 2)
    return Dataset(
        X=X.astype(np.float32),
        y=error_area(err, pcfg.center_radius_mm).astype(np.int64) if k else np.zeros(0, np.int64),
        class_names=AREA_NAMES,
        targets=err,
        target_names=("error_x", "error_y"),
        target_units=("mm", "mm"),
        groups=np.full(k, trial, np.int64),
        channel_names=EQ1_CHANNELS,
        channel_units=EQ1_UNITS,
        sample_rate=pcfg.record_hz,
        meta=_meta(cfg),
    )


def _meta(cfg: SlideConfig) -> dict[str, Any]:
    from assemblykit.sim.peg import _meta as peg_meta

    meta = peg_meta(cfg.peg_config())
    meta.update(
        collection=cfg.to_dict(),
        sample=(
            f"sliding window: the {cfg.window} samples a predictor sees in one search cycle "
            f"of search-and-insert under {cfg.contact_force_n:g} N, labelled with the true error"
        ),
    )
    return meta


def simulate_peg_slide(
    config: SlideConfig | None = None,
    out: str | Path | None = None,
    *,
    workers: int | str = 1,
    ray_address: str | None = None,
    progress: bool = True,
) -> Any:
    """Run the sliding collection; returns its Dataset ``(n, 20, window)`` (see the module).

    With ``out`` the file is written through :func:`assemblykit.sim.record.run_episodes`:
    resumable after an interruption, the same bytes for any ``workers``.
    """
    from assemblykit.data import Dataset, load_dataset
    from assemblykit.sim.record import run_episodes

    cfg = config if config is not None else SlideConfig()
    if not isinstance(cfg, SlideConfig):
        raise ConfigError(
            f"simulate_peg_slide: config must be a SlideConfig, got {type(cfg).__name__}"
        )
    rng = np.random.default_rng(np.random.SeedSequence([cfg.seed, 5]))
    starts = rng.uniform(-cfg.error_mm, cfg.error_mm, size=(cfg.trials, 2))
    d = cfg.to_dict()
    params = [
        {"config": d, "trial": i, "episode": _EPISODE_BASE + cfg.seed * 10_000 + i,
         "start_mm": starts[i].tolist()}
        for i in range(cfg.trials)
    ]  # fmt: skip
    template = _windows(cfg, [], [], 0)  # the file header: no sample yet
    results = run_episodes(
        slide_episode, params, out=out, template=template if out is not None else None,
        keys=[f"slide{i:06d}" for i in range(cfg.trials)], workers=workers,
        ray_address=ray_address, progress=progress, description="peg slides",
    )  # fmt: skip
    if out is not None:
        return load_dataset(out)
    ds = Dataset.concat(results)
    ds.meta = _meta(cfg)
    return ds
