"""Files written by ``cpgbot simulate``: trace.parquet, spikes.csv, summary.json.

All files are first written into a hidden sibling folder of the output
folder and moved into place only when complete, so a failed run leaves
nothing half-written.
"""

from __future__ import annotations

import csv
import json
import os
import shutil
import tempfile
from collections.abc import Callable
from importlib.metadata import version
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from snn.activity import module_bursts, module_sequence, period_ms
from snn.protocols import ProtocolRun


def trace_table(run: ProtocolRun) -> pa.Table:
    """Column ``t_ms``, then ``v:<label>`` (mV) for every cell."""
    result = run.result
    columns = {"t_ms": result.t_ms}
    for k, label in enumerate(result.network.labels):
        columns[f"v:{label}"] = np.ascontiguousarray(result.v[:, k])
    return pa.table(columns)


def summary(run: ProtocolRun, settings: dict) -> dict:
    """The summary of a run: module sequence, period, spike counts, and what it ran with."""
    result = run.result
    bursts = module_bursts(result.network, result.spike_t_ms, result.spike_cell)
    period = period_ms(bursts, "A") if "A" in result.network.modules else None
    return {
        "circuit": run.circuit,
        "loop": "open",
        "module_sequence": module_sequence(bursts),
        "period_ms": period,
        "spike_counts": result.spike_counts(),
        "stimuli": [{"t_ms": t, "cell": cell} for t, cell in run.stimuli],
        "activations": [
            {"module": b.module, "start_ms": b.start_ms, "end_ms": b.end_ms, "e2_spikes": b.e2_spikes} for b in bursts
        ],
        "settings": settings,
        "cpgbot_version": version("cpgbot"),
    }


def write_simulation(run: ProtocolRun, out_dir: Path, settings: dict,
                     extra: Callable[[Path], None] | None = None) -> dict:  # fmt: skip
    """Write the run's files into ``out_dir`` atomically; ``extra(tmp_dir)`` may add more. Returns the summary."""
    out_dir = Path(out_dir)
    out_dir.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out_dir.name}.", dir=out_dir.parent))
    try:
        pq.write_table(trace_table(run), tmp / "trace.parquet")
        with open(tmp / "spikes.csv", "w", newline="") as f:
            writer = csv.writer(f)
            writer.writerow(["t_ms", "cell", "label"])
            labels = run.result.network.labels
            for t, cell in zip(run.result.spike_t_ms, run.result.spike_cell, strict=True):
                writer.writerow([f"{t:.6f}", int(cell), labels[cell]])
        info = summary(run, settings)
        (tmp / "summary.json").write_text(json.dumps(info, indent=2) + "\n")
        if extra is not None:
            extra(tmp)
        if not out_dir.exists():
            tmp.rename(out_dir)
        else:
            for item in tmp.iterdir():
                os.replace(item, out_dir / item.name)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return info
