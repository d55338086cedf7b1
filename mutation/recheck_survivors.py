"""Run the mutants a cosmic-ray session saw survive against today's tests.

After writing tests for the survivors of a session, this applies each surviving mutant's diff
to a scratch copy of the checkout (the module as it is now; a diff that no longer applies is
reported), runs the configuration's test command there, and prints which survive still. The
checkout you run it from is never changed.

    .venv/bin/python mutation/recheck_survivors.py mutation/loop_analysis.toml SESSION.sqlite
"""

from __future__ import annotations

import argparse
import os
import shutil
import sqlite3
import subprocess
import sys
import tempfile
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def survivors(session):
    with sqlite3.connect(session) as db:
        return db.execute("SELECT m.job_id, m.operator_name, m.start_pos_row, r.diff FROM work_results r "
                          "JOIN mutation_specs m ON m.job_id = r.job_id WHERE r.test_outcome = 'SURVIVED' "
                          "ORDER BY m.start_pos_row").fetchall()


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("config")
    p.add_argument("session")
    p.add_argument("--moved-to", metavar="FILE", help="where code of the module has moved since the session: a "
                                                        "diff that no longer applies to the module is tried there")
    p.add_argument("--shard", default="1/1", metavar="I/N", help="only every N-th survivor from the I-th (to run "
                                                                   "N of these at once)")
    args = p.parse_args(argv)
    cfg = tomllib.loads(Path(args.config).read_text())["cosmic-ray"]
    command, module = cfg["test-command"], cfg["module-path"]
    i, n = (int(x) for x in args.shard.split("/"))
    rows = survivors(args.session)[i - 1::n]
    scratch = Path(tempfile.mkdtemp(prefix="flexsim-recheck-"))
    repo = scratch / "repo"
    shutil.copytree(ROOT, repo, ignore=shutil.ignore_patterns(".venv", ".git", "runs", "site", "__pycache__",
                                                              "*.sqlite", ".pytest_cache"))
    if (ROOT.parent / "shared").exists():
        os.symlink(ROOT.parent / "shared", scratch / "shared")
    # the test command says "python": this interpreter (the project's venv), the copy's package
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1", PYTHONPATH=str(repo),
               PATH=os.pathsep.join([str(Path(sys.executable).parent), os.environ.get("PATH", "")]))
    left = 0
    try:
        base = subprocess.run(command, shell=True, cwd=repo, env=env, capture_output=True, text=True, timeout=600)
        if base.returncode:
            print(f"the tests fail without any mutant (exit {base.returncode}):\n{base.stdout[-2000:]}{base.stderr[-2000:]}")
            return 2
        for job, op, row, diff in rows:
            patch = diff.split("\n", 1)[1] if diff.startswith("--- mutation diff ---") else diff
            applied = subprocess.run(["patch", "-p1", "--forward", "--silent", "-r", "-", "-d", str(repo)],
                                     input=patch, text=True, capture_output=True)
            if applied.returncode and args.moved_to:
                patch = patch.replace(f"a/{module}", f"a/{args.moved_to}").replace(f"b/{module}", f"b/{args.moved_to}")
                applied = subprocess.run(["patch", "-p1", "--forward", "--silent", "-r", "-", "-d", str(repo)],
                                         input=patch, text=True, capture_output=True)
            if applied.returncode:
                print(f"NOT APPLIED  line {row + 1} {op}")
                left += 1
                continue
            try:
                out = subprocess.run(command, shell=True, cwd=repo, env=env, capture_output=True, text=True,
                                     timeout=600)
                killed = out.returncode != 0
            finally:
                subprocess.run(["patch", "-p1", "-R", "--silent", "-r", "-", "-d", str(repo)], input=patch,
                               text=True, capture_output=True, check=True)
            change = [ln[1:].strip() for ln in patch.splitlines() if ln.startswith("+") and not ln.startswith("+++")]
            print(f"{'killed  ' if killed else 'SURVIVES'}  line {row + 1} {op}: {change[0][:90] if change else ''}",
                  flush=True)
            left += not killed
    finally:
        shutil.rmtree(scratch, ignore_errors=True)
    print(f"{len(rows)} survivors of the session; {left} survive today's tests")
    return 0


if __name__ == "__main__":
    sys.exit(main())
