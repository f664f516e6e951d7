"""The notebooks are stored with outputs cleared (their figures are shown from docs/img) and
executed here (FFTENV_QUICK=1 shortens them): without errors, showing their figures inline (no
forced backend), writing only under the git-ignored ``_out/``."""

import importlib.util
import os
import pathlib
import re

import pytest

nbformat = pytest.importorskip("nbformat")
nbclient = pytest.importorskip("nbclient")

NB_DIR = pathlib.Path(__file__).resolve().parents[2] / "notebooks"
NOTEBOOKS = sorted(NB_DIR.glob("*.ipynb"))
SHOWS_FIGURES = {"01_quickstart.ipynb", "02_reproduce_paper.ipynb", "03_rl_vs_baseline.ipynb"}


@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.name for p in NOTEBOOKS])
def test_notebook_is_stored_without_outputs(path):
    nb = nbformat.read(path, as_version=4)
    for cell in nb.cells:
        if cell.cell_type == "code":
            assert not cell.outputs and cell.execution_count is None, f"{path.name}: clear outputs before committing"


@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.name for p in NOTEBOOKS])
def test_notebook_shows_its_figures_to_a_reader(path):
    """Stored without outputs, so the markdown shows the figures from docs/img, which must exist."""
    nb = nbformat.read(path, as_version=4)
    text = "\n".join(c.source for c in nb.cells if c.cell_type == "markdown")
    images = re.findall(r"!\[[^\]]*\]\(([^)]+)\)", text)
    if path.name in SHOWS_FIGURES:
        assert images, f"{path.name}: no figure for a reader of the repository"
    for img in images:
        assert (path.parent / img).resolve().is_file(), f"{path.name}: missing {img}"
    code = "\n".join(c.source for c in nb.cells if c.cell_type == "code")
    assert "matplotlib.use(" not in code  # a forced backend hides the figures in Jupyter


@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.name for p in NOTEBOOKS])
def test_notebook_executes(path, tmp_path, monkeypatch):
    if path.name.startswith("03") and importlib.util.find_spec("stable_baselines3") is None:
        pytest.skip("needs the train extra")
    monkeypatch.setenv("FFTENV_QUICK", "1")
    monkeypatch.delenv("MPLBACKEND", raising=False)  # the kernel's inline backend, as in Jupyter
    repo = str(NB_DIR.parent)
    monkeypatch.setenv("PYTHONPATH", repo + os.pathsep + os.environ.get("PYTHONPATH", ""))
    monkeypatch.setenv("FFTENV_REPO", repo)
    nb = nbformat.read(path, as_version=4)
    client = nbclient.NotebookClient(nb, timeout=600, kernel_name="python3",
                                     resources={"metadata": {"path": str(tmp_path)}})
    client.execute()
    outputs = [o for c in nb.cells if c.cell_type == "code" for o in c.outputs]
    assert not [o for o in outputs if o.output_type == "error"]
    images = [o for o in outputs if o.output_type == "display_data" and any(k.startswith("image/") for k in o.data)]
    if path.name in SHOWS_FIGURES:
        assert images, f"{path.name}: no figure shown"
    assert {p.name for p in tmp_path.iterdir()} <= {"_out"}, "outputs belong under the ignored _out/"
