"""The wheel works without the source tree: built from the repository, installed without ``-e``
into a fresh virtual environment, its ``pushstudy`` runs ``scenarios``, ``solve seed`` and
``report`` on the small committed result folder ``tests/data/smoke`` (four runs of the smoke
study). The environment gets the dependencies from this one's site-packages through a plain
path entry (its ``.pth`` files, and so this checkout's editable install, are not read)."""

from __future__ import annotations

import shutil
import subprocess
import sys
import sysconfig
import venv
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _run(args: list[str], cwd: Path, timeout: float = 300) -> subprocess.CompletedProcess:
    return subprocess.run(args, cwd=cwd, capture_output=True, text=True, timeout=timeout)


SOURCE = ("pyproject.toml", "README.md", "problems", "solvers", "study")  # what the wheel is built from


@pytest.mark.slow
def test_the_installed_wheel_lists_solves_and_reports(tmp_path):
    source = tmp_path / "source"  # a copy, so that the build leaves nothing in the checkout
    source.mkdir()
    for name in SOURCE:
        copy = shutil.copytree if (ROOT / name).is_dir() else shutil.copy2
        copy(
            ROOT / name,
            source / name,
            **({"ignore": shutil.ignore_patterns("__pycache__")} if copy is shutil.copytree else {}),
        )
    build = _run(
        [sys.executable, "-m", "pip", "wheel", "--no-deps", "-w", str(tmp_path / "dist"), str(source)], tmp_path
    )
    assert build.returncode == 0, build.stderr
    (wheel,) = (tmp_path / "dist").glob("pushstudy-*.whl")

    env_dir = tmp_path / "fresh"
    venv.EnvBuilder(with_pip=False).create(env_dir)
    python = env_dir / "bin" / "python"
    install = _run([sys.executable, "-m", "pip", "--python", str(python), "install", "--no-deps", str(wheel)], tmp_path)
    assert install.returncode == 0, install.stderr
    site = Path(
        _run([str(python), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"], tmp_path).stdout.strip()
    )
    (site / "dependencies.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")

    where = _run([str(python), "-c", "import study, study.report, study.bench; print(study.__file__)"], tmp_path)
    assert where.returncode == 0, where.stderr
    assert Path(where.stdout.strip()).is_relative_to(env_dir)  # the wheel's copy, not this checkout

    pushstudy = str(env_dir / "bin" / "pushstudy")
    listed = _run([pushstudy, "scenarios"], tmp_path)
    assert listed.returncode == 0 and "seed" in listed.stdout, listed.stderr

    solved = _run([pushstudy, "solve", "seed", "--out", str(tmp_path / "plan")], tmp_path)
    assert solved.returncode == 0, solved.stdout + solved.stderr
    assert "SUCCESS" in solved.stdout and (tmp_path / "plan" / "trajectory.csv").is_file()

    results = tmp_path / "smoke"
    shutil.copytree(ROOT / "tests" / "data" / "smoke", results)
    reported = _run([pushstudy, "report", str(results)], tmp_path)
    assert reported.returncode == 0, reported.stdout + reported.stderr
    assert "seed" in (results / "REPORT.md").read_text(encoding="utf-8")
