"""USD export: the fluid as an animated PointInstancer or Points prim, streamed to a .usdc file.

This is the only module that imports ``pxr`` (usd-core); the solver never does, so
``import mpswarp`` works without it. Use it as::

    from mpswarp.usd import UsdWriter

    sim = mpswarp.Simulation("dam_break_2d")
    with UsdWriter("dam.usdc", sim) as usd:
        for frame in sim.frames():
            usd.write_frame(frame)

The stage, y up and in metres, looks like this (``walls=True`` adds ``Walls``)::

    /Simulation                      Xform, the defaultPrim
        Fluid                        PointInstancer (default) or Points
            Prototypes/Particle      Sphere of diameter l0 (PointInstancer only)
        Walls                        Points, not animated

Streaming: frames are authored as time samples of one binary (crate) layer, and the layer is
saved every ``save_every`` frames or ``save_bytes`` of samples, whichever comes first. Saving a
crate layer to its own file appends the new samples to the file and leaves the layer holding
only file offsets for them, so the process keeps at most one batch of frames in memory however
long the run (benchmarks/usd_export.py measures the peak RSS).

Atomic write: everything goes to a hidden temporary file beside the destination, which is
moved onto the destination (``os.replace``) only when the export is complete. If the export
stops early (an exception or Ctrl-C inside the ``with`` block), the frames written so far are
finalised (``endTimeCode`` set to the last one) and the file is moved to the *partial* name
``NAME.partial.usdc`` instead, so a complete earlier export at the destination is never replaced
by a truncated one; the exception then propagates. Every periodic save also leaves a consistent
file on disk, so even a killed process leaves the last saved frames readable in the
temporary file. No other failure leaves the temporary behind: if the frames cannot be kept
(the partial name is taken by a directory, the disk is full), the temporary is removed and the
reason is added as a note to the exception that stopped the export (or, from :meth:`UsdWriter.abort`,
given as a warning), which still propagates unchanged.

Refused input: the writer checks its arguments and the destination (a directory there is refused
before the first frame), and each frame's arrays (shapes, one entry per particle, finite values),
with an error naming the argument or the frame's time, before anything of it is written.
"""

from __future__ import annotations

import dataclasses
import os
import secrets
import warnings
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from pxr import Gf, Sdf, Tf, Usd, UsdGeom, Vt

from . import __version__
from .checks import check_choice, check_finite, check_integer, check_positive, check_time

PRIM_KINDS = ("instancer", "points")
ROOT_PATH = "/Simulation"
FLUID_PATH = ROOT_PATH + "/Fluid"
WALLS_PATH = ROOT_PATH + "/Walls"
PROTOTYPE_PATH = FLUID_PATH + "/Prototypes/Particle"
DEFAULT_SAVE_EVERY = 10
"""Frames between saves; also the most frames a hard kill can lose [1]."""
DEFAULT_SAVE_BYTES = 64 * 2**20
"""Bytes of unsaved samples that trigger a save, whatever ``save_every`` says [B]."""
FLUID_COLOR = (0.18, 0.42, 0.85)
WALL_COLOR = (0.55, 0.55, 0.55)
_EXTENSIONS = (".usdc", ".usd")


@dataclass(frozen=True)
class StageInfo:
    """What the writer needs besides the frames, for exports that do not come from a Simulation.

    Attributes:
        name: Scene name, recorded in the layer's custom data.
        dimension: 2 or 3; 2D positions are written with z = 0.
        particle_spacing: l0 [m]: the sphere diameter, point width and wall width.
        fps: Output frames per simulated second [1/s]; time code k is t = k / fps.
        time_step: Simulation dt [s], used to snap frame times to whole time codes; None: 1e-6 frame.
        wall_positions: (N_wall, d) wall particle positions [m], needed for ``walls=True``.
    """

    name: str
    dimension: int
    particle_spacing: float
    fps: float
    time_step: float | None = None
    wall_positions: np.ndarray | None = None

    @classmethod
    def from_simulation(cls, sim, fps: float | None = None, walls: bool = False) -> StageInfo:
        """The info of a :class:`mpswarp.Simulation`; fps defaults to the scene's output_fps."""
        return cls(name=sim.scene.name, dimension=sim.model.dimension, particle_spacing=float(sim.model.l0),
                   fps=float(sim.scene.numerics.output_fps if fps is None else fps), time_step=float(sim.dt),
                   wall_positions=sim.wall_positions() if walls else None)


