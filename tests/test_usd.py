"""USD export: round trip, USD's own validators, velocities against positions, interruption, memory.

The references here cannot share a bug with the exporter: the frames as the simulation produced
them (copied before the simulation moves on), the validators that ship with USD, and free fall,
where symplectic Euler (x_{n+1} = x_n + dt u_{n+1}) makes the finite difference of positions over
a frame differ from the mean of its end velocities by exactly g dt / 2.
"""

from __future__ import annotations

import dataclasses
import subprocess
import sys
import textwrap
import tomllib

import numpy as np
import pytest

import mpswarp

pxr = pytest.importorskip("pxr", reason="USD export needs usd-core")
from pxr import Gf, Sdf, Usd, UsdGeom, UsdValidation  # noqa: E402

from mpswarp import cli  # noqa: E402
from mpswarp.usd import StageInfo, UsdWriter, partial_path, write_usd  # noqa: E402


TINY_TOML = """\
name = "tiny"
dimension = 2
particle_spacing = 0.0146
[numerics]
end_time = 0.05
output_fps = 60.0
escaped = "retire"
[tank]
min = [0.0, 0.0]
max = [0.584, 0.438]
headroom = 0.3
[[fluid]]
min = [0.0, 0.0]
max = [0.146, 0.292]
"""


def tiny_dam_break_2d() -> mpswarp.Scene:
    """The 2D dam break (Martin & Moyce column a = 0.146 m) at l0 = a / 10: 200 fluid particles."""
    return mpswarp.scene_from_dict(tomllib.loads(TINY_TOML))


def tiny_dam_break_3d() -> mpswarp.Scene:
    """A 3D dam break at l0 = 0.05 m: 200 fluid particles."""
    return mpswarp.scene_from_dict({
        "name": "tiny_3d", "dimension": 3, "particle_spacing": 0.05,
        "physics": {"gravity": [0.0, -9.8, 0.0]},
        "numerics": {"end_time": 0.05, "escaped": "retire"},
        "tank": {"min": [0.0, 0.0, 0.0], "max": [1.0, 0.6, 0.2], "headroom": 0.4},
        "fluid": [{"min": [0.0, 0.0, 0.0], "max": [0.25, 0.5, 0.2]}],
    })


FREE_FALL = {
    "name": "free_fall_2d", "dimension": 2, "particle_spacing": 0.02,
    "physics": {"gravity": [0.0, -9.8]},
    # 50 steps per frame exactly, so every frame lands on its nominal time k / fps.
    "numerics": {"time_step": 2.0e-4, "end_time": 0.06, "output_fps": 100.0},
    "tank": {"min": [0.0, 0.0], "max": [0.4, 0.8]},
    # 0.5 m above the floor: 0.06 s of fall moves it 18 mm, far from any wall.
    "fluid": [{"min": [0.1, 0.5], "max": [0.3, 0.7]}],
}


def copy_frame(frame: mpswarp.Frame) -> mpswarp.Frame:
    # On the CPU a Frame's arrays may view the live device buffers, which the next step overwrites.
    arrays = {f.name: getattr(frame, f.name) for f in dataclasses.fields(frame)}
    return dataclasses.replace(frame, **{k: v.copy() for k, v in arrays.items() if isinstance(v, np.ndarray)})


def export(scene, path, fps=None, end_time=None, **options) -> list[mpswarp.Frame]:
    """Run ``scene`` into ``path`` with a UsdWriter; return copies of the frames written."""
    sim = mpswarp.Simulation(scene, device="cpu")
    frames = []
    with UsdWriter(path, sim, fps=fps, **options) as usd:
        for frame in sim.frames(end_time=end_time, fps=fps):
            usd.write_frame(frame)
            frames.append(copy_frame(frame))
    return frames


def validation_errors(path) -> list[str]:
    """Every validator registered with USD, run over the stage at every authored time."""
    stage = Usd.Stage.Open(str(path))
    validators = UsdValidation.ValidationRegistry().GetOrLoadAllValidators()
    assert len(validators) > 10  # the core, UsdGeom, UsdShade, UsdSkel, UsdPhysics... plugins loaded
    context = UsdValidation.ValidationContext(validators)
    span = UsdValidation.ValidationTimeRange(Gf.Interval(stage.GetStartTimeCode(), stage.GetEndTimeCode()), True)
    errors = list(context.Validate(stage, span)) + list(context.Validate(stage.GetRootLayer()))
    return [f"{e.GetValidator().GetMetadata().name if e.GetValidator() else '?'}: {e.GetName()}: {e.GetMessage()}"
            for e in errors if not e.HasNoError()]


