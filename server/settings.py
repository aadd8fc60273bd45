"""One configuration object per server process, validated at start-up (pydantic-settings).

Values come from keyword arguments (the CLI) or ``CPGBOT_*`` environment
variables. Unsafe values fail loudly with a message that names them.
"""

from __future__ import annotations

import ipaddress
import os
import secrets
from pathlib import Path
from typing import Literal

from pydantic import Field, model_validator
from pydantic_settings import BaseSettings, SettingsConfigDict

from hardware.safety import SafetyLimits
from server.runtime import SIM_K_P_PA


def _default_loop_cpu() -> int | None:
    cpus = sorted(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else []
    return cpus[-1] if len(cpus) > 1 else None


def is_loopback(host: str) -> bool:
    """True for 127.0.0.0/8, ::1 and localhost."""
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


class Settings(BaseSettings):
    """The server's settings; see ``cpgbot serve --help``."""

    model_config = SettingsConfigDict(env_prefix="CPGBOT_", extra="forbid")

    robot: Literal["sim", "beaglebone"] = "sim"
    host: str = "127.0.0.1"
    port: int = Field(8000, ge=1, le=65535)
    dashboard_port: int = Field(8080, ge=1, le=65535)
    dashboard: bool = True
    #: Browser origins besides the dashboard's (any host on ``dashboard_port``) that may call the API
    #: from a page, e.g. a dashboard started elsewhere with ``cpgbot dashboard``.
    cors_origins: list[str] = []
    token: str | None = None
    protect_reads: bool = False
    record_dir: Path | None = None
    data_dir: Path = Path("cpgbot-data")
    dt_ms: float = Field(0.5, gt=0, le=1.0)
    k_p_pA: float | None = Field(None, ge=0, le=1000)
    pwm_limit: float = Field(0.3, gt=0, le=1.0)
    beaglebone_config: Path | None = None
    sysfs_root: Path = Path("/sys")
    upload_limit_mb: float = Field(2048.0, gt=0)
    mocap_workers: int = Field(1, ge=1, le=8)
    mocap_queue: int = Field(4, ge=1, le=100)
    ws_send_timeout_s: float = Field(2.0, gt=0, le=60)
    #: Run the real-time loop in its own OS process (the web side cannot delay it).
    loop_process: bool = True
    #: Give the loop's thread SCHED_FIFO priority when the system allows it (as root, or with CAP_SYS_NICE).
    realtime_priority: bool = True
    #: CPU the loop keeps to itself (mocap workers stay off it); default the last one, none on one CPU.
    loop_cpu: int | None = Field(default_factory=lambda: _default_loop_cpu())

    @model_validator(mode="after")
    def _check(self) -> Settings:
        limits = SafetyLimits()
        if self.pwm_limit > limits.pwm_ceiling:
            raise ValueError(f"pwm_limit = {self.pwm_limit}: at most {limits.pwm_ceiling} is allowed "
                             "(the safety ceiling)")  # fmt: skip
        if self.token is not None and len(self.token) < 8:
            raise ValueError("token: use at least 8 characters")
        if not self.loopback and self.token is None:
            self.token = secrets.token_urlsafe(24)
            self.generated_token = True
        return self

    generated_token: bool = False

    @property
    def loopback(self) -> bool:
        return is_loopback(self.host)

    @property
    def auth_required(self) -> bool:
        """Tokens are needed off loopback (or whenever one is set)."""
        return self.token is not None

    @property
    def k_p(self) -> float:
        """Feedback gain (pA): the setting, or the default for the robot."""
        return self.k_p_pA if self.k_p_pA is not None else (SIM_K_P_PA if self.robot == "sim" else 25.0)

    @property
    def dashboard_origin_regex(self) -> str:
        """Origins of the dashboard's pages: any host, on the dashboard's port."""
        return rf"https?://[^/]+:{self.dashboard_port}"

    @property
    def upload_limit_bytes(self) -> int:
        return int(self.upload_limit_mb * 1024 * 1024)
