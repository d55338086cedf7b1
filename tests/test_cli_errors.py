"""Careless input, table-driven: exit status 2, one line on stderr naming the input, no traceback,
and the destination untouched."""

import os
import signal
from pathlib import Path

import numpy as np
import pytest

from flexsim.cli import main

ROOT = Path(__file__).resolve().parent.parent
REC = str(ROOT / "controllers" / "recommended.npz")
RIG_SPEC = str(ROOT / "models" / "two_link_rig.toml")


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    d = tmp_path_factory.mktemp("bad")
    (d / "binary.toml").write_bytes(bytes(range(256)) * 4)
    good = (ROOT / "controllers" / "h2.npz").read_bytes()
    (d / "truncated.npz").write_bytes(good[:3000])
    (d / "text.npz").write_text("not a controller\n")
    (d / "copy.npz").write_bytes((ROOT / "controllers" / "pd.npz").read_bytes())
    (d / "copy.json").write_text((ROOT / "controllers" / "pd.json").read_text())
    z = dict(np.load(ROOT / "controllers" / "pd.npz"))
    z["A"] = z["A"].copy()
    z["A"][0, 0] = np.nan
    np.savez(d / "nan.npz", **z)
    big = (ROOT / "models" / "two_link.toml").read_text().replace("elements_per_link = 10", "elements_per_link = 10000")
    (d / "big.toml").write_text(big)
    segs = (ROOT / "models" / "two_link.toml").read_text().replace("segments_per_link = 10", "segments_per_link = 10000")
    (d / "segs.toml").write_text(segs)
    (d / "modes.toml").write_text("flexible_modes = 100\n")
    paper = (ROOT / "models" / "two_link.toml").read_text()
    (d / "mm.toml").write_text(paper.replace("thickness_m = 0.0015", "thickness_m = 1.5", 1))       # mm typed as m
    (d / "tiny.toml").write_text(paper.replace("length_m = 0.3", "length_m = 1e-9", 1))
    (d / "huge.toml").write_text(paper.replace("length_m = 0.3", "length_m = 1e6", 1))
    # within every field's range, yet a chain so stiff for its mass that it needs sub-µs steps
    stiff = paper.replace("length_m = 0.3", "length_m = 0.02").replace("mass_per_length_kg_m = 0.1993",
                                                                        "mass_per_length_kg_m = 0.001")
    (d / "stiff.toml").write_text(stiff.replace("youngs_modulus_pa = 113.8e9", "youngs_modulus_pa = 9e11"))
    fam = "[[family]]\nname='m'\nmoves_deg=[[[0,0],[1,1]]]\n"
    (d / "suite_number.toml").write_text("suite = 3\n" + fam)
    (d / "suite_nospec.toml").write_text("[suite]\narm_spec='nope.toml'\n" + fam)
    (d / "suite_strings.toml").write_text("family = ['a', 'b']\n")
    (d / "a_file").write_text("x")
    (d / "plan.csv").write_text("time [s],excitation1 [N·m],excitation2 [N·m]\n0.0,0,0\n0.002,0,0\n0.004,0,0\n")
    (d / "badplan.csv").write_text("t,a,b\n0,0,0\n")
    (d / "log.csv").write_text("time [s],tau1 [N·m],tau2 [N·m],theta1 [rad],theta2 [rad]\n"
                               "0.0,0,0,0,0\n0.001,0,0,0,0\n0.002,0,0,0,0\n")
    (d / "a_dir.rrd").mkdir()
    os.symlink(d / "elsewhere.rrd", d / "link.rrd")
    return d


