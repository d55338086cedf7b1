"""The package works outside its checkout: a wheel holds the arm specs and the controllers, and
installed into a fresh virtual environment it runs the main job from an empty directory."""

import json
import os
import shutil
import subprocess
import sys
import venv
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent


@pytest.mark.slow
def test_wheel_installed_outside_the_checkout_runs_demo_and_modes(tmp_path):
    dist = tmp_path / "dist"
    build = subprocess.run([sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", "-w", str(dist), str(ROOT)],
                           capture_output=True, text=True, cwd=tmp_path)
    assert build.returncode == 0, build.stderr[-2000:]
    for leftover in ("build", "flexsim.egg-info"):     # setuptools' scratch space in the source tree
        shutil.rmtree(ROOT / leftover, ignore_errors=True)
    wheel = next(dist.glob("flexsim-*.whl"))
    env_dir = tmp_path / "venv"
    venv.EnvBuilder(with_pip=True).create(env_dir)
    py = env_dir / "bin" / "python"
    site = subprocess.run([str(py), "-c", "import site; print(site.getsitepackages()[0])"], capture_output=True,
                          text=True, check=True).stdout.strip()
    # The dependencies come from this environment (no network needed); flexsim itself only from the wheel.
    deps = [p for p in sys.path if p.endswith("site-packages")]
    Path(site, "_flexsim_test_deps.pth").write_text("\n".join(deps) + "\n")
    inst = subprocess.run([str(py), "-m", "pip", "install", "-q", "--no-deps", str(wheel)], capture_output=True,
                          text=True)
    assert inst.returncode == 0, inst.stderr[-2000:]
    empty = tmp_path / "empty"
    empty.mkdir()
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"} | {"OPENBLAS_NUM_THREADS": "1"}
    where = subprocess.run([str(py), "-c", "import flexsim, flexsim.resources as r; print(flexsim.__file__); "
                                          "print(r.MODELS_DIR)"], capture_output=True, text=True, cwd=empty, env=env)
    file, models = where.stdout.split()
    assert file.startswith(site) and models.startswith(site)        # not the checkout
    exe = env_dir / "bin" / "flexsim"
    # the version has one source (flexsim/_version.py): the package, the wheel's metadata and --version say it
    import re

    source = re.search(r'__version__ = "([^"]+)"', (ROOT / "flexsim" / "_version.py").read_text()).group(1)
    assert not re.search(r'__version__ = "', (ROOT / "flexsim" / "__init__.py").read_text())
    pkg = subprocess.run([str(py), "-c", "import flexsim; print(flexsim.__version__)"], capture_output=True, text=True,
                         cwd=empty, env=env)
    assert pkg.stdout.strip() == source, pkg
    said = subprocess.run([str(exe), "--version"], capture_output=True, text=True, cwd=empty, env=env)
    meta = subprocess.run([str(py), "-c", "import importlib.metadata as m; print(m.version('flexsim'))"],
                          capture_output=True, text=True, cwd=empty, env=env)
    assert said.stdout.strip() == f"flexsim {source}" and meta.stdout.strip() == source, (said, meta)
    assert f"version = \"{source}\"" not in (ROOT / "pyproject.toml").read_text()       # not written twice
    modes = subprocess.run([str(exe), "modes", "--json"], capture_output=True, text=True, cwd=empty, env=env)
    assert modes.returncode == 0, modes.stderr
    assert abs(json.loads(modes.stdout)["frequencies_hz"][0] - 39.723) < 1e-3
    demo = subprocess.run([str(exe), "demo", "--duration", "1.5"], capture_output=True, text=True, cwd=empty, env=env)
    assert demo.returncode == 0, demo.stderr
    assert "recommended" in demo.stdout and (empty / "runs" / "demo.rrd").stat().st_size > 10_000
    assert not (empty / "controllers").exists()                   # nothing re-synthesized beside the user