def read(path, attr_name: str, code: float) -> np.ndarray:
    stage = Usd.Stage.Open(str(path))
    return np.asarray(stage.GetPrimAtPath("/Simulation/Fluid").GetAttribute(attr_name).Get(code))


def bits(a: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(a).view(np.uint8)


# -- round trip ----------------------------------------------------------------------------

@pytest.mark.parametrize("prim", ["instancer", "points"])
@pytest.mark.parametrize("scene", [tiny_dam_break_2d, tiny_dam_break_3d], ids=["2d", "3d"])
def test_round_trip_is_bit_exact(tmp_path, prim, scene):
    """positions, velocities, ids and pressure read back at several time codes equal the frames bit for bit."""
    path = tmp_path / "out.usdc"
    # save_every=2 spreads the frames over several appends to the file, which must not disturb them.
    frames = export(scene(), path, fps=200.0, end_time=0.04, prim=prim, save_every=2)
    assert len(frames) == 9
    positions = "positions" if prim == "instancer" else "points"
    d = frames[0].positions.shape[1]
    for k in (0, 1, 4, 7, 8):
        f = frames[k]
        x, u = read(path, positions, k), read(path, "velocities", k)
        assert x.dtype == np.float32 and x.shape == (len(f.positions), 3)
        assert np.array_equal(bits(x[:, :d]), bits(f.positions)), f"positions differ at frame {k}"
        assert np.array_equal(bits(u[:, :d]), bits(f.velocities)), f"velocities differ at frame {k}"
        if d == 2:
            assert not x[:, 2].any() and not u[:, 2].any()
        assert np.array_equal(read(path, "ids", k), f.ids)
        assert np.array_equal(bits(read(path, "primvars:pressure", k)), bits(f.pressures))
        speed = read(path, "primvars:speed", k)
        np.testing.assert_allclose(speed, np.linalg.norm(f.velocities, axis=1), rtol=1e-6, atol=1e-9)
    assert not np.array_equal(frames[0].positions, frames[8].positions)  # the fluid did move


def test_stage_layout_and_metadata(tmp_path):
    """The metadata DCC tools read, the instancer's prototype of diameter l0, and static walls."""
    path = tmp_path / "out.usdc"
    scene = tiny_dam_break_2d()
    frames = export(scene, path, fps=120.0, end_time=0.05, walls=True)
    stage = Usd.Stage.Open(str(path))
    assert UsdGeom.GetStageUpAxis(stage) == UsdGeom.Tokens.y
    assert UsdGeom.GetStageMetersPerUnit(stage) == 1.0
    assert stage.GetDefaultPrim().GetPath() == Sdf.Path("/Simulation")
    assert stage.GetTimeCodesPerSecond() == stage.GetFramesPerSecond() == 120.0
    assert stage.GetStartTimeCode() == 0.0 and stage.GetEndTimeCode() == 6.0 == len(frames) - 1
    layer_data = stage.GetRootLayer().customLayerData
    assert layer_data["mpswarp:complete"] and layer_data["mpswarp:framesWritten"] == len(frames)

    fluid = UsdGeom.PointInstancer(stage.GetPrimAtPath("/Simulation/Fluid"))
    assert fluid and fluid.GetPositionsAttr().GetTimeSamples() == [float(k) for k in range(len(frames))]
    sphere = UsdGeom.Sphere(stage.GetPrimAtPath(fluid.GetPrototypesRel().GetTargets()[0]))
    assert sphere and sphere.GetRadiusAttr().Get() == pytest.approx(0.5 * scene.particle_spacing)
    proto = np.asarray(fluid.GetProtoIndicesAttr().Get(3))
    assert proto.shape == (len(frames[3].positions),) and not proto.any()
    lo, hi = (np.asarray(v) for v in fluid.GetExtentAttr().Get(3))
    x = frames[3].positions
    np.testing.assert_allclose(lo[:2], x.min(axis=0) - 0.5 * scene.particle_spacing, atol=1e-7)
    np.testing.assert_allclose(hi[:2], x.max(axis=0) + 0.5 * scene.particle_spacing, atol=1e-7)
    assert UsdGeom.Primvar(fluid.GetPrim().GetAttribute("primvars:pressure")).GetInterpolation() == "vertex"

    walls = UsdGeom.Points(stage.GetPrimAtPath("/Simulation/Walls"))
    wall_x = np.asarray(walls.GetPointsAttr().Get())
    assert walls.GetPointsAttr().GetNumTimeSamples() == 0
    assert np.array_equal(wall_x[:, :2], mpswarp.Simulation(scene, device="cpu").wall_positions())


def test_retired_particles_leave_the_arrays_and_ids_say_who_is_who(tmp_path):
    """A particle that leaves the box drops out of every array from then on; ids keep the others."""
    path = tmp_path / "out.usdc"
    n = 5
    x = np.arange(3 * n, dtype=np.float32).reshape(n, 3)
    active = np.ones(n, dtype=bool)
    info = StageInfo("synthetic", 3, 0.1, fps=10.0)
    with UsdWriter(path, info) as usd:
        for k in range(3):
            if k == 2:
                active[1] = False
            usd.write_frame(mpswarp.Frame(time=k / 10.0, step=k, positions=x + k, velocities=x * 0.5,
                                          pressures=np.zeros(n, np.float32), number_densities=np.ones(n, np.float32),
                                          active=active.copy(), ids=np.arange(n, dtype=np.int64)))
    assert read(path, "ids", 1).tolist() == [0, 1, 2, 3, 4]
    assert read(path, "ids", 2).tolist() == [0, 2, 3, 4]
    assert np.array_equal(read(path, "positions", 2), (x + 2)[[0, 2, 3, 4]])
    assert len(read(path, "protoIndices", 2)) == 4
    assert validation_errors(path) == []


# -- validators ----------------------------------------------------------------------------

@pytest.mark.parametrize("prim", ["instancer", "points"])
def test_usd_validators_report_nothing(tmp_path, prim):
    """All validators of USD's validation framework pass on an export with walls."""
    path = tmp_path / "out.usdc"
    sim = mpswarp.Simulation(tiny_dam_break_2d(), device="cpu")
    result = write_usd(sim, path, end_time=0.03, fps=120.0, prim=prim, walls=True)
    assert result.complete and result.path == path and result.frames == 5
    assert validation_errors(path) == []


def test_validators_catch_a_broken_stage(tmp_path):
    """The same check fails on an export stripped of its stage metadata."""
    path = tmp_path / "out.usdc"
    export(tiny_dam_break_2d(), path, end_time=0.02)
    layer = Sdf.Layer.FindOrOpen(str(path))
    broken = tmp_path / "broken.usdc"
    layer.Export(str(broken))
    layer = Sdf.Layer.FindOrOpen(str(broken))
    layer.ClearDefaultPrim()
    layer.pseudoRoot.ClearInfo("upAxis")
    layer.Save()
    errors = validation_errors(broken)
    assert any("MissingDefaultPrim" in e for e in errors), errors
    assert any("MissingUpAxisMetadata" in e for e in errors), errors


# -- physics of the exported velocities ----------------------------------------------------

def test_velocities_match_finite_differences_of_positions(tmp_path):
    """(x_{k+1} - x_k) / (t_{k+1} - t_k) = (u_k + u_{k+1}) / 2 - g dt / 2 in free fall, read from the file.

    Symplectic Euler sums dt u_{n+1} over the frame, which exceeds the trapezoid of the end
    velocities by g dt / 2 under constant gravity; the tolerance is one step's change of
    velocity, g dt, plus the float32 rounding of the positions divided by the frame time.
    """
    path = tmp_path / "fall.usdc"
    scene = mpswarp.scene_from_dict(FREE_FALL)
    frames = export(scene, path, prim="points")
    assert len(frames) == 7
    stage = Usd.Stage.Open(str(path))
    points = UsdGeom.Points(stage.GetPrimAtPath("/Simulation/Fluid"))
    fps = stage.GetTimeCodesPerSecond()
    codes = points.GetPointsAttr().GetTimeSamples()
    g, dt = 9.8, scene.numerics.time_step
    for a, b in zip(codes[:-1], codes[1:]):
        xa, xb = (np.asarray(points.GetPointsAttr().Get(c), np.float64) for c in (a, b))
        ua, ub = (np.asarray(points.GetVelocitiesAttr().Get(c), np.float64) for c in (a, b))
        frame_time = (b - a) / fps
        residual = (xb - xa) / frame_time - 0.5 * (ua + ub)
        tolerance = g * dt + 4 * np.finfo(np.float32).eps * np.abs(xb).max() / frame_time
        assert np.abs(residual).max() <= tolerance, (a, np.abs(residual).max(), tolerance)
        # and the velocities really move: one frame of free fall changes them by g / fps
        assert np.mean(ua[:, 1] - ub[:, 1]) == pytest.approx(g * frame_time, rel=0.05)


# -- interruption and atomic write ---------------------------------------------------------

def test_an_interrupted_export_leaves_a_valid_partial_file(tmp_path):
    """An error after 4 frames: the partial file holds exactly those frames, the destination is untouched."""
    path = tmp_path / "out.usdc"
    path.write_text("an earlier export")
    sim = mpswarp.Simulation(tiny_dam_break_2d(), device="cpu")
    frames = []
    with pytest.raises(RuntimeError, match="mid-run"):
        with UsdWriter(path, sim, fps=200.0, save_every=3) as usd:
            for frame in sim.frames(end_time=1.0, fps=200.0):
                usd.write_frame(frame)
                frames.append(copy_frame(frame))
                if len(frames) == 4:
                    raise RuntimeError("mid-run failure")
    assert path.read_text() == "an earlier export"
    result = usd.result
    assert result.path == partial_path(path) == tmp_path / "out.partial.usdc"
    assert not result.complete and result.frames == 4 and result.end_time_code == 3.0
    stage = Usd.Stage.Open(str(result.path))
    assert stage.GetEndTimeCode() == 3.0
    assert stage.GetRootLayer().customLayerData["mpswarp:framesWritten"] == 4
    assert not stage.GetRootLayer().customLayerData["mpswarp:complete"]
    assert np.array_equal(read(result.path, "positions", 3)[:, :2], frames[3].positions)
    assert validation_errors(result.path) == []
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out.partial.usdc", "out.usdc"]  # no temporary left


def test_a_frame_cut_off_while_authored_is_rolled_back(tmp_path):
    """Ctrl-C between one attribute's sample and the next leaves no half frame in the partial file."""
    path = tmp_path / "out.usdc"

    class CtrlCOnSet:
        def __init__(self, attr):
            self.attr = attr

        def Set(self, value, code):  # noqa: N802 - Usd.Attribute's name
            raise KeyboardInterrupt

        def ClearAtTime(self, code):  # noqa: N802
            return self.attr.ClearAtTime(code)

    with pytest.raises(KeyboardInterrupt):
        with UsdWriter(path, StageInfo("synthetic", 3, 0.01, fps=30.0)) as usd:
            for k in range(3):
                if k == 2:
                    usd._speed_attr = CtrlCOnSet(usd._speed_attr)  # positions and velocities are set by then
                usd.write_frame(synthetic_frame(10, k, 30.0))
    assert usd.result.frames == 2
    stage = Usd.Stage.Open(str(usd.result.path))
    fluid = UsdGeom.PointInstancer(stage.GetPrimAtPath("/Simulation/Fluid"))
    assert fluid.GetPositionsAttr().GetTimeSamples() == [0.0, 1.0]
    assert fluid.GetVelocitiesAttr().GetTimeSamples() == [0.0, 1.0]
    assert stage.GetEndTimeCode() == 1.0


def test_the_destination_appears_only_when_complete(tmp_path):
    """While frames are written the file is a hidden temporary beside the destination, growing as it streams."""
    path = tmp_path / "out.usdc"
    info = StageInfo("synthetic", 3, 0.01, fps=30.0)
    n = 2000
    sizes = []
    with UsdWriter(path, info, save_every=2) as usd:
        for k in range(6):
            usd.write_frame(synthetic_frame(n, k, 30.0))
            assert not path.exists()
            sizes.append(usd.temp_path.stat().st_size)
        temp = usd.temp_path
    assert path.exists() and not temp.exists()
    # saved every second frame: the file grows by two frames of samples at each save
    assert sizes[1] < sizes[3] < sizes[5] and sizes[2] == sizes[1]
    assert sizes[5] - sizes[1] > 4 * n * 24  # at least positions and velocities


def test_rejects_what_it_cannot_stream(tmp_path):
    info = StageInfo("synthetic", 3, 0.01, fps=30.0)
    with pytest.raises(ValueError, match="usdc"):
        UsdWriter(tmp_path / "out.usda", info)
    with pytest.raises(ValueError, match="needs a name before its extension"):
        UsdWriter(tmp_path / ".usdc", info)  # (its suffix is empty: a dot file)
    with pytest.raises(ValueError, match="prim"):
        UsdWriter(tmp_path / "out.usdc", info, prim="mesh")
    with pytest.raises(OSError):
        UsdWriter(tmp_path / "missing" / "out.usdc", info)
    with UsdWriter(tmp_path / "out.usdc", info) as usd:
        usd.write_frame(synthetic_frame(10, 1, 30.0))
        with pytest.raises(ValueError, match="not after"):
            usd.write_frame(synthetic_frame(10, 1, 30.0))



# -- refused input and failures at the end ---------------------------------------------------

def only_entries(directory) -> list[str]:
    """What ``directory`` holds; a temporary of the writer would show here as a hidden ``.*.tmp.usdc``."""
    return sorted(p.name for p in directory.iterdir())


def test_a_directory_at_the_destination_is_refused_before_the_run(tmp_path):
    """``out.usdc`` an existing directory: refused when the writer is made, before any step, naming it."""
    (tmp_path / "out.usdc").mkdir()
    info = StageInfo("synthetic", 3, 0.01, fps=30.0)
    with pytest.raises(IsADirectoryError, match=r"out\.usdc.*is a directory"):
        UsdWriter(tmp_path / "out.usdc", info)
    sim = mpswarp.Simulation(tiny_dam_break_2d(), device="cpu")
    with pytest.raises(IsADirectoryError, match=r"out\.usdc.*is a directory"):
        write_usd(sim, tmp_path / "out.usdc", end_time=0.02)
    assert sim.step_count == 0
    assert only_entries(tmp_path) == ["out.usdc"] and not list((tmp_path / "out.usdc").iterdir())


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="needs Linux's /proc, a folder that takes no file")
def test_a_folder_that_refuses_files_is_named_in_the_systems_words():
    """/proc takes no new file (even from root): the writer says so before any step, naming the
    folder and the system's reason, not USD's internal error text."""
    info = StageInfo("synthetic", 3, 0.01, fps=30.0)
    with pytest.raises(OSError) as caught:
        UsdWriter("/proc/out.usdc", info)
    text = str(caught.value)
    assert "cannot write /proc/out.usdc: the folder /proc refuses a new file" in text, text
    assert "pxr" not in text and "crateFile" not in text, text


