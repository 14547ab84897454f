"""Every kind of bad scene is refused before any kernel runs, with the field and the reason."""

import tomllib
from importlib import resources

import pytest

import mpswarp
from mpswarp import SceneError, scene_from_dict


def base():
    text = resources.files("mpswarp.scenes").joinpath("dam_break_2d.toml").read_text()
    return tomllib.loads(text)


def refuse(data, field, words):
    with pytest.raises(SceneError) as e:
        scene_from_dict(data)
    assert e.value.field == field, str(e.value)
    for w in words:
        assert w in str(e.value), str(e.value)
    return e.value


def test_base_scene_is_valid():
    assert scene_from_dict(base()).name == "dam_break_2d"


def test_unknown_key():
    d = base()
    d["physics"]["viscosity"] = 1e-6
    refuse(d, "physics.viscosity", ["unknown key", "kinematic_viscosity"])
    d = base()
    d["colour"] = "blue"
    refuse(d, "colour", ["unknown key"])


@pytest.mark.parametrize("value", [0.0, -0.01])
def test_nonpositive_spacing(value):
    d = base()
    d["particle_spacing"] = value
    refuse(d, "particle_spacing", ["positive"])


def test_bad_dimension_and_vector_length():
    d = base()
    d["dimension"] = 4
    refuse(d, "dimension", ["2 or 3"])
    d = base()
    d["physics"]["gravity"] = [0.0, -9.8, 0.0]
    refuse(d, "physics.gravity", ["2 numbers"])


def test_fluid_outside_tank():
    d = base()
    d["fluid"][0]["max"] = [0.7, 0.292]
    refuse(d, "fluid[0]", ["outside the tank", "x"])


def test_fluid_overlapping_obstacle_wall():
    d = base()
    d["obstacle"] = [{"min": [0.1, 0.0], "max": [0.2, 0.1]}]
    refuse(d, "fluid[0]", ["overlaps", "obstacle[0]"])


def test_fluid_blocks_overlapping_each_other():
    d = base()
    d["fluid"].append({"min": [0.1, 0.1], "max": [0.2, 0.2]})
    refuse(d, "fluid[1]", ["overlaps fluid[0]"])


def test_time_step_breaking_sound_courant():
    d = base()
    d["numerics"]["time_step"] = 2e-4  # c = 23.9 m/s, l0 = 3.65 mm: c dt / l0 = 1.3
    refuse(d, "numerics.time_step", ["Courant", "c dt < l0"])


def test_time_step_breaking_velocity_courant():
    d = base()
    d["physics"]["sound_speed_factor"] = None
    d["physics"]["sound_speed"] = 1.0  # so only the flow-speed limit can bite
    d["numerics"]["time_step"] = 1e-3  # u_max ~ 2.4 m/s: u dt / l0 = 0.65
    refuse(d, "numerics.time_step", ["u_max dt < 0.2 l0"])


def test_time_step_too_small_to_finish():
    # gravity 1e30 m/s^2: c = 10 sqrt(2 g H) ~ 3e15 m/s, so dt ~ 3e-18 s and 1e16 steps to the end
    d = base()
    d["physics"]["gravity"] = [0.0, -1.0e30]
    refuse(d, "numerics.end_time", ["steps of dt", "more than 1e+09", "physics.gravity"])


def test_courant_numbers_out_of_range():
    d = base()
    d["numerics"]["courant_sound"] = 1.5
    refuse(d, "numerics.courant_sound", ["Courant"])
    d = base()
    d["numerics"]["courant_velocity"] = 0.3
    refuse(d, "numerics.courant_velocity", ["margin"])


def test_words_not_codes():
    d = base()
    d["numerics"]["grid"] = 1
    refuse(d, "numerics.grid", ["dense", "hash"])
    d = base()
    d["physics"]["pressure_gradient"] = "minimum"
    refuse(d, "physics.pressure_gradient", ["symmetric", "pmin"])


def test_tank_not_whole_spacings():
    d = base()
    d["tank"]["max"] = [0.5843, 0.438]
    refuse(d, "tank.max", ["whole number"])


def test_sound_speed_twice():
    d = base()
    d["physics"]["sound_speed"] = 22.0
    refuse(d, "physics.sound_speed", ["exactly one"])


@pytest.mark.parametrize("spacing,words", [(0.0004, "GiB"), (0.00002, "int32")])
def test_more_particles_than_device_holds(spacing, words):
    """Scenes of ~5e8 and ~1e14 particles are refused from their counts, before any array is made."""
    import dataclasses

    s = dataclasses.replace(mpswarp.resolve_scene("dam_break_3d"), particle_spacing=spacing)
    with pytest.raises(SceneError) as e:
        mpswarp.Simulation(s, device="cpu")
    assert e.value.field == "particle_spacing"
    assert "particles" in str(e.value) and words in str(e.value), str(e.value)


def test_malformed_toml(tmp_path):
    p = tmp_path / "bad.toml"
    p.write_text("dimension = = 2\n")
    with pytest.raises(SceneError, match="not valid TOML"):
        mpswarp.load_scene(p)


def test_scene_file_not_utf8(tmp_path):
    p = tmp_path / "latin1.toml"
    p.write_bytes('name = "d\u00e9j\u00e0"\n'.encode("latin-1"))
    with pytest.raises(SceneError, match="not UTF-8 text.*0xe9"):
        mpswarp.load_scene(p)


def test_unknown_scene_name():
    with pytest.raises(SceneError, match="built-in"):
        mpswarp.resolve_scene("no_such_scene")
