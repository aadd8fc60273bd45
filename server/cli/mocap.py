"""``cpgbot mocap``: track the markers in an overhead video and measure the forward speed."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Annotated

import typer

from server.cli.common import fail


def mocap(
    video: Annotated[Path, typer.Argument(help="Overhead video of the robot.")],
    out: Annotated[
        Path,
        typer.Option(help="Folder for tracks.csv, summary.json, traces.png, displacement.png, calibrated.toml."),
    ],
    config: Annotated[Path | None, typer.Option(help="Mocap TOML config (docs/mocap.md).")] = None,
) -> None:
    """Track the three magenta markers and measure the forward speed."""
    from rich.progress import Progress

    from mocap.config import MocapConfig, MocapError
    from mocap.files import write_mocap
    from mocap.pipeline import analyze_video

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
    cycles = info["whole_cycles"]
    across = f"over {cycles} whole gait cycles" if info["speed_stderr_from"] == "cycles" else "regression only"
    typer.echo(
        f"{video}: {info['frames']} frames, scale {info['scale_cm_per_px']:.4f} cm/px, forward speed "
        f"{speed:.3f} +- {err:.3f} cm/min ({across}; {parts}); {info['color']['description']}; wrote {out}"
    )
    for warning in info["warnings"]:
        typer.secho(f"warning: {warning}", err=True, fg=typer.colors.YELLOW)
