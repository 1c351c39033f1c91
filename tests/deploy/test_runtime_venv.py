"""A fresh venv with ONLY the runtime dependencies (`pip install .`, no extras) serves a placement,
and torch is not importable there: the runtime image needs nothing from the training side.

The project is copied to tmp_path first so that the build leaves nothing in the checkout, and the
server runs from tmp_path so that it imports the installed package, not the working tree.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import httpx
import pytest

from tests.api.helpers import AUTH_A, ROOT, launch

pytestmark = pytest.mark.slow


def _copy_project(dest: Path) -> Path:
    src = dest / "src"
    src.mkdir()
    for name in ("pyproject.toml", "README.md"):
        shutil.copy2(ROOT / name, src / name)
    ignore = shutil.ignore_patterns("__pycache__", "*.nbi", "*.nbc", "*.egg-info")
    for package in ("service", "training"):
        shutil.copytree(ROOT / package, src / package, ignore=ignore)
    return src


def test_runtime_only_venv_serves_a_placement_without_torch(tmp_path: Path) -> None:
    src = _copy_project(tmp_path)
    venv = tmp_path / "venv"
    subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True, timeout=120)
    python = venv / "bin" / "python"
    env = {k: v for k, v in os.environ.items() if k not in ("VIRTUAL_ENV", "PYTHONPATH")}
    install = subprocess.run(
        [str(python), "-m", "pip", "install", "--quiet", str(src)],
        capture_output=True, text=True, timeout=600, env=env, cwd=tmp_path,
    )
    assert install.returncode == 0, install.stdout[-3000:] + install.stderr[-3000:]
    frozen = subprocess.run([str(python), "-m", "pip", "freeze"], capture_output=True, text=True, check=True).stdout
    assert "torch" not in frozen.lower(), frozen
    no_torch = subprocess.run([str(python), "-c", "import torch"], capture_output=True, text=True, cwd=tmp_path)
    assert no_torch.returncode != 0 and "No module named 'torch'" in no_torch.stderr
    where = subprocess.run(
        [str(python), "-c", "import service; print(service.__file__)"],
        capture_output=True, text=True, check=True, cwd=tmp_path,
    ).stdout
    assert str(venv) in where, where

    # the console script declared in pyproject, from the fresh venv
    script = str(venv / "bin" / "packing-service")
    server = launch(f"sqlite:///{tmp_path / 'deploy.db'}", tmp_path / "server.log", argv=[script], cwd=tmp_path)
    try:
        with httpx.Client(base_url=server.base, headers=AUTH_A, timeout=30) as c:
            ship = c.post("/v1/shipments", json={"container": {"length": 80, "width": 45, "height": 45}})
            assert ship.status_code == 201, ship.text
            sid = ship.json()["id"]
            r = c.post(f"/v1/shipments/{sid}/placements",
                       json={"box_id": "SKU-1", "size": {"length": 30, "width": 20, "height": 10}})
            assert r.status_code == 201, r.text
            assert r.json()["position"] == {"x": 0, "y": 0, "z": 0}
            assert c.get(f"/v1/shipments/{sid}").json()["boxes_placed"] == 1
            # the installed package carries the viewer and the vendored browser assets (package data)
            for asset in ("/static/viewer.js", "/static/vendor/three/three.module.js",
                          "/static/vendor/three/addons/controls/OrbitControls.js",
                          "/static/vendor/swagger-ui/swagger-ui-bundle.js", "/static/vendor/redoc/redoc.standalone.js"):
                assert c.get(asset).status_code == 200, asset
            assert c.get(f"/v1/shipments/{sid}/view").status_code == 200
            assert c.get(f"/v1/shipments/{sid}/containers/0/render.svg").status_code == 200
    finally:
        server.stop()
    assert "torch" not in server.log().lower()
