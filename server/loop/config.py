"""What the real-time loop is built from (the server's settings make one; the loop process gets it as JSON)."""

from __future__ import annotations

from pathlib import Path
from typing import Literal

from pydantic import BaseModel, ConfigDict, field_validator

from hardware.limits import DT_DEFAULT_MS, PWM_LIMIT_DEFAULT, WATCHDOG_MS, check_io_every, default_k_p

#: How long (µs) before a deadline a loop with a CPU of its own stops sleeping and spins: wake-ups within a
#: few µs for 30 % of that CPU.
SPIN_US = 150.0
#: The spin of a loop that shares its only CPU (the BeagleBone Black): short, as every µs spun is taken from the
#: web server, the dashboard and the mocap worker, but not none, as the wake-up alone is some 10-60 µs late.
SHARED_SPIN_US = 20.0
#: Time (ms) between the frames the loop hands to the API and the stream (100 Hz, the stream's highest rate), and
#: the range a setting may choose: on the board's one core a frame is the dearest part of a control period
#: (docs/hardware.md, "The step budget"), and 20 ms still feeds the stream's default 50 Hz.
FRAME_MS = 10.0
FRAME_MS_MIN, FRAME_MS_MAX = 10.0, 100.0
#: Events (the operator's actions, faults) kept in memory for the API and the stream; the recorder keeps them all.
EVENTS_KEPT = 1000


def check_frame_ms(value: object) -> float:
    """``value`` as the time between frames (ms), or ValueError naming the allowed range."""
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not FRAME_MS_MIN <= value <= FRAME_MS_MAX:
        raise ValueError(
            f"frame_ms = {value!r}: give the time between frames in ms, {FRAME_MS_MIN:g} to {FRAME_MS_MAX:g}"
        )
    return float(value)


def default_spin_us(loop_cpu: int | None) -> float:
    """The spin (µs) for a loop pinned to ``loop_cpu``: SPIN_US on a CPU of its own, SHARED_SPIN_US on a shared one.

    On one core (the BeagleBone Black) every µs spun is taken from the web
    server, the dashboard and the mocap worker. Under ``taskset -c 0`` with a
    page open for 120 s (benchmarks/realtime.py --cpus 1, docs/hardware.md
    "One core"), a 150 µs spin cost the loop 56 % of the core against 26 %
    for none and doubled /api/status's p99; in a quieter spell, 20 µs took
    the loop's p99 lateness from 31 to 18 µs (the C loop's: 25-30) for 24 %
    of the core against 21 %, and 50 µs to 0.4 µs for 29 %.
    """
    return SPIN_US if loop_cpu is not None else SHARED_SPIN_US


class LoopConfig(BaseModel):
    """The loop's own configuration (the server's settings make one; the loop process gets it as JSON)."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    robot: Literal["sim", "beaglebone"] = "sim"
    dt_ms: float = DT_DEFAULT_MS
    k_p_pA: float | None = None
    pwm_limit: float = PWM_LIMIT_DEFAULT
    watchdog_ms: float = WATCHDOG_MS
    record_dir: Path | None = None
    beaglebone_config: Path | None = None
    sysfs_root: Path = Path("/sys")
    realtime_priority: bool = True
    loop_cpu: int | None = None
    #: How long (µs) before each deadline the loop stops sleeping and spins.
    spin_us: float = SPIN_US
    #: Start the gait as soon as the loop is up; otherwise the robot waits, stopped, for Start.
    autostart: bool = False
    #: Model steps per read of the robot: the loop reads, checks and drives once every io_every x dt.
    io_every: int = 1
    #: Time (ms) between frames to the API (rounded to whole control periods).
    frame_ms: float = FRAME_MS
    #: The loop's kernels: compiled ahead of time when current, else numba's JIT (auto); only the compiled
    #: ones, the loop refusing to start without them (aot); numba's JIT (jit).
    kernels: Literal["auto", "aot", "jit"] = "auto"

    @field_validator("io_every")
    @classmethod
    def _io_every(cls, value: int) -> int:
        return check_io_every(value)

    @field_validator("frame_ms")
    @classmethod
    def _frame_ms(cls, value: float) -> float:
        return check_frame_ms(value)

    @property
    def k_p(self) -> float:
        """Feedback gain (pA): the setting, or the robot's default."""
        return self.k_p_pA if self.k_p_pA is not None else default_k_p(self.robot)