def test_cli_refuses_a_directory_at_the_usd_path_in_one_line(tmp_path, capsys):
    scene = tmp_path / "tiny.toml"
    scene.write_text(TINY_TOML)
    (tmp_path / "isdir.usdc").mkdir()
    assert cli.main(["run", str(scene), "--quiet", "--usd", str(tmp_path / "isdir.usdc")]) == 2
    out, err = capsys.readouterr()
    assert "Traceback" not in err and "isdir.usdc" in err and "is a directory" in err, err
    assert "tiny:" not in out  # no summary line: nothing was run
    assert only_entries(tmp_path) == ["isdir.usdc", "tiny.toml"]


def test_a_destination_that_becomes_a_directory_keeps_the_frames_in_the_partial_file(tmp_path):
    """The directory appears during the run: close() fails naming it, the frames go to the partial file."""
    path = tmp_path / "out.usdc"
    with pytest.raises(IsADirectoryError, match=r"out\.usdc.*is a directory") as caught:
        with UsdWriter(path, StageInfo("synthetic", 3, 0.01, fps=30.0)) as usd:
            for k in range(3):
                usd.write_frame(synthetic_frame(10, k, 30.0))
            path.mkdir()
    assert "out.partial.usdc" in str(caught.value)
    assert only_entries(tmp_path) == ["out.partial.usdc", "out.usdc"]
    assert usd.result.path == partial_path(path) and usd.result.frames == 3 and not usd.result.complete
    stage = Usd.Stage.Open(str(usd.result.path))
    layer_data = stage.GetRootLayer().customLayerData
    assert not layer_data["mpswarp:complete"] and layer_data["mpswarp:framesWritten"] == 3


