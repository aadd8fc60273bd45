"""The real-time loop in its own OS process.

The web server's work (JSON, websockets, uploads, garbage collection) then
cannot delay a step through the GIL, and a crash on the web side cannot leave
a motor running: the loop process watches its parent and stops the motors
when it goes. Commands and status travel over a pipe; frames over a ring
buffer in shared memory, polled by a thread on the server side.
``LoopProcess`` offers the interface of ``Runtime`` that the API uses.
"""

from __future__ import annotations

import multiprocessing
import os
import sys
import threading
import time
from multiprocessing import shared_memory

import numpy as np

from server.runtime import Frame, Subscription, _realtime_priority
from snn.network import Network

RING_SLOTS = 256
#: SCHED_FIFO priority of the loop process's helper threads (the loop's own is 50).
HELPER_PRIORITY = 40
STATES = ("stopped", "running", "faulted")
DIRECTIONS = ("forward", "reverse")


class FrameRing:
    """Frames as rows of float64 in shared memory; one writer, any number of readers.

    Row layout: seq, step, t_ms, v[n], spiked[n], active[m], active module
    (-1 none), positions[4], efforts[4], direction, state, x_cm (NaN none), markers_cm[6] (NaN none), seq.
    A row is valid when both seq fields agree.
    """

    def __init__(self, n_cells: int, n_modules: int, name: str | None = None, slots: int = RING_SLOTS) -> None:
        self.n, self.m, self.slots = n_cells, n_modules, slots
        self.width = 3 + 2 * n_cells + n_modules + 1 + 8 + 3 + 6 + 1
        size = 8 * (1 + slots * self.width)
        self.shm = shared_memory.SharedMemory(name=name, create=name is None, size=size)
        self.count = np.ndarray((1,), np.int64, self.shm.buf, 0)
        self.rows = np.ndarray((slots, self.width), np.float64, self.shm.buf, 8)
        if name is None:
            self.count[0] = 0

    def write(self, frame: Frame, spiked: np.ndarray, modules: tuple[str, ...]) -> None:
        k = int(self.count[0])
        row = self.rows[k % self.slots]
        n, m = self.n, self.m
        row[0] = -1.0
        row[1] = frame.step
        row[2] = frame.t_ms
        row[3 : 3 + n] = frame.v
        row[3 + n : 3 + 2 * n] = spiked
        row[3 + 2 * n : 3 + 2 * n + m] = frame.active
        base = 3 + 2 * n + m
        row[base] = modules.index(frame.active_module) if frame.active_module else -1
        row[base + 1 : base + 5] = frame.positions
        row[base + 5 : base + 9] = frame.efforts
        row[base + 9] = DIRECTIONS.index(frame.direction)
        row[base + 10] = STATES.index(frame.state)
        row[base + 11] = np.nan if frame.x_cm is None else frame.x_cm
        row[base + 12 : base + 18] = np.nan if frame.markers_cm is None else frame.markers_cm.ravel()
        row[-1] = k
        row[0] = k
        self.count[0] = k + 1

    def read_since(self, k: int, modules: tuple[str, ...]) -> tuple[list[Frame], int]:
        """Frames written after count ``k`` (the newest ``slots`` at most) and the new count."""
        end = int(self.count[0])
        frames = []
        n, m = self.n, self.m
        for j in range(max(k, end - self.slots + 1), end):
            row = self.rows[j % self.slots].copy()
            if row[0] != j or row[-1] != j:
                continue  # overwritten while we read
            base = 3 + 2 * n + m
            module = int(row[base])
            spikes = np.flatnonzero(row[3 + n : 3 + 2 * n]).tolist()
            frames.append(Frame(
                t_ms=float(row[2]), step=int(row[1]), v=row[3 : 3 + n], spikes=spikes,
                active=[bool(a) for a in row[3 + 2 * n : base]], active_module=modules[module] if module >= 0 else None,
                positions=row[base + 1 : base + 5], efforts=row[base + 5 : base + 9],
                direction=DIRECTIONS[int(row[base + 9])], state=STATES[int(row[base + 10])],
                x_cm=None if np.isnan(row[base + 11]) else float(row[base + 11]),
                markers_cm=None if np.isnan(row[base + 12]) else row[base + 12 : base + 18].reshape(3, 2),
            ))  # fmt: skip
        return frames, end

    def close(self, unlink: bool = False) -> None:
        del self.count, self.rows
        self.shm.close()
        if unlink:
            self.shm.unlink()


class _RingWriter:
    """A subscriber of the child's Runtime that copies each frame into the ring."""

    def __init__(self, ring: FrameRing, modules: tuple[str, ...]) -> None:
        self.ring, self.modules = ring, modules

    def offer(self, frame: Frame) -> None:
        spiked = np.zeros(self.ring.n)
        spiked[frame.spikes] = 1.0
        self.ring.write(frame, spiked, self.modules)


