"""The ``cpgbot`` command line."""

from __future__ import annotations

import math
import os
import subprocess
import sys
from enum import StrEnum
from pathlib import Path
from typing import Annotated

import typer

app = typer.Typer(help="cpgbot: a spiking CPG for a crawling voxel robot.", no_args_is_help=True,
                  add_completion=False, pretty_exceptions_enable=False)  # fmt: skip


@app.callback()
def _root() -> None:
    """cpgbot: a spiking CPG for a crawling voxel robot."""


class Circuit(StrEnum):
    latch = "latch"
    cpg = "cpg"
    reversible = "reversible"


def fail(message: str) -> None:
    """Print a one-line error for the user and exit with status 2 (bad input)."""
    typer.secho(f"Error: {message}", err=True, fg=typer.colors.RED)
    raise typer.Exit(code=2)


def _times(values: list[str]) -> list[float]:
    times: list[float] = []
    for value in values:
        for part in value.split(","):
            try:
                times.append(float(part))
            except ValueError:
                fail(f"--stimulus-at {part!r} is not a number of seconds")
    return times


@app.command()
def simulate(
    circuit: Annotated[Circuit, typer.Option(help="Which circuit to simulate.")],
    duration: Annotated[float, typer.Option(help="Model time to simulate (s).")],
    out: Annotated[Path, typer.Option(help="Folder for trace.parquet, spikes.csv and summary.json.")],
    dt: Annotated[float, typer.Option(help="Integration step (ms), 0 < dt <= 1.")] = 0.5,
    open_loop: Annotated[bool, typer.Option("--open-loop", help="Run without proprioceptive feedback.")] = False,
    stimulus_at: Annotated[list[str], typer.Option("--stimulus-at", help="Aversive stimulus time (s); repeat or "
                                                    "separate by commas. Reversible circuit only.")] = [],  # noqa: B006
    k_p: Annotated[float, typer.Option("--k-p", help="Proprioceptive gain (pA) for the simulated robot.")] = 150.0,
    plot: Annotated[Path | None, typer.Option(help="Also draw the circuit's figure to this PNG.")] = None,
) -> None:
    """Simulate a circuit (the rings drive the simulated robot) and write its trace, spikes and summary."""
    from rich.progress import Progress

    from server import figures
    from server.closed_loop import run_robot
    from server.simulation_files import SimulationOutput, write_simulation
    from snn.cells import ModelError
    from snn.protocols import run_protocol, validate_stimuli
    from snn.simulator import MAX_DT_MS

    times_s = _times(stimulus_at)
    if not math.isfinite(duration) or duration <= 0:
        fail(f"--duration {duration:g}: the model time to simulate must be a positive number of seconds")
    if not math.isfinite(dt) or not 0 < dt <= MAX_DT_MS:
        fail(f"--dt {dt:g}: the step must satisfy 0 < dt <= {MAX_DT_MS:g} ms")
    if not math.isfinite(k_p) or not 0 <= k_p <= 1000:
        fail(f"--k-p {k_p:g}: the feedback gain must satisfy 0 <= k_p <= 1000 pA")
    if plot is not None and plot.suffix.lower() != ".png":
        fail(f"--plot {plot}: the figure is written as PNG; give a file name ending in .png")
    if out.exists() and not out.is_dir():
        fail(f"--out {out} exists and is not a folder")
    duration_ms = duration * 1000.0
    stimuli_ms = [t * 1000.0 for t in times_s]
    try:
        validate_stimuli(circuit.value, duration_ms, stimuli_ms)
    except ModelError as error:
        fail(str(error))
    robot = circuit is not Circuit.latch
    settings = {"circuit": circuit.value, "duration_s": duration, "dt_ms": dt, "stimulus_at_s": sorted(times_s),
                "robot": "sim" if robot else None, "open_loop": open_loop if robot else None,
                "k_p_pA": k_p if robot and not open_loop else None}  # fmt: skip
    with Progress(transient=True, disable=not sys.stderr.isatty()) as progress:
        task = progress.add_task(f"simulating {circuit.value}", total=duration_ms)
        tick = lambda t: progress.update(task, completed=t)  # noqa: E731
        if robot:
            result = SimulationOutput.from_robot(run_robot(circuit.value, duration_ms, dt, stimuli_ms, open_loop,
                                                           k_p, on_progress=tick))  # fmt: skip
        else:
            record_every = max(1, round(0.1 / dt))
            settings["record_every_steps"] = record_every
            protocol = run_protocol(circuit.value, duration_ms, dt, stimuli_ms, record_every, on_segment=tick)
            result = SimulationOutput.from_protocol(protocol)
    info = write_simulation(result, out, settings)
    if plot is not None:
        plot.parent.mkdir(parents=True, exist_ok=True)
        if not robot:
            figures.latch_activity(protocol.result, plot, reset_at_ms=duration_ms / 2)
        elif open_loop:
            figures.open_vs_closed(result, None, plot)
        else:
            reference = SimulationOutput.from_robot(run_robot(circuit.value, min(duration_ms, 4000.0), dt,
                                                              open_loop=True))  # fmt: skip
            figures.open_vs_closed(reference, result, plot)
    period = info["period_ms"]
    speed = info.get("forward_speed_cm_per_min")
    typer.echo(f"{circuit.value} ({info['loop']} loop): {duration:g} s at dt = {dt:g} ms; modules "
               f"{'-'.join(info['module_sequence'][:12])}{'...' if len(info['module_sequence']) > 12 else ''}; "
               f"period {'n/a' if period is None else f'{period / 1000:.2f} s'}"
               f"{'' if speed is None else f'; forward speed {speed:.2f} cm/min'}; wrote {out}")  # fmt: skip