def test_a_failed_final_move_removes_the_temporary(tmp_path, monkeypatch):
    """Whatever stops the last rename (here a refused permission), the hidden temporary goes with it."""
    path = tmp_path / "out.usdc"
    usd = UsdWriter(path, StageInfo("synthetic", 3, 0.01, fps=30.0))
    usd.write_frame(synthetic_frame(10, 0, 30.0))

    def refuse(src, dst):
        raise PermissionError(13, "Permission denied", str(src), None, str(dst))

    monkeypatch.setattr(mpswarp.usd.os, "replace", refuse)
    with pytest.raises(PermissionError, match=r"out\.usdc.*Permission denied"):
        usd.close()
    monkeypatch.undo()
    assert only_entries(tmp_path) == []
    assert usd.result.path is None and not usd.result.complete


def test_the_run_error_survives_a_directory_at_the_partial_path(tmp_path):
    """The run's own error propagates; the frames that cannot be kept are a note on it, and no temporary stays."""
    path = tmp_path / "out.usdc"
    partial_path(path).mkdir()
    with pytest.raises(RuntimeError, match="particle escaped") as caught:
        with UsdWriter(path, StageInfo("synthetic", 3, 0.01, fps=30.0)) as usd:
            for k in range(2):
                usd.write_frame(synthetic_frame(10, k, 30.0))
            raise RuntimeError("particle escaped")
    notes = " ".join(getattr(caught.value, "__notes__", []))
    assert "out.partial.usdc" in notes and "is a directory" in notes, notes
    assert only_entries(tmp_path) == ["out.partial.usdc"]
    assert usd.result.path is None and "is a directory" in usd.result.problem

    usd = UsdWriter(path, StageInfo("synthetic", 3, 0.01, fps=30.0))
    usd.write_frame(synthetic_frame(10, 0, 30.0))
    with pytest.warns(RuntimeWarning, match=r"out\.partial\.usdc.*is a directory"):
        assert usd.abort().path is None
    assert only_entries(tmp_path) == ["out.partial.usdc"]


