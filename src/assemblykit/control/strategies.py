"""Assembly strategies: search-and-insert (seed 001 §3.2, §4.4) and model-free baselines.

Every strategy is a controller in LeRobot's style: :meth:`reset` before a trial, then
:meth:`select_action` once per control cycle (``cycle_s``, 20 ms as in seed 001) with an
observation dict (see :func:`assemblykit.control.trials.observe`)::

    obs = {"time": float, "pose": (6,), "wrench": (6,), "tau_ext": (7,), "tau_in": (7,),
           "history": (channels, history_samples) or None, "channel_names": tuple}

and returns an :class:`Action`: a relative TCP move [mm] for this cycle, or ``done``. A
strategy states how much sensor history it needs (``history_samples``); the runner fetches
that much. Strategies never talk to a robot themselves: the runner passes their moves
through the safety layer (:class:`~assemblykit.control.safety.SafeRobot`).

The peg strategies share one phase machine (:class:`ForceSearch`):

``approach``
    descend at ``descent_speed_mm_s`` until the tared ``Fz`` reaches ``contact_force_n``
    (30 N);
``search``
    every cycle move in the plate plane (what differs between strategies) while a
    force loop holds ``Fz`` at 30 N: ``dz = gain * (Fz - 30 N)``, at most ``max_dz_mm``;
``insert``
    a drop of ``Fz`` below ``drop_fraction * contact_force_n`` together with the TCP
    sinking ``drop_depth_mm`` below the contact height means the hole is found (a force
    drop alone can be a stick-slip bounce):
    descend at ``insert_speed_mm_s`` to ``target_depth_mm`` below the plate surface; if the
    force builds up again before any depth is gained, go back to ``search``;
``blocked``
    the insert gained depth, then stalled: ``Fz`` at or above the search force for
    ``stall_cycles`` cycles without another 0.05 mm of depth. The peg is on the hole's
    bottom above the believed target (a depth misjudged, e.g. a calibration error) or
    wedged in the bore; pressing on gains nothing and loads the jam. The strategy lifts
    until ``Fz`` is under ``approach_slow_n`` and ends the trial unsuccessfully (the
    loop's status ``"blocked"``).

A trial succeeds when the TCP is ``target_depth_mm`` below the surface (in any phase).

Two guards of our own keep the force loop away from the safety layer's limit (both in
:meth:`ForceSearch.select_action`, for every phase): a **following-error gate** shortens
downward commands while the arm has not yet executed the previous ones (a late command
stream made the 30 N loop oscillate up to the 40 N stop), and a **lateral yield** gives
the XY target way when the peg is caught on an edge (a lateral spring of 24-30 N, not
``Fz``, carried ``|F|`` to the limit without any fault).

Search moves
------------
- :class:`SearchAndInsert` (learned): a classifier's error area gives the direction
  (``step_mm`` against the error direction; seed 001's 8 areas); a regressor's error vector
  gives the move ``-gain * e`` (its length capped at ``max_step_mm``, the strategy's own
  speed limit, below the safety layer's). When the model says the peg is at the hole (class
  ``center``, or a predicted error below ``fine_radius_mm``) but no drop comes, a fine
  Archimedean spiral around that point covers the model's residual error.
- :class:`SpiralSearch`: the classic model-free spiral from the contact point.
- :class:`StraightDescent`: press straight down where the peg is; succeeds only if the
  start error is inside the chamfer's capture range.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from assemblykit.errors import ConfigError
from assemblykit.registry import STRATEGIES

__all__ = [
    "AREA_CORRECTION",
    "Action",
    "ForceSearch",
    "SearchAndHop",
    "SearchAndInsert",
    "Spiral",
    "SpiralSearch",
    "StraightDescent",
]

PHASES = ("approach", "search", "insert", "blocked", "done")
#: Depth an insert must add to count as progress [mm] (false drop and stall tests).
_DEPTH_GAIN_MM = 0.05

# Error areas of the peg dataset (assemblykit.sim.peg.AREA_NAMES: 45-degree sectors of the
# error direction e = peg - hole, E = +x, counter-clockwise); the correcting move is -e.
_SECTORS = ("E", "NE", "N", "NW", "W", "SW", "S", "SE")
AREA_CORRECTION: dict[str, np.ndarray] = {
    name: -np.array([math.cos(k * math.pi / 4), math.sin(k * math.pi / 4)])
    for k, name in enumerate(_SECTORS)
}


@dataclass
class Action:
    """One cycle's command.

    Attributes
    ----------
    move_mm : ndarray of shape (3,)
        Relative TCP move (dx, dy, dz) [mm].
    done : bool
        The strategy has finished (target depth reached).
    phase : str
        The phase that produced the action.
    """

    move_mm: np.ndarray = field(default_factory=lambda: np.zeros(3))
    done: bool = False
    phase: str = ""


class Spiral:
    """Archimedean spiral ``r = pitch * theta / 2 pi`` walked at constant path speed.

    :meth:`next` gives the relative move of one cycle (``speed * cycle`` along the path).
    """

    def __init__(self, pitch_mm: float, step_mm: float):
        self.pitch = float(pitch_mm)
        self.step = float(step_mm)
        self.theta = 0.0
        self.pos = np.zeros(2)

    def next(self) -> np.ndarray:
        b = self.pitch / (2 * math.pi)
        # dtheta from the arc length element ds = b sqrt(1 + theta^2) dtheta
        self.theta += self.step / (b * math.sqrt(1.0 + self.theta**2))
        r = b * self.theta
        new = np.array([r * math.cos(self.theta), r * math.sin(self.theta)])
        move, self.pos = new - self.pos, new
        return move


def _positive(owner: str, **values: Any) -> None:
    for name, v in values.items():
        if (
            isinstance(v, bool)
            or not isinstance(v, (int, float))
            or not v > 0
            or not math.isfinite(v)
        ):
            raise ConfigError(f"{owner}: {name} must be a finite number > 0, got {v!r}")


class ForceSearch:
    """The approach / search / insert phase machine of seed 001 (subclasses move in XY).

    Parameters
    ----------
    contact_force_n : float, default 30
        Force that ends the approach and is held during the search (seed 001).
    descent_speed_mm_s : float, default 5
    insert_speed_mm_s : float, default 5
    target_depth_mm : float, default 2.5
        Depth below the plate surface (task frame z = 0) that counts as inserted.
    drop_fraction : float, default 0.5
        ``Fz`` below this fraction of ``contact_force_n`` during the search = hole found.
    search_force_n : float, optional
        Force held while moving in the search (default ``contact_force_n``, seed 001's
        30 N); lower it for parts that must not be loaded that hard while sliding.
    approach_slow_n, approach_slow_mm_s : float, default 2, 2.5
        Below the contact force, once ``Fz`` exceeds ``approach_slow_n``, descend at the
        slower speed (the force then rises 1 N per 20 ms cycle, not 2 N).
    drop_depth_mm : float, default 0.3
        How far below the contact height the TCP must be for a force drop to count.
    force_gain_mm_per_n : float, default 0.02
        Search force loop: ``dz = gain * (Fz - contact_force_n)``.
    max_dz_mm : float, default 0.1
        Largest z correction per cycle in the search.
    cycle_s : float, default 0.02
        Control cycle (seed 001: 20 ms).
    backoff_force_n : float, default 36
        Compliance of the strategy itself: a cycle that starts with ``|F|`` above this
        makes no lateral move and lifts by ``max_dz_mm`` (a peg caught on the hole's edge
        while sliding, or jammed, is relieved before the safety layer's 40 N stop).
    search_region_mm : float, default 25
        Half width of the square around the nominal hole (task frame origin) that the
        strategy searches: a move whose target lies outside is shortened to the region's
        edge. The hole lies within the part's placement tolerance, so a model that points
        further away is wrong; the safety layer's workspace limit stays the last line.
    max_following_mm : float or None, default 0.15
        Following-error gate (our addition): while touching (``Fz >= approach_slow_n``), a
        downward command is shortened so that the downward motion commanded but not yet
        executed stays within this bound; None turns the gate off. What is executed is
        read from the measured pose: under a press the TCP sits ``Fz *
        arm_compliance_mm_per_n`` above the arm's target, so ``z - Fz * compliance`` is
        the target the arm has reached and the strategy's own integral of its z commands
        (``cmd_z``) is the target it asked for. Without it a late command stream (100 ms of
        actuator lag is five 20 ms cycles) makes the 30 N force loop unstable: the force
        swung 22-36 N and single samples passed the 40 N limit (``assemblykit faults``). The
        gate also skips the downward steps that one-sample contact chatter (a 30 N press
        reading 4 N) asked for. In the unfaulted loop the commanded-but-unexecuted motion
        in contact is within about 0.1 mm, below the bound.
    arm_compliance_mm_per_n : float, default 0.05
        The arm's Cartesian compliance (the twin's impedance: 20 N/mm); for a stiff
        position-controlled arm set it to the measured deflection per newton.
    max_lateral_force_n : float or None, default 20
        Lateral yield (our addition): a cycle that starts with ``|(Fx, Fy)|`` above this
        makes no search move; instead the XY target yields along the contact's push by
        ``(|Fxy| - max_lateral_force_n / 2) * arm_compliance_mm_per_n`` (at most
        ``max_yield_mm``), which releases most of the arm's lateral spring. Sliding on the
        plate under 30 N costs 4.5-10.5 N of friction on the twin (friction 0.15-0.35), a
        peg caught on the hole's chamfer while the search drives on 24-30 N: that lateral
        spring, not ``Fz``, took ``|F|`` to 38-40 N in ``assemblykit faults`` trials without
        any fault (``Fz`` was 23 N). None turns it off.
    max_yield_mm : float, default 0.5
    insert_lateral_force_n : float or None, default 5
        Insert compliance (our addition): in the insert, where the peg is in the hole and
        any lateral force is a wall pushing back on the arm's XY target, the lateral yield
        starts at this force instead of ``max_lateral_force_n`` (the same move: along the
        push by ``(|Fxy| - insert_lateral_force_n / 2) * arm_compliance_mm_per_n``, at most
        ``max_yield_mm``), so the insert does not keep a wall loaded. A peg that dropped in
        off centre slid down a wall at 15-17 N and was held on the floor at 30 N with that
        lateral spring still loaded; the wall contact letting go moved the load within one
        2 ms sample and the true ``Fz`` jumped 30.6 -> 40.6 N, ``|F|`` 35 -> 42 N, a limit
        violation (``assemblykit faults --strategy search-and-hop``, calibration-drift 1,
        trial 30: the believed depth 1 mm short, so the floor read as 2 mm deep). None
        leaves the insert to ``max_lateral_force_n``. A search cycle in the hole's mouth
        (more than ``drop_depth_mm`` below the contact height while ``Fz`` has not yet
        dropped: the peg on the hole's chamfer, whose push points to the hole) yields the
        same way. Before, the search held the peg there at Fz 22-28 N with the chamfer
        pushing back at 20-21 N, just under the search's 20 N yield, until one 2 ms load
        shift took the true ``|F|`` 35.5 -> 43.3 N (``assemblykit faults --strategy
        search-and-insert``, slide-trained model, actuator lag 1, trial 70).

    In the insert (and in the mouth) a yield waits for the yields before it: what of the XY
    motion commanded along the push is not yet executed counts against ``max_yield_mm``
    (the executed target read from the measured pose as the following-error gate reads z:
    ``xy - Fxy * arm_compliance_mm_per_n``; the strategy's own integral of its XY commands
    is ``cmd_xy``), and a cycle with nothing left to give holds still. Without it, 100 ms of
    actuator lag (five 20 ms cycles) turned the insert's 5 N yield into an oscillation: five
    0.5 mm yields in flight drove the peg across the 0.2 mm clearance into the opposite wall
    (``Fx`` -12 -> +37 -> -30 N) and the spiral's success under lag 1 fell 0.74 -> 0.42,
    every lost trial a force stop (``assemblykit faults --strategy spiral``). The search's
    yields (on the plate, away from an edge, nothing to overshoot into) are not gated: gated,
    one 0.5 mm yield per lag left the spiral driving back into the edge at 15-19 N beside
    the 30 N press, and lag 0.5 lost 15 of 90 successes to force stops.
    stall_cycles : int or None, default 10
        Insert stall (our addition): this many insert cycles at ``Fz >= search_force_n``
        without 0.05 mm more depth end the trial as ``blocked`` (after unloading); None
        holds the press until the time limit. Under a 1 mm calibration error the believed
        target lies below the hole's floor, and pressing 30-36 N into the floor with a 16 N
        lateral wall contact, one wall contact's release moved the load within one 1 ms
        physics step and the true ``|F|`` jumped 36 -> 43 N (``assemblykit faults
        --strategy search-and-hop``, calibration-drift 1): no reaction at the control rate
        catches that, only not pressing on into a stall does.

    An insert cycle that starts at ``Fz >= search_force_n`` (after the insert gained depth;
    before, it is a false drop and the search resumes) runs the search's force loop instead
    of pressing on: an insert is never loaded harder than the search. Before (session 10),
    the insert's 5 mm/s into a floor or a jam took ``Fz`` on to ``backoff_force_n`` within
    the stall count, and at 36 N a contact letting go within one 2 ms sample reached a true
    39.7 N, 0.3 N under the limit (``assemblykit faults --strategy straight-descent
    --error-mm 0.5 --time-limit 5``, calibration-drift 1, trial 87: 36.3 -> 39.7 N in one
    sample, then 0.4 N).
    """

    name = "force-search"
    history_samples = 0

    def __init__(
        self,
        *,
        contact_force_n: float = 30.0,
        descent_speed_mm_s: float = 5.0,
        insert_speed_mm_s: float = 5.0,
        target_depth_mm: float = 2.5,
        drop_fraction: float = 0.5,
        search_force_n: float | None = None,
        approach_slow_n: float = 2.0,
        approach_slow_mm_s: float = 2.5,
        drop_depth_mm: float = 0.3,
        force_gain_mm_per_n: float = 0.02,
        max_dz_mm: float = 0.1,
        cycle_s: float = 0.02,
        search_region_mm: float = 25.0,
        backoff_force_n: float = 36.0,
        max_following_mm: float | None = 0.15,
        arm_compliance_mm_per_n: float = 0.05,
        max_lateral_force_n: float | None = 20.0,
        max_yield_mm: float = 0.5,
        insert_lateral_force_n: float | None = 5.0,
        stall_cycles: int | None = 10,
    ):
        _positive(
            type(self).__name__, contact_force_n=contact_force_n, search_region_mm=search_region_mm,
            backoff_force_n=backoff_force_n,
            descent_speed_mm_s=descent_speed_mm_s, insert_speed_mm_s=insert_speed_mm_s,
            target_depth_mm=target_depth_mm, drop_depth_mm=drop_depth_mm, force_gain_mm_per_n=force_gain_mm_per_n,
            max_dz_mm=max_dz_mm, cycle_s=cycle_s,
        )  # fmt: skip
        if not 0 < drop_fraction < 1:
            raise ConfigError(
                f"{type(self).__name__}: drop_fraction must be in (0, 1), got {drop_fraction!r}"
            )
        self.contact_force_n = float(contact_force_n)
        self.descent_speed_mm_s = float(descent_speed_mm_s)
        self.insert_speed_mm_s = float(insert_speed_mm_s)
        self.target_depth_mm = float(target_depth_mm)
        self.drop_fraction = float(drop_fraction)
        self.drop_depth_mm = float(drop_depth_mm)
        if search_force_n is not None:
            _positive(type(self).__name__, search_force_n=search_force_n)
        self.search_force_n = (
            float(search_force_n) if search_force_n is not None else self.contact_force_n
        )
        _positive(
            type(self).__name__,
            approach_slow_n=approach_slow_n,
            approach_slow_mm_s=approach_slow_mm_s,
        )
        self.approach_slow_n = float(approach_slow_n)
        self.approach_slow_mm_s = float(approach_slow_mm_s)
        self.force_gain_mm_per_n = float(force_gain_mm_per_n)
        self.max_dz_mm = float(max_dz_mm)
        self.cycle_s = float(cycle_s)
        self.search_region_mm = float(search_region_mm)
        self.backoff_force_n = float(backoff_force_n)
        if max_following_mm is not None:
            _positive(type(self).__name__, max_following_mm=max_following_mm)
        if isinstance(arm_compliance_mm_per_n, bool) or not (
            isinstance(arm_compliance_mm_per_n, (int, float))
            and math.isfinite(arm_compliance_mm_per_n)
            and arm_compliance_mm_per_n >= 0
        ):
            raise ConfigError(
                f"{type(self).__name__}: arm_compliance_mm_per_n must be a finite number >= 0, "
                f"got {arm_compliance_mm_per_n!r}"
            )
        if max_lateral_force_n is not None:
            _positive(type(self).__name__, max_lateral_force_n=max_lateral_force_n)
        if insert_lateral_force_n is not None:
            _positive(type(self).__name__, insert_lateral_force_n=insert_lateral_force_n)
        _positive(type(self).__name__, max_yield_mm=max_yield_mm)
        self.insert_lateral_force_n = (
            None if insert_lateral_force_n is None else float(insert_lateral_force_n)
        )
        self.max_lateral_force_n = (
            None if max_lateral_force_n is None else float(max_lateral_force_n)
        )
        self.max_yield_mm = float(max_yield_mm)
        if stall_cycles is not None and (
            isinstance(stall_cycles, bool) or not isinstance(stall_cycles, int) or stall_cycles < 1
        ):
            raise ConfigError(
                f"{type(self).__name__}: stall_cycles must be an int >= 1 or None, got {stall_cycles!r}"
            )
        self.stall_cycles = stall_cycles
        self.max_following_mm = None if max_following_mm is None else float(max_following_mm)
        self.arm_compliance_mm_per_n = float(arm_compliance_mm_per_n)
        self.reset()

    def reset(self) -> None:
        """Forget the previous trial."""
        self.phase = "approach"
        self.contact_z: float | None = None
        self.insert_z: float | None = None
        self.n_drops = 0
        self.n_backoffs = 0
        self.n_gated = 0  # cycles whose downward command the following-error gate shortened
        self.n_yields = 0  # cycles of lateral yield (max_lateral_force_n)
        self.insert_best_z: float | None = None  # deepest z of the current insert
        self.n_stalled = 0  # insert cycles at the search force without new depth
        self.cmd_z: float | None = None  # the strategy's own integral of its z commands
        self.cmd_xy: np.ndarray | None = None  # ... and of its XY commands
        self.n_yields_held = 0  # yield cycles that waited for an earlier yield in flight
        self._reset_search()

    def _reset_search(self) -> None:
        """Subclass hook: clear the search state."""

    def search_move(self, obs: dict[str, Any]) -> np.ndarray:
        """The XY move of one search cycle [mm] (subclasses)."""
        return np.zeros(2)

    def select_action(self, obs: dict[str, Any]) -> Action:
        """The move for this cycle from the observation (see the module docstring)."""
        if self.cmd_z is None:
            self.cmd_z = float(obs["pose"][2])
        if self.cmd_xy is None:
            self.cmd_xy = np.array(obs["pose"][:2], dtype=float)
        action = self._action(obs)
        if action.done:
            return action
        phase = action.phase
        if (
            phase == "search"
            and self.contact_z is not None
            and float(obs["pose"][2]) < self.contact_z - self.drop_depth_mm
        ):
            phase = "insert"  # in the hole's mouth (on its chamfer): yield as the insert does
        give = self._lateral_yield(obs, phase)
        if float(np.linalg.norm(np.asarray(obs["wrench"][:3], dtype=float))) > self.backoff_force_n:
            xy = give if give is not None else np.zeros(2)
            action.move_mm = np.array([xy[0], xy[1], self.max_dz_mm])
            self.n_backoffs += 1
            self.cmd_z += self.max_dz_mm
            self._add_xy(xy)
            return action
        if give is not None:
            action.move_mm = np.array([give[0], give[1], float(action.move_mm[2])])
            return self._finish(obs, action)
        # keep the XY target inside the search region (NaN passes on to the safety layer)
        xy = np.asarray(obs["pose"][:2], dtype=float)
        r = self.search_region_mm
        move = action.move_mm
        target = np.clip(xy + move[:2], -r, r)
        inside = np.abs(xy) <= r  # already outside (a start error): only moves back count
        move[:2] = np.where(inside | (np.abs(target) < np.abs(xy)), target - xy, move[:2])
        return self._finish(obs, action)

    def _finish(self, obs: dict[str, Any], action: Action) -> Action:
        self._gate(obs, action.move_mm)
        if math.isfinite(float(action.move_mm[2])):
            self.cmd_z += float(action.move_mm[2])
        self._add_xy(action.move_mm[:2])
        return action

    def _add_xy(self, xy: Any) -> None:
        xy = np.asarray(xy, dtype=float)
        if self.cmd_xy is not None and np.all(np.isfinite(xy)):
            self.cmd_xy = self.cmd_xy + xy

    def _lateral_yield(self, obs: dict[str, Any], phase: str = "") -> np.ndarray | None:
        """The XY move of a lateral yield (``max_lateral_force_n``, in the insert
        ``insert_lateral_force_n``), or None."""
        limits = [self.max_lateral_force_n]
        if phase == "insert":
            limits.append(self.insert_lateral_force_n)
        limits = [v for v in limits if v is not None]
        if not limits:
            return None
        limit = min(limits)
        fxy = np.asarray(obs["wrench"][:2], dtype=float)
        n = float(np.hypot(fxy[0], fxy[1]))
        if not n > limit:  # NaN: the safety layer's
            return None
        self.n_yields += 1
        u = fxy / n
        give = min(self.max_yield_mm, (n - 0.5 * limit) * self.arm_compliance_mm_per_n)
        if phase == "insert" and self.cmd_xy is not None:  # earlier yields still in flight count
            reached = np.asarray(obs["pose"][:2], dtype=float) - fxy * self.arm_compliance_mm_per_n
            in_flight = float(np.dot(self.cmd_xy - reached, u))
            if math.isfinite(in_flight):
                left = max(0.0, self.max_yield_mm - in_flight)
                if left < give:
                    give = left
                    self.n_yields_held += 1
        return u * give

    def _gate(self, obs: dict[str, Any], move: np.ndarray) -> None:
        """The following-error gate (``max_following_mm``) on ``move`` (in place)."""
        fz = float(obs["wrench"][2])
        dz = float(move[2])
        if self.max_following_mm is None or not dz < 0 or not fz >= self.approach_slow_n:
            return  # NaN commands pass on to the safety layer
        reached = float(obs["pose"][2]) - fz * self.arm_compliance_mm_per_n
        in_flight = reached - float(self.cmd_z)  # > 0: downward motion not yet executed
        allowed = max(0.0, self.max_following_mm - in_flight)
        if -dz > allowed:
            move[2] = -allowed
            self.n_gated += 1

    def _stalled(self, z: float, fz: float) -> bool:
        """Count an insert cycle towards the stall (``stall_cycles``); True: stalled."""
        if self.insert_best_z is None or z < self.insert_best_z - _DEPTH_GAIN_MM:
            self.insert_best_z, self.n_stalled = z, 0
            return False
        if fz >= self.search_force_n:
            self.n_stalled += 1
        return self.stall_cycles is not None and self.n_stalled >= self.stall_cycles

    def _action(self, obs: dict[str, Any]) -> Action:
        z = float(obs["pose"][2])
        fz = float(obs["wrench"][2])
        if z <= -self.target_depth_mm:
            self.phase = "done"
            return Action(np.zeros(3), done=True, phase="done")
        if self.phase == "approach":
            if fz >= self.contact_force_n:
                self.phase, self.contact_z = "search", z
            elif z < -self.drop_depth_mm:  # fell into the hole without ever pressing: it is found
                self.phase, self.insert_z = "insert", z
            else:
                v = (
                    self.approach_slow_mm_s
                    if fz >= self.approach_slow_n
                    else self.descent_speed_mm_s
                )
                return Action(np.array([0.0, 0.0, -v * self.cycle_s]), phase="approach")
        if self.phase == "insert":
            if fz >= self.search_force_n and z >= (self.insert_z or 0.0) - _DEPTH_GAIN_MM:
                self.phase = "search"  # blocked before gaining depth: a false drop
                self.insert_best_z, self.n_stalled = None, 0
            elif self._stalled(z, fz):
                self.phase = "blocked"
            elif fz >= self.search_force_n:  # held at the search force, not pressed harder
                return Action(np.array([0.0, 0.0, self._force_dz(fz)]), phase="insert")
            else:
                return Action(
                    np.array([0.0, 0.0, -self.insert_speed_mm_s * self.cycle_s]), phase="insert"
                )
        if self.phase == "blocked":  # unload, then end without success
            if fz < self.approach_slow_n:
                return Action(np.zeros(3), done=True, phase="blocked")
            return Action(np.array([0.0, 0.0, self.max_dz_mm]), phase="blocked")
        # search
        dropped = z < (self.contact_z if self.contact_z is not None else 0.0) - self.drop_depth_mm
        if fz < self.drop_fraction * self.search_force_n and dropped:
            self.phase, self.insert_z = "insert", z
            self.n_drops += 1
            return Action(
                np.array([0.0, 0.0, -self.insert_speed_mm_s * self.cycle_s]), phase="insert"
            )
        xy = np.asarray(self.search_move(obs), dtype=float)
        return Action(np.array([xy[0], xy[1], self._force_dz(fz)]), phase="search")

    def _force_dz(self, fz: float) -> float:
        """The force loop's z move: ``gain * (Fz - search_force_n)``, within ``max_dz_mm``."""
        return float(
            np.clip(
                self.force_gain_mm_per_n * (fz - self.search_force_n),
                -self.max_dz_mm,
                self.max_dz_mm,
            )
        )


class StraightDescent(ForceSearch):
    """Model-free baseline: press straight down at the start point (no lateral search)."""

    name = "straight-descent"


class SpiralSearch(ForceSearch):
    """Model-free baseline: Archimedean spiral around the contact point while holding 30 N.

    Parameters
    ----------
    pitch_mm : float, default 1.0
        Distance between turns; below the capture width of the chamfered hole (2 x (0.1 mm
        clearance + 0.5 mm chamfer) for the default peg) so no hole position is skipped.
    speed_mm_s : float, default 5
        Path speed (faster sliding makes stick-slip force spikes on the twin).
    **kwargs
        :class:`ForceSearch` parameters.
    """

    name = "spiral"

    def __init__(self, *, pitch_mm: float = 1.0, speed_mm_s: float = 5.0, **kwargs: Any):
        _positive("SpiralSearch", pitch_mm=pitch_mm, speed_mm_s=speed_mm_s)
        self.pitch_mm = float(pitch_mm)
        self.speed_mm_s = float(speed_mm_s)
        super().__init__(**kwargs)

    def _reset_search(self) -> None:
        self.spiral = Spiral(self.pitch_mm, self.speed_mm_s * self.cycle_s)

    def search_move(self, obs: dict[str, Any]) -> np.ndarray:
        return self.spiral.next()


class SearchAndInsert(ForceSearch):
    """Learned search-and-insert (seed 001 §3.2, §4.4) driven by a :class:`Predictor`.

    The predictor is asked every search cycle while the pressed peg slides. A model trained
    on static 30 N holds (seed 001's collection, ``simulate peg``) reads those windows badly:
    on the twin the median prediction error while sliding was 14-21 mm from ±20 mm starts
    against 4-6 mm at rest, and the level-0 success of ``assemblykit faults`` was 0.20 against
    0.70 for :class:`SearchAndHop` with the same model (benchmarks/faults/README.md). Use
    this strategy with a model trained on windows recorded while sliding
    (:mod:`assemblykit.control.slide`, ``assemblykit simulate peg-slide``), or SearchAndHop.

    Parameters
    ----------
    predictor : Predictor
        A classifier of the error areas or a regressor of the error vector [mm].
    step_mm : float, default 0.1
        Classifier: move per cycle against the predicted error direction (5 mm/s).
    gain : float, default 0.7
        Regressor: fraction of the predicted error corrected per cycle.
    max_step_mm : float, default 0.1
        Regressor: longest move per cycle (the strategy's speed limit, 5 mm/s: sliding a
        pressed peg faster makes stick-slip spikes above 40 N on the twin).
    fine_radius_mm : float, default 1.0
        Regressor: a predicted error shorter than this starts the fine spiral.
    fine_pitch_mm, fine_speed_mm_s : float, default 0.8, 5
        The fine spiral around the point the model calls the hole.
    **kwargs
        :class:`ForceSearch` parameters.
    """

    name = "search-and-insert"

    def __init__(
        self,
        predictor: Any,
        *,
        step_mm: float = 0.1,
        gain: float = 0.7,
        max_step_mm: float = 0.1,
        fine_radius_mm: float = 1.0,
        fine_pitch_mm: float = 0.8,
        fine_speed_mm_s: float = 5.0,
        **kwargs: Any,
    ):
        _positive(
            type(self).__name__, step_mm=step_mm, gain=gain, max_step_mm=max_step_mm,
            fine_radius_mm=fine_radius_mm, fine_pitch_mm=fine_pitch_mm,
            fine_speed_mm_s=fine_speed_mm_s,
        )  # fmt: skip
        self.predictor = predictor
        self.step_mm = float(step_mm)
        self.gain = float(gain)
        self.max_step_mm = float(max_step_mm)
        self.fine_radius_mm = float(fine_radius_mm)
        self.fine_pitch_mm = float(fine_pitch_mm)
        self.fine_speed_mm_s = float(fine_speed_mm_s)
        self.history_samples = int(predictor.window)
        super().__init__(**kwargs)

    def _reset_search(self) -> None:
        self.fine: Spiral | None = None
        self.last_prediction = None

    def _fine_step(self) -> np.ndarray:
        if self.fine is None:
            self.fine = Spiral(self.fine_pitch_mm, self.fine_speed_mm_s * self.cycle_s)
        return self.fine.next()

    def search_move(self, obs: dict[str, Any]) -> np.ndarray:
        pred = self.predictor(obs["history"], obs["channel_names"])
        self.last_prediction = pred
        if pred.kind == "classifier":
            if pred.label is None:  # non-finite output: the safety layer stops the NaN move
                return np.full(2, np.nan)
            if pred.label not in AREA_CORRECTION:  # "center": the peg is at the hole
                return self._fine_step()
            self.fine = None
            return self.step_mm * AREA_CORRECTION[pred.label]
        e = np.asarray(pred.error_mm, dtype=float)[:2]
        length = float(np.hypot(e[0], e[1]))
        if length < self.fine_radius_mm:  # NaN is not < r: it goes on to the safety layer
            return self._fine_step()
        self.fine = None
        move = -self.gain * e
        scale = (
            self.max_step_mm / (self.gain * length)
            if self.gain * length > self.max_step_mm
            else 1.0
        )
        return move * scale


class SearchAndHop(SearchAndInsert):
    """Learned search that predicts at rest and moves in free air (a twin-robust variant).

    Each search round: hold ``contact_force_n`` still for ``settle_cycles`` (the window the
    model sees is then a static 30 N press, exactly the collection's hold), average the
    predictions of the last ``average_cycles`` cycles, lift
    ``hop_clearance_mm`` above the contact height, move the predicted correction at
    ``hop_speed_mm_s`` through the air, press again (fast, then slow below the contact
    force). A regressor's move is ``-gain * e``; a classifier's is ``hop_mm`` against the
    predicted direction, halved whenever the direction turns back (a bisection of the
    error). When the model calls the peg at the hole, the fine spiral of
    :class:`SearchAndInsert` slides at ``search_force_n``. Parameters as
    :class:`SearchAndInsert` plus the ones named here (defaults: 8 and 5 cycles, 0.5 mm,
    20 mm/s, hop 4 mm, gain 1.0); the fine spiral ends at ``fine_max_radius_mm`` (3 mm) and a new
    prediction is made.
    """

    name = "search-and-hop"

    def __init__(
        self,
        predictor: Any,
        *,
        settle_cycles: int = 8,
        average_cycles: int = 5,
        hop_clearance_mm: float = 0.5,
        hop_speed_mm_s: float = 20.0,
        hop_mm: float = 4.0,
        min_hop_mm: float = 0.5,
        fine_max_radius_mm: float = 3.0,
        gain: float = 1.0,
        **kwargs: Any,
    ):
        _positive("SearchAndHop", hop_clearance_mm=hop_clearance_mm, hop_speed_mm_s=hop_speed_mm_s,
                  hop_mm=hop_mm, min_hop_mm=min_hop_mm)  # fmt: skip
        if not isinstance(settle_cycles, int) or settle_cycles < 1:
            raise ConfigError(
                f"SearchAndHop: settle_cycles must be an int >= 1, got {settle_cycles!r}"
            )
        if not isinstance(average_cycles, int) or not 1 <= average_cycles <= settle_cycles:
            raise ConfigError(
                f"SearchAndHop: average_cycles must be an int in [1, settle_cycles], got {average_cycles!r}"
            )
        self.settle_cycles = settle_cycles
        self.average_cycles = average_cycles
        self.hop_clearance_mm = float(hop_clearance_mm)
        self.hop_speed_mm_s = float(hop_speed_mm_s)
        self.hop_mm = float(hop_mm)
        self.min_hop_mm = float(min_hop_mm)
        self.fine_max_radius_mm = float(fine_max_radius_mm)
        super().__init__(predictor, gain=gain, **kwargs)

    def _reset_search(self) -> None:
        super()._reset_search()
        self.stage = "settle"
        self.count = 0
        self.pending = np.zeros(2)
        self.hop = self.hop_mm
        self.last_dir: np.ndarray | None = None
        self.hops = 0

    def _action(self, obs: dict[str, Any]) -> Action:
        action = self._hop_action(obs) if self.phase == "search" else None
        return action if action is not None else super()._action(obs)

    def search_move(self, obs: dict[str, Any]) -> np.ndarray:
        """Fine stage: slide the spiral up to ``fine_max_radius_mm``, then predict again."""
        move = self._fine_step()
        if float(np.hypot(*self.fine.pos)) > self.fine_max_radius_mm:
            self.fine, self.stage, self.count = None, "settle", 0
        return move

    def _plan(self, preds: list[Any]) -> np.ndarray | None:
        """The correction to hop from the settle's predictions, or None for the fine spiral.

        A regressor's error vectors are averaged; a classifier's probabilities are.
        """
        pred = preds[-1]
        self.last_prediction = pred
        if pred.kind == "classifier":
            proba = np.mean([p.proba for p in preds], axis=0)
            if not np.all(np.isfinite(proba)):  # non-finite output: safety stops the NaN hop
                return np.full(2, np.nan)
            names = getattr(self.predictor, "class_names", ()) or ()
            if len(names) == len(proba):
                pred = type(pred)("classifier", label=names[int(np.argmax(proba))], proba=proba)
            if pred.label not in AREA_CORRECTION:
                return None
            d = AREA_CORRECTION[pred.label]
            if self.last_dir is not None and float(d @ self.last_dir) < 0:
                self.hop = max(self.min_hop_mm, self.hop / 2)
            self.last_dir = d
            return self.hop * d
        e = np.mean([np.asarray(p.error_mm, dtype=float)[:2] for p in preds], axis=0)
        if float(np.hypot(e[0], e[1])) < self.fine_radius_mm:  # NaN goes on: safety stops it
            return None
        return -self.gain * e

    def _hop_action(self, obs: dict[str, Any]) -> Action | None:
        z = float(obs["pose"][2])
        fz = float(obs["wrench"][2])
        if z <= -self.target_depth_mm:
            return None  # the base class reports done
        surface = self.contact_z if self.contact_z is not None else 0.0
        if self.stage == "fine":
            return None  # the base search: force loop + fine spiral through search_move
        if self.stage == "settle":
            if z < surface - self.drop_depth_mm and fz < self.drop_fraction * self.contact_force_n:
                return None  # dropped into the hole while pressing: base class inserts
            self.count += 1
            dz = float(
                np.clip(
                    self.force_gain_mm_per_n * (fz - self.contact_force_n),
                    -self.max_dz_mm,
                    self.max_dz_mm,
                )
            )
            if self.count == 1:
                self.preds = []
            if self.count > self.settle_cycles - self.average_cycles:
                self.preds.append(self.predictor(obs["history"], obs["channel_names"]))
            if self.count < self.settle_cycles:
                return Action(np.array([0.0, 0.0, dz]), phase="search")
            plan = self._plan(self.preds)
            self.count = 0
            if plan is None:
                self.stage = "fine"
                return None
            self.pending, self.stage, self.hops = plan, "lift", self.hops + 1
        if self.stage == "lift":
            up = surface + self.hop_clearance_mm - (self.cmd_z or 0.0)
            v = self.hop_speed_mm_s * self.cycle_s
            if up > 1e-9:
                return Action(np.array([0.0, 0.0, min(v, up)]), phase="search")
            self.stage = "move"
        if self.stage == "move":
            v = self.hop_speed_mm_s * self.cycle_s
            length = float(np.hypot(*self.pending))
            if length > 1e-9 or not np.isfinite(length):
                step = self.pending if not length > v else self.pending * (v / length)
                self.pending = self.pending - step
                return Action(np.array([step[0], step[1], 0.0]), phase="search")
            self.stage = "press"
        # press: fast in the air, slow once touching, until the contact force again
        if fz >= self.contact_force_n:
            self.stage, self.count = "settle", 0
            return Action(np.zeros(3), phase="search")
        if z < surface - self.drop_depth_mm:
            self.phase, self.insert_z = "insert", z
            return Action(
                np.array([0.0, 0.0, -self.insert_speed_mm_s * self.cycle_s]), phase="insert"
            )
        v = self.approach_slow_mm_s if fz >= self.approach_slow_n else self.descent_speed_mm_s
        return Action(np.array([0.0, 0.0, -v * self.cycle_s]), phase="search")


@STRATEGIES.register("search-and-hop", learned=True, scene="peg")
def search_and_hop(**params: Any) -> SearchAndHop:
    """Learned search predicting at rest under 30 N and hopping through the air."""
    return SearchAndHop(**params)


@STRATEGIES.register("search-and-insert", learned=True, scene="peg", seed="001")
def search_and_insert(**params: Any) -> SearchAndInsert:
    """Learned search-and-insert of seed 001 (needs ``predictor=``)."""
    return SearchAndInsert(**params)


@STRATEGIES.register("spiral", learned=False, scene="peg")
def spiral_search(**params: Any) -> SpiralSearch:
    """Model-free spiral search baseline."""
    return SpiralSearch(**params)


@STRATEGIES.register("straight-descent", learned=False, scene="peg")
def straight_descent(**params: Any) -> StraightDescent:
    """Model-free straight descent baseline."""
    return StraightDescent(**params)