def _resolution(text: str) -> tuple[int, int]:
    try:
        width, height = (int(v) for v in text.lower().split("x"))
    except ValueError:
        fail(f"--resolution {text!r}: write WIDTHxHEIGHT, e.g. 1280x720")
    if not (160 <= width <= 4096 and 120 <= height <= 4096):
        fail(f"--resolution {text}: width 160-4096 and height 120-4096 pixels are allowed")
    return width, height


@app.command("render-video")
def render_video(
    duration: Annotated[float, typer.Option(help="Length of the video (s).")],
    out: Annotated[Path, typer.Option(help="Video file to write (.mp4 or .avi).")],
    truth: Annotated[Path, typer.Option(help="Ground-truth CSV to write.")],
    reverse_at: Annotated[float | None, typer.Option(help="Aversive stimulus at this time (s).")] = None,
    resolution: Annotated[str, typer.Option(help="WIDTHxHEIGHT in pixels.")] = "1280x720",
    fps: Annotated[float, typer.Option(help="Frames per second.")] = 30.0,
    codec: Annotated[str, typer.Option(help="FourCC: mp4v (MPEG-4) or MJPG.")] = "mp4v",
    noise: Annotated[float, typer.Option(help="Sensor noise (grey levels, sigma).")] = 4.0,
    drop_fraction: Annotated[float, typer.Option(help="Fraction of frames lost (written black).")] = 0.0,
    hide_marker: Annotated[int | None, typer.Option(help="Hide this marker (0-2) behind an occluder...")] = None,
    hide_from: Annotated[float, typer.Option(help="... from this time (s) ...")] = 0.0,
    hide_for: Annotated[float, typer.Option(help="... for this long (s).")] = 0.0,
    seed: Annotated[int, typer.Option(help="Random seed of noise and texture.")] = 0,
) -> None:
    """Render a synthetic overhead video of the simulated robot walking, with ground truth."""
    import numpy as np

    from mocap.config import MocapError
    from mocap.render import RenderSettings
    from mocap.render import render_video as render
    from server.closed_loop import marker_trajectories, run_robot

    width, height = _resolution(resolution)
    if not math.isfinite(duration) or not 0 < duration <= 3600:
        fail(f"--duration {duration:g}: give 0 < duration <= 3600 s")
    if not math.isfinite(fps) or not 1 <= fps <= 240:
        fail(f"--fps {fps:g}: give 1 to 240 frames per second")
    if reverse_at is not None and not 0 < reverse_at < duration:
        fail(f"--reverse-at {reverse_at:g}: it must lie inside the video (0 to {duration:g} s)")
    if not 0 <= drop_fraction < 1:
        fail(f"--drop-fraction {drop_fraction:g}: give a fraction in [0, 1)")
    if hide_marker is not None and hide_marker not in (0, 1, 2):
        fail(f"--hide-marker {hide_marker}: markers are 0 (front left), 1 (front right), 2 (rear)")
    settings = RenderSettings(width=width, height=height, fps=fps, codec=codec, noise_sigma=noise,
                              drop_fraction=drop_fraction, hide_marker=hide_marker, hide_from_s=hide_from,
                              hide_for_s=hide_for, seed=seed,
                              origin_px=(0.3 * width, 0.53 * height), px_per_cm=30.0 * width / 1280)  # fmt: skip
    t_s = np.arange(round(duration * fps)) / fps
    run = run_robot("reversible", duration * 1000.0 + 1.0, stimulus_at_ms=[] if reverse_at is None else
                    [reverse_at * 1000.0], seed=seed)  # fmt: skip
    markers = marker_trajectories(run, t_s)
    for path in (out, truth):
        path.parent.mkdir(parents=True, exist_ok=True)
    try:
        render(markers, t_s, out, truth, settings)
    except MocapError as error:
        fail(str(error))
    typer.echo(f"wrote {out} ({len(t_s)} frames, {width}x{height} at {fps:g} fps) and {truth}")