CASES = [
    # (argv with {d} for the folder of bad files, text the message must contain)
    (["modes", "--config", "{d}/binary.toml"], "not a text"),
    (["synth", "--method", "h2", "--design", "{d}/binary.toml"], "not a text"),
    (["run", "--controller", "{d}/truncated.npz"], "not a flexsim controller"),
    (["run", "--controller", "{d}/text.npz"], "not a flexsim controller"),
    (["run", "--controller", "{d}/nan.npz"], "NaN"),
    (["run", "--controller", str(ROOT / "controllers")], "is a directory"),
    (["run", "--controller", REC, "--duration", "inf"], "--duration"),
    (["run", "--controller", REC, "--duration", "nan"], "--duration"),
    (["run", "--controller", REC, "--seed", "-1"], "--seed"),
    (["run", "--controller", REC, "--noise", "nan"], "--noise"),
    (["run", "--controller", REC, "--noise", "10"], "--noise"),
    (["run", "--controller", REC, "--rate", "0"], "--rate"),
    (["run", "--controller", REC, "--disturbance", "1,2"], "--disturbance"),
    (["paper", "--duration", "-1"], "--duration"),
    (["paper", "--duration", "nan"], "--duration"),
    (["paper", "--duration", "0.0001"], "--duration"),
    (["model", "build", "--segments", "500"], "--segments"),
    (["compare", "--segments", "1"], "--segments"),
    (["compare", "--elements", "1"], "--elements"),
    (["modes", "--elements", "10000"], "--elements"),
    (["modes", "--config", "{d}/big.toml"], "elements_per_link"),
    (["model", "build", "--config", "{d}/segs.toml", "--out", "{d}/m.xml"], "segments_per_link"),
    (["synth", "--method", "h2", "--order", "200"], "--order"),
    (["synth", "--method", "h2", "--design", "{d}/modes.toml"], "flexible_modes"),
    (["synth", "--method", "h2", "--out", "/proc/h2.npz"], "/proc/h2.npz"),
    (["synth", "--method", "pd", "--out", "{d}/a_file/pd.npz"], "a_file"),
    (["run", "--controller", REC, "--out", "{d}/link.rrd"], "symbolic link"),
    (["run", "--controller", REC, "--out", "{d}/a_dir.rrd"], "directory"),
    (["run", "--controller", REC, "--out", "/dev/null"], "device"),
    (["run", "--controller", REC, "--out", "/proc/x.rrd"], "/proc/x.rrd"),
    (["robust", "--controller", REC, "--grid", "theta2=0:1:0"], "--grid"),
    # issue 20's careless cases: each once a traceback, a hang or a silent wrong output
    (["robust", "--controller", REC, "--grid", "theta2=0:inf:1"], "infinitely many"),
    (["robust", "--controller", REC, "--grid", "theta2=0:1e12:1e-6"], "between 1 and 1000"),
    (["modes", "--plot", "{d}/m.jpg"], "PNG"),
    (["evaluate", "--controllers", REC, "--out", ""], "empty path"),
    (["run", "--controller", REC, "--out", ""], "empty path"),
    (["run", "--controller", REC, "--config", "{d}/mm.toml"], "thickness_m = 1.5"),
    (["modes", "--config", "{d}/tiny.toml"], "length_m = 1e-09"),
    (["modes", "--config", "{d}/huge.toml"], "unit slip"),
    (["model", "build", "--config", "{d}/stiff.toml", "--out", "{d}/stiff.xml"], "steps per simulated second"),
    (["evaluate", "--controllers", REC, "--suite", "{d}/suite_number.toml"], "is a table"),
    (["evaluate", "--controllers", REC, "--suite", "{d}/suite_nospec.toml"], "no such file"),
    (["evaluate", "--controllers", REC, "--suite", "{d}/suite_strings.toml"], "each [[family]] is a table"),
    (["evaluate", "--controllers", REC, "--scheduler", "not a url"], "tcp://HOST:PORT"),
    (["evaluate", "--controllers", REC, "--scheduler", "tcp://127.0.0.1:abc"], "tcp://HOST:PORT"),
    (["evaluate", "--controllers", REC, "--scheduler", "localhost"], "tcp://HOST:PORT"),
    (["evaluate", "--controllers", REC, "--scheduler", ""], "tcp://HOST:PORT"),
    (["evaluate", "--controllers", f"{ROOT}/controllers/h2.npz,{ROOT}/controllers/sweep/h2.npz"],
     "'h2': two controllers share a name"),
    (["robust", "--controller", REC, "--grid", "theta2=0 theta2=1"], "theta2 given twice"),
    (["shape", "--controller", "{d}/copy.npz", "--out", "{d}/copy.npz"], "is the --controller file itself"),
    (["shape", "--controller", REC, "--out", "noext"], "controller files end in .npz"),
    (["run", "--controller", "own_controllers:raising", "--duration", "1.5"],
     "raised ValueError at t = 0.003 s: gain table not loaded"),
    (["run", "--controller", "own_controllers:strings", "--duration", "1.5"], "returned ('a', 'b')"),
    (["run", "--controller", "os:system", "--duration", "1.5"], "raised TypeError"),
    (["compare", "--segments", "60", "--duration", "0.01"], "at most 55 segments per link"),
    (["identify", "--log", "{d}/log.csv", "--plan", "{d}/plan.csv", "--spec", RIG_SPEC, "--params", "E1",
      "--out", "{d}/cal.toml"], "sampled at 500 Hz and --log"),
    (["identify", "--log", "{d}/log.csv", "--plan", "{d}/badplan.csv", "--spec", RIG_SPEC, "--params", "E1",
      "--out", "{d}/cal.toml"], "the header must be"),
    (["identify", "--log", "{d}/log.csv", "--plan", "{d}/plan.csv", "--spec", RIG_SPEC, "--params", "E1",
      "--out", "{d}/cal.txt"], "the calibrated spec is a .toml file"),
]


