"""Every TOML committed under experiments/ loads as what it is, so none rots unseen."""

from pathlib import Path

import pytest

from gp_rhc.config import load_config, read_toml
from gp_rhc.sweep import load_sweep

EXPERIMENTS = Path(__file__).resolve().parents[1] / "experiments"
FILES = sorted(EXPERIMENTS.rglob("*.toml"))


def kind_of(data: dict) -> str:
    """A sweep lists its algorithms; a kernel file (fit_kernel.py's output, read by
    kernel_check.py and the sweeps that copy it) is a lone [model] table; the rest are
    run configs."""
    if "algorithms" in data:
        return "sweep"
    return "kernel" if set(data) == {"model"} else "run"


def test_the_committed_files_are_found_and_of_every_kind():
    kinds = [kind_of(read_toml(path)) for path in FILES]
    assert len(FILES) > 50 and {"sweep", "kernel", "run"} == set(kinds)


@pytest.mark.parametrize("path", FILES, ids=[str(p.relative_to(EXPERIMENTS)) for p in FILES])
def test_a_committed_config_validates(path):
    """A sweep validates every cell (its bases and variants with it); a run config
    validates with its base resolved; a kernel file validates as the [model] of its
    folder's run.toml."""
    data = read_toml(path)
    kind = kind_of(data)
    if kind == "sweep":
        cells, _ = load_sweep(path)
        assert cells
    elif kind == "kernel":
        load_config(path.parent / "run.toml", model=data["model"])
    else:
        load_config(path)
