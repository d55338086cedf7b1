"""The documentation: the site builds with warnings as errors (the CLI reference generated from
the parser, the API reference from the docstrings), every parameter of the documented API is
documented (as python-control checks its own), and every Examples section runs."""

import dataclasses
import doctest
import importlib
import inspect
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
API = [line.split("::: ")[1].strip() for line in (ROOT / "docs" / "api.md").read_text().splitlines()
       if line.startswith("::: ")]


def _object(name):
    mod, _, attr = name.rpartition(".")
    try:
        return getattr(importlib.import_module(mod), attr)
    except (ImportError, AttributeError):
        return importlib.import_module(name)


def _documented(doc):
    names = set()
    for section in ("Parameters", "Attributes", "Other Parameters"):
        m = re.search(rf"^{section}\n-+\n(.*?)(?=^\w[\w ]*\n-+\n|\Z)", doc, re.S | re.M)
        if m:
            for line in m.group(1).splitlines():
                head = re.match(r"^([\w*][\w*, ]*?)\s*:", line)
                if head:
                    names |= {n.strip().lstrip("*") for n in head.group(1).split(",")}
    return names


def test_docs_site_builds_strict(tmp_path):
    # no -q: it hides the warnings from strict mode's count, and a build with warnings would pass
    r = subprocess.run([sys.executable, "-m", "mkdocs", "build", "--strict", "-d", str(tmp_path / "site")],
                       cwd=ROOT, capture_output=True, text=True, env=dict(os.environ, NO_MKDOCS_2_WARNING="1"))
    assert r.returncode == 0, r.stderr[-3000:]
    assert "WARNING" not in r.stderr, r.stderr[-3000:]
    cli = (tmp_path / "site" / "cli" / "index.html").read_text()
    assert "flexsim synth" in cli and "--delay-samples" in cli          # generated from the parser
    assert "hinfstruct" in (tmp_path / "site" / "api" / "index.html").read_text()


@pytest.mark.parametrize("name", API)
def test_every_public_parameter_is_documented(name):
    obj = _object(name)
    if inspect.ismodule(obj):
        assert obj.__doc__ and len(obj.__doc__) > 80
        return
    doc = inspect.getdoc(obj) or ""
    if inspect.isclass(obj):
        params = [f.name for f in dataclasses.fields(obj)] if dataclasses.is_dataclass(obj) else []
    else:
        params = [p for p in inspect.signature(obj).parameters if p != "self"]
    missing = [p for p in params if not p.startswith("_") and p not in _documented(doc)]
    assert not missing, f"{name}: undocumented {missing}"


@pytest.mark.parametrize("name", [n for n in API if "Examples" in (inspect.getdoc(_object(n)) or "")])
def test_examples_run(name):
    obj = _object(name)
    runner = doctest.DocTestRunner(optionflags=doctest.ELLIPSIS)
    for test in doctest.DocTestFinder(recurse=False).find(obj, name):
        runner.run(test)
    assert runner.failures == 0 and runner.tries > 0


def _python_block(text, marker):
    lines = text.split(marker, 1)[1].splitlines()
    start = next(i for i, line in enumerate(lines) if line.startswith("```python"))
    end = next(i for i in range(start + 1, len(lines)) if lines[i].startswith("```"))
    return "\n".join(lines[start + 1:end])


def test_the_readme_python_example_runs_and_the_getting_started_page_shows_it(tmp_path):
    code = _python_block((ROOT / "README.md").read_text(), "<!-- ci:python -->")
    assert code in (ROOT / "docs" / "getting-started.md").read_text()
    assert len(code.splitlines()) <= 12 and code.count("fx.") >= 7
    r = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, capture_output=True, text=True,
                       env=dict(os.environ, OPENBLAS_NUM_THREADS="1"))
    assert r.returncode == 0, r.stderr[-2000:]
    assert re.match(r"final error \d\.\d\de-0\d rad, residual tip \d+\.\d{4} mm RMS", r.stdout)
    assert (tmp_path / "runs" / "pd.rrd").stat().st_size > 10_000


def test_the_front_door_names_resolve_and_import_lazily():
    import flexsim

    for name in flexsim.__all__:
        assert getattr(flexsim, name) is not None, name
    r = subprocess.run([sys.executable, "-c", "import sys, flexsim; print(sorted(m for m in ('mujoco', 'control', "
                        "'cvxpy', 'scipy') if m in sys.modules))"], capture_output=True, text=True)
    assert r.stdout.strip() == "[]", r.stdout
