"""The controller-method registry: every registered method is offered, resolvable and runs on a
stated arm; a new method is one function plus one registration line (a toy one proves it)."""

import json

import pytest

from flexsim import methods
from flexsim.cli import build_parser, main
from flexsim.design.collocated import pd_controller
from flexsim.io.controller_files import run_arm_spec_path
from flexsim.model.spec import DAMPED_ARM_SPEC_PATH, MOTORS_ARM_SPEC_PATH


@pytest.mark.parametrize("name", list(methods.METHODS))
def test_every_registered_method_resolves_and_names_its_arm(name):
    m = methods.get_method(name)
    assert callable(m.load())
    record = {"method": name, "arm_spec": "models/two_link_motors.toml"}
    expected = MOTORS_ARM_SPEC_PATH if m.runs_on == "own" else DAMPED_ARM_SPEC_PATH
    assert run_arm_spec_path(record).resolve() == expected.resolve()


def test_synth_offers_exactly_the_registry():
    synth = next(a for a in build_parser()._subparsers._group_actions[0].choices.items() if a[0] == "synth")[1]
    method = next(a for a in synth._actions if a.dest == "method")
    assert list(method.choices) == list(methods.METHODS)


def synthesize_toy(spec, *, rate_hz, name, progress=None, reads=None):
    import time

    from flexsim.design.arm_synthesis import ArmController, controller_record

    t0 = time.perf_counter()
    K, _ = pd_controller((1.0, 1.0), (0.05, 0.01), 2000.0)
    return ArmController("toy", K, controller_record(spec, K, "toy", name, rate_hz, t0, reads=reads))


@pytest.fixture
def toy():
    m = methods.register(methods.ControllerMethod("toy", "a toy PD", "test_methods:synthesize_toy", "own",
                                                  ("reads",)))
    yield m
    del methods.METHODS["toy"]


def test_a_registered_toy_method_is_synthesized_and_its_options_checked(toy, tmp_path, capsys):
    out = tmp_path / "toy.npz"
    assert main(["synth", "--method", "toy", "--reads", "theta", "--out", str(out), "--json"]) == 0
    rec = json.loads(capsys.readouterr().out)
    assert rec["method"] == "toy" and rec["reads"] == "theta" and rec["verification"]["sampled"]["stable"]
    stored = json.loads(out.with_suffix(".json").read_text())
    assert stored["name"] == "toy" and stored["runs_on"] == "models/two_link_motors.toml"
    assert main(["synth", "--method", "toy", "--terms", "2", "--out", str(tmp_path / "x.npz")]) == 2
    assert "--terms does not apply to --method toy (its options: --reads)" in capsys.readouterr().err
    with pytest.raises(Exception, match="registered twice"):
        methods.register(toy)


def test_synthesize_dispatches_to_every_registered_method_with_one_signature(toy):
    """The library's one way in: a registered method by name, its own options only."""
    import flexsim as fx

    spec = fx.load_arm_spec(fx.MOTORS_ARM_SPEC_PATH)
    d = fx.synthesize(spec, "toy", reads="theta")
    assert d.record["method"] == "toy" and d.record["reads"] == "theta"
    with pytest.raises(fx.SpecError, match="option 'terms' is not one it takes .its options: reads"):
        fx.synthesize(spec, "toy", terms=2)
    with pytest.raises(fx.SpecError, match="unknown; registered: .*toy"):
        fx.synthesize(spec, "nobody")
    pd = fx.synthesize(spec, "pd", kp=(1.0, 1.0), kd=(0.05, 0.02))
    assert pd.record["method"] == "pd" and pd.record["verification"]["sampled"]["stable"]
    assert pd.record["gains"] == fx.synthesize(spec, "pd", kp=(1.0, 1.0), kd=(0.05, 0.02)).record["gains"]


def synthesize_gained(spec, *, rate_hz, name, progress=None, gain=None):
    import time

    from flexsim.design.arm_synthesis import ArmController, controller_record

    t0 = time.perf_counter()
    g = 1.0 if gain is None else gain
    K, _ = pd_controller((g, g), (0.05, 0.01), 2000.0)
    return ArmController("gained", K, controller_record(spec, K, "gained", name, rate_hz, t0, gain_nm_rad=g))