@app.command()
def mocap(
    video: Annotated[Path, typer.Argument(help="Overhead video of the robot.")],
    out: Annotated[Path, typer.Option(help="Folder for tracks.csv, summary.json, traces.png, displacement.png.")],
    config: Annotated[Path | None, typer.Option(help="Mocap TOML config (docs/mocap.md).")] = None,
) -> None:
    """Track the three magenta markers and measure the forward speed."""
    from rich.progress import Progress

    from mocap.config import MocapConfig, MocapError
    from mocap.pipeline import analyze_video
    from server.mocap_files import write_mocap

    try:
        cfg = MocapConfig.load(config)
        with Progress(transient=True, disable=not sys.stderr.isatty()) as progress:
            task = progress.add_task(f"tracking {video.name}", total=None)
            result = analyze_video(video, cfg, progress=lambda k, n: progress.update(task, completed=k, total=n))
    except MocapError as error:
        fail(str(error))
    info = write_mocap(result, out, {"video": str(video), "config": str(config) if config else "default"})
    if result.status != "ok":
        typer.secho(f"{video}: {result.message}; wrote {out}", err=True, fg=typer.colors.YELLOW)
        raise typer.Exit(code=3)
    speed, err = info["speed_cm_per_min"], info["speed_stderr"]
    parts = ", ".join(f"{s['direction']} {s['speed_cm_per_min']:+.2f} cm/min" for s in info["segments"])
    typer.echo(f"{video}: {info['frames']} frames, scale {info['scale_cm_per_px']:.4f} cm/px, forward speed "
               f"{speed:.3f} +- {err:.3f} cm/min ({parts}); wrote {out}")  # fmt: skip


@app.command()
def serve(
    robot: Annotated[str, typer.Option(help="sim (the simulated robot) or beaglebone.")] = "sim",
    host: Annotated[str, typer.Option(help="Address to bind; off loopback a token is required.")] = "127.0.0.1",
    port: Annotated[int, typer.Option(help="API port.")] = 8000,
    dashboard_port: Annotated[int, typer.Option(help="Dashboard port.")] = 8080,
    no_dashboard: Annotated[bool, typer.Option("--no-dashboard", help="Do not start the dashboard.")] = False,
    token: Annotated[str | None, typer.Option(help="Bearer token (generated off loopback if not given).")] = None,
    record: Annotated[Path | None, typer.Option(help="Record every step into this folder.")] = None,
    data_dir: Annotated[Path, typer.Option(help="Folder for mocap jobs (SQLite table, uploads, results).")] = Path(
        "cpgbot-data"),  # fmt: skip
    protect_reads: Annotated[bool, typer.Option("--protect-reads", help="Token for reads and the websocket too.")]
    = False,  # fmt: skip
) -> None:
    """Run the robot's server: the real-time loop, the REST API and the websocket."""
    import uvicorn
    from pydantic import ValidationError

    from server.app import create_app
    from server.settings import Settings

    try:
        settings = Settings(robot=robot, host=host, port=port, dashboard_port=dashboard_port,
                            dashboard=not no_dashboard, token=token, record_dir=record, data_dir=data_dir,
                            protect_reads=protect_reads)  # fmt: skip
    except ValidationError as error:
        fail("; ".join(f"{'.'.join(map(str, e['loc'])) or 'settings'}: {e['msg']}" for e in error.errors()))
    shown = "localhost" if settings.loopback else settings.host
    base = f"{shown}:{settings.port}"
    typer.echo(f"cpgbot server on the {settings.robot} robot: http://{base}/api/status "
               f"(API docs http://{base}/docs, websocket ws://{base}/ws/state)")  # fmt: skip
    if settings.generated_token:
        typer.echo(f"token (needed for control and uploads): {settings.token}")
    if settings.dashboard and not _port_free(settings.host, settings.dashboard_port):
        fail(f"dashboard port {settings.dashboard_port} on {settings.host} is in use; choose another with "
             "--dashboard-port, or --no-dashboard")  # fmt: skip
    dashboard = None
    if settings.dashboard:
        dashboard = _start_dashboard(settings)
        typer.echo(f"dashboard: http://{shown}:{settings.dashboard_port}")
    if settings.record_dir is not None:
        typer.echo(f"recording into {settings.record_dir}")
    try:
        # Open websockets (the dashboard's among them) must not hold a shutdown up: motors stop in lifespan's end.
        uvicorn.run(create_app(settings), host=settings.host, port=settings.port, log_level="warning",
                    timeout_graceful_shutdown=2)  # fmt: skip
    finally:
        if dashboard is not None:
            dashboard.terminate()
            try:
                dashboard.wait(timeout=10)
            except subprocess.TimeoutExpired:
                dashboard.kill()