@dataclass(frozen=True)
class UsdExportResult:
    """Where an export went and what it holds.

    Attributes:
        path: The file written: the destination, or the partial file if the export stopped early.
        complete: True when every frame was written and the file is at the destination.
        frames: Frames the file holds.
        start_time_code: First time code (t = start / fps).
        end_time_code: Last time code.
        fps: Time codes (and frames) per second [1/s].
        problem: Why the frames written were not kept, when an aborted export had some; else None.
    """

    path: Path | None
    complete: bool
    frames: int
    start_time_code: float
    end_time_code: float
    fps: float
    problem: str | None = None

    @property
    def time_span(self) -> str:
        """The simulated times the frames cover, ``"t = 0 .. 1 s"``."""
        return f"t = {self.start_time_code / self.fps:.4g} .. {self.end_time_code / self.fps:.4g} s"

    def describe(self) -> str:
        """One line for a log: file, frames and the time span they cover."""
        if self.path is None:
            return f"no USD file written ({self.problem or 'no frame was complete'})"
        state = "" if self.complete else ", partial: the run stopped early"
        return f"{self.path}: {self.frames} frame(s), {self.time_span}{state}"


def partial_path(path: str | os.PathLike) -> Path:
    """Where an interrupted export of ``path`` goes: ``out.usdc`` -> ``out.partial.usdc``."""
    path = Path(path)
    return path.with_name(f"{path.stem}.partial{path.suffix}")


