"""The documentation builds strictly, and its code example is a working task."""

import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.skipif(
    shutil.which("mkdocs") is None and not Path(sys.prefix, "bin", "mkdocs").exists(),
    reason="mkdocs is not installed (pip install -e '.[dev]')",
)
def test_docs_build_strictly(tmp_path):
    result = subprocess.run(
        [sys.executable, "-m", "mkdocs", "build", "--strict", "-q", "-d", str(tmp_path / "site")],
        cwd=ROOT,
        capture_output=True,
        text=True,
        env={**os.environ, "NO_MKDOCS_2_WARNING": "1"},
    )
    assert result.returncode == 0, result.stdout + result.stderr
    assert (tmp_path / "site" / "api" / "index.html").exists()
    html = (tmp_path / "site" / "theory" / "index.html").read_text()
    assert "Choices in the audits" in html  # theory/README.md was included


def test_extending_example_is_a_working_task():
    text = (ROOT / "docs" / "extending.md").read_text()
    code = re.search(r"```python\n(.*?)```", text, re.S).group(1)
    namespace: dict = {}
    exec(code, namespace)
    import torch

    task = namespace["Drift"]()
    traj = task.rollout(
        lambda s: torch.zeros(*s.shape[:-1], 1), lambda s: torch.ones(*s.shape[:-1], 1), n=2
    )
    assert traj.states.shape == (2, 21, 1) and (traj.rewards <= 1).all()
    # the stated L_f is the exact one: the sampled Jacobian norm (the estimate / 1.1) reaches it
    assert task.estimate_lipschitz("f").value / 1.1 == pytest.approx(task.L_f, abs=1e-4)