def test_cli_run_error_survives_a_directory_at_the_partial_path(tmp_path, capsys, monkeypatch):
    """``mpswarp run`` stopped by an escaped particle prints that error, not the failed move of the partial file."""
    scene = tmp_path / "tiny.toml"
    scene.write_text(TINY_TOML)
    real_frames = mpswarp.Simulation.frames

    def frames_then_escape(self, *args, **kwargs):
        for k, frame in enumerate(real_frames(self, *args, **kwargs)):
            if k == 2:
                raise mpswarp.SimulationError("step 7: 1 fluid particle(s) left the simulation box")
            yield frame

    monkeypatch.setattr(mpswarp.Simulation, "frames", frames_then_escape)
    (tmp_path / "out.partial.usdc").mkdir()
    assert cli.main(["run", str(scene), "--quiet", "--usd", str(tmp_path / "out.usdc")]) == 2
    err = capsys.readouterr().err
    assert "mpswarp: error: step 7: 1 fluid particle(s) left the simulation box" in err, err
    assert "out.partial.usdc: it is a directory" in err, err  # the abort's warning
    assert "Errno" not in err and "Traceback" not in err, err
    assert only_entries(tmp_path) == ["out.partial.usdc", "tiny.toml"]


def frame_with(n: int = 10, k: int = 0, **changes) -> mpswarp.Frame:
    return dataclasses.replace(synthetic_frame(n, k, 30.0), **changes)