def _child_main(settings_json: str, conn, ring_name: str, n_cells: int, n_modules: int) -> None:
    from server.app import build_runtime
    from server.settings import Settings

    settings = Settings.model_validate_json(settings_json)
    if settings.realtime_priority:
        # Every thread of this process (they inherit it) gets real-time priority below the loop's: a helper
        # thread preempted by ordinary work while holding the GIL would otherwise stall the loop (priority
        # inversion; seen as 20-480 ms stalls with Chromium rendering on the machine). A helper that holds the
        # GIL in Python code is asked to let go after 0.5 ms rather than the default 5 ms.
        _realtime_priority(HELPER_PRIORITY)
        sys.setswitchinterval(0.0005)
    runtime = build_runtime(settings, realtime_priority=settings.realtime_priority, cpu=settings.loop_cpu)
    ring = FrameRing(n_cells, n_modules, name=ring_name)
    runtime._subscribers.append(_RingWriter(ring, runtime.network.modules))
    runtime.install_signal_handlers()
    parent = os.getppid()

    def watch_parent() -> None:
        while True:
            time.sleep(0.05)
            if os.getppid() != parent:
                runtime.emergency_stop("server", "the web server's process ended")
                runtime.close()
                os._exit(1)

    threading.Thread(target=watch_parent, daemon=True).start()
    runtime.start()
    conn.send(("ready", None))
    commands = {"start": runtime.start, "stop": runtime.stop, "reset": runtime.reset, "status": runtime.status,
                "aversive": runtime.trigger_aversive, "k_p": runtime.set_k_p, "pwm_limit": runtime.set_pwm_limit,
                "pause": runtime.inject_pause, "reset_stats": runtime.stats.reset}  # fmt: skip
    try:
        while True:
            try:
                name, args = conn.recv()
            except EOFError:
                break
            if name == "close":
                break
            try:
                conn.send(("ok", commands[name](*args)))
            except Exception as error:  # noqa: BLE001  (reported to the caller, the loop goes on)
                conn.send(("error", (type(error).__name__, str(error))))
    finally:
        runtime.close()
        ring.close()
        conn.send(("closed", None)) if not conn.closed else None


class LoopProcess:
    """The runtime in a child process, with the interface of ``Runtime`` that the API uses."""

    def __init__(self, settings, network: Network) -> None:
        self.network = network
        self._modules = network.modules
        self._ring = FrameRing(network.n_cells, len(network.modules))
        ctx = multiprocessing.get_context("spawn")
        self._conn, child = ctx.Pipe()
        self._lock = threading.Lock()
        self._proc = ctx.Process(target=_child_main, name="cpgbot-loop",
                                 args=(settings.model_dump_json(), child, self._ring.shm.name, network.n_cells,
                                       len(network.modules)))  # fmt: skip
        self._proc.start()
        if not self._conn.poll(120) or self._conn.recv()[0] != "ready":
            raise RuntimeError("the loop process did not start")
        if settings.loop_cpu is not None and hasattr(os, "sched_setaffinity"):
            others = set(os.sched_getaffinity(0)) - {settings.loop_cpu}
            if others:
                os.sched_setaffinity(0, others)  # the web server's threads stay off the loop's core
        self._subscribers: list[Subscription] = []
        self._read = 0
        self._polling = True
        self._poller = threading.Thread(target=self._poll, name="cpgbot-frames", daemon=True)
        self._poller.start()

    def _call(self, name: str, *args, timeout: float = 10.0):
        with self._lock:
            if not self._proc.is_alive():
                raise RuntimeError("the loop process is not running")
            self._conn.send((name, args))
            if not self._conn.poll(timeout):
                raise RuntimeError(f"the loop process did not answer {name!r} within {timeout} s")
            kind, value = self._conn.recv()
        if kind == "error":
            error_type, message = value
            raise (ValueError if error_type == "ValueError" else RuntimeError)(message)
        return value

    def _poll(self) -> None:
        while self._polling:
            frames, self._read = self._ring.read_since(self._read, self._modules)
            for frame in frames:
                for sub in list(self._subscribers):
                    sub.offer(frame)
            time.sleep(0.004)

    def start(self) -> None:
        self._call("start")

    def stop(self) -> None:
        self._call("stop")

    def reset(self) -> None:
        self._call("reset")

    def status(self) -> dict:
        return self._call("status")

    def trigger_aversive(self) -> tuple[str, str]:
        return tuple(self._call("aversive"))

    def set_k_p(self, value: float) -> None:
        self._call("k_p", value)

    def set_pwm_limit(self, value: float) -> None:
        self._call("pwm_limit", value)

    def inject_pause(self, ms: float) -> None:
        self._call("pause", ms)

    def reset_stats(self) -> None:
        """Start a new window of lateness statistics."""
        self._call("reset_stats")

    def subscribe(self, maxlen: int = 64) -> Subscription:
        sub = Subscription(maxlen)
        self._subscribers.append(sub)
        return sub

    def unsubscribe(self, sub: Subscription) -> None:
        if sub in self._subscribers:
            self._subscribers.remove(sub)

    def close(self) -> None:
        """Stop the motors and the loop process (it closes the recorder), then free the ring."""
        self._polling = False
        if self._proc.is_alive():
            try:
                with self._lock:
                    self._conn.send(("close", ()))
                    self._conn.poll(15)
            except (OSError, EOFError):
                pass
            self._proc.join(timeout=15)
            if self._proc.is_alive():
                self._proc.terminate()  # SIGTERM: its handler stops the motors first
                self._proc.join(timeout=5)
        self._poller.join(timeout=1)
        self._ring.close(unlink=True)
