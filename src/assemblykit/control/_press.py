"""The force-limited press (and lift) of a buckling attempt, shared by the MPCC and CAEC
strategies.

One press descends at ``speed_mm_s`` while the measured ``Fz`` stays under
``block_force_n`` and backs off in proportion to the excess above it; no depth gained for
``stall_s`` at ``Fz >= block_force_n / 2`` is *blocked* (the pins on the female's face, or
stuck in the holes).

**Slip catch.** Under a Cartesian impedance a press held at ``block_force_n`` loads the
impedance spring by ``block_force_n / stiffness`` (2.5 mm at 10 N and 4000 N/m on the MPCC
twin). Pins that stick in the holes and then break free release that spring: the part
slides down at up to ~15 mm/s and hits the next shoulder, which on the MPCC twin gave
single-sample force spikes of 44-88 N (limit 40 N) in 3 of 40 presses at 2 mm/s. A measured
descent faster than ``slip_factor`` times the press speed over one cycle therefore
re-anchors the command at the measured pose (at most ``max_catch_mm`` per cycle, under
the safety layer's step limit), which releases the stored force before the impact.

The lift out of the holes is the same motion upward (``direction=+1``, the force being
the pull ``-Fz``): pins stuck in the holes load the spring in tension, and on release the
part shot up into the hole edge (a 45 N spike at 1 mm/s on the MPCC twin), so the lift is
force-limited and slip-caught too; it never counts as blocked.
"""

from __future__ import annotations

import math

from assemblykit.errors import ConfigError

__all__ = ["ForceLimitedPress"]


class ForceLimitedPress:
    """State of one force-limited press (module docstring).

    Parameters
    ----------
    speed_mm_s : float
        Press speed.
    block_force_n : float
        Force limit of the press.
    stall_s : float
        No depth gained for this long (at ``Fz >= block_force_n / 2``) = blocked.
    cycle_s : float
        The strategy's control cycle.
    backoff_mm_per_n : float
        Back-off per newton above ``block_force_n`` (capped at one cycle at ``speed_mm_s``).
    slip_factor, max_catch_mm : float, default 1.5, 1.5
        The slip catch.
    progress_mm : float, default 0.05
        Depth that counts as progress for the stall timer.
    direction : {-1, +1}, default -1
        -1 a press (down, force ``Fz``), +1 a lift (up, force ``-Fz``: never blocked).
    """

    def __init__(
        self,
        *,
        speed_mm_s: float,
        block_force_n: float,
        stall_s: float,
        cycle_s: float,
        backoff_mm_per_n: float,
        slip_factor: float = 1.5,
        max_catch_mm: float = 1.5,
        progress_mm: float = 0.05,
        direction: int = -1,
    ):
        values = {
            "speed_mm_s": speed_mm_s, "block_force_n": block_force_n, "stall_s": stall_s,
            "cycle_s": cycle_s, "backoff_mm_per_n": backoff_mm_per_n,
            "slip_factor": slip_factor, "max_catch_mm": max_catch_mm, "progress_mm": progress_mm,
        }  # fmt: skip
        for name, v in values.items():
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not (v > 0 and math.isfinite(v)):  # fmt: skip
                raise ConfigError(f"ForceLimitedPress: {name} must be a finite number > 0, got {v!r}")  # fmt: skip
        self.speed_mm_s = float(speed_mm_s)
        self.block_force_n = float(block_force_n)
        self.stall_s = float(stall_s)
        self.cycle_s = float(cycle_s)
        self.backoff_mm_per_n = float(backoff_mm_per_n)
        self.slip_factor = float(slip_factor)
        self.max_catch_mm = float(max_catch_mm)
        self.progress_mm = float(progress_mm)
        if direction not in (-1, 1):
            raise ConfigError(f"ForceLimitedPress: direction must be -1 or +1, got {direction!r}")
        self.direction = int(direction)
        self.catches = 0
        self.start(math.inf)

    def start(self, z: float) -> None:
        """Begin a press at measured height ``z`` [mm]."""
        self._best_z = float(z)
        self._stall = 0
        self._last_z = math.inf

    def step(self, z: float, cz: float, force: float) -> float | None:
        """The z move [mm] for this cycle, or None when a press is blocked.

        ``z`` measured and ``cz`` commanded height [mm], ``force`` the force against the
        motion [N] (``Fz`` for a press, ``-Fz`` for a lift).
        """
        c, d = self.cycle_s, self.direction
        speed = d * (z - self._last_z) / c if math.isfinite(self._last_z) else 0.0
        self._last_z = z
        lead = d * (cz - z)  # how far the command runs ahead of the part
        if speed > self.slip_factor * self.speed_mm_s and lead > 0:
            self._stall = 0
            self.catches += 1
            return -d * min(lead, self.max_catch_mm)
        if d * (z - self._best_z) > self.progress_mm:
            self._best_z, self._stall = z, 0
        else:
            self._stall += 1
        if d < 0 and self._stall * c >= self.stall_s and force >= 0.5 * self.block_force_n:
            return None
        if force < self.block_force_n:
            return d * self.speed_mm_s * c
        return -d * min(self.speed_mm_s * c, self.backoff_mm_per_n * (force - self.block_force_n))