def bad_frame(case: str) -> tuple[mpswarp.Frame, str]:
    """A frame at t = 1/30 s with one defect, and the pattern the refusal must match."""
    x = synthetic_frame(10, 1, 30.0).positions
    nan_x, inf_u, nan_p = x.copy(), x * 0.5, x[:, 0].copy()
    nan_x[3, 1], inf_u[7, 0], nan_p[2] = np.nan, -np.inf, np.nan
    cases = {
        "nan-x": ({"positions": nan_x}, r"positions.*NaN or inf.*1 of 10 particles"),
        "inf-u": ({"velocities": inf_u}, r"velocities.*NaN or inf"),
        "nan-p": ({"pressures": nan_p}, r"pressures.*NaN or inf"),
        "short-p": ({"pressures": np.zeros(9, np.float32)}, r"pressures.*\(9,\).*10 particles"),
        "long-ids": ({"ids": np.arange(11)}, r"ids.*\(11,\).*10 particles"),
        "float-ids": ({"ids": np.arange(10) + 0.5}, r"ids.*whole numbers"),
        "long-active": ({"active": np.ones(12, bool)}, r"active.*\(12,\).*10 particles"),
        "str-x": ({"positions": x.astype(str)}, r"positions.*numbers"),
        "2d-u": ({"velocities": x[:, :2]}, r"velocities.*\(10, 2\)"),
        "nan-time": ({"time": float("nan")}, r"time.*nan"),
    }
    changes, message = cases[case]
    return frame_with(k=1, **changes), message if case == "nan-time" else r"t = 0\.0333\d* s.*" + message


@pytest.mark.parametrize("case", ["nan-x", "inf-u", "nan-p", "short-p", "long-ids", "float-ids", "long-active",
                                  "str-x", "2d-u", "nan-time"])
def test_write_frame_refuses_a_bad_frame_and_writes_nothing_of_it(tmp_path, case):
    """Each refusal names the frame's time and the problem; the frames before and after are unharmed."""
    frame, message = bad_frame(case)
    path = tmp_path / "out.usdc"
    with UsdWriter(path, StageInfo("synthetic", 3, 0.01, fps=30.0)) as usd:
        usd.write_frame(frame_with(k=0))
        with pytest.raises(ValueError, match=message):
            usd.write_frame(frame)
        usd.write_frame(frame_with(k=2))
    assert usd.result.frames == 2
    stage = Usd.Stage.Open(str(path))
    for attr in stage.GetPrimAtPath("/Simulation/Fluid").GetAttributes():
        assert attr.GetTimeSamples() in ([], [0.0, 2.0], [0.0]), (attr.GetName(), attr.GetTimeSamples())
    assert validation_errors(path) == []