class UsdWriter:
    """Streams simulation frames into a USD file, frame by frame, with bounded memory.

    Use as a context manager: leaving the block normally completes the file at ``path``;
    leaving it by an exception finalises the frames written so far into
    :func:`partial_path` (``NAME.partial.usdc``), leaves ``path`` untouched, records the
    outcome in :attr:`result` and re-raises.

    Args:
        path: Destination, ``.usdc`` or ``.usd`` (written in the binary crate format, the only
            one that can be appended to without holding the whole animation in memory).
        source: A :class:`mpswarp.Simulation`, or a :class:`StageInfo`.
        fps: Frames (and time codes) per second; default the scene's ``output_fps``. Feed
            frames taken at this rate, e.g. ``sim.frames(fps=fps)``.
        prim: ``"instancer"`` (UsdGeom.PointInstancer with a sphere prototype) or ``"points"``
            (UsdGeom.Points).
        walls: Also write the wall particles, as a static Points prim ``/Simulation/Walls``.
        save_every: Save the layer every this many frames.
        save_bytes: Save sooner when the unsaved samples reach this many bytes.

    Raises:
        TypeError: An argument of the wrong type (``path`` not a str or os.PathLike, ``fps`` or
            ``save_every`` not a number...), or a ``source`` that is neither of the above.
        ValueError: Bad ``prim``, ``fps``, ``save_every``, ``save_bytes``, extension, or stage
            info (spacing, dimension, missing or misshapen wall positions).
        OSError: The destination is a directory (IsADirectoryError), its directory is missing, or
            the temporary file cannot be created.
    """

    def __init__(self, path: str | os.PathLike, source, fps: float | None = None, prim: str = "instancer",
                 walls: bool = False, save_every: int = DEFAULT_SAVE_EVERY, save_bytes: int = DEFAULT_SAVE_BYTES):
        path = _file_name("path", path)
        if fps is not None:
            fps = check_positive(fps, "fps")
        check_choice(prim, "prim", PRIM_KINDS)
        if not isinstance(walls, (bool, np.bool_)):
            raise TypeError(f"walls must be True or False, got {walls!r}")
        save_every = check_integer(save_every, "save_every", 1)
        save_bytes = check_integer(save_bytes, "save_bytes", 0)
        if isinstance(source, StageInfo):
            info = source if fps is None else dataclasses.replace(source, fps=fps)
        elif hasattr(source, "scene") and hasattr(source, "model"):
            info = StageInfo.from_simulation(source, fps=fps, walls=walls)
        else:
            raise TypeError(f"source must be a mpswarp.Simulation or a StageInfo, got {type(source).__name__}")
        _check_info(info, walls=bool(walls))
        self.path = Path(path)
        if self.path.name.lower() in _EXTENSIONS:
            raise ValueError(f"{self.path.name}: the file needs a name before its extension (dam{self.path.name})")
        if self.path.suffix.lower() not in _EXTENSIONS:
            raise ValueError(f"{self.path.name}: USD export streams the binary crate format; name the file "
                             f".usdc or .usd (usdcat converts it to .usda text afterwards)")
        if not self.path.parent.is_dir():
            raise FileNotFoundError(f"cannot write {self.path}: no directory {self.path.parent}")
        _refuse_directory(self.path)
        self.info = info
        self.prim = prim
        self.walls = bool(walls)
        self.save_every = save_every
        self.save_bytes = save_bytes
        self.fps = info.fps
        self.radius = 0.5 * info.particle_spacing
        self.frames_written = 0
        self.result: UsdExportResult | None = None
        self._time_codes: list[float] = []
        self._unsaved_frames = 0
        self._unsaved_bytes = 0
        self._ids: np.ndarray | None = None
        self._authoring: float | None = None
        # A fresh name per writer: Sdf keeps open layers in a registry by path, so reusing a
        # name that another open stage holds would fail, and two runs must not share a file.
        self.temp_path = self.path.with_name(f".{self.path.name}.{os.getpid()}.{secrets.token_hex(4)}.tmp.usdc")
        try:  # the folder's own refusal (read-only, no permission) in the system's words, not USD's
            os.close(os.open(self.temp_path, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644))
        except OSError as e:
            raise type(e)(f"cannot write {self.path}: the folder {self.path.parent} refuses a new file "
                          f"({e.strerror or e})") from None
        try:
            self._stage = Usd.Stage.CreateNew(str(self.temp_path))
        except Tf.ErrorException as e:
            _remove(self.temp_path)
            raise OSError(f"cannot create {self.temp_path}: {_tf_message(e)}") from None
        self._layer = self._stage.GetRootLayer()
        self._define_stage()
        self._save()

    # -- stage layout --------------------------------------------------------------------
    def _define_stage(self) -> None:
        stage = self._stage
        UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.y)
        UsdGeom.SetStageMetersPerUnit(stage, UsdGeom.LinearUnits.meters)
        stage.SetTimeCodesPerSecond(self.fps)
        stage.SetFramesPerSecond(self.fps)
        stage.SetStartTimeCode(0.0)
        stage.SetEndTimeCode(0.0)
        root = UsdGeom.Xform.Define(stage, ROOT_PATH)
        stage.SetDefaultPrim(root.GetPrim())
        self._layer.documentation = f"mpswarp {__version__} simulation of scene {self.info.name!r}"
        self._set_custom_data(complete=False)

        if self.prim == "instancer":
            fluid = UsdGeom.PointInstancer.Define(stage, FLUID_PATH)
            UsdGeom.Scope.Define(stage, FLUID_PATH + "/Prototypes")
            sphere = UsdGeom.Sphere.Define(stage, PROTOTYPE_PATH)
            sphere.CreateRadiusAttr(self.radius)
            r = self.radius
            sphere.CreateExtentAttr(Vt.Vec3fArray([Gf.Vec3f(-r, -r, -r), Gf.Vec3f(r, r, r)]))
            sphere.CreateDisplayColorAttr(Vt.Vec3fArray([Gf.Vec3f(*FLUID_COLOR)]))
            fluid.CreatePrototypesRel().SetTargets([Sdf.Path(PROTOTYPE_PATH)])
            self._x_attr = fluid.CreatePositionsAttr()
            self._proto_attr = fluid.CreateProtoIndicesAttr()
        else:
            fluid = UsdGeom.Points.Define(stage, FLUID_PATH)
            fluid.CreateWidthsAttr(Vt.FloatArray([2.0 * self.radius]))
            fluid.SetWidthsInterpolation(UsdGeom.Tokens.constant)
            fluid.CreateDisplayColorAttr(Vt.Vec3fArray([Gf.Vec3f(*FLUID_COLOR)]))
            self._x_attr = fluid.CreatePointsAttr()
            self._proto_attr = None
        self._u_attr = fluid.CreateVelocitiesAttr()
        self._id_attr = fluid.CreateIdsAttr()
        self._extent_attr = fluid.CreateExtentAttr()
        # "vertex" primvars are per point on Points and per instance on a PointInstancer.
        primvars = UsdGeom.PrimvarsAPI(fluid.GetPrim())
        self._p_attr = primvars.CreatePrimvar("pressure", Sdf.ValueTypeNames.FloatArray,
                                              UsdGeom.Tokens.vertex).GetAttr()
        self._speed_attr = primvars.CreatePrimvar("speed", Sdf.ValueTypeNames.FloatArray,
                                                  UsdGeom.Tokens.vertex).GetAttr()
        self._p_attr.SetDocumentation("Particle pressure [Pa]")
        self._speed_attr.SetDocumentation("Particle speed |u| [m/s]")

        if self.walls:
            walls = UsdGeom.Points.Define(stage, WALLS_PATH)
            x = _as_vec3(self.info.wall_positions, self.info.dimension)
            walls.CreatePointsAttr(Vt.Vec3fArray.FromNumpy(x))
            walls.CreateWidthsAttr(Vt.FloatArray([2.0 * self.radius]))
            walls.SetWidthsInterpolation(UsdGeom.Tokens.constant)
            walls.CreateExtentAttr(_extent(x, self.radius))
            walls.CreateDisplayColorAttr(Vt.Vec3fArray([Gf.Vec3f(*WALL_COLOR)]))

    def _set_custom_data(self, complete: bool) -> None:
        self._layer.customLayerData = {
            "mpswarp:version": __version__,
            "mpswarp:scene": self.info.name,
            "mpswarp:dimension": int(self.info.dimension),
            "mpswarp:particleSpacing": float(self.info.particle_spacing),
            "mpswarp:timeStep": float(self.info.time_step or 0.0),
            "mpswarp:framesWritten": int(self.frames_written),
            "mpswarp:complete": bool(complete),
        }

    # -- writing -------------------------------------------------------------------------
    def time_code(self, time: float) -> float:
        """The time code of a frame at simulated time ``time`` [s].

        ``Simulation.frames`` lands on the first step at or after k / fps, so a frame time
        within one step of a whole frame is that frame; other times (the shorter last
        frame of a run) keep their fractional code.

        Raises:
            TypeError, ValueError: ``time`` is not a finite number.
        """
        code = check_finite(time, "frame time") * self.fps
        nearest = round(code)
        tolerance = min(0.49, max((self.info.time_step or 0.0) * self.fps, 1e-6))
        return float(nearest) if abs(code - nearest) <= tolerance else code

    def write_frame(self, frame, time_code: float | None = None) -> None:
        """Author one frame (a :class:`mpswarp.Frame` or anything with its fields).

        Retired particles (``frame.active`` False) are left out; ``ids`` say which particle
        each entry is. ``ids`` (and ``protoIndices``) are authored only when that set changes,
        and hold until the next change.

        Args:
            frame: positions (N, d), velocities (N, d), pressures (N,), ids (N,), active (N,), time.
            time_code: Override the time code computed from ``frame.time``.

        Raises:
            TypeError: A frame without one of those fields.
            ValueError: A time that is not finite or not after the previous frame's, arrays of the
                wrong shape or type, or NaN or inf among the values of the particles written.
                Nothing of a refused frame is written, and the writer takes the next one.
            OSError: A periodic save failed.
        """
        if self._stage is None:
            raise RuntimeError("write_frame on a closed UsdWriter")
        if time_code is None:
            time = _field(frame, "time")
            code = self.time_code(time)
            where = f"frame at t = {float(time):.6g} s"
        else:
            code = check_finite(time_code, "time_code")
            where = f"frame at time code {code:g}"
        if self._time_codes and code <= self._time_codes[-1]:
            raise ValueError(f"frame at time code {code:g} is not after the last one ({self._time_codes[-1]:g}); "
                             f"frames must be taken less often than once a step and in order")
        x, u, ids, pressure = self._frame_arrays(frame, where)
        speed = np.sqrt(np.einsum("ij,ij->i", u, u, dtype=np.float32))
        new_ids = self._ids is None or not np.array_equal(ids, self._ids)
        # Vt arrays are built before any sample is authored, so an interruption while they are
        # built leaves the stage untouched; one during authoring is undone by _abort.
        values = [(self._x_attr, Vt.Vec3fArray.FromNumpy(x)), (self._u_attr, Vt.Vec3fArray.FromNumpy(u)),
                  (self._p_attr, Vt.FloatArray.FromNumpy(pressure)), (self._speed_attr, Vt.FloatArray.FromNumpy(speed)),
                  (self._extent_attr, _extent(x, self.radius))]
        if new_ids:
            values.append((self._id_attr, Vt.Int64Array.FromNumpy(ids)))
            if self._proto_attr is not None:
                values.append((self._proto_attr, Vt.IntArray.FromNumpy(np.zeros(len(ids), dtype=np.int32))))
        self._authoring = code
        for attr, value in values:
            attr.Set(value, code)
        self._authoring = None
        if new_ids:
            self._ids = ids
        self._time_codes.append(code)
        self.frames_written += 1
        self._unsaved_frames += 1
        self._unsaved_bytes += x.nbytes + u.nbytes + pressure.nbytes + speed.nbytes + (ids.nbytes if new_ids else 0)
        if self._unsaved_frames >= self.save_every or self._unsaved_bytes >= self.save_bytes:
            self._save()

    def _frame_arrays(self, frame, where: str) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """The particles of ``frame`` to write, as (N, 3) float32 x and u, int64 ids and float32
        pressures, once their shapes, types and values are checked; ``where`` names the frame."""
        d = self.info.dimension
        positions = _numbers(frame, "positions", where)
        velocities = _numbers(frame, "velocities", where)
        if positions.ndim != 2 or positions.shape[1] != d:
            raise ValueError(f"{where}: positions have shape {positions.shape}, expected (N, {d})")
        n = len(positions)
        if velocities.shape != positions.shape:
            raise ValueError(f"{where}: velocities have shape {velocities.shape}, expected {positions.shape} "
                             f"like the positions")
        pressures = _numbers(frame, "pressures", where)
        ids = _numbers(frame, "ids", where)
        active = getattr(frame, "active", None)
        active = None if active is None else _numbers(frame, "active", where)
        for name, a in (("pressures", pressures), ("ids", ids), ("active", active)):
            if a is not None and a.shape != (n,):
                raise ValueError(f"{where}: {name} have shape {a.shape}, expected ({n},), one for each of the "
                                 f"{n} particles of the positions")
        if ids.dtype.kind not in "iu":
            raise ValueError(f"{where}: ids must be whole numbers, got dtype {ids.dtype}")
        if active is not None and active.dtype.kind not in "biu":
            raise ValueError(f"{where}: active must be booleans, got dtype {active.dtype}")
        keep = slice(None) if active is None or active.all() else active.astype(bool)
        x = _as_vec3(positions[keep], d)
        u = _as_vec3(velocities[keep], d)
        ids = np.ascontiguousarray(ids[keep], dtype=np.int64)
        pressure = np.ascontiguousarray(pressures[keep], dtype=np.float32)
        # Checked as float32, as written: a float64 beyond float32's range would be written as inf.
        for name, a in (("positions", x), ("velocities", u), ("pressures", pressure)):
            if not np.isfinite(a).all():
                bad = ~np.isfinite(a.reshape(len(a), -1)).all(axis=1)
                raise ValueError(f"{where}: {name} hold NaN or inf (as float32) for {int(bad.sum())} of "
                                 f"{len(a)} particles (first: id {int(ids[bad][0])}); the run diverged, or "
                                 f"the arrays are not the simulation's")
        return x, u, ids, pressure

    def _save(self, complete: bool = False) -> None:
        """Bring the time range and frame count up to date and append the new samples to the file."""
        if self._time_codes:
            self._stage.SetStartTimeCode(self._time_codes[0])
            self._stage.SetEndTimeCode(self._time_codes[-1])
        self._set_custom_data(complete=complete)
        try:
            saved = self._layer.Save()
        except Tf.ErrorException as e:
            raise OSError(f"cannot save {self.temp_path}: {_tf_message(e)}") from None
        if not saved:
            raise OSError(f"cannot save {self.temp_path}")
        self._unsaved_frames = 0
        self._unsaved_bytes = 0

    def _release(self) -> None:
        # Dropping the stage and layer closes the file and frees the layer's registry entry.
        self._stage = self._layer = None
        self._x_attr = self._u_attr = self._id_attr = self._proto_attr = None
        self._p_attr = self._speed_attr = self._extent_attr = None

    def close(self) -> UsdExportResult:
        """Finish the file and move it onto the destination. Idempotent.

        No temporary file outlives a failure here: if the file cannot be finished (the
        destination has become a directory, a full disk), the frames go to the partial file as
        with :meth:`abort`; if the finished file cannot be moved onto the destination, it is removed.

        Returns:
            The :class:`UsdExportResult`, also kept in :attr:`result`.

        Raises:
            OSError: The file could not be finished or moved; the message says where the frames are.
        """
        if self._stage is None:
            return self.result
        try:
            _refuse_directory(self.path)
            self._save(complete=True)
        except OSError as e:
            kept = self._abort(warn=False)
            fate = (f"the {kept.frames} frame(s) written are kept in {kept.path}" if kept.path is not None
                    else kept.problem or "no frame was written")
            raise type(e)(f"{e}; {fate}") from None
        except BaseException as e:  # Ctrl-C while saving: as inside the with block
            kept = self._abort(warn=False)
            if kept.problem is not None:
                e.add_note(f"USD export: {kept.problem}")
            raise
        self._release()
        try:
            os.replace(self.temp_path, self.path)
        except OSError as e:
            _remove(self.temp_path)
            problem = f"cannot move the finished file onto {self.path}: {_reason(e)}"
            self.result = UsdExportResult(None, False, 0, 0.0, 0.0, self.fps, problem=problem)
            raise type(e)(f"{problem}; its {self.frames_written} frame(s) are lost") from None
        self.result = self._make_result(self.path, complete=True)
        return self.result

    def abort(self) -> UsdExportResult:
        """Stop early: keep the complete frames written so far in the partial file. Idempotent.

        The destination is left as it was. With no complete frame, or if the frames cannot be
        kept (a full disk, a directory at the partial name), nothing is kept: a file is either
        finalised or removed. abort runs while another error propagates, so it raises nothing
        of its own: why the frames could not be kept is in the result's ``problem`` and a
        RuntimeWarning.

        Returns:
            The :class:`UsdExportResult`; its ``path`` is the partial file, or None.
        """
        return self._abort(warn=True)

    def _abort(self, warn: bool) -> UsdExportResult:
        if self._stage is None:
            return self.result
        target = partial_path(self.path)
        problem = None
        try:
            if self._authoring is not None:
                for attr in (self._x_attr, self._u_attr, self._p_attr, self._speed_attr, self._extent_attr,
                             self._id_attr, self._proto_attr):
                    if attr is not None:
                        attr.ClearAtTime(self._authoring)
                self._authoring = None
            keep = self.frames_written > 0
            if keep:
                self._save()
        except Exception as e:  # noqa: BLE001 - the caller's exception matters more than this one
            keep = False
            problem = f"cannot save the {self.frames_written} frame(s) written: {e}"
        self._release()
        if keep:
            try:
                os.replace(self.temp_path, target)
            except OSError as e:
                keep = False
                problem = f"cannot keep the {self.frames_written} frame(s) written in {target}: {_reason(e)}"
        if keep:
            self.result = self._make_result(target, complete=False)
        else:
            _remove(self.temp_path)
            self.result = UsdExportResult(None, False, 0, 0.0, 0.0, self.fps, problem=problem)
        if problem is not None and warn:
            warnings.warn(f"USD export: {problem}", RuntimeWarning, stacklevel=3)
        return self.result

    def _make_result(self, path: Path, complete: bool) -> UsdExportResult:
        codes = self._time_codes or [0.0]
        return UsdExportResult(path, complete, self.frames_written, codes[0], codes[-1], self.fps)

    def __enter__(self) -> UsdWriter:
        return self

    def __exit__(self, exc_type, exc, tb) -> bool:
        if exc_type is None:
            self.close()
        else:
            # The block's exception propagates as it is; why its frames are lost is a note on it.
            kept = self._abort(warn=False)
            if kept.problem is not None and exc is not None:
                exc.add_note(f"USD export: {kept.problem}")
        return False

    def __del__(self):
        # A writer dropped without close() must not leave its temporary file behind.
        if getattr(self, "_stage", None) is not None:
            try:
                self.abort()
            except Exception:  # noqa: BLE001 - nothing useful to do while being collected
                pass


