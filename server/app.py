"""The FastAPI application: it assembles routers and owns the hardware's lifetime."""

from __future__ import annotations

import time
from contextlib import asynccontextmanager

from fastapi import FastAPI
from fastapi.middleware.cors import CORSMiddleware

from hardware.safety import SafetyLimits
from server.jobs import JobManager
from server.recorder import Recorder
from server.routers import control, mocap, recordings, status, stream
from server.runtime import Runtime
from server.settings import Settings
from snn.cpg import CpgController


def build_runtime(settings: Settings, realtime_priority: bool = False, cpu: int | None = None) -> Runtime:
    """Robot, CPG, safety limits and (optionally) the recorder, from the settings."""
    if settings.robot == "sim":
        from hardware.simulated import SimulatedRobot

        robot = SimulatedRobot()
    else:
        from hardware.beaglebone import BeagleBoneConfig, BeagleBoneRobot

        robot = BeagleBoneRobot(BeagleBoneConfig.load(settings.beaglebone_config), settings.sysfs_root)
    cpg = CpgController(dt_ms=settings.dt_ms, k_p_pA=settings.k_p)
    recorder = None
    if settings.record_dir is not None:
        name = time.strftime("%Y%m%d-%H%M%S")
        recorder = Recorder(settings.record_dir / name, cpg.network.labels, settings.dt_ms,
                            settings={"robot": settings.robot, "k_p_pA": settings.k_p, "dt_ms": settings.dt_ms,
                                      "pwm_limit": settings.pwm_limit})  # fmt: skip
    return Runtime(robot, cpg, limits=SafetyLimits(pwm_limit=settings.pwm_limit), recorder=recorder,
                   realtime_priority=realtime_priority, cpu=cpu)


def create_app(settings: Settings, runtime: Runtime | None = None) -> FastAPI:
    """The app; the runtime starts with it and stops (motors first) when it shuts down."""

    @asynccontextmanager
    async def lifespan(app: FastAPI):
        if runtime is not None:
            app.state.runtime = runtime
        elif settings.loop_process:
            from server.loop_process import LoopProcess
            from snn.circuits import reversible_cpg

            app.state.runtime = LoopProcess(settings, reversible_cpg())
        else:
            app.state.runtime = build_runtime(settings)
        app.state.jobs = JobManager(settings.data_dir, settings.mocap_workers, settings.mocap_queue,
                                    avoid_cpu=settings.loop_cpu if settings.loop_process else None)  # fmt: skip
        app.state.runtime.start()
        try:
            yield
        finally:
            app.state.runtime.close()
            app.state.jobs.close()

    app = FastAPI(title="cpgbot", version="0.1.0", lifespan=lifespan,
                  description="The service on the robot: live neural state, actuator positions, the reversal "
                              "trigger and motion-capture jobs. Websocket schema: docs/api.md.")  # fmt: skip
    app.state.settings = settings
    # The dashboard's page uploads videos straight to this API (not through the dashboard's websocket), so
    # its origin may call us; tokens travel in headers, never cookies, so no credentials are allowed.
    app.add_middleware(CORSMiddleware, allow_origins=settings.cors_origins,
                       allow_origin_regex=settings.dashboard_origin_regex, allow_methods=["GET", "POST", "PUT"],
                       allow_headers=["Authorization", "Content-Type", "X-Filename"])  # fmt: skip
    for router in (status.router, control.router, stream.router, mocap.router, recordings.router):
        app.include_router(router)
    return app