def test_a_retired_particle_may_hold_nan(tmp_path):
    """Only the particles written are checked: a retired one is left out whatever its position."""
    x = synthetic_frame(10, 0, 30.0).positions.copy()
    x[4] = np.nan
    active = np.ones(10, bool)
    active[4] = False
    with UsdWriter(tmp_path / "out.usdc", StageInfo("synthetic", 3, 0.01, fps=30.0)) as usd:
        usd.write_frame(frame_with(positions=x, active=active))
    assert read(tmp_path / "out.usdc", "ids", 0).tolist() == [0, 1, 2, 3, 5, 6, 7, 8, 9]


@pytest.mark.parametrize("argument, value, error", [
    ("path", 123, TypeError), ("path", b"out.usdc", TypeError), ("fps", "x", TypeError),
    ("fps", float("nan"), ValueError), ("fps", True, TypeError), ("save_every", "3", TypeError),
    ("save_every", 2.5, TypeError), ("save_every", 0, ValueError), ("save_bytes", "1e6", TypeError),
    ("save_bytes", -1, ValueError), ("end_time", "1", TypeError), ("end_time", -0.1, ValueError),
    ("end_time", float("inf"), ValueError), ("walls", "no", TypeError), ("prim", ["points"], ValueError),
    ("on_frame", "print", TypeError),
])
def test_write_usd_names_a_bad_argument(tmp_path, argument, value, error):
    """A bad argument to write_usd is refused before any step, naming the argument, and leaves no file."""
    sim = mpswarp.Simulation(tiny_dam_break_2d(), device="cpu")
    arguments = {"path": tmp_path / "out.usdc", "end_time": 0.02, argument: value}
    with pytest.raises(error, match=rf"^{argument}\b"):
        write_usd(sim, **arguments)
    assert sim.step_count == 0 and only_entries(tmp_path) == []


def test_usd_writer_names_a_bad_source_or_stage_info(tmp_path):
    with pytest.raises(TypeError, match="source"):
        UsdWriter(tmp_path / "out.usdc", "dam_break_2d")
    with pytest.raises(TypeError, match="fps"):
        UsdWriter(tmp_path / "out.usdc", StageInfo("synthetic", 3, 0.01, fps="30"))
    with pytest.raises(ValueError, match="particle_spacing"):
        UsdWriter(tmp_path / "out.usdc", StageInfo("synthetic", 3, float("nan"), fps=30.0))
    with pytest.raises(ValueError, match="wall_positions"):
        UsdWriter(tmp_path / "out.usdc", StageInfo("synthetic", 3, 0.01, fps=30.0,
                                                   wall_positions=np.zeros((4, 2))), walls=True)
    assert only_entries(tmp_path) == []


# -- memory ---------------------------------------------------------------------------------

MEMORY_PROBE = """
import resource, sys
import numpy as np

def peak_kib():
    # VmHWM, not ru_maxrss: the latter keeps the pytest parent's peak across fork and exec.
    try:
        with open("/proc/self/status") as f:
            return next(int(line.split()[1]) for line in f if line.startswith("VmHWM:"))
    except (OSError, StopIteration):
        return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss

from mpswarp.simulation import Frame
from mpswarp.usd import StageInfo, UsdWriter
n, frames, save_every = int(sys.argv[1]), int(sys.argv[2]), int(sys.argv[3])
rng = np.random.default_rng(1)
x = rng.random((n, 3), dtype=np.float32)
u = rng.standard_normal((n, 3), dtype=np.float32)
p = rng.random(n, dtype=np.float32)
peaks = []
with UsdWriter(sys.argv[4], StageInfo("probe", 3, 0.01, 60.0), save_every=save_every) as usd:
    for k in range(frames):
        x += 1e-3 * u; u *= np.float32(0.999); p += np.float32(1.0)  # every frame differs
        usd.write_frame(Frame(k / 60.0, k, x, u, p, p, np.ones(n, bool), np.arange(n)))
        if k + 1 in (2 * save_every, frames):
            peaks.append(peak_kib())
print((peaks[1] - peaks[0]) / 1024.0)
"""


