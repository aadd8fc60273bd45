"""The names the loop speaks in: its states and the commands it takes."""

from __future__ import annotations

from enum import StrEnum


class LoopState(StrEnum):
    """Lifecycle of the loop: it starts ``stopped``; only ``reset`` leaves ``faulted``."""

    STOPPED = "stopped"
    RUNNING = "running"
    FAULTED = "faulted"


class Command(StrEnum):
    """Requests to the loop: the first four are applied inside a step, the rest by the caller's thread."""

    STIMULUS = "stimulus"
    K_P = "k_p"
    PWM_LIMIT = "pwm_limit"
    PAUSE = "pause"
    START = "start"
    STOP = "stop"
    RESET = "reset"
    STATUS = "status"
    RESET_STATS = "reset_stats"
    EVENTS = "events"
    CLOSE = "close"