def test_a_method_with_an_option_of_its_own_is_one_registration_and_synth_offers_its_flag(tmp_path, capsys):
    """One registration with a MethodOption: `flexsim synth` gets the flag (built from it, bounds
    and help included), passes its value, and refuses it for the other methods."""
    option = methods.MethodOption("gain", "float", "the toy's proportional gain, N·m/rad (default 1)", "K", low=0,
                                  high=10, low_open=True, unit=" N·m/rad")
    methods.register(methods.ControllerMethod("gained", "a toy with its own option", "test_methods:synthesize_gained",
                                              "own", (option,)))
    try:
        assert "--gain K" in build_parser()._subparsers._group_actions[0].choices["synth"].format_help()
        out = tmp_path / "g.npz"
        assert main(["synth", "--method", "gained", "--gain", "2.5", "--out", str(out)]) == 0
        record = json.loads(out.with_suffix(".json").read_text())
        assert record["method"] == "gained" and record["gain_nm_rad"] == 2.5
        capsys.readouterr()
        with pytest.raises(SystemExit) as info:                       # the parser's own refusal
            main(["synth", "--method", "gained", "--gain", "20", "--out", str(tmp_path / "h.npz")])
        assert info.value.code == 2 and "--gain: '20': at most 10 N·m/rad" in capsys.readouterr().err
        assert main(["synth", "--method", "pd", "--gain", "2", "--out", str(tmp_path / "i.npz")]) == 2
        assert "--gain does not apply to --method pd" in capsys.readouterr().err
        with pytest.raises(Exception, match="defined differently"):
            methods.register(methods.ControllerMethod("again", "x", "test_methods:synthesize_gained", "own",
                                                      (methods.MethodOption("gain", "int", "other"),)))
        with pytest.raises(Exception, match="defined by no registration"):
            methods.register(methods.ControllerMethod("nobody", "x", "test_methods:synthesize_gained", "own",
                                                      ("volume",)))
    finally:
        methods.METHODS.pop("gained", None)
        methods.OPTIONS.pop("gain", None)


@pytest.mark.parametrize("name", sorted(methods.METHODS))
def test_every_built_in_entry_has_the_one_signature(name):
    import inspect

    params = inspect.signature(methods.METHODS[name].load()).parameters
    assert [p for p in ("rate_hz", "name", "progress") if params[p].kind is inspect.Parameter.KEYWORD_ONLY] == \
        ["rate_hz", "name", "progress"]
    assert set(methods.METHODS[name].options) <= set(params)


@pytest.fixture
def ring_family():
    """A toy scenario family: moves from one configuration out to a ring of targets."""
    import math

    from flexsim.evaluation import suite

    @suite.family_kind("ring", keys=("centre_deg", "radius_deg", "points"))
    def _ring(fam, where):
        c = fam.get("centre_deg", [0, 0])
        r, n = fam.get("radius_deg", 10), fam.get("points", 4)
        start = tuple(math.radians(x) for x in c)
        return [(start, (math.radians(c[0] + r * math.cos(2 * math.pi * k / n)),
                         math.radians(c[1] + r * math.sin(2 * math.pi * k / n)))) for k in range(n)], None
    yield
    del suite.FAMILY_KINDS["ring"]


def test_a_registered_toy_family_expands_with_the_common_keys_parsed_once(ring_family):
    from flexsim.evaluation.suite import suite_from_dict

    s = suite_from_dict({"suite": {"name": "toy", "arm_spec": "models/two_link_motors.toml"},
                         "family": [{"name": "ring", "kind": "ring", "centre_deg": [30, 60], "radius_deg": 5,
                                     "points": 3, "draws": 2, "payload_kg": [0, 0.1], "noise_std_rad": 1e-5}]},
                        source="s.toml")
    assert [c.case_id for c in s.cases] == [f"ring-{k:03d}" for k in range(6)] and s.kinds == {"ring": "ring"}
    assert all(c.noise_std_rad == 1e-5 and 0 <= c.payload_kg <= 0.1 for c in s.cases)
    assert len({c.payload_kg for c in s.cases}) == 6                      # drawn per case
    with pytest.raises(Exception, match="'ring'"):                      # the kind is offered by name
        suite_from_dict({"suite": {"arm_spec": "models/two_link_motors.toml"},
                         "family": [{"name": "x", "kind": "nope"}]}, source="s.toml")