def test_memory_does_not_grow_with_the_frame_count(tmp_path):
    """Peak RSS after 160 frames of 40k particles is that after 10: 200 MB of samples never sit in memory."""
    n, frames, save_every = 40_000, 160, 5
    run = subprocess.run([sys.executable, "-c", MEMORY_PROBE, str(n), str(frames), str(save_every),
                          str(tmp_path / "probe.usdc")], capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stderr
    growth_mb = float(run.stdout.strip().splitlines()[-1])
    streamed_mb = (frames - 2 * save_every) * n * 32 / 2**20  # what holding every frame would add
    assert growth_mb < 0.1 * streamed_mb, (growth_mb, streamed_mb)


def test_the_solver_does_not_import_usd():
    """usd-core is optional at run time: mpswarp and its CLI import without pxr and simulate."""
    code = textwrap.dedent("""
        import sys
        sys.modules["pxr"] = None  # any import of pxr now fails
        import mpswarp, mpswarp.cli
        sim = mpswarp.Simulation(mpswarp.scene_from_dict(%r), device="cpu")
        sim.step(2)
        print("ok")
    """ % (FREE_FALL,))
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert run.returncode == 0 and run.stdout.strip().endswith("ok"), run.stderr


# -- command line ---------------------------------------------------------------------------

def test_cli_run_writes_usd(tmp_path, capsys):
    """``mpswarp run SCENE --usd out.usdc --fps 120 --usd-prim points --walls``."""
    scene = tmp_path / "tiny.toml"
    scene.write_text(TINY_TOML)
    out = tmp_path / "out.usdc"
    assert cli.main(["run", str(scene), "--quiet", "--usd", str(out), "--fps", "120",
                     "--usd-prim", "points", "--walls"]) == 0
    assert "out.usdc" in capsys.readouterr().out
    stage = Usd.Stage.Open(str(out))
    assert stage.GetTimeCodesPerSecond() == 120.0 and stage.GetEndTimeCode() == 6.0
    assert UsdGeom.Points(stage.GetPrimAtPath("/Simulation/Fluid"))
    assert stage.GetPrimAtPath("/Simulation/Walls").IsValid()
    assert validation_errors(out) == []


def test_cli_interrupt_keeps_the_frames_and_says_how_many(tmp_path, capsys, monkeypatch):
    """Ctrl-C after 3 frames: exit 130, a valid partial file of 3 frames, and a message naming both."""
    scene = tmp_path / "tiny.toml"
    scene.write_text(TINY_TOML)
    real_frames = mpswarp.Simulation.frames

    def frames_then_ctrl_c(self, *args, **kwargs):
        for k, frame in enumerate(real_frames(self, *args, **kwargs)):
            if k == 3:
                raise KeyboardInterrupt
            yield frame

    monkeypatch.setattr(mpswarp.Simulation, "frames", frames_then_ctrl_c)
    out = tmp_path / "out.usdc"
    assert cli.main(["run", str(scene), "--quiet", "--usd", str(out)]) == 130
    err = capsys.readouterr().err
    partial = tmp_path / "out.partial.usdc"
    assert not out.exists() and partial.exists()
    assert "3 frames" in err and "out.partial.usdc" in err, err
    stage = Usd.Stage.Open(str(partial))
    assert stage.GetEndTimeCode() == 2.0
    assert validation_errors(partial) == []


def test_cli_usd_errors_are_one_line(tmp_path, capsys):
    scene = tmp_path / "tiny.toml"
    scene.write_text(TINY_TOML)
    assert cli.main(["run", str(scene), "--quiet", "--usd", str(tmp_path / "out.usda")]) == 2
    assert cli.main(["run", str(scene), "--quiet", "--usd", str(tmp_path / "out.usdc"), "--fps", "0"]) == 2
    err = capsys.readouterr().err
    errors = [line for line in err.splitlines() if line.startswith("mpswarp:")]
    assert "Traceback" not in err and len(errors) == 2, err
    assert errors[0].startswith("mpswarp: error: --usd: ") and errors[1].startswith("mpswarp: error: --fps: ")
    assert not list(tmp_path.glob("*.usd*")) and not list(tmp_path.glob(".*"))


def synthetic_frame(n: int, k: int, fps: float) -> mpswarp.Frame:
    x = np.full((n, 3), k, dtype=np.float32) + np.arange(n, dtype=np.float32)[:, None]
    return mpswarp.Frame(time=k / fps, step=k, positions=x, velocities=x * 0.5, pressures=x[:, 0].copy(),
                         number_densities=np.ones(n, np.float32), active=np.ones(n, bool),
                         ids=np.arange(n, dtype=np.int64))
