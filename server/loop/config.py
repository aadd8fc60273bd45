"""What the real-time loop is built from (the server's settings make one; the loop process gets it as JSON)."""

from __future__ import annotations

from pathlib import Path
from typing import Literal

from pydantic import BaseModel, ConfigDict, field_validator

from hardware.limits import DT_DEFAULT_MS, PWM_LIMIT_DEFAULT, WATCHDOG_MS, check_io_every, default_k_p

#: How long (µs) before a deadline a loop with a CPU of its own stops sleeping and spins: wake-ups within a
#: few µs for 30 % of that CPU.
SPIN_US = 150.0
#: Events (the operator's actions, faults) kept in memory for the API and the stream; the recorder keeps them all.
EVENTS_KEPT = 1000


def default_spin_us(loop_cpu: int | None) -> float:
    """The spin (µs) for a loop pinned to ``loop_cpu``: SPIN_US on a CPU of its own, 0 on a shared one.

    On one core (the BeagleBone Black) every µs spun is taken from the web
    server, the dashboard and the mocap worker: under ``taskset -c 0`` with a
    page open for 120 s, a 150 µs spin cost the loop 56 % of the core against
    26 % for none, overran twice as many steps and doubled /api/status's p99,
    for the same p99 lateness (120 against 114 µs; benchmarks/realtime.py
    --cpus 1, docs/hardware.md "One core").
    """
    return SPIN_US if loop_cpu is not None else 0.0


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

    @field_validator("io_every")
    @classmethod
    def _io_every(cls, value: int) -> int:
        return check_io_every(value)

    @property
    def k_p(self) -> float:
        """Feedback gain (pA): the setting, or the robot's default."""
        return self.k_p_pA if self.k_p_pA is not None else default_k_p(self.robot)
