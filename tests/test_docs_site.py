"""make docs: the API reference builds from the docstrings, with the README's examples."""

import shutil
import subprocess
import sys
from pathlib import Path

import pytest

PDOC = shutil.which("pdoc") or str(Path(sys.executable).with_name("pdoc"))


def test_the_api_reference_builds_with_the_readme(tmp_path):
    if not Path(PDOC).is_file():
        pytest.skip("pdoc is not installed (make test installs it)")
    r = subprocess.run([PDOC, "--docformat", "google", "-o", str(tmp_path), "platoonlc"],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    top = (tmp_path / "platoonlc.html").read_text()
    # the README, its commands and its step-by-step section
    assert "make demo" in top and "Step by step, with your own controller on a CAV" in top
    sim = (tmp_path / "platoonlc" / "simulation.html").read_text()
    assert "Simulation" in sim and "reset" in sim and "step" in sim
    assert "PlatoonLaneChange-v0" in (tmp_path / "platoonlc" / "envs.html").read_text()
