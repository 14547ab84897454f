"""Scenes as data: dataclasses that a TOML scene file maps onto one to one, and their checks.

A scene declares its physics (dimension, gravity, viscosity on or off, walls) and the solver
runs only the passes it needs. Lengths are in metres, times in seconds, SI throughout; vectors
have one entry per dimension (x, y[, z]) with y up.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from .errors import SceneError
from .particles import box_site_count, pressure_wave_limit, shared_site, viscosity_limit

GRADIENT_FORMS = ("symmetric", "pmin")
GRIDS = ("dense", "hash")
SEARCHES = ("particle-loop", "cell-loop", "all-pairs")
ESCAPE_POLICIES = ("error", "retire")
COURANT_POLICIES = ("error", "adapt")
FLUID_SHAPES = ("box", "ball")
VELOCITY_COURANT_LIMIT = 0.2  # u_max dt < 0.2 l0 (METHOD.md): also the grid's margin
SOUND_COURANT_LIMIT = 1.0  # c dt < l0 (lower for some re below 2.08 l0: sound_courant_limit)
# The most steps a run may need to reach its end time: far beyond any real run (a billion steps
# take days on a GPU), and what a scene whose time step is absurdly small (a huge gravity or sound
# speed) would need, which would otherwise run without end.
MAX_STEPS = 1e9


def sound_courant_limit(dimension: int, re_over_l0: float) -> float:
    """The largest c dt / l0 a scene may use: c dt < l0 (METHOD.md), or the lower limit at which
    pressure waves on the lattice go unstable (:func:`mpswarp.particles.pressure_wave_limit`). That
    one binds where re lies just beyond a shell of neighbours (r = l0, 2 l0), whose weights are
    near zero but whose slopes w' are not: re_over_l0 below 1.93 or in (2, 2.075) in 2D, below 1.84
    in 3D (0.25 at re = 1.05 l0, 0.70 at 1.5 l0, 0.96 just beyond 2 l0 in 2D)."""
    return min(SOUND_COURANT_LIMIT, pressure_wave_limit(dimension, float(re_over_l0)))


@dataclass
class Physics:
    """What the fluid is and which forces act on it."""

    gravity: list[float] = field(default_factory=lambda: [0.0, -9.8])
    """Gravitational acceleration, one entry per dimension [m/s^2]. All zeros: no gravity."""
    density: float = 1000.0
    """Fluid density rho [kg/m^3]."""
    kinematic_viscosity: float = 1.0e-6
    """Kinematic viscosity nu [m^2/s]. 0 means the viscosity pass does not run at all."""
    sound_speed: float | None = None
    """Artificial sound speed c [m/s]. Give this or ``sound_speed_factor``, not both."""
    sound_speed_factor: float | None = 10.0
    """k in c = k sqrt(2 g H), H the height of the highest fluid above the tank floor [1]."""
    pressure_gradient: str = "symmetric"
    """Pressure-gradient form: ``symmetric`` (P_i + P_j, the seed's) or ``pmin`` (P_j - P_min,i)."""
    collision_distance_over_l0: float = 0.9
    """Approaching pairs closer than this many l0 exchange normal velocity [1]. 0: no collision pass."""
    restitution: float = 0.2
    """Coefficient of restitution of the collision model [1]."""
    artificial_viscosity: float = 0.0
    """alpha in an artificial kinematic viscosity alpha c l0 added to the physical one [1].

    The seed's scheme damps nothing, and its (P_i + P_j) w / r^2 gradient is not the derivative of
    the number density's energy, so a still tank gains energy and never comes to rest (it keeps
    moving at ~5 % of sqrt(2 g H)). alpha c l0 damps that and vanishes as l0 -> 0; it runs inside the
    viscosity pass (no extra pass, nothing when 0). 0: off, the seed's scheme. 0.005 still leaves a
    tank sloshing; 0.01 brings it to rest within ~2 s and gives the best dam-break front; 0.02 comes
    to rest faster and slows the front (``benchmarks/accuracy.py``)."""


@dataclass
class Numerics:
    """How the equations are discretised and stepped."""

    re_over_l0: float = 2.1
    """Effective radius re in units of the particle spacing l0 [1]."""
    weight_cap_over_l0: float = 0.0
    """Pairs closer than this many l0 are weighted as if this far apart: w(max(r, r_cap)), and the
    gradient's w / r^2 becomes w(r_cap) / (r r_cap), so both stay bounded as r -> 0 [1].
    Particles placed almost on top of each other otherwise fly apart faster than the grid margin in
    one step; 0.8 lets them separate over a few steps. Below 1, so a lattice is untouched. 0: the
    exact w = re / r - 1."""
    courant_sound: float = 0.4
    """c dt / l0 used to choose dt; at most 1, less for some ``re_over_l0`` below 2.08
    (:func:`sound_courant_limit`) [1]."""
    courant_velocity: float = 0.1
    """u_max dt / l0 used to choose dt, u_max estimated from the free-fall height; at most 0.2 [1]."""
    time_step: float | None = None
    """Fixed time step dt [s]; None derives it from the two Courant numbers. Checked against both limits."""
    grid: str = "dense"
    """Neighbour structure rebuilt every step: ``dense`` (cell grid) or ``hash`` (wp.HashGrid)."""
    search: str = "particle-loop"
    """Neighbour loop: ``particle-loop`` (textbook), ``cell-loop`` (the seed's) or ``all-pairs``."""
    end_time: float = 1.0
    """Simulated time at which a run stops [s]."""
    output_fps: float = 60.0
    """Output frames per simulated second [1/s]: progress, USD frames and checks run at this rate."""
    escaped: str = "error"
    """A fluid particle leaving the simulation box: ``error`` stops the run, ``retire`` removes and counts it."""
    on_courant_violation: str = "error"
    """A ``time_step`` that breaks c dt < l0 or u_max dt < 0.2 l0: ``error`` refuses the scene (naming
    the limit and the largest dt it allows); ``adapt`` lowers dt to the one ``courant_sound`` and
    ``courant_velocity`` give (``Model`` warns, naming both; see ``Scene.time_step_adaptation``)."""


@dataclass
class Tank:
    """An open-topped box of wall particles with dummy particles behind them."""

    min: list[float] = field(default_factory=lambda: [0.0, 0.0])
    """Inner corner of the tank (floor, left and back faces) [m]."""
    max: list[float] = field(default_factory=lambda: [1.0, 0.6])
    """Opposite inner corner; its y is the top of the side walls [m]."""
    wall_layers: int = 2
    """Layers of wall particles (number density and pressure, they push the fluid back) [1]."""
    dummy_layers: int | None = None
    """Layers of dummy particles behind the walls (number density only); None: enough to fill re [1]."""
    headroom: float = 0.2
    """Height above the side walls that still belongs to the simulation box [m]."""


@dataclass
class FluidBlock:
    """A box of fluid particles on the lattice."""

    min: list[float] = field(default_factory=lambda: [0.0, 0.0])
    """Lower corner [m]."""
    max: list[float] = field(default_factory=lambda: [0.25, 0.5])
    """Upper corner [m]."""
    velocity: list[float] | None = None
    """Initial velocity [m/s]; None: at rest."""
    shape: str = "box"
    """``box`` fills min..max; ``ball`` fills the disc (2D) or ball (3D) inscribed in it, an ellipse
    where min..max is not a square."""


@dataclass
class FluidParticle:
    """One fluid particle placed by hand, off the lattice (probes, the near-coincident hard case)."""

    position: list[float] = field(default_factory=lambda: [0.0, 0.0])
    """Position [m]; inside the tank, and it may sit on top of another particle."""
    velocity: list[float] | None = None
    """Initial velocity [m/s]; None: at rest."""


@dataclass
class Obstacle:
    """A solid box of wall particles inside the tank (its core is dummy particles)."""

    min: list[float] = field(default_factory=lambda: [0.0, 0.0])
    """Lower corner [m]."""
    max: list[float] = field(default_factory=lambda: [0.1, 0.1])
    """Upper corner [m]."""


@dataclass
class Scene:
    """A complete simulation setup, as read from a scene file."""

    name: str = "scene"
    """Short identifier, used in output names."""
    description: str = ""
    """One line on what the scene shows."""
    dimension: int = 2
    """2 or 3."""
    particle_spacing: float = 0.01
    """Initial particle spacing l0 [m]."""
    physics: Physics = field(default_factory=Physics)
    numerics: Numerics = field(default_factory=Numerics)
    tank: Tank = field(default_factory=Tank)
    fluid: list[FluidBlock] = field(default_factory=list)
    """Fluid blocks; they may not overlap each other, the walls or obstacles."""
    obstacle: list[Obstacle] = field(default_factory=list)
    """Solid boxes inside the tank."""
    particle: list[FluidParticle] = field(default_factory=list)
    """Single fluid particles off the lattice, added after the fluid blocks' particles."""

    # -- derived quantities ---------------------------------------------------------------
    @property
    def l0(self) -> float:
        return self.particle_spacing

    @property
    def re(self) -> float:
        """Effective radius [m]."""
        return self.numerics.re_over_l0 * self.particle_spacing

    @property
    def gravity_magnitude(self) -> float:
        return math.sqrt(sum(g * g for g in self.physics.gravity))

    @property
    def fluid_height(self) -> float:
        """Height of the highest fluid above the tank floor [m]."""
        tops = [b.max[1] for b in self.fluid] + [q.position[1] + 0.5 * self.particle_spacing for q in self.particle]
        if not tops:
            return 0.0
        return max(tops) - self.tank.min[1]

    @property
    def sound_speed(self) -> float:
        """The artificial sound speed c [m/s], given or derived from the fluid height."""
        p = self.physics
        if p.sound_speed is not None:
            return p.sound_speed
        return p.sound_speed_factor * math.sqrt(2.0 * self.gravity_magnitude * self.fluid_height)

    @property
    def expected_max_speed(self) -> float:
        """Free-fall speed from the top of the fluid to the floor plus any initial speed [m/s]."""
        v0 = max((math.sqrt(sum(v * v for v in b.velocity)) for b in [*self.fluid, *self.particle] if b.velocity),
                 default=0.0)
        return math.sqrt(2.0 * self.gravity_magnitude * max(self.fluid_height, 0.0)) + v0

    @property
    def dummy_layers(self) -> int:
        if self.tank.dummy_layers is not None:
            return self.tank.dummy_layers
        return max(1, int(math.floor(self.numerics.re_over_l0 + 1e-9)))

    @property
    def effective_viscosity(self) -> float:
        """Kinematic viscosity the viscosity pass uses: physical plus artificial, nu + alpha c l0 [m^2/s]."""
        p = self.physics
        return p.kinematic_viscosity + p.artificial_viscosity * self.sound_speed * self.particle_spacing

    @property
    def courant_time_step(self) -> float:
        """The largest dt that both Courant numbers (``courant_sound``, ``courant_velocity``) allow [s]."""
        n = self.numerics
        l0 = self.particle_spacing
        limits = [n.courant_sound * l0 / self.sound_speed]
        u = self.expected_max_speed
        if u > 0.0:
            limits.append(n.courant_velocity * l0 / u)
        return min(limits)

    @property
    def sound_courant_limit(self) -> float:
        """The largest c dt / l0 this scene's ``re_over_l0`` allows (:func:`sound_courant_limit`)."""
        return sound_courant_limit(self.dimension, self.numerics.re_over_l0)

    def courant_violation(self, dt: float) -> str | None:
        """Which Courant limit (c dt < l0 or the lattice's lower one, u_max dt < 0.2 l0) a time step
        dt [s] breaks, in words; None if neither."""
        l0, c, u = self.particle_spacing, self.sound_speed, self.expected_max_speed
        limit = self.sound_courant_limit
        if c * dt >= limit * l0:
            if limit < SOUND_COURANT_LIMIT:
                return (f"dt = {dt:g} s breaks the pressure waves' stability limit at re = "
                        f"{self.numerics.re_over_l0:g} l0: c dt / l0 = {c * dt / l0:.3g} >= {limit:.3g} "
                        f"with c = {c:.4g} m/s (largest dt {limit * l0 / c:.3g} s)")
            return (f"dt = {dt:g} s breaks the Courant limit c dt < l0: c dt / l0 = {c * dt / l0:.3g} "
                    f"with c = {c:.4g} m/s (largest dt {l0 / c:.3g} s)")
        if u * dt >= VELOCITY_COURANT_LIMIT * l0:
            return (f"dt = {dt:g} s breaks the Courant limit u_max dt < 0.2 l0: u_max ~ {u:.3g} m/s "
                    f"gives u dt / l0 = {u * dt / l0:.3g} (largest dt {VELOCITY_COURANT_LIMIT * l0 / u:.3g} s)")
        return None

    @property
    def time_step(self) -> float:
        """dt [s]: the scene's ``time_step`` (lowered to :attr:`courant_time_step` where it breaks a
        Courant limit and ``on_courant_violation`` is ``adapt``), or :attr:`courant_time_step`."""
        n = self.numerics
        if n.time_step is None:
            return self.courant_time_step
        if n.on_courant_violation == "adapt" and self.courant_violation(n.time_step):
            return min(n.time_step, self.courant_time_step)
        return n.time_step

    @property
    def time_step_adaptation(self) -> str | None:
        """Why and how ``on_courant_violation = "adapt"`` lowered the scene's time step; None if it did not.

        :class:`mpswarp.Model` warns with it when it builds the scene.
        """
        n = self.numerics
        if n.time_step is None or n.on_courant_violation != "adapt":
            return None
        broken = self.courant_violation(n.time_step)
        if not broken:
            return None
        return (f"numerics.time_step: {broken}; adapted to dt = {self.time_step:.4g} s "
                f"(numerics.on_courant_violation = 'adapt')")

    def with_overrides(self, physics: dict[str, Any] | None = None, **numerics: Any) -> Scene:
        """A copy with some ``numerics`` fields replaced (``grid="hash"``, ``end_time=0.1``), and
        the ``physics`` fields given (``physics={"sound_speed_factor": 7.0}``). Not validated."""
        changes = {"numerics": dataclasses.replace(self.numerics, **numerics)}
        if physics:
            changes["physics"] = dataclasses.replace(self.physics, **physics)
        return dataclasses.replace(self, **changes)

    def validate(self) -> Scene:
        """Check every field; raise :class:`SceneError` naming the first bad one. Returns self."""
        _validate(self)
        return self


# -- loading ------------------------------------------------------------------------------

_SECTIONS = {"physics": Physics, "numerics": Numerics, "tank": Tank}
_LISTS = {"fluid": FluidBlock, "obstacle": Obstacle, "particle": FluidParticle}
# Keys a scene file must give in each table of a list: their dataclass defaults are a 2D example.
_REQUIRED = {"fluid": ("min", "max"), "obstacle": ("min", "max"), "particle": ("position",)}


def _build(cls, data: Any, where: str):
    if not isinstance(data, dict):
        raise SceneError(where, f"expected a table, got {type(data).__name__}")
    names = {f.name for f in dataclasses.fields(cls)}
    for key in data:
        if key not in names:
            prefix = f"{where}." if where else ""
            raise SceneError(f"{prefix}{key}", f"unknown key; {cls.__name__} has: {', '.join(sorted(names))}")
    return data


def scene_from_dict(data: dict, source: str = "scene") -> Scene:
    """Build a :class:`Scene` from the tables of a scene file and validate it."""
    _build(Scene, data, "")
    if data.get("dimension") == 3:
        data = {"physics": {}, **data}  # no [physics] table: defaults, with gravity in its 3D form below
    kwargs: dict[str, Any] = {}
    for key, value in data.items():
        if key in _SECTIONS:
            value = _build(_SECTIONS[key], value, key)
            if key == "physics" and "sound_speed" in value and "sound_speed_factor" not in value:
                # TOML has no None: a file that gives c itself unsets the factor's default.
                value = {**value, "sound_speed_factor": None}
            if key == "physics" and "gravity" not in value and data.get("dimension") == 3:
                value = {**value, "gravity": [0.0, -9.8, 0.0]}  # the default's 3D form
            kwargs[key] = _SECTIONS[key](**value)
        elif key in _LISTS:
            if not isinstance(value, list):
                raise SceneError(key, f"expected an array of tables ([[{key}]]), got {type(value).__name__}")
            cls = _LISTS[key]
            items = []
            for k, item in enumerate(value):
                item = _build(cls, item, f"{key}[{k}]")
                for name in _REQUIRED[key]:
                    if name not in item:
                        raise SceneError(f"{key}[{k}].{name}", "missing: a scene file must give it")
                items.append(cls(**item))
            kwargs[key] = items
        else:
            kwargs[key] = value
    kwargs.setdefault("name", Path(source).stem)
    return Scene(**kwargs).validate()


def load_scene(path: str | Path) -> Scene:
    """Read and validate a TOML scene file."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")  # TOML is UTF-8, whatever the locale's encoding
    except OSError as e:
        raise SceneError("", f"cannot read scene file {path}: {e.strerror}") from None
    except UnicodeDecodeError as e:
        raise SceneError("", f"{path.name} is not UTF-8 text, as TOML must be: byte {e.object[e.start]:#04x} "
                             f"at offset {e.start}") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise SceneError("", f"{path.name} is not valid TOML: {e}") from None
    return scene_from_dict(data, source=path.name)


def builtin_scenes() -> dict[str, Path]:
    """The scene files shipped with mpswarp, by name."""
    from importlib import resources

    root = resources.files("mpswarp.scenes")
    return {Path(p.name).stem: Path(str(p)) for p in root.iterdir() if p.name.endswith(".toml")}


def resolve_scene(name_or_path: str | Path | Scene | None) -> Scene:
    """A Scene from a Scene, a file path or a built-in name; None gives the default scene."""
    if isinstance(name_or_path, Scene):
        return name_or_path.validate()
    if name_or_path is None:
        name_or_path = DEFAULT_SCENE
    path = Path(name_or_path)
    if path.suffix == ".toml" or path.exists():
        return load_scene(path)
    scenes = builtin_scenes()
    if str(name_or_path) in scenes:
        return load_scene(scenes[str(name_or_path)])
    raise SceneError("", f"no scene file or built-in scene named {str(name_or_path)!r} "
                         f"(built-in: {', '.join(sorted(scenes))})")


DEFAULT_SCENE = "dam_break_2d"


# -- validation ---------------------------------------------------------------------------


def _number(value, where: str, *, positive=False, nonnegative=False, integer=False):
    kinds = (int,) if integer else (int, float)
    if isinstance(value, bool) or not isinstance(value, kinds):
        raise SceneError(where, f"expected {'an integer' if integer else 'a number'}, got {value!r}")
    if not math.isfinite(value):
        raise SceneError(where, f"must be finite, got {value!r}")
    if positive and value <= 0:
        raise SceneError(where, f"must be positive, got {value!r}")
    if nonnegative and value < 0:
        raise SceneError(where, f"must not be negative, got {value!r}")
    return value


def _vector(value, where: str, dim: int) -> list[float]:
    if not isinstance(value, (list, tuple)) or len(value) != dim:
        raise SceneError(where, f"expected {dim} numbers (one per dimension), got {value!r}")
    for k, v in enumerate(value):
        _number(v, f"{where}[{k}]")
    return [float(v) for v in value]


def _choice(value, where: str, choices) -> str:
    if value not in choices:
        raise SceneError(where, f"must be one of {', '.join(choices)}; got {value!r}")
    return value


def _box(lo, hi, where: str, dim: int):
    lo = _vector(lo, f"{where}.min", dim)
    hi = _vector(hi, f"{where}.max", dim)
    for k in range(dim):
        if hi[k] <= lo[k]:
            raise SceneError(f"{where}.max", f"must exceed min along axis {'xyz'[k]} ({hi[k]} <= {lo[k]})")
    return lo, hi


def _refuse_shared_site(s: Scene, a, b, where: str, other: str) -> None:
    """Blocks that touch where a face lies on a site centre would both fill those sites: two
    particles on one spot (or fluid on a wall's), which nothing would part."""
    x = shared_site(a, b, s.tank.min, s.particle_spacing, s.dimension)
    if x is not None:
        raise SceneError(where, f"shares lattice sites with {other}, e.g. ({', '.join(f'{v:.6g}' for v in x)}) m "
                                f"(a face on a site centre): move the touching faces apart by half a spacing, "
                                f"or onto a face of the lattice (tank.min + k l0)")


def _overlap(a, b, dim: int, eps: float) -> bool:
    return all(a[0][k] < b[1][k] - eps and b[0][k] < a[1][k] - eps for k in range(dim))


def _validate(s: Scene) -> None:
    if not isinstance(s.name, str) or not s.name:
        raise SceneError("name", "must be a non-empty string")
    if not isinstance(s.description, str):
        raise SceneError("description", f"must be a string, got {s.description!r}")
    if type(s.dimension) is not int or s.dimension not in (2, 3):
        raise SceneError("dimension", f"must be 2 or 3 (an integer), got {s.dimension!r}")
    d = s.dimension
    l0 = _number(s.particle_spacing, "particle_spacing", positive=True)
    p, n, t = s.physics, s.numerics, s.tank

    _vector(p.gravity, "physics.gravity", d)
    _number(p.density, "physics.density", positive=True)
    _number(p.kinematic_viscosity, "physics.kinematic_viscosity", nonnegative=True)
    if (p.sound_speed is None) == (p.sound_speed_factor is None):
        raise SceneError("physics.sound_speed", "give exactly one of sound_speed and sound_speed_factor")
    if p.sound_speed is not None:
        _number(p.sound_speed, "physics.sound_speed", positive=True)
    else:
        _number(p.sound_speed_factor, "physics.sound_speed_factor", positive=True)
    _choice(p.pressure_gradient, "physics.pressure_gradient", GRADIENT_FORMS)
    _number(p.collision_distance_over_l0, "physics.collision_distance_over_l0", nonnegative=True)
    if p.collision_distance_over_l0 >= 1.0:
        raise SceneError("physics.collision_distance_over_l0", "must be below 1 (a fraction of l0)")
    _number(p.restitution, "physics.restitution", nonnegative=True)
    if p.restitution > 1.0:
        raise SceneError("physics.restitution", f"must be at most 1, got {p.restitution}")
    _number(p.artificial_viscosity, "physics.artificial_viscosity", nonnegative=True)
    if p.artificial_viscosity > 0.5:
        # alpha c l0 dt / lambda0 stays far inside the explicit viscosity's stability limit below this.
        raise SceneError("physics.artificial_viscosity",
                         f"must be at most 0.5 (it is alpha in alpha c l0; ~0.02 damps the noise), got {p.artificial_viscosity}")

    _number(n.re_over_l0, "numerics.re_over_l0", positive=True)
    if not 1.0 < n.re_over_l0 <= 4.0:
        raise SceneError("numerics.re_over_l0", f"must lie in (1, 4], got {n.re_over_l0}")
    _number(n.weight_cap_over_l0, "numerics.weight_cap_over_l0", nonnegative=True)
    if n.weight_cap_over_l0 >= 1.0:
        raise SceneError("numerics.weight_cap_over_l0",
                         f"must be below 1 (a fraction of l0, so that a lattice's weights are exact), got {n.weight_cap_over_l0}")
    _number(n.courant_sound, "numerics.courant_sound", positive=True)
    if n.courant_sound > SOUND_COURANT_LIMIT:
        raise SceneError("numerics.courant_sound", f"breaks the Courant limit c dt < l0: {n.courant_sound} > 1")
    limit = sound_courant_limit(s.dimension, n.re_over_l0)
    if limit < SOUND_COURANT_LIMIT and n.courant_sound >= limit:
        raise SceneError("numerics.courant_sound",
                         f"{n.courant_sound} breaks the pressure waves' stability limit c dt / l0 < {limit:.3g} "
                         f"at re_over_l0 = {n.re_over_l0:g}: lower courant_sound or raise re_over_l0")
    _number(n.courant_velocity, "numerics.courant_velocity", positive=True)
    if n.courant_velocity > VELOCITY_COURANT_LIMIT:
        raise SceneError("numerics.courant_velocity",
                         f"breaks the Courant limit u dt < 0.2 l0 (the grid margin): {n.courant_velocity} > 0.2")
    _choice(n.grid, "numerics.grid", GRIDS)
    _choice(n.search, "numerics.search", SEARCHES)
    if n.search == "cell-loop" and n.grid != "dense":
        raise SceneError("numerics.search", "the cell loop walks the cells of the dense grid: set grid = 'dense'")
    _number(n.end_time, "numerics.end_time", positive=True)
    _number(n.output_fps, "numerics.output_fps", positive=True)
    _choice(n.escaped, "numerics.escaped", ESCAPE_POLICIES)
    _choice(n.on_courant_violation, "numerics.on_courant_violation", COURANT_POLICIES)

    tlo, thi = _box(t.min, t.max, "tank", d)
    _number(t.wall_layers, "tank.wall_layers", positive=True, integer=True)
    if t.dummy_layers is not None:
        _number(t.dummy_layers, "tank.dummy_layers", nonnegative=True, integer=True)
    _number(t.headroom, "tank.headroom", nonnegative=True)
    for k in range(d):
        cells = (thi[k] - tlo[k]) / l0
        if not cells < 1e9:  # (also inf: a spacing that underflows the division)
            raise SceneError("particle_spacing", f"the tank is {cells:.3g} spacings along {'xyz'[k]}: "
                                                 f"l0 = {l0:g} m is far too fine for a {thi[k] - tlo[k]:g} m tank")
        if abs(cells - round(cells)) > 1e-3 or round(cells) < 1:
            raise SceneError("tank.max", f"the tank is {thi[k] - tlo[k]:g} m along {'xyz'[k]}, "
                                         f"not a whole number of particle spacings (l0 = {l0:g} m)")

    if not s.fluid and not s.particle:
        raise SceneError("fluid", "the scene has no fluid block")
    eps = 1e-6 * l0
    boxes = []
    for k, b in enumerate(s.fluid):
        where = f"fluid[{k}]"
        lo, hi = _box(b.min, b.max, where, d)
        if b.velocity is not None:
            _vector(b.velocity, f"{where}.velocity", d)
        _choice(b.shape, f"{where}.shape", FLUID_SHAPES)
        for a in range(d):
            if lo[a] < tlo[a] - eps or hi[a] > thi[a] + eps:
                raise SceneError(where, f"fluid outside the tank along {'xyz'[a]}: "
                                        f"{lo[a]:.10g} .. {hi[a]:.10g} m, tank {tlo[a]:.10g} .. {thi[a]:.10g} m")
        for other, (olo, ohi) in enumerate(boxes):
            if _overlap((lo, hi), (olo, ohi), d, eps):
                raise SceneError(where, f"overlaps fluid[{other}]")
            _refuse_shared_site(s, b, s.fluid[other], where, f"fluid[{other}]")
        boxes.append((lo, hi))
    for k, o in enumerate(s.obstacle):
        where = f"obstacle[{k}]"
        lo, hi = _box(o.min, o.max, where, d)
        for a in range(d):
            if lo[a] < tlo[a] - eps or hi[a] > thi[a] + eps:
                raise SceneError(where, f"obstacle outside the tank along {'xyz'[a]}")
        if box_site_count(o, t.min, l0, d) == 0:
            raise SceneError(where, f"holds no lattice site: an obstacle must span at least one spacing "
                                    f"(l0 = {l0:g} m) along each axis")
        for f, fb in enumerate(boxes):
            if _overlap((lo, hi), fb, d, eps):
                raise SceneError(f"fluid[{f}]", f"overlaps the walls of obstacle[{k}]")
            _refuse_shared_site(s, s.fluid[f], o, f"fluid[{f}]", f"the walls of obstacle[{k}]")
        for other in range(k):
            ob = s.obstacle[other]
            if _overlap((lo, hi), (ob.min, ob.max), d, eps):
                raise SceneError(where, f"overlaps obstacle[{other}]: obstacles may touch but not overlap "
                                        f"(build an L or a step from boxes side by side)")
            _refuse_shared_site(s, o, ob, where, f"obstacle[{other}]")
    for k, q in enumerate(s.particle):
        where = f"particle[{k}]"
        x = _vector(q.position, f"{where}.position", d)
        if q.velocity is not None:
            _vector(q.velocity, f"{where}.velocity", d)
        if not all(tlo[a] < x[a] < thi[a] for a in range(d)):
            raise SceneError(f"{where}.position", f"outside the tank: {x}, tank {tlo} .. {thi} m")
        for o, ob in enumerate(s.obstacle):
            if all(ob.min[a] - 0.5 * l0 < x[a] < ob.max[a] + 0.5 * l0 for a in range(d)):
                raise SceneError(f"{where}.position", f"inside the walls of obstacle[{o}]")

    if s.fluid_height <= 0.0 and p.sound_speed is None:
        raise SceneError("physics.sound_speed_factor", "needs fluid above the tank floor; give sound_speed")
    if s.sound_speed <= 0.0:
        raise SceneError("physics.sound_speed_factor",
                         "derives c = k sqrt(2 g H) = 0 (no gravity): give sound_speed instead")

    if n.time_step is not None:
        _number(n.time_step, "numerics.time_step", positive=True)
        broken = s.courant_violation(n.time_step)
        if broken and n.on_courant_violation == "error":
            raise SceneError("numerics.time_step",
                             f"{broken}; lower it, or set numerics.on_courant_violation = 'adapt'")
    if not math.isfinite(s.sound_speed) or not math.isfinite(s.expected_max_speed):
        raise SceneError("physics.gravity", f"gives c = {s.sound_speed:g} m/s and a fall speed of "
                                            f"{s.expected_max_speed:g} m/s: not finite")
    dt = s.time_step
    steps = n.end_time / dt if dt > 0.0 else math.inf
    if steps > MAX_STEPS:
        raise SceneError("numerics.end_time",
                         f"needs {steps:.3g} steps of dt = {dt:.3g} s to reach {n.end_time:g} s, more than "
                         f"{MAX_STEPS:.0e} (c = {s.sound_speed:.4g} m/s, l0 = {l0:g} m): check physics.gravity, "
                         f"the sound speed and particle_spacing")
    # The kernels compute in float32: rho and the pressure scale c^2 rho must keep far inside its range.
    if not 1e-30 <= p.density <= 1e30 or s.sound_speed ** 2 * p.density > 1e30:
        raise SceneError("physics.density", f"rho = {p.density:g} kg/m^3 with c = {s.sound_speed:.4g} m/s gives a "
                                            f"pressure scale c^2 rho = {s.sound_speed ** 2 * p.density:.3g} Pa, "
                                            f"outside what float32 kernels hold (rho in 1e-30..1e30, c^2 rho <= 1e30)")
    if dt * n.output_fps > 1.0:
        raise SceneError("numerics.output_fps", f"a frame (1/{n.output_fps:g} s) is shorter than one step (dt = {dt:g} s)")
    if n.end_time < dt:
        raise SceneError("numerics.end_time", f"{n.end_time:g} s is shorter than one step (dt = {dt:g} s)")
    # The viscosity pass is explicit: nu <lap u> dt must not overshoot (particles.viscosity_limit).
    nu = s.effective_viscosity
    limit = viscosity_limit(d, float(n.re_over_l0))
    if nu * dt / (l0 * l0) >= limit:
        physical = p.kinematic_viscosity >= p.artificial_viscosity * s.sound_speed * l0
        raise SceneError("physics.kinematic_viscosity" if physical else "physics.artificial_viscosity",
                         f"nu = {nu:.3g} m^2/s (physical plus artificial) breaks the explicit viscosity's "
                         f"stability limit: nu dt / l0^2 = {nu * dt / l0 ** 2:.3g} >= {limit:.3g} (dt = {dt:.3g} s, "
                         f"l0 = {l0:g} m); lower the viscosity, or dt (numerics.time_step or courant_sound)")
