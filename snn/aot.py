"""The real-time loop's two kernels compiled ahead of time, so that its process runs without numba.

``python -m snn.aot`` (run by ``make``) compiles ``snn.cpg.closed_loop_step`` and
``closed_loop_substeps`` with numba's ahead-of-time compiler (``numba.pycc``) into the extension module
``snn/_loop_kernels*.so``, for the argument types the JIT itself infers on a warm-up run. The module carries a
digest of the model's sources: a module older than the sources is not used (the loop falls back to numba's JIT
and says so), so an edited kernel can never run in its old form.
"""

from __future__ import annotations

import hashlib
import importlib
import sys
from pathlib import Path

PACKAGE_DIR = Path(__file__).resolve().parent
MODULE = "_loop_kernels"
KERNELS = ("closed_loop_step", "closed_loop_substeps")


def sources_digest(package_dir: Path = PACKAGE_DIR) -> int:
    """A digest (int64) of the model's sources (``snn/*.py``): the compiled kernels hold the one they came from."""
    digest = hashlib.sha256()
    for path in sorted(package_dir.glob("*.py")):
        digest.update(path.name.encode() + b"\0" + path.read_bytes())
    return int(digest.hexdigest()[:15], 16)


def load(directory: Path = PACKAGE_DIR):
    """(the compiled module, None) when it is present and current; else (None, why not)."""
    if not list(directory.glob(f"{MODULE}.*")):
        return None, f"no kernels compiled ahead of time in {directory} (make builds them)"
    sys.modules.pop(MODULE, None)  # one loaded from another folder
    sys.path.insert(0, str(directory))
    try:
        module = importlib.import_module(MODULE)
    except ImportError as error:
        return None, f"the kernels compiled ahead of time do not load: {error}"
    finally:
        sys.path.remove(str(directory))
    if module.sources_digest() != sources_digest():
        return None, "the kernels compiled ahead of time are older than the model's sources (make rebuilds them)"
    return module, None


def build(output_dir: Path = PACKAGE_DIR) -> Path:
    """Compile the loop's kernels into ``output_dir``; the module's path."""
    import numpy as np
    from numba.pycc import CC

    from snn import cpg
    from snn.circuits import reversible_cpg

    controller = cpg.CpgController(reversible_cpg())
    controller.step(np.full(4, 0.5))  # the JIT infers each kernel's argument types from the loop's own arrays
    controller.step(np.full(4, 0.5), substeps=2)
    compiler = CC(MODULE)
    compiler.output_dir = str(output_dir)
    compiler.verbose = False
    for name in KERNELS:
        kernel = getattr(cpg, name)
        (signature,) = kernel.nopython_signatures
        compiler.export(name, signature)(kernel.py_func)
    digest = sources_digest()
    compiler.export("sources_digest", "i8()")(lambda: digest)
    compiler.compile()
    (built,) = output_dir.glob(f"{MODULE}.*")
    return built


if __name__ == "__main__":
    print(f"kernels compiled ahead of time: {build()}")
