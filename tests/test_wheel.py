"""The package as users get it: a wheel, installed (not editable, no checkout), runs the demo."""
from __future__ import annotations

import shutil
import subprocess
import sys
import sysconfig
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def test_an_installed_wheel_runs_the_demo(tmp_path):
    pytest.importorskip("build")
    dist = tmp_path / "dist"
    # A copy of the package sources: building in the checkout would leave build/ behind.
    src = tmp_path / "src"
    skipped = {".venv", ".git", "demo-output", "build", ".pytest_cache", ".hypothesis"}
    shutil.copytree(ROOT, src, ignore=lambda folder, names: [
        n for n in names if (Path(folder) == ROOT and n in skipped) or n == "__pycache__" or n.endswith(".egg-info")])
    subprocess.run([sys.executable, "-m", "build", "--wheel", "--no-isolation", "--outdir", str(dist), str(src)],
                   check=True, capture_output=True)
    (wheel,) = dist.glob("ul14tools-*.whl")
    env_dir = tmp_path / "clean"
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(env_dir)], check=True)
    python = env_dir / "bin" / "python"
    subprocess.run([sys.executable, "-m", "pip", "--python", str(python), "install", "--quiet",
                    "--no-deps", "--no-index", str(wheel)], check=True)
    # The dependencies come from this environment's site-packages, added by a .pth file (nothing
    # is downloaded); .pth files inside that folder are not run, so its editable ul14tools is not seen.
    site = subprocess.run([str(python), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                          check=True, capture_output=True, text=True).stdout.strip()
    Path(site, "deps.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")
    where = subprocess.run([str(python), "-c", "import ul14tools; print(ul14tools.__file__)"], cwd=tmp_path,
                           check=True, capture_output=True, text=True).stdout
    assert where.startswith(str(env_dir)) and (Path(where).parent / "py.typed").is_file()
    run = subprocess.run([str(env_dir / "bin" / "ul14"), "demo", "--out", str(tmp_path / "demo"), "--no-models"],
                         cwd=tmp_path, capture_output=True, text=True)
    assert run.returncode == 0, run.stderr[-2000:]
    assert "page:" in run.stdout and (tmp_path / "demo" / "leaderboard" / "index.html").is_file()
    version = subprocess.run([str(env_dir / "bin" / "ul14"), "--version"], capture_output=True, text=True).stdout
    from ul14tools import __version__

    assert version.strip() == f"ul14tools {__version__}"