def write_usd(sim, path: str | os.PathLike, end_time: float | None = None, fps: float | None = None,
              prim: str = "instancer", walls: bool = False,
              on_frame: Callable[[object], None] | None = None, **writer_options) -> UsdExportResult:
    """Run ``sim`` to ``end_time`` and stream every output frame into ``path``.

    Args:
        sim: A :class:`mpswarp.Simulation`.
        path: Destination ``.usdc`` / ``.usd`` file.
        end_time: Simulated time to stop at [s]; default the scene's.
        fps: Output frame rate [1/s]; default the scene's ``output_fps``.
        prim: ``"instancer"`` or ``"points"``.
        walls: Also write the walls as a static prim.
        on_frame: Called with each frame after it is written (progress reporting).
        **writer_options: ``save_every``, ``save_bytes`` of :class:`UsdWriter`.

    Returns:
        The :class:`UsdExportResult`. On an exception, the partial file is kept (see
        :class:`UsdWriter`) and the exception propagates.

    Raises:
        TypeError, ValueError, OSError: Bad arguments or destination, refused before the first
            step (see :class:`UsdWriter`), naming the argument.
    """
    if not hasattr(sim, "frames"):
        raise TypeError(f"sim must be a mpswarp.Simulation, got {type(sim).__name__}")
    if end_time is not None:
        end_time = check_time(end_time, "end_time")
    if on_frame is not None and not callable(on_frame):
        raise TypeError(f"on_frame must be callable or None, got {type(on_frame).__name__} {on_frame!r}")
    with UsdWriter(path, sim, fps=fps, prim=prim, walls=walls, **writer_options) as writer:
        for frame in sim.frames(end_time=end_time, fps=writer.fps):
            writer.write_frame(frame)
            if on_frame is not None:
                on_frame(frame)
    return writer.result