def _port_free(host: str, port: int) -> bool:
    import socket

    with socket.socket(socket.AF_INET6 if ":" in host else socket.AF_INET) as probe:
        probe.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            probe.bind((host, port))
        except OSError:
            return False
    return True


def _start_dashboard(settings) -> subprocess.Popen:
    """The dashboard in a process of its own (its drawing cannot slow the API); it ends with this one."""
    api = f"http://127.0.0.1:{settings.port}" if settings.loopback or settings.host in ("0.0.0.0", "::") else (
        f"http://{settings.host}:{settings.port}")  # fmt: skip
    env = {**os.environ, "CPGBOT_DASHBOARD_TOKEN": settings.token or ""}
    command = [sys.executable, "-m", "server.cli", "dashboard", "--server", api, "--host", settings.host,
               "--port", str(settings.dashboard_port), "--parent-pid", str(os.getpid())]  # fmt: skip
    return subprocess.Popen(command, env=env)


@app.command()
def dashboard(
    server: Annotated[str, typer.Option(help="The API server's URL.")] = "http://127.0.0.1:8000",
    token: Annotated[str | None, typer.Option(envvar="CPGBOT_DASHBOARD_TOKEN",
                                              help="The server's bearer token, if it needs one.")] = None,
    host: Annotated[str, typer.Option(help="Address the dashboard binds.")] = "127.0.0.1",
    port: Annotated[int, typer.Option(help="Dashboard port.")] = 8080,
    parent_pid: Annotated[int | None, typer.Option(hidden=True, help="Exit when this process is gone.")] = None,
) -> None:
    """The browser dashboard (viser) for a running server: live network and robot, controls, uploads."""
    from urllib.parse import urlsplit

    from web.dashboard import DashboardError, run_dashboard

    parts = urlsplit(server)
    if parts.scheme not in ("http", "https") or not parts.hostname:
        fail(f"--server {server!r}: give the API's URL, such as http://127.0.0.1:8000")
    if not 1 <= port <= 65535:
        fail(f"--port {port}: use 1-65535")
    typer.echo(f"cpgbot dashboard for {server}: http://{'localhost' if host == '127.0.0.1' else host}:{port}")
    try:
        run_dashboard(server, token or None, host, port, parent_pid)
    except DashboardError as error:
        fail(f"dashboard: {error}")


@app.command()
def ranges(
    out: Annotated[Path | None, typer.Option(help="Also write the table as CSV (parameter,min,nominal,max,unit).")]
    = None,  # fmt: skip
    dt: Annotated[float, typer.Option(help="Classifier step (ms).")] = 0.02,
) -> None:
    """One-at-a-time parameter ranges of the latch module (Poincaré viability, bisection to 3 digits)."""
    import pandas as pd
    from rich.console import Console
    from rich.table import Table

    from snn.ranges import PARAMETERS, parameter_ranges

    if not 0 < dt <= 0.1:
        fail(f"--dt {dt}: the classifier needs a fine step, 0 < dt <= 0.1 ms")
    console = Console(stderr=True)
    with console.status("searching ...") as status:
        found = parameter_ranges(dt_ms=dt, progress=lambda name: status.update(
            f"searching ... {name} done ({PARAMETERS.index(name) + 1}/{len(PARAMETERS)})"))  # fmt: skip
    table = Table(title="Latch module: one-at-a-time viable ranges (E1 and E2 together)")
    for column in ("parameter", "min", "nominal", "max", "unit", "note"):
        table.add_column(column, justify="right" if column in ("min", "nominal", "max") else "left")
    for r in found:
        table.add_row(r.parameter, f"{r.low:g}", f"{r.nominal:g}", f"{r.high:g}", r.unit, r.note)
    Console().print(table)
    if out is not None:
        frame = pd.DataFrame([{"parameter": r.parameter, "min": r.low, "nominal": r.nominal, "max": r.high,
                               "unit": r.unit} for r in found])  # fmt: skip
        from server.atomic import atomic_folder

        with atomic_folder(out.parent) as tmp:  # the CSV appears whole or not at all
            frame.to_csv(tmp / out.name, index=False)
        typer.echo(f"wrote {out}")


