"""Interrupts: Ctrl-C or SIGTERM on a 3-controller evaluation of the standard suite stops within
2 s on the process-pool path, keeps every finished row and says how many; a SIGKILL of the parent
leaves no worker alive 2 s later (workers die with their parent)."""

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
CONTROLLERS = ",".join(str(ROOT / "controllers" / f"{n}.npz") for n in ("recommended", "tuned", "pd"))


def _start(out):
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1")
    # started with SIGINT ignored, as a background job of a non-interactive shell (CI) starts it:
    # the command must still stop on Ctrl-C
    return subprocess.Popen([sys.executable, "-m", "flexsim.cli", "evaluate", "--controllers", CONTROLLERS,
                             "--workers", "2", "--batch", "4", "--out", str(out)], cwd=ROOT, env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_IGN))


def _wait_for_rows(out, proc, n=1, timeout=120):
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout:
        rows = _rows(out)
        if len(rows) >= n:
            return rows
        assert proc.poll() is None, proc.stderr.read()
        time.sleep(0.1)
    raise AssertionError("no row within the timeout")


def _rows(out):
    """The finished rows (a row being written is a hidden temporary beside them)."""
    return [p for p in (out / "rows").glob("*/*.json") if not p.name.startswith(".")]


def _alive(marker):
    """Processes whose command line holds ``marker`` (the evaluation's unique --out)."""
    pids = []
    for p in Path("/proc").iterdir():
        if p.name.isdigit():
            try:
                if marker in (p / "cmdline").read_bytes().decode(errors="replace") and \
                        (p / "stat").read_text().split()[2] != "Z":
                    pids.append(int(p.name))
            except OSError:
                pass
    return pids


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_interrupt_stops_within_2_s_and_keeps_the_rows(tmp_path, sig):
    out = tmp_path / f"eval-{sig.name}"
    proc = _start(out)
    _wait_for_rows(out, proc)
    t0 = time.monotonic()
    proc.send_signal(sig)
    proc.wait(timeout=30)
    elapsed = time.monotonic() - t0
    err = proc.stderr.read()
    assert proc.returncode == 130, err
    assert elapsed < 2.0, f"stopped after {elapsed:.1f} s"
    kept = _rows(out)
    assert not [p for p in (out / "rows").glob("*/.*")], "a temporary file was left behind"
    assert kept and f"{len(kept)} of 180 rows finished and kept" in err.splitlines()[-1]
    time.sleep(0.5)
    assert not _alive(str(out)), "a worker outlived the interrupted evaluation"


def test_sigkill_of_the_parent_leaves_no_worker(tmp_path):
    out = tmp_path / "eval-kill"
    proc = _start(out)
    _wait_for_rows(out, proc)
    assert len(_alive(str(out))) >= 2                          # the parent and its workers
    proc.kill()
    proc.wait()
    t0 = time.monotonic()
    while _alive(str(out)) and time.monotonic() - t0 < 2.0:
        time.sleep(0.05)
    assert not _alive(str(out)), f"orphans {time.monotonic() - t0:.1f} s after SIGKILL: {_alive(str(out))}"
