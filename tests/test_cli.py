"""The command line, run as a user would: a short run, a listing, and errors in one line."""

import subprocess
import sys

import pytest

from mpswarp.cli import main


def test_run_short(tmp_path, capsys):
    scene = tmp_path / "s.toml"
    scene.write_text(SMALL)
    assert main(["run", str(scene), "--device", "cpu", "--end-time", "0.02", "--quiet"]) == 0
    out = capsys.readouterr().out.strip().splitlines()
    assert len(out) == 1 and out[0].startswith("small:") and "steps to t = 0.02" in out[0]
    assert "particle-steps/s" in out[0]


def test_run_builtin_with_grid(capsys):
    assert main(["run", "hydrostatic_2d", "--device", "cpu", "--grid", "hash", "--end-time", "0.002", "--quiet"]) == 0
    assert "hydrostatic_2d:" in capsys.readouterr().out


def test_scenes_listing(capsys):
    assert main(["scenes"]) == 0
    out = capsys.readouterr().out
    for name in ("dam_break_2d", "dam_break_3d", "hydrostatic_2d", "hydrostatic_3d"):
        assert name in out


@pytest.mark.parametrize("args,words", [
    (["run", "no_such_scene"], "no scene file or built-in scene"),
    (["run", "hydrostatic_2d", "--end-time", "-1"], "--end-time"),
    (["run", "hydrostatic_2d", "--device", "cuda:7"], "--device"),
    (["run", "hydrostatic_2d", "--grid", "hash", "--search", "cell-loop"], "--search: the cell loop"),
    (["run", "hydrostatic_2d", "--fps", "inf"], "--fps: must be a positive, finite rate"),
    (["run", "hydrostatic_2d", "--fps", "1e10"], "--fps: a frame (1/1e+10 s) is shorter than one step"),
    (["run", "hydrostatic_2d", "--end-time", "inf"], "--end-time: must be a positive, finite time"),
])
def test_errors_are_one_line_exit_2(args, words, capsys):
    assert main(args) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1].startswith("mpswarp: error:") and words in err[-1]
    assert not any("Traceback" in line for line in err)


def test_bad_scene_file_subprocess(tmp_path):
    """Through the console entry point: exit status 2, one readable line, no traceback."""
    scene = tmp_path / "bad.toml"
    scene.write_text(SMALL.replace("particle_spacing = 0.02", "particle_spacing = -0.02"))
    r = subprocess.run([sys.executable, "-m", "mpswarp", "run", str(scene)], capture_output=True, text=True)
    assert r.returncode == 2
    assert "particle_spacing: must be positive" in r.stderr and "Traceback" not in r.stderr


def test_warnings_are_one_line(capsys):
    """A scene whose time step is adapted (on_courant_violation = "adapt") warns in one line."""
    assert main(["run", "courant_broken_2d", "--device", "cpu", "--end-time", "0.002", "--quiet"]) == 0
    err = [line for line in capsys.readouterr().err.splitlines() if "warning" in line.lower()]
    assert err and all(line.startswith("mpswarp: warning: numerics.time_step:") for line in err), err


def test_debug_shows_traceback():
    with pytest.raises(Exception):
        main(["--debug", "run", "no_such_scene"])


SMALL = """
name = "small"
dimension = 2
particle_spacing = 0.02
[physics]
kinematic_viscosity = 0.0
[numerics]
end_time = 0.1
[tank]
min = [0.0, 0.0]
max = [0.4, 0.3]
[[fluid]]
min = [0.0, 0.0]
max = [0.1, 0.2]
"""
