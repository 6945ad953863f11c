"""The exploration notebooks execute top to bottom (small sizes) with the venv's own kernel."""

import gc
import os
import sys
import warnings
from pathlib import Path

import nbformat
import pytest
import zmq
from jupyter_client.kernelspec import KernelSpecManager
from jupyter_client.manager import KernelManager
from nbclient import NotebookClient

EXPERIMENTS = Path(__file__).resolve().parents[1] / "experiments"
# ipykernel installs this kernelspec inside the environment (sys.prefix) with the package;
# nothing is installed at test time and kernels elsewhere (user, system) are not looked at.
KERNELS = Path(sys.prefix) / "share" / "jupyter" / "kernels"
SMALL = {"JAXMIS_NB_SIZE": "200", "JAXMIS_NB_RES": "16", "JAXMIS_NB_SPP": "4",
         "MPLBACKEND": "Agg", "XLA_FLAGS": os.environ.get("XLA_FLAGS", "")}


def _kernel_manager() -> KernelManager:
    if not (KERNELS / "python3" / "kernel.json").exists():
        pytest.skip(f"no python3 kernelspec in {KERNELS} (is ipykernel installed in the venv?)")
    specs = KernelSpecManager(kernel_dirs=[str(KERNELS)])
    # a zmq context of its own, destroyed after the run
    manager = KernelManager(kernel_name="python3", kernel_spec_manager=specs,
                            context=zmq.Context())
    spec = manager.kernel_spec
    assert Path(spec.resource_dir).resolve().is_relative_to(Path(sys.prefix).resolve())
    # jupyter_client runs argv 'python' as sys.executable: this venv's interpreter
    assert spec.argv[0] in ("python", "python3", sys.executable), spec.argv
    return manager


@pytest.mark.parametrize("name", ["explore_1d.ipynb", "explore_render.ipynb"])
def test_notebook_runs(name, monkeypatch):
    for key, value in SMALL.items():
        monkeypatch.setenv(key, value)
    notebook = nbformat.read(EXPERIMENTS / name, as_version=4)
    manager = _kernel_manager()
    client = NotebookClient(notebook, km=manager, timeout=240,
                            resources={"metadata": {"path": str(EXPERIMENTS)}})
    try:
        client.execute()
    finally:
        manager.cleanup_resources()
        manager.context.destroy(linger=0)
        # jupyter_client leaves a few zmq sockets to the garbage collector; collect them here,
        # where their ResourceWarnings can be silenced, not at an arbitrary later point
        del client, manager
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", ResourceWarning)
            gc.collect()
    errors = [o for cell in notebook.cells if cell.cell_type == "code"
              for o in cell.get("outputs", []) if o.get("output_type") == "error"]
    assert not errors, errors
