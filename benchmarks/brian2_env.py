"""Brian2's own virtual environment under benchmarks/ (Brian2 2.9 needs numpy < 2.3)."""

import subprocess
import sys
from pathlib import Path

VENV = Path(__file__).parent / ".brian2-venv"
REQUIREMENTS = ["brian2==2.9.0", "numpy<2.3", "cython", "setuptools"]


def brian2_python() -> Path:
    """The venv's interpreter, creating the venv and installing Brian2 on first use."""
    python = VENV / "bin" / "python"
    if not python.exists() or subprocess.run([python, "-c", "import brian2"], capture_output=True).returncode:
        print(f"creating Brian2's virtual environment in {VENV} ...", file=sys.stderr)
        subprocess.run([sys.executable, "-m", "venv", VENV], check=True)
        subprocess.run([python, "-m", "pip", "install", "--quiet", *REQUIREMENTS], check=True)
    return python
