"""cpgbot installed from a wheel (``pip install .``, as on a board without the source tree) has all it reads."""

import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("snn", "hardware", "mocap", "server", "web")


def tracked(*paths: str) -> list[str]:
    out = subprocess.run(["git", "ls-files", *paths], cwd=ROOT, capture_output=True, text=True, check=True).stdout
    return out.split()


def test_the_wheel_holds_every_file_the_packages_read(tmp_path):
    # A wheel held the Python files only: on a board installed with `pip install .` the loop could not start
    # ("BeagleBone config .../hardware/beaglebone.toml: No such file or directory"), nor could mocap.
    source = tmp_path / "source"
    for name in ["pyproject.toml", "README.md", *tracked(*PACKAGES)]:
        (source / name).parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(ROOT / name, source / name)
    build = "import sys; from setuptools import build_meta; print(build_meta.build_wheel(sys.argv[1]))"
    done = subprocess.run(
        [sys.executable, "-c", build, str(tmp_path / "dist")], cwd=source, capture_output=True, text=True
    )
    assert done.returncode == 0, done.stderr[-3000:]
    wheel = tmp_path / "dist" / done.stdout.split()[-1]
    inside = set(zipfile.ZipFile(wheel).namelist())
    data = [name for name in tracked(*PACKAGES) if not name.endswith(".py")]
    assert "hardware/beaglebone.toml" in data and "mocap/default.toml" in data
    assert [name for name in data if name not in inside] == []