@pytest.mark.parametrize("argv,needle", CASES, ids=[" ".join(c[0][:4]) for c in CASES])
def test_bad_input_one_line_exit_2(argv, needle, files, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    argv = [a.replace("{d}", str(files)) for a in argv]
    before = {p: (p.stat().st_mtime_ns if p.exists() else None) for p in files.iterdir()}
    try:
        code = main(argv)
    except SystemExit as exc:
        code = exc.code
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2
    assert err and "Traceback" not in "\n".join(err)
    assert needle in err[-1]
    assert len([line for line in err if "error" in line]) == 1
    after = {p: (p.stat().st_mtime_ns if p.exists() else None) for p in files.iterdir()}
    assert after == before                                   # nothing touched, nothing new
    assert not any(tmp_path.iterdir())                       # nor in the working directory
    assert (files / "link.rrd").is_symlink() and (files / "a_dir.rrd").is_dir()


def test_negative_values_need_no_equals(tmp_path, capsys):
    out = tmp_path / "r.rrd"
    assert main(["run", "--controller", REC, "--start", "0,0", "--target", "-10deg,-5deg", "--duration", "0.3",
                 "--out", str(out)]) == 0
    err = capsys.readouterr().err
    assert "unfinished move" in err                          # 0.3 s < the 1 s move: said so
    assert out.stat().st_size > 0


def test_sigterm_mid_write_leaves_no_file(tmp_path):
    """A process terminated while writing leaves neither the target nor a hidden temporary."""
    import subprocess
    import sys

    target = tmp_path / "out.rrd"
    code = ("import os, signal, sys\n"
            "from flexsim.atomic import atomic_path\n"
            f"with atomic_path({str(target)!r}) as tmp:\n"
            "    tmp.write_bytes(b'half')\n"
            "    os.kill(os.getpid(), signal.SIGTERM)\n")
    rc = subprocess.run([sys.executable, "-c", code], capture_output=True).returncode
    assert rc == 128 + 15
    assert list(tmp_path.iterdir()) == []


def test_sigterm_mid_write_still_reaches_the_programs_own_handler(tmp_path):
    """A program that handles SIGTERM itself (a server flushing its state) still gets the signal
    when flexsim's write cleans up: the temporary goes, then the program's handler runs."""
    import subprocess
    import sys

    target, note = tmp_path / "out.json", tmp_path / "handler-ran"
    code = ("import os, signal, sys\n"
            "from flexsim.atomic import atomic_path\n"
            f"signal.signal(signal.SIGTERM, lambda s, f: open({str(note)!r}, 'w').write(str(s)))\n"
            f"with atomic_path({str(target)!r}) as tmp:\n"
            "    tmp.write_bytes(b'half')\n"
            "    os.kill(os.getpid(), signal.SIGTERM)\n")
    rc = subprocess.run([sys.executable, "-c", code], capture_output=True).returncode
    assert rc == 128 + 15
    assert note.read_text() == str(int(signal.SIGTERM))
    assert sorted(p.name for p in tmp_path.iterdir()) == ["handler-ran"]


def test_nonsense_is_warned_about(tmp_path, capsys):
    """Asked for, computed, and said to make little sense: a pulse after the run ends, a move
    longer than the run (in a suite and on the command line)."""
    assert main(["run", "--controller", REC, "--duration", "0.3", "--move-time", "0.1",
                 "--disturbance", "0.5,0.1,0.01,0", "--out", str(tmp_path / "r.rrd")]) == 0
    assert "after the run ends (0.3 s): it never acts" in capsys.readouterr().err
    suite = tmp_path / "s.toml"
    suite.write_text("[suite]\nduration_s = 0.3\n[[family]]\nname='long'\nmove_time_s = 0.5\nmoves_deg=[[[0,0],[1,1]]]\n"
                     "[[family]]\nname='late'\nkind='disturbance'\nat_deg=[[0,0]]\npulse=[0.4, 0.1, 0.01, 0]\n")
    assert main(["evaluate", "--controllers", REC, "--suite", str(suite), "--workers", "1",
                 "--out", str(tmp_path / "e")]) == 0
    err = capsys.readouterr().err
    assert "family 'long': the move (0.5 s) is not over before the run ends" in err
    assert "family 'late': the pulse starts at 0.4 s, after the run ends" in err


@pytest.mark.parametrize("argv", [
    ["synth", "--method", "pd", "--out", "{tmp}/pd.npz"],
    ["modes", "--plot", "{tmp}/m.png"],
    ["evaluate", "--controllers", "controllers/pd.npz", "--suite", "{tmp}/s.toml", "--out", "{tmp}/ev"],
    ["paper", "--duration", "0.2", "--out", "{tmp}/paper"],
    ["compare", "--duration", "0.1", "--segments", "4", "--elements", "4", "--out", "{tmp}/compare"],
])
def test_a_full_disk_is_one_line_and_leaves_nothing(argv, tmp_path, capsys, monkeypatch):
    """ENOSPC while a file is written: one line naming the file, exit 2, no temporary left."""
    import errno

    import flexsim.atomic as atomic

    (tmp_path / "s.toml").write_text('[suite]\nname = "one"\narm_spec = "models/two_link_motors.toml"\n'
                                     'duration_s = 0.2\n[[family]]\nname = "m"\nkind = "move"\nmove_time_s = 0.1\n'
                                     'moves_deg = [[[30, 60], [31, 61]]]\n')

    def full(src, dst):
        raise OSError(errno.ENOSPC, "No space left on device")
    monkeypatch.setattr(atomic.os, "replace", full)
    assert main([a.replace("{tmp}", str(tmp_path)) for a in argv]) == 2
    lines = capsys.readouterr().err.strip().splitlines()                # progress lines may come first
    assert "could not be written: No space left on device; free some space" in lines[-1]
    assert ": error: output " in lines[-1]
    assert not any("Traceback" in line for line in lines)
    assert not [p for p in tmp_path.rglob(".*") if p.is_file()]             # no temporary file left


def test_no_library_message_names_a_command_line_flag():
    """The library speaks of its own parameters; the command line owns its flags. Every string in
    flexsim/ outside flexsim/cli/ (docstrings aside) is searched for the parser's option names."""
    import argparse
    import ast
    import re

    from flexsim.cli import build_parser

    flags = set()
    stack = [build_parser()]
    while stack:
        parser = stack.pop()
        for action in parser._actions:
            flags |= {o for o in action.option_strings if o.startswith("--") and o != "--help"}
            if isinstance(action, argparse._SubParsersAction):
                stack.extend(action.choices.values())
    assert {"--out", "--config", "--scheduler", "--design"} <= flags
    pattern = re.compile(r"(?<![\w-])(" + "|".join(re.escape(f) for f in sorted(flags, key=len, reverse=True)) + r")(?![\w-])")
    found = []
    for path in sorted((ROOT / "flexsim").rglob("*.py")):
        if "cli" in path.relative_to(ROOT / "flexsim").parts:
            continue
        tree = ast.parse(path.read_text())
        docstrings = {id(n.body[0].value) for n in ast.walk(tree)
                      if isinstance(n, (ast.Module, ast.ClassDef, ast.FunctionDef, ast.AsyncFunctionDef))
                      and n.body and isinstance(n.body[0], ast.Expr) and isinstance(n.body[0].value, ast.Constant)}
        for node in ast.walk(tree):
            if isinstance(node, ast.Constant) and isinstance(node.value, str) and id(node) not in docstrings:
                text = node.value
                for m in pattern.finditer(text):
                    found.append(f"{path.relative_to(ROOT)}:{node.lineno}: {m.group(1)} in {text[:60]!r}")
    assert not found, "\n".join(found)


def _rrd_full(monkeypatch):
    """A disk with room for the rows, the table and the report, not for a recording."""
    import errno

    import flexsim.atomic as atomic

    real = atomic.os.replace

    def replace(src, dst):
        if str(dst).endswith(".rrd"):
            raise OSError(errno.ENOSPC, "No space left on device")
        return real(src, dst)
    monkeypatch.setattr(atomic.os, "replace", replace)


def test_a_full_disk_at_the_worst_case_recording_keeps_the_report(tmp_path, capsys, monkeypatch):
    """Rows and table fit, the worst-case recording does not: the report is written and says which
    recording is missing and why; before, the evaluation ended in a traceback without a report."""
    (tmp_path / "s.toml").write_text('[suite]\nname = "one"\narm_spec = "models/two_link_motors.toml"\n'
                                     'duration_s = 0.2\n[[family]]\nname = "m"\nkind = "move"\nmove_time_s = 0.1\n'
                                     'moves_deg = [[[30, 60], [31, 61]]]\n')
    _rrd_full(monkeypatch)
    assert main(["evaluate", "--controllers", "controllers/pd.npz", "--suite", str(tmp_path / "s.toml"),
                 "--workers", "1", "--out", str(tmp_path / "ev")]) == 0
    err = capsys.readouterr().err
    assert "the worst case of pd (m-000) was not recorded" in err and "No space left on device" in err
    report = (tmp_path / "ev" / "report.md").read_text()
    assert "| pd | m |" in report and "Worst case of pd (m-000) not recorded:" in report
    assert not list((tmp_path / "ev").glob("*.rrd"))
    assert not [p for p in tmp_path.rglob(".*") if p.is_file()]             # no temporary file left


def test_a_full_disk_in_demo_is_one_line(tmp_path, capsys, monkeypatch):
    _rrd_full(monkeypatch)
    assert main(["demo", "--duration", "0.2", "--out", str(tmp_path / "d.rrd")]) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert "could not be written: No space left on device" in lines[-1] and len(lines) == 1
    assert not [p for p in tmp_path.rglob("*") if p.is_file()]


def test_a_two_dof_controller_at_a_rate_its_loop_cannot_hold_still_gets_a_report(tmp_path, capsys):
    """At 100 Hz the recommended loop is unstable: its rows say "not run" (why, in the row), no
    worst case is re-run for a recording (there is nothing to shape for), and the report is written;
    before, the worst-case step redesigned the shaper, failed, and the evaluation ended without one."""
    (tmp_path / "s.toml").write_text('[suite]\nname = "slow"\narm_spec = "models/two_link_motors.toml"\n'
                                     'rate_hz = 100.0\nduration_s = 0.5\n[[family]]\nname = "m"\nkind = "move"\n'
                                     'move_time_s = 0.3\nmoves_deg = [[[30, 60], [33, 62]]]\n')
    assert main(["evaluate", "--controllers", "controllers/recommended.npz", "--suite", str(tmp_path / "s.toml"),
                 "--workers", "1", "--out", str(tmp_path / "ev")]) == 0
    out = capsys.readouterr().out
    report = (tmp_path / "ev" / "report.md").read_text()
    assert "| recommended | m | 0/1 | 0 |" in report and "1 not run" in report
    assert "no worst case recorded" in out and not list((tmp_path / "ev").glob("*.rrd"))


@pytest.mark.parametrize("rate", [3.0, 7.0, 66.0])
def test_a_suite_sampled_too_slowly_to_see_the_first_mode_is_refused(tmp_path, capsys, rate):
    """At 3 Hz over 0.5 s two samples read a tip peak of 0 and a stable arm; at 7 Hz a two-DOF
    controller's loop cannot be shaped. A rate not above twice the first flexible mode (33.1 Hz on
    the motor preset, `flexsim modes`) is refused before any work, naming the case and the rate."""
    (tmp_path / "s.toml").write_text(f'[suite]\nname = "slow"\narm_spec = "models/two_link_motors.toml"\n'
                                     f'rate_hz = {rate}\nduration_s = 0.5\n[[family]]\nname = "m"\nkind = "move"\n'
                                     f'move_time_s = 0.3\nmoves_deg = [[[30, 60], [33, 62]]]\n')
    assert main(["evaluate", "--controllers", "controllers/recommended.npz", "--suite", str(tmp_path / "s.toml"),
                 "--out", str(tmp_path / "ev")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and f"samples at {rate:g} Hz" in err and "33.1 Hz" in err and "> 66.29" in err
    assert not (tmp_path / "ev").exists()


@pytest.mark.parametrize("argv", [
    ["synth", "--method", "pd", "--out", "{f}.npz"],
    ["shape", "--controller", "controllers/robust.npz", "--shaper", "zv", "--out", "{f}.npz"],
    ["run", "--controller", "controllers/pd.npz", "--duration", "0.05", "--out", "{f}.rrd"],
    ["demo", "--duration", "0.05", "--out", "{f}.rrd"],
    ["model", "build", "--segments", "4", "--out", "{f}.xml"],
    ["modes", "--plot", "{f}.png"],
    ["robust", "--controller", "controllers/pd.npz", "--grid", "theta2=0 payload=0 e=1", "--no-margins",
     "--plot", "{f}.png"],
])
def test_no_command_replaces_an_existing_file_without_overwrite(argv, tmp_path, capsys):
    """One rule for every writer: an existing output is refused before any work, in one line naming
    it and the flag, and left as it was; ``--overwrite`` replaces it. (``shape --out`` replaced a
    file without a word.)"""
    stem = str(tmp_path / "old")
    args = [a.replace("{f}", stem) for a in argv]
    target = Path(next(a for a in args if a.startswith(stem)))
    target.write_bytes(b"the user's own file")
    assert main(args) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and f"{str(target)!r} exists" in err and "--overwrite" in err
    assert target.read_bytes() == b"the user's own file"
    if argv[0] in ("model", "modes"):                      # the cheap ones: --overwrite replaces it
        assert main(args + ["--overwrite"]) == 0
        assert target.read_bytes() != b"the user's own file"


def test_the_rate_check_finds_the_slowest_family_wherever_it_is(tmp_path, capsys):
    """Where the candidates differ: the first family samples at 1 kHz, the third at 50 Hz — the
    check names the third's case, not the first's."""
    (tmp_path / "s.toml").write_text('[suite]\nname = "mixed"\narm_spec = "models/two_link_motors.toml"\n'
                                     'duration_s = 0.5\n'
                                     + "".join(f'[[family]]\nname = "f{i}"\nkind = "move"\nrate_hz = {r}\n'
                                               f'move_time_s = 0.3\nmoves_deg = [[[30, 60], [33, 62]]]\n'
                                               for i, r in enumerate((1000.0, 500.0, 50.0, 800.0))))
    assert main(["evaluate", "--controllers", "controllers/pd.npz", "--suite", str(tmp_path / "s.toml"),
                 "--out", str(tmp_path / "ev")]) == 2
    err = capsys.readouterr().err
    assert "case f2-000 samples at 50 Hz" in err


def test_errors_come_by_kind_under_one_base(tmp_path):
    """A controller file that cannot be read is a ControllerFileError (a kind of bad input); a
    bad spec a SpecError; both FlexsimErrors, as are synthesis and simulation failures."""
    import flexsim as fx

    with pytest.raises(fx.ControllerFileError, match="not found"):
        fx.load_controller(tmp_path / "none.npz")
    (tmp_path / "junk.npz").write_bytes(b"junk")
    with pytest.raises(fx.ControllerFileError):
        fx.load_controller(tmp_path / "junk.npz")
    with pytest.raises(fx.SpecError) as info:
        fx.load_arm_spec(tmp_path / "none.toml")
    assert not isinstance(info.value, fx.ControllerFileError)
    for kind in (fx.SpecError, fx.ControllerFileError, fx.SynthesisError, fx.SimulationDiverged):
        assert issubclass(kind, fx.FlexsimError)
