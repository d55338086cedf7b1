"""The arm spec holds Table I and refuses bad input with an error naming field, value and fix."""

import math

import pytest

from flexsim.errors import SpecError
from flexsim.resources import PROJECT_ROOT as ROOT
from flexsim.model.spec import arm_spec_from_dict, load_arm_spec


def test_paper_table_one(paper_spec):
    s = paper_spec
    assert (s.link1.length_m, s.link2.length_m) == (0.3, 0.3)
    assert s.link1.thickness_m == 1.5e-3 and s.link2.thickness_m == 1e-3
    assert s.link1.width_m == 30e-3 and s.link2.width_m == 25e-3
    assert s.link1.mass_per_length_kg_m == 0.1993 and s.link2.mass_per_length_kg_m == 0.1107
    assert s.initial_angles_rad == pytest.approx((math.pi / 6, math.pi / 3))
    # Flexural rigidities quoted in DESIGN.md from Table I, and a titanium-like density.
    assert s.link1.flexural_rigidity_n_m2 == pytest.approx(0.9602, rel=1e-4)
    assert s.link2.flexural_rigidity_n_m2 == pytest.approx(0.2371, rel=1e-3)
    assert 4300 < s.link1.density_kg_m3 < 4500
    assert s.elements_per_link == 10 and not s.gravity
    assert s.hub_inertia_kg_m2 == s.payload_mass_kg == s.elbow_motor_mass_kg == 0.0


def _base():
    link = dict(length_m=0.3, thickness_m=1e-3, width_m=0.02, mass_per_length_kg_m=0.1,
                youngs_modulus_pa=1e11)
    return {"link1": dict(link), "link2": dict(link)}


@pytest.mark.parametrize("field", ["length_m", "thickness_m", "width_m", "mass_per_length_kg_m",
                                   "youngs_modulus_pa"])
@pytest.mark.parametrize("value", [0.0, -1.0])
def test_non_positive_link_values(field, value):
    data = _base()
    data["link2"][field] = value
    with pytest.raises(SpecError, match=rf"link2\.{field} = {value!r}: must be > 0"):
        arm_spec_from_dict(data)


@pytest.mark.parametrize("section,key", [("inertia", "hub_inertia_kg_m2"),
                                         ("inertia", "payload_inertia_kg_m2"),
                                         ("damping", "stiffness_damping_s"),
                                         ("damping", "modal_damping_ratio")])
def test_negative_inertia_or_damping(section, key):
    data = _base()
    data[section] = {key: -0.5}
    with pytest.raises(SpecError, match=rf"{section}\.{key} = -0.5: must be >= 0"):
        arm_spec_from_dict(data)


def test_zero_elements():
    data = _base()
    data["discretization"] = {"elements_per_link": 0}
    with pytest.raises(SpecError, match=r"elements_per_link = 0: must be a whole number >= 1"):
        arm_spec_from_dict(data)


def test_misspelt_key_suggests_the_right_one():
    data = _base()
    data["link1"]["lenght_m"] = data["link1"].pop("length_m")
    with pytest.raises(SpecError, match=r"unknown key link1\.lenght_m \(did you mean 'length_m'\?\)"):
        arm_spec_from_dict(data)


def test_unknown_section():
    data = _base()
    data["payload"] = {}
    with pytest.raises(SpecError, match=r"unknown section \[payload\]"):
        arm_spec_from_dict(data)


def test_missing_link_field():
    data = _base()
    del data["link1"]["youngs_modulus_pa"]
    with pytest.raises(SpecError, match=r"\[link1\] is missing youngs_modulus_pa"):
        arm_spec_from_dict(data)


def test_wrong_type():
    data = _base()
    data["link1"]["width_m"] = "wide"
    with pytest.raises(SpecError, match=r"link1\.width_m = 'wide': expected a finite number"):
        arm_spec_from_dict(data)


def test_missing_file(tmp_path):
    with pytest.raises(SpecError, match=r"not found; give a TOML arm spec file such as"):
        load_arm_spec(tmp_path / "absent.toml")


def test_invalid_toml(tmp_path):
    p = tmp_path / "bad.toml"
    p.write_text("[link1\nlength_m = 1\n")
    with pytest.raises(SpecError, match="not valid TOML"):
        load_arm_spec(p)


def test_replace_validates(paper_spec):
    assert paper_spec.replace(payload_mass_kg=0.05).payload_mass_kg == 0.05
    with pytest.raises(SpecError, match="payload_mass_kg"):
        paper_spec.replace(payload_mass_kg=-1.0)


# --- presets as overlays ----------------------------------------------------------------------------

def _paper_dict():
    import tomllib
    return tomllib.loads((ROOT / "models" / "two_link.toml").read_text())


def test_presets_are_the_paper_arm_plus_their_differences():
    # built by hand from the paper preset: the overlays must give exactly this, every other key the paper's
    from flexsim.model.spec import DAMPED_ARM_SPEC_PATH, MOTORS_ARM_SPEC_PATH
    d = _paper_dict()
    d["arm"]["name"] = "two_link_damped"
    d["damping"]["stiffness_damping_s"] = 2e-5
    damped = arm_spec_from_dict(d)
    d["arm"]["name"] = "two_link_motors"
    d["inertia"].update(shoulder_armature_kg_m2=1e-4, elbow_armature_kg_m2=2.5e-5)
    motors = arm_spec_from_dict(d)
    assert load_arm_spec(DAMPED_ARM_SPEC_PATH).replace(source=None) == damped
    assert load_arm_spec(MOTORS_ARM_SPEC_PATH).replace(source=None) == motors
    assert motors.link1 == load_arm_spec().link1 and motors.payload_mass_kg == 0.0


def test_user_overlay_on_a_preset(tmp_path):
    # base is found beside the file, else among the presets; a table replaces only the keys it lists
    f = tmp_path / "heavy.toml"
    f.write_text('base = "two_link_motors.toml"\n[inertia]\npayload_mass_kg = 0.1\n[link2]\nthickness_m = 0.0012\n')
    spec = load_arm_spec(f)
    assert spec.name == "heavy" and spec.payload_mass_kg == 0.1 and spec.shoulder_armature_kg_m2 == 1e-4
    assert spec.link2.thickness_m == 0.0012 and spec.link2.length_m == 0.3 and spec.stiffness_damping_s == 2e-5
    (tmp_path / "heavier.toml").write_text('base = "heavy.toml"\n[arm]\nname = "h2"\n[inertia]\npayload_mass_kg = 0.2\n')
    spec = load_arm_spec(tmp_path / "heavier.toml")
    assert spec.name == "h2" and spec.payload_mass_kg == 0.2 and spec.link2.thickness_m == 0.0012


@pytest.mark.parametrize("text, words", [
    ('base = "nowhere.toml"\n', ["nowhere.toml", "not found"]),
    ('base = 3\n', ["base = 3", "must name"]),
    ('base = "loop.toml"\n', ["loop", "chain of bases"]),
    ('base = "two_link.toml"\n[inertia]\npayload_kg = 0.1\n', ["payload_kg", "payload_mass_kg"]),
])
def test_bad_overlay_is_one_line(tmp_path, text, words):
    f = tmp_path / "loop.toml"
    f.write_text(text)
    with pytest.raises(SpecError) as e:
        load_arm_spec(f)
    msg = str(e.value)
    assert "\n" not in msg and all(w in msg for w in words)