@pytest.mark.parametrize("name", list(methods.METHODS))
def test_every_method_writes_one_record_type_that_states_its_arm(name):
    """The record any method writes (one builder, one type) round-trips through
    ControllerRecord and states the arm it runs on: its own for a method registered 'own', the
    damped preset for the LMI designs made with design damping."""
    import time

    from flexsim.design.arm_synthesis import controller_record
    from flexsim.io.controller_record import ControllerRecord
    from flexsim.model.spec import load_arm_spec

    spec = load_arm_spec(MOTORS_ARM_SPEC_PATH)
    K, _ = pd_controller((1.0, 1.0), (0.05, 0.01), 2000.0)
    d = controller_record(spec, K, name, f"my_{name}", 1000.0, time.perf_counter(), gamma=1.5)
    rec = ControllerRecord.from_dict(json.loads(json.dumps(d)))
    assert rec.to_dict() == json.loads(json.dumps(d))
    assert rec.details == {"gamma": 1.5} and rec.name == f"my_{name}" and rec.rate_hz == 1000.0
    expected = MOTORS_ARM_SPEC_PATH if methods.get_method(name).runs_on == "own" else DAMPED_ARM_SPEC_PATH
    assert rec.run_spec_path().resolve() == expected.resolve() == run_arm_spec_path(d).resolve()
    assert rec.verification["sampled"]["stable"] and rec.arm_spec == "models/two_link_motors.toml"


def test_the_record_decides_the_arm_not_the_method(tmp_path):
    from flexsim.io.controller_files import CONTROLLERS_DIR, load_controller

    for f in sorted(CONTROLLERS_DIR.rglob("*.npz")):               # every committed file states it
        assert load_controller(f)[1]["runs_on"].startswith("models/"), f
    pd_on_damped = {"name": "x", "method": "pd", "arm_spec": "models/two_link_motors.toml",
                    "runs_on": "models/two_link_damped.toml"}
    assert run_arm_spec_path(pd_on_damped).resolve() == DAMPED_ARM_SPEC_PATH.resolve()
    older = {k: v for k, v in pd_on_damped.items() if k != "runs_on"}  # a file before the field: its method's rule
    assert run_arm_spec_path(older).resolve() == MOTORS_ARM_SPEC_PATH.resolve()


@pytest.mark.parametrize("data,words", [
    ([], "not a JSON object"),
    ({"method": "pd"}, "no name"),
    ({"name": "x"}, "no method"),
    ({"name": "", "method": "pd"}, "name = ''"),
])
def test_a_record_that_is_not_one_is_refused_naming_the_field(data, words):
    from flexsim.io.controller_record import ControllerRecord
    from flexsim.errors import SpecError

    with pytest.raises(SpecError, match=words):
        ControllerRecord.from_dict(data)


@pytest.mark.parametrize("record, arm", [
    ({"method": "user", "source": "pkg:K"}, MOTORS_ARM_SPEC_PATH),           # a StateSpace object
    ({"method": "law", "law": "CallableLaw", "source": "pkg:f"}, MOTORS_ARM_SPEC_PATH),   # a ControlLaw / callable
    ({"method": "nobody-registered"}, DAMPED_ARM_SPEC_PATH),                   # an old file of an unknown method
    ({"method": "law", "runs_on": "models/two_link_rig.toml"}, MOTORS_ARM_SPEC_PATH.with_name("two_link_rig.toml")),
])
def test_a_controller_without_a_record_of_its_arm_runs_where_each_rule_says(record, arm):
    """Where the candidates differ: a controller object of either kind (StateSpace, control law)
    runs on the motor preset, the standard suite's arm, as in evaluate; an old file of an unknown
    method on the damped preset; a stated ``runs_on`` before either rule."""
    assert run_arm_spec_path(record) == arm
