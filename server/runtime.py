"""The real-time loop: it owns the robot and the network; everything else sees snapshots.

Every step (``dt_ms``, 0.5 ms by default) against absolute deadlines::

    z = robot.read_positions()
    efforts = cpg.step(z)                    (feedback, network, muscles)
    efforts = safety.check(z, efforts)       (limits, sensor faults)
    robot.apply_efforts(efforts)
    row -> recorder, frame -> subscribers    (bounded, drop rather than block)

Any fault, exception, stall or signal stops the motors first, then sets the
state to ``faulted`` with a reason; only ``reset()`` leaves it. A watchdog
thread stops the motors if a step hangs. ``realtime=False`` steps as fast as
possible in the caller's thread (offline simulation).
"""

from __future__ import annotations

import contextlib
import ctypes
import os
import signal
import threading
import time
from collections import deque
from dataclasses import dataclass, field

import numpy as np

from hardware.robot import Fault, Robot
from hardware.safety import SafetyFault, SafetyLimits, SafetyMonitor, check_pwm_limit
from hardware.simulated import SimulatedRobot
from server.recorder import Recorder, RowLayout
from snn.cpg import CpgController

#: Feedback gain (pA) that entrains the simulated robot's gait (each actuator
#: reaches about 98 % of its stroke); SPEC's 25 pA leaves strokes at ~45 %.
SIM_K_P_PA = 150.0
FRAME_EVERY_MS = 10.0
BLOCK_ROWS = 200
#: The loop sleeps until this long (s) before a deadline, then spins.
SPIN_S = 150e-6
LATENESS_WINDOW = 1 << 15  # the last 16 s at 0.5 ms: percentiles stay cheap


class LatenessStats:
    """Lateness of the loop's wake-ups (us) over the last ``LATENESS_WINDOW`` steps, and overruns."""

    def __init__(self) -> None:
        self._samples = np.zeros(LATENESS_WINDOW)
        self.count = 0
        self.overruns = 0
        self.max_us = 0.0

    def add(self, lateness_us: float, dt_us: float) -> None:
        self._samples[self.count % LATENESS_WINDOW] = lateness_us
        self.count += 1
        if lateness_us > dt_us:
            self.overruns += 1
        if lateness_us > self.max_us:
            self.max_us = lateness_us

    def reset(self) -> None:
        """Start a new measurement window."""
        self.count = 0
        self.overruns = 0
        self.max_us = 0.0

    def summary(self) -> dict:
        """p50, p99, max (us) and overruns."""
        n = min(self.count, LATENESS_WINDOW)
        if n == 0:
            return {"lateness_p50_us": None, "lateness_p99_us": None, "lateness_max_us": None, "overruns": 0}
        p50, p99 = np.percentile(self._samples[:n], [50, 99])
        return {"lateness_p50_us": float(p50), "lateness_p99_us": float(p99), "lateness_max_us": self.max_us,
                "overruns": self.overruns}  # fmt: skip


@dataclass
class Frame:
    """A decimated snapshot for subscribers (dashboards, websockets)."""

    t_ms: float
    step: int
    v: np.ndarray
    spikes: list[int]
    active: list[bool]
    active_module: str | None
    positions: np.ndarray
    efforts: np.ndarray
    direction: str
    state: str
    x_cm: float | None
    markers_cm: np.ndarray | None = None  # (3, 2) ground truth of the simulated robot


@dataclass
class Subscription:
    """Frames for one consumer; the oldest are dropped when it falls behind."""

    maxlen: int = 64
    frames: deque = field(init=False)
    dropped: int = 0

    def __post_init__(self) -> None:
        self.frames = deque(maxlen=self.maxlen)

    def offer(self, frame: Frame) -> None:
        if len(self.frames) == self.maxlen:
            self.dropped += 1
        self.frames.append(frame)


def _realtime_priority(priority: int = 50) -> str:
    """Make the calling thread SCHED_FIFO (it then preempts ordinary work on its core); returns the policy."""
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
        return f"SCHED_FIFO {priority}"
    except (AttributeError, OSError, PermissionError) as error:
        return f"normal ({type(error).__name__}: no real-time priority)"


def _fine_timer_slack() -> None:
    # Linux wakes sleeping threads up to 50 us late by default (timer slack);
    # 1 ns makes sleep() precise for this thread. Elsewhere this is a no-op.
    with contextlib.suppress(Exception):
        ctypes.CDLL(None, use_errno=True).prctl(29, 1, 0, 0, 0)  # PR_SET_TIMERSLACK


