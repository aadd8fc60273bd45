"""What the API needs of the loop, whether it runs in this process (``Runtime``) or its own (``LoopProcess``)."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Protocol

from server.loop.publisher import Subscription
from snn.network import Network


class RuntimeHandle(Protocol):
    """The loop as the API drives it. Commands are thread-safe; ``status`` is a snapshot."""

    @property
    def network(self) -> Network:
        """The network the loop runs."""
        ...

    def start(self) -> None:
        """Start (or resume) the gait; RuntimeError while faulted."""
        ...

    def stop(self) -> None:
        """Motors to zero, then stop (idempotent)."""
        ...

    def reset(self) -> None:
        """Leave ``faulted``; the state becomes ``stopped``."""
        ...

    def status(self) -> dict:
        """State, direction, model time, positions, efforts, fault, gains and loop timing."""
        ...

    def trigger_aversive(self) -> tuple[str, str, int | None]:
        """Deliver the aversive stimulus; (direction before, direction expected after, step delivered at)."""
        ...

    def set_k_p(self, k_p_pA: float) -> None:
        """Feedback gain (pA); ValueError out of range."""
        ...

    def set_pwm_limit(self, value: float) -> None:
        """PWM duty limit (fraction); ValueError above the ceiling."""
        ...

    def inject_pause(self, ms: float) -> None:
        """Testing aid: the next step hangs for ``ms`` (a stalled loop)."""
        ...

    def reset_stats(self) -> None:
        """Start a new window of lateness statistics."""
        ...

    def events_since(self, after: int = 0) -> list[dict]:
        """Events (``id``, ``kind``, ``t_ms``, ``unix_s``, details) numbered above ``after``, oldest first."""
        ...

    def subscribe(self, maxlen: int = 64) -> Subscription:
        """Frames from now on, the oldest dropped past ``maxlen``."""
        ...

    def unsubscribe(self, sub: Subscription) -> None: ...

    def close(self) -> None:
        """Motors to zero, then stop everything and release the robot."""
        ...


def numbered_after(events: Sequence[dict], after: int) -> list[dict]:
    """The events (oldest first, ``id`` increasing) numbered above ``after``: ``events_since`` of both handles."""
    if not events or events[-1]["id"] <= after:
        return []  # the usual answer to a stream asking every frame, without a pass over the events
    return [event for event in list(events) if event["id"] > after]
