import os

# One BLAS thread for the whole suite, set before numpy loads (and inherited by the processes the
# tests start, Dask's workers among them, which pin their own to one): results that go through
# BLAS then round alike in every process, and two threads do not oversubscribe the 2-core
# machines the suite runs on.
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import shutil  # noqa: E402
import subprocess  # noqa: E402
from pathlib import Path  # noqa: E402

import pytest  # noqa: E402

from flexsim.model.spec import load_arm_spec  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent


def _git_status():
    if not shutil.which("git") or not (ROOT / ".git").exists():
        return None
    out = subprocess.run(["git", "status", "--porcelain", "--untracked-files=all"], cwd=ROOT, capture_output=True,
                         text=True)
    return out.stdout if out.returncode == 0 else None


def _is_xdist_worker(config):
    """True inside a pytest-xdist worker: the checkout check and the background synthesis belong to
    the process that runs the whole session, not to each of its workers."""
    return hasattr(config, "workerinput")


def pytest_sessionstart(session):
    if not _is_xdist_worker(session.config):
        session.config._flexsim_git_status = _git_status()


#: The slowest test re-runs `flexsim synth --method tuned` (about a minute of one core).
TUNED_TEST = "test_tuned.py::test_recommended_is_what_synth_tuned_makes"

#: The tests that take seconds, run first so that the two workers of `pytest -n 2` (the README's
#: command) finish together instead of one of them ending the session alone on a long test.
SLOW_FIRST = (
    TUNED_TEST,
    "test_recording_view.py::",
    "test_calibration.py::test_the_fit_recovers_what_it_was_not_told",
    "test_packaging.py::",
    "test_evaluate.py::test_dask_local_cluster",
    "test_evaluate.py::test_two_concurrent_evaluations",
)


def pytest_collection_modifyitems(session, config, items):
    """Slow tests first (a stable sort, the same order in every xdist worker, as xdist requires)."""
    def rank(item):
        for i, key in enumerate(SLOW_FIRST):
            if key in item.nodeid:
                return i
        return len(SLOW_FIRST)
    items.sort(key=rank)


def _start_tuned_synthesis():
    import sys
    import tempfile

    tmp = tempfile.mkdtemp(prefix="flexsim-tuned-")
    out = Path(tmp) / "tuned.npz"
    with open(Path(tmp) / "stderr.txt", "w") as err:          # a file, not a pipe: its progress never blocks it
        proc = subprocess.Popen([sys.executable, "-m", "flexsim.cli", "synth", "--method", "tuned", "--rate", "1000",
                                 "--out", str(out)], stdout=subprocess.DEVNULL, stderr=err)
    return proc, out, tmp


def pytest_collection_finish(session):
    """Without xdist the suite is serial: the tuned synthesis starts in the background as soon as it
    is collected, on the core the suite leaves idle, and its test waits for it. Under xdist both
    cores are busy with workers, so the test runs it itself (scheduled first, see SLOW_FIRST)."""
    if _is_xdist_worker(session.config):
        return
    if any(item.nodeid.endswith(TUNED_TEST) for item in session.items):
        session.config._flexsim_tuned = _start_tuned_synthesis()


@pytest.fixture(scope="session")
def tuned_synthesis(request):
    """The file `flexsim synth --method tuned` wrote (started in the background, or here)."""
    tuned = getattr(request.config, "_flexsim_tuned", None)
    if tuned is None:
        tuned = request.config._flexsim_tuned = _start_tuned_synthesis()
    proc, out, tmp = tuned
    proc.wait()
    assert proc.returncode == 0, (Path(tmp) / "stderr.txt").read_text()[-2000:]
    return out


def pytest_sessionfinish(session, exitstatus):
    """The suite must leave the checkout as it found it (no stray logs, no rewritten files)."""
    tuned = getattr(session.config, "_flexsim_tuned", None)
    if tuned is not None:
        proc, _, tmp = tuned
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        shutil.rmtree(tmp, ignore_errors=True)
    if _is_xdist_worker(session.config):
        return
    before = getattr(session.config, "_flexsim_git_status", None)
    after = _git_status()
    if before is None or after is None or os.environ.get("FLEXSIM_SKIP_GIT_CHECK"):
        return
    new = sorted(set(after.splitlines()) - set(before.splitlines()))
    if new:
        print("\nflexsim: the test suite changed the checkout (git status --porcelain):\n  " + "\n  ".join(new))
        session.exitstatus = pytest.ExitCode.TESTS_FAILED


@pytest.fixture(scope="session")
def paper_spec():
    """Table I of the paper, as committed in models/two_link.toml."""
    return load_arm_spec()


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item, call):
    """With FLEXSIM_REQUIRE_ALL=1 (set by .ci/run) a skipped test fails: CI provides ../shared and
    Chromium, so a check that did not run there is a check that is missing."""
    outcome = yield
    report = outcome.get_result()
    if report.skipped and not hasattr(report, "wasxfail") and os.environ.get("FLEXSIM_REQUIRE_ALL") == "1":
        reason = report.longrepr[2] if isinstance(report.longrepr, tuple) else str(report.longrepr)
        report.outcome = "failed"
        report.longrepr = f"skipped where FLEXSIM_REQUIRE_ALL=1 (CI) requires every test to run: {reason}"