@app.command()
def montecarlo(
    variant: Annotated[str, typer.Option(help="one (E1 varies), same (E1 and E2 alike) or independent.")],
    samples: Annotated[int, typer.Option(help="Number of random modules.")],
    out: Annotated[Path, typer.Option(help="Folder for summary.json, samples.parquet and the finished chunks.")],
    spread: Annotated[float, typer.Option(help="Size of the variation, in (0, 1].")] = 0.10,
    seed: Annotated[int, typer.Option(help="Random seed.")] = 0,
    scheduler: Annotated[str | None, typer.Option(help="Address of a Dask scheduler (tcp://host:port); "
                                                       "default a LocalCluster here.")] = None,  # fmt: skip
    chunk_size: Annotated[int, typer.Option(help="Modules per Dask task.")] = 2000,
    dt: Annotated[float, typer.Option(help="Classifier step (ms).")] = 0.02,
) -> None:
    """The Monte Carlo experiment of SPEC section 8, on Dask; rerun after a crash to finish what is missing."""
    from snn.montecarlo import Experiment, MonteCarloError, run

    if not 0 < dt <= 0.1:
        fail(f"--dt {dt}: the classifier needs a fine step, 0 < dt <= 0.1 ms")
    try:
        experiment = Experiment(variant, samples, spread, seed, chunk_size, dt)
        summary = run(experiment, out, scheduler)
    except MonteCarloError as error:
        fail(str(error))
    low, high = summary["ci95"]
    typer.echo(f"{summary['variant']}: {summary['failures']} of {summary['samples']} modules fail "
               f"({100 * summary['failure_rate']:.3f} %, 95 % CI {100 * low:.3f}-{100 * high:.3f} %); wrote {out}")


@app.command()
def lda(
    out: Annotated[Path, typer.Option(help="Folder for pointcloud.png and summary.json.")],
    samples: Annotated[int, typer.Option(help="Number of random modules.")] = 1000,
    spread: Annotated[float, typer.Option(help="Size of the variation, in (0, 1].")] = 0.15,
    seed: Annotated[int, typer.Option(help="Random seed.")] = 0,
    variant: Annotated[str, typer.Option(help="one, same or independent (the cloud is E1's variation).")] = "same",
) -> None:
    """The labelled point cloud of random variations and its linear discriminant axis."""
    import json

    from server import figures
    from server.atomic import atomic_folder
    from snn.cells import ModelError
    from snn.lda import point_cloud
    from snn.variation import Variant

    if samples <= 1:
        fail(f"--samples {samples}: give at least 2")
    if variant not in {v.value for v in Variant}:
        fail(f"--variant {variant!r}: use one of {[v.value for v in Variant]}")
    try:
        cloud = point_cloud(samples, spread, seed, variant)
    except (ModelError, ValueError) as error:
        fail(str(error))
    weights = cloud.axis_weights()
    summary = {"samples": samples, "spread": spread, "seed": seed, "variant": variant,
               "viable": int(cloud.viable.sum()), "failures": int((~cloud.viable).sum()),
               "lda_accuracy": cloud.accuracy, "axis_weights": weights}  # fmt: skip
    with atomic_folder(out) as tmp:
        figures.point_cloud(cloud, tmp / "pointcloud.png", spread)
        (tmp / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    top = ", ".join(f"{p} {w:+.2f}" for p, w in list(weights.items())[:4])
    typer.echo(f"{summary['failures']} of {samples} fail; LDA axis dominated by {top}; wrote {out}")


@app.command("figures")
def figures_command(
    out: Annotated[Path, typer.Option(help="Folder for the PNG figures.")],
) -> None:
    """Every figure of SPEC section 9 the offline tools can draw, from fresh simulations (a few minutes)."""
    from rich.console import Console

    from server.figure_set import draw_all

    if out.exists() and not out.is_dir():
        fail(f"--out {out} exists and is not a folder")
    with Console(stderr=True).status("drawing ...") as status:
        paths = draw_all(out, progress=lambda name: status.update(f"drawing {name} ..."))
    typer.echo("wrote " + ", ".join(str(p) for p in paths))


def main() -> None:
    app()


if __name__ == "__main__":
    main()