def _as_vec3(x: np.ndarray, dimension: int) -> np.ndarray:
    """(N, 3) contiguous float32; 2D gets z = 0. float32 input is copied bit for bit."""
    x = np.asarray(x)
    if dimension == 3:
        return np.ascontiguousarray(x, dtype=np.float32)
    out = np.zeros((len(x), 3), dtype=np.float32)
    out[:, :2] = x
    return out


def _extent(x: np.ndarray, radius: float):
    if len(x) == 0:
        return Vt.Vec3fArray([Gf.Vec3f(0.0), Gf.Vec3f(0.0)])
    # Column by column: numpy reduces an (N, 3) array along axis 0 twenty times slower.
    lo = [float(x[:, k].min()) - radius for k in range(3)]
    hi = [float(x[:, k].max()) + radius for k in range(3)]
    return Vt.Vec3fArray([Gf.Vec3f(*lo), Gf.Vec3f(*hi)])


def _file_name(name: str, value) -> str:
    """``value`` as a file name, or a TypeError/ValueError naming the argument ``name``."""
    if isinstance(value, os.PathLike):
        value = os.fspath(value)
    if not isinstance(value, str):
        raise TypeError(f"{name} must be a file name (str or os.PathLike of str), got {type(value).__name__} "
                        f"{value!r}")
    if not value.strip():
        raise ValueError(f"{name} is empty")
    return value


