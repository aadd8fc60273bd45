"""What the processes load, for a 512 MB board with no pyarrow build: the API never loads the model's compiler,
and the loop runs without pyarrow unless it records."""

import subprocess
import sys

from tests.server.helpers import ROOT


def run_python(code: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=300)


def test_the_api_process_loads_neither_numba_nor_pandas_nor_pyarrow():
    # numba with LLVM is about 60 MB of the loop process's memory, pandas 40 and pyarrow 30: the API, which only
    # describes the network and relays frames, must not hold its own copies.
    done = run_python(
        "import sys\n"
        "import server.app, server.loop.loop_process, server.routers.stream\n"
        "from snn.circuits import reversible_cpg\n"
        "reversible_cpg()\n"
        "print(sorted(m for m in ('numba', 'llvmlite', 'pandas', 'pyarrow') if m in sys.modules))\n"
    )
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == "[]"


def test_without_pyarrow_the_loop_walks_and_a_recording_is_refused_naming_what_is_missing(tmp_path):
    done = run_python(
        "import sys\n"
        "sys.modules['pyarrow'] = None  # as on Debian armhf, where no pyarrow exists\n"
        "from pathlib import Path\n"
        "from server.loop.build import build_runtime\n"
        "from server.loop.config import LoopConfig\n"
        "runtime = build_runtime(LoopConfig())\n"
        "runtime.realtime = False\n"
        "runtime.run_steps(4000)\n"
        "print(runtime.state, runtime.cpg.t_ms)\n"
        f"try:\n    build_runtime(LoopConfig(record_dir=Path({str(tmp_path)!r})))\n"
        "except RuntimeError as error:\n    print('refused:', error)\n"
    )
    assert done.returncode == 0, done.stderr
    walked, refused = done.stdout.strip().splitlines()
    assert walked == "running 2000.0"
    assert "pyarrow" in refused and "--record" in refused
    assert not any(tmp_path.iterdir())  # nothing half-made


def loop_maps(env: dict, tmp_path) -> tuple[str, dict]:
    """The loop process's memory map once a ``cpgbot serve`` walks, and its status."""
    import time

    import httpx

    from tests.server.helpers import Server

    tmp_path.mkdir()
    server = Server(tmp_path, env=env)
    try:
        deadline = time.monotonic() + 60
        while (status := httpx.get(f"{server.url}/api/status").json())["active_module"] is None:  # walking
            assert time.monotonic() < deadline, status
            time.sleep(0.2)
        return open(f"/proc/{server.loop_pid()}/maps").read(), status
    finally:
        server.stop()


def test_the_loop_walks_without_numba_on_the_kernels_compiled_ahead_of_time(tmp_path):
    # numba and LLVM were about 120 MB of the loop process's PSS: the loop steps the model with its two
    # kernels compiled ahead of time (make builds them) and never loads them.
    from snn import aot

    if aot.load()[0] is None:
        aot.build()
    maps, status = loop_maps({}, tmp_path / "ahead")
    assert status["state"] == "running" and status["sim_time_ms"] > 0
    assert "llvmlite" not in maps and "numba" not in maps
    maps, status = loop_maps({"CPGBOT_KERNELS": "jit"}, tmp_path / "jit")  # asked for: numba's JIT, as before
    assert status["state"] == "running"
    assert "llvmlite" in maps