class Runtime:
    """Couples a robot and the CPG at a fixed step; thread-safe commands, snapshot status."""

    def __init__(self, robot: Robot | None = None, cpg: CpgController | None = None, *, dt_ms: float = 0.5,
                 realtime: bool = True, limits: SafetyLimits | None = None, k_p_pA: float | None = None,
                 recorder: Recorder | None = None, frame_every_ms: float = FRAME_EVERY_MS,
                 keep_rows: bool = False, realtime_priority: bool = False, cpu: int | None = None) -> None:  # fmt: skip
        self.robot = robot if robot is not None else SimulatedRobot()
        self.cpg = cpg if cpg is not None else CpgController(dt_ms=dt_ms)
        if k_p_pA is not None:
            self.cpg.k_p_pA = k_p_pA
        self.dt_ms = self.cpg.sim.dt_ms
        self.realtime = realtime
        self.safety = SafetyMonitor(limits)
        self.robot.pwm_limit = self.safety.limits.pwm_limit
        self.recorder = recorder
        self.keep_rows = keep_rows
        self.realtime_priority = realtime_priority
        self.cpu = cpu
        self.scheduling = "normal"
        self.rows: list[np.ndarray] = []
        self.stats = LatenessStats()
        self.state = "stopped"
        self.fault: Fault | None = None
        self.events: list[dict] = []
        self._simulated = isinstance(self.robot, SimulatedRobot)
        self._frame_every = max(1, round(frame_every_ms / self.dt_ms))
        self._subscribers: list[Subscription] = []
        self._commands: deque = deque()
        self._lock = threading.RLock()  # guards the motors: stop vs apply
        self._thread: threading.Thread | None = None
        self._watchdog: threading.Thread | None = None
        self._running = threading.Event()
        self._heartbeat = time.perf_counter()
        self._started = False
        n = self.cpg.network.n_cells
        self._layout = RowLayout(n)
        self._block = np.empty((BLOCK_ROWS, self._layout.width))
        self._block_row = 0
        self._frame_spikes = np.zeros(n, dtype=bool)
        self.z = np.zeros(4)
        self.efforts = np.zeros(4)
        self.steps = 0

    @property
    def network(self):
        """The network the loop runs."""
        return self.cpg.network

    # --- commands (any thread) -------------------------------------------------

    def start(self) -> None:
        """Start (or resume) the loop; refused while faulted."""
        with self._lock:
            if self.state == "faulted":
                raise RuntimeError(f"runtime is faulted ({self.fault.message}); reset it first")
            if self.state == "running":
                return
            if not self._started:
                self.cpg.start()
                self._started = True
            self.state = "running"
            self._event("start")
        if self.realtime:
            self.cpg.warm_up()
            self._heartbeat = time.perf_counter()
            self._running.set()
            self._thread = threading.Thread(target=self._loop, name="cpgbot-loop", daemon=True)
            self._thread.start()
            self._watchdog = threading.Thread(target=self._watch, name="cpgbot-watchdog", daemon=True)
            self._watchdog.start()

    def stop(self) -> None:
        """Stop the motors, then the loop (idempotent)."""
        with self._lock:
            self.robot.stop()
            self.efforts = np.zeros(4)
            if self.state == "running":
                self.state = "stopped"
                self._event("stop")
        self._join()

    def reset(self) -> None:
        """Leave ``faulted`` (the motors are already stopped); the state becomes ``stopped``."""
        self._join()
        with self._lock:
            self.robot.stop()
            if self.state == "faulted":
                self._event("reset", fault=self.fault.to_dict() if self.fault else None)
            self.state = "stopped"
            self.fault = None
            self.safety.reset()

    def trigger_aversive(self) -> tuple[str, str]:
        """Deliver the aversive stimulus at the next step; returns (direction before, expected after)."""
        before = self.cpg.direction
        self._commands.append(("aversive", None))
        return before, "reverse" if before == "forward" else "forward"

    def set_k_p(self, k_p_pA: float) -> None:
        """Feedback gain (pA), applied at the next step."""
        if not np.isfinite(k_p_pA) or not 0 <= k_p_pA <= 1000:
            raise ValueError(f"k_p = {k_p_pA!r} pA: the feedback gain must satisfy 0 <= k_p <= 1000 pA")
        self._commands.append(("k_p", float(k_p_pA)))

    def set_pwm_limit(self, value: float) -> None:
        """PWM duty limit (fraction), at most the safety ceiling."""
        value = check_pwm_limit(value, self.safety.limits.pwm_ceiling)
        self._commands.append(("pwm_limit", value))

    def reset_stats(self) -> None:
        """Start a new window of lateness statistics."""
        self.stats.reset()

    def inject_pause(self, ms: float) -> None:
        """Testing aid: make the next step hang for ``ms`` (a stalled loop)."""
        self._commands.append(("pause", float(ms)))

    def emergency_stop(self, kind: str, message: str, actuator: int | None = None) -> None:
        """Motors to zero first, then ``faulted`` with the reason."""
        with self._lock:
            with contextlib.suppress(Exception):
                self.robot.stop()
            self.efforts = np.zeros(4)
            if self.state != "faulted":
                self.fault = Fault(kind, message, actuator, self.cpg.t_ms)
                self.state = "faulted"
                self._event("fault", fault=self.fault.to_dict())
        self._running.clear()

    def subscribe(self, maxlen: int = 64) -> Subscription:
        sub = Subscription(maxlen)
        self._subscribers.append(sub)
        return sub

    def unsubscribe(self, sub: Subscription) -> None:
        with contextlib.suppress(ValueError):
            self._subscribers.remove(sub)

    def install_signal_handlers(self) -> None:
        """SIGTERM and SIGINT stop the motors first, then fault the runtime (main thread only)."""

        def handler(signum, _frame):
            self.emergency_stop("signal", f"received {signal.Signals(signum).name}")

        signal.signal(signal.SIGTERM, handler)
        signal.signal(signal.SIGINT, handler)

    def status(self) -> dict:
        """A snapshot for the API."""
        cpg = self.cpg
        return {
            "state": self.state,
            "direction": cpg.direction,
            "sim_time_ms": cpg.t_ms,
            "robot": self.robot.name,
            "positions": self.z.tolist(),
            "efforts": self.efforts.tolist(),
            "active_module": cpg.active_module,
            "fault": self.fault.to_dict() if self.fault else None,
            "k_p_pA": cpg.k_p_pA,
            "pwm_limit": self.robot.pwm_limit,
            "loop": {"dt_ms": self.dt_ms, **self.stats.summary(), "realtime": self.realtime,
                     "scheduling": self.scheduling},
        }

    # --- the loop ----------------------------------------------------------------

    def run_steps(self, n_steps: int) -> None:
        """Offline: ``n_steps`` steps as fast as possible in this thread (``realtime=False``)."""
        if self.realtime:
            raise RuntimeError("run_steps is for realtime=False; a realtime runtime runs in its own thread")
        if self.state == "stopped":
            self.start()
        for _ in range(n_steps):
            if self.state != "running":
                break
            self._guarded_step()

    def _guarded_step(self) -> None:
        try:
            self._step()
        except SafetyFault as fault:
            self.emergency_stop(fault.fault.kind, fault.fault.message, fault.fault.actuator)
        except Exception as error:  # noqa: BLE001  (any fault stops the motors)
            self.emergency_stop("exception", f"{type(error).__name__}: {error}")

    def _step(self) -> None:
        cpg, robot = self.cpg, self.robot
        while self._commands:
            self._apply_command(*self._commands.popleft())
        z = robot.read_positions()
        efforts = cpg.step(z)
        safe = self.safety.check(z, efforts, self.dt_ms, cpg.t_ms)
        with self._lock:
            if self.state != "running":
                return
            robot.apply_efforts(safe)
        for fault in robot.faults():
            raise SafetyFault(fault)
        self.z, self.efforts = z, safe
        if self._simulated:
            robot.advance(self.dt_ms)
        self.steps += 1
        self._frame_spikes |= cpg.sim.spiked
        if self.recorder is not None or self.keep_rows:
            self._record_row(z, safe)
        if self.steps % self._frame_every == 0 and self._subscribers:
            self._publish()

    def _apply_command(self, kind: str, value) -> None:
        if kind == "aversive":
            self.cpg.trigger_aversive()
            self._event("stimulus", cell=self.cpg.stimuli[-1][1])
        elif kind == "k_p":
            self.cpg.k_p_pA = value
        elif kind == "pwm_limit":
            self.robot.pwm_limit = value
        elif kind == "pause":
            time.sleep(value / 1000.0)

    def _record_row(self, z: np.ndarray, efforts: np.ndarray) -> None:
        row, lay = self._block[self._block_row], self._layout
        row[0] = self.steps
        row[1] = self.cpg.t_ms
        row[lay.state] = self.cpg.sim.state.ravel()
        # 0: no spike; 1 + f: a spike at fraction f of the step (kept to the ms for offline runs).
        spikes = row[lay.spikes]
        spikes[:] = self.cpg.sim.spiked
        spikes += self.cpg.spike_frac
        row[lay.z] = z
        row[lay.efforts] = efforts
        row[lay.x_cm] = self.robot.pose.x_cm if self._simulated else np.nan
        self._block_row += 1
        if self._block_row == BLOCK_ROWS:
            self._flush_block()

    def _flush_block(self) -> None:
        if self._block_row == 0:
            return
        block = self._block[: self._block_row].copy()
        self._block_row = 0
        if self.keep_rows:
            self.rows.append(block)
        if self.recorder is not None:
            self.recorder.offer(block)

    def _publish(self) -> None:
        cpg = self.cpg
        frame = Frame(
            t_ms=cpg.t_ms, step=self.steps, v=cpg.sim.v.copy(), spikes=np.flatnonzero(self._frame_spikes).tolist(),
            active=cpg.active.tolist(), active_module=cpg.active_module, positions=self.z.copy(),
            efforts=self.efforts.copy(), direction=cpg.direction, state=self.state,
            x_cm=self.robot.pose.x_cm if self._simulated else None,
            markers_cm=self.robot.markers_cm() if self._simulated else None,
        )  # fmt: skip
        self._frame_spikes[:] = False
        for sub in list(self._subscribers):
            sub.offer(frame)

    def _loop(self) -> None:
        _fine_timer_slack()
        if self.cpu is not None:
            with contextlib.suppress(OSError, AttributeError):
                os.sched_setaffinity(0, {self.cpu})  # this thread only: the loop keeps its core to itself
        if self.realtime_priority:
            self.scheduling = _realtime_priority()
        if self.cpu is not None:
            self.scheduling += f", CPU {self.cpu}"
        dt_s = self.dt_ms / 1000.0
        dt_us = self.dt_ms * 1000.0
        deadline = self._heartbeat = time.perf_counter()
        while self._running.is_set() and self.state == "running":
            deadline += dt_s
            remaining = deadline - time.perf_counter()
            if remaining > SPIN_S:
                time.sleep(remaining - SPIN_S)
            while time.perf_counter() < deadline:
                pass
            now = time.perf_counter()
            self._heartbeat = now
            lateness = now - deadline
            self.stats.add(lateness * 1e6, dt_us)
            try:
                self.safety.check_lateness(lateness * 1000.0, self.cpg.t_ms)
            except SafetyFault as fault:
                self.emergency_stop(fault.fault.kind, fault.fault.message)
                break
            self._guarded_step()
        self._flush_block()

    def _watch(self) -> None:
        # A step that hangs never reaches the next deadline check: stop the motors from here.
        bound = self.safety.limits.watchdog_ms / 1000.0
        while self._running.is_set() and self.state == "running":
            time.sleep(min(0.01, bound / 4))
            stalled = time.perf_counter() - self._heartbeat
            if stalled > bound + self.dt_ms / 1000.0:
                self.emergency_stop("watchdog", f"loop stalled for {stalled * 1000:.0f} ms (bound "
                                    f"{bound * 1000:g} ms)")  # fmt: skip

    def _join(self) -> None:
        self._running.clear()
        for thread in (self._thread, self._watchdog):
            if thread is not None and thread is not threading.current_thread():
                thread.join(timeout=5.0)
        self._thread = self._watchdog = None
        if not self.realtime:
            self._flush_block()

    def _event(self, kind: str, **details) -> None:
        event = {"kind": kind, "t_ms": self.cpg.t_ms, **details}
        self.events.append(event)
        if self.recorder is not None:
            self.recorder.event(kind, self.cpg.t_ms, **details)

    def close(self) -> None:
        """Stop the motors and the loop, close the recorder and the robot."""
        self.stop()
        if self.recorder is not None:
            self._flush_block()
            self.recorder.close()
            self.recorder = None
        self.robot.close()
