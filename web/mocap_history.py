"""The Motion capture tab's history: the server's newest jobs, each with its speed, and which one the page shows."""

from __future__ import annotations

import html
import time

#: How many of the server's newest jobs the tab lists (GET /api/mocap?limit=).
HISTORY_JOBS = 10
#: The job chooser's first choice: follow whichever job is newest.
NEWEST = "the newest"


def job_label(job: dict) -> str:
    """A job in the chooser: when it was uploaded, its file and the start of its id."""
    when = time.strftime("%H:%M:%S", time.localtime(job["created"])) if job.get("created") else "?"
    return f"{when} · {job.get('filename') or '?'} · {job['id'][:8]}"


def chooser_options(history: list[dict]) -> tuple[str, ...]:
    """The chooser's labels: NEWEST, then every job listed, newest first."""
    return (NEWEST, *(job_label(job) for job in history))


def chosen_job(label: str, history: list[dict]) -> str | None:
    """The id of the job a label names; None for NEWEST or a job no longer listed."""
    return next((job["id"] for job in history if job_label(job) == label), None)


def _speed(job: dict) -> str:
    summary = job.get("summary")
    if job["status"] == "failed":
        return f"failed: {html.escape(job.get('error') or 'unknown error', quote=False)}"
    if summary is None:
        return job["status"]
    cycles = summary.get("whole_cycles")
    over = f" over {cycles} cycles" if cycles else ""
    return f"{summary['speed_cm_per_min']:+.3f} ± {summary['speed_stderr']:.3f} cm/min{over}"


def history_markdown(history: list[dict], shown: str | None) -> str:
    """The newest jobs as a table (upload time, file, speed or state), the one shown in bold."""
    if not history:
        return ""
    rows = []
    for job in history:
        when, name, speed = job_label(job).split(" · ")[0], html.escape(job.get("filename") or "?"), _speed(job)
        if job["id"] == shown:
            when, name, speed = f"**{when}**", f"**{name}**", f"**{speed}**"
        rows.append(f"| {when} | {name} | {speed} |")
    return (
        f"**The server's {len(history)} newest analyses** (choose one above to see its figures)\n\n"
        "| uploaded | file | forward speed |\n|---|---|---|\n" + "\n".join(rows)
    )