def _check_info(info: StageInfo, walls: bool) -> None:
    """Refuse stage info that would fail, or write nonsense, once the file exists."""
    if not isinstance(info.name, str):
        raise TypeError(f"name must be a str, got {type(info.name).__name__} {info.name!r}")
    if isinstance(info.dimension, (bool, np.bool_)) or info.dimension not in (2, 3):
        raise ValueError(f"dimension must be 2 or 3, got {info.dimension!r}")
    check_positive(info.particle_spacing, "particle_spacing")
    check_positive(info.fps, "fps")
    if info.time_step is not None:
        check_positive(info.time_step, "time_step")
    if walls:
        if info.wall_positions is None:
            raise ValueError("walls=True needs StageInfo.wall_positions")
        x = _numbers(info, "wall_positions", "stage info")
        if x.ndim != 2 or x.shape[1] != info.dimension:
            raise ValueError(f"wall_positions have shape {x.shape}, expected (N, {info.dimension})")
        if not np.isfinite(x).all():
            raise ValueError("wall_positions hold NaN or inf")


def _field(frame, name: str):
    try:
        return getattr(frame, name)
    except AttributeError:
        raise TypeError(f"a frame needs {name!r}, as mpswarp.Frame has; {type(frame).__name__} has none") from None


def _numbers(holder, name: str, where: str) -> np.ndarray:
    """``holder.name`` as a numpy array of numbers (booleans included), or an error naming it."""
    value = _field(holder, name)
    try:
        a = np.asarray(value)
    except (TypeError, ValueError) as e:
        raise ValueError(f"{where}: {name} is not an array of numbers ({e})") from None
    if a.dtype.kind not in "biuf":
        raise ValueError(f"{where}: {name} must be numbers, got dtype {a.dtype}")
    return a


def _refuse_directory(path: Path) -> None:
    # os.replace onto a symbolic link replaces the link, so only a real directory is in the way.
    if path.is_dir() and not path.is_symlink():
        raise IsADirectoryError(f"cannot write {path}: it is a directory")


def _reason(e: OSError) -> str:
    """What went wrong, without the temporary's hidden name that ``str(e)`` of os.replace holds."""
    if isinstance(e, IsADirectoryError):
        return "it is a directory"
    return e.strerror or str(e)


def _remove(path: Path) -> None:
    try:
        path.unlink(missing_ok=True)
    except OSError:  # nothing better to do while another error is on its way
        pass


def _tf_message(e: Exception) -> str:
    text = str(e).strip().splitlines()
    return text[-1] if text else type(e).__name__


__all__ = ["PRIM_KINDS", "StageInfo", "UsdExportResult", "UsdWriter", "partial_path", "write_usd"]
