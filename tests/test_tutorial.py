"""docs/tutorial.ipynb runs from top to bottom (nbclient, the project's own
Python as its kernel), its figures say what its text says, and it is kept
in git without outputs."""

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
TUTORIAL = ROOT / "docs" / "tutorial.ipynb"


def test_the_tutorial_is_stored_without_outputs():
    nbformat = pytest.importorskip("nbformat", reason="nbformat is not installed (.[test])")
    nb = nbformat.read(TUTORIAL, as_version=4)
    code = [c for c in nb.cells if c.cell_type == "code"]
    assert code and all(not c.outputs and c.execution_count is None for c in code)


@pytest.mark.slow
def test_the_tutorial_runs_and_its_robot_gets_there(tmp_path):
    nbformat = pytest.importorskip("nbformat", reason="nbformat is not installed (.[test])")
    nbclient = pytest.importorskip("nbclient", reason="nbclient is not installed (.[test])")
    pytest.importorskip("ipykernel", reason="ipykernel is not installed (.[test])")
    nb = nbformat.read(TUTORIAL, as_version=4)
    # ipykernel's own "python3" kernel is the Python that runs it: this one
    client = nbclient.NotebookClient(nb, timeout=600, kernel_name="python3",
                                     resources={"metadata": {"path": str(tmp_path)}})
    client.execute()
    outputs = [o for c in nb.cells if c.cell_type == "code" for o in c.outputs]
    text = "\n".join(o.get("text", "") for o in outputs)
    final = [float(m) for m in re.findall(r"final ([\d.]+) mm", text)]
    assert len(final) == 3 and max(final) < 5.0, text
    assert re.search(r"tool point ([\d.]+) mm from the goal", text)
    images = sum("image/png" in o.get("data", {}) for o in outputs)
    assert images == 2  # the two figures were drawn
