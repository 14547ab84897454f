"""Particles on the lattice: fluid blocks, tank walls, dummy layers, obstacles; n0 and lambda0.

Lattice sites sit at ``tank.min + (index + 1/2) l0``, so the tank's inner faces lie half a
spacing outside the outermost fluid particles and half a spacing inside the first wall layer.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:  # (annotations only: the scene module reads the lattice's limits from here)
    from .scene import Scene

FLUID, WALL, DUMMY, RETIRED = 0, 1, 2, 3
KIND_NAMES = {FLUID: "fluid", WALL: "wall", DUMMY: "dummy", RETIRED: "retired"}


def _lattice_neighbours(dimension: int, re_over_l0: float):
    """The offsets r_ij / l0 of a perfect lattice's sites within re of an interior particle
    (itself excluded), their lengths and weights w = re/r - 1."""
    reach = int(math.ceil(re_over_l0))
    axis = np.arange(-reach, reach + 1, dtype=np.float64)
    offsets = np.stack(np.meshgrid(*([axis] * dimension), indexing="ij"), axis=-1).reshape(-1, dimension)
    r = np.sqrt((offsets * offsets).sum(axis=1))
    near = (r > 0.0) & (r < re_over_l0)
    return offsets[near], r[near], re_over_l0 / r[near] - 1.0


def lattice_constants(dimension: int, re_over_l0: float) -> tuple[float, float]:
    """n0 and lambda0 / l0^2 summed over a perfect lattice around an interior particle.

    n0 = sum_j w(|r_ij|), lambda0 = sum_j |r_ij|^2 w / sum_j w, with w(r) = re/r - 1 (METHOD.md).
    """
    _, r, w = _lattice_neighbours(dimension, re_over_l0)
    n0 = float(w.sum())
    return n0, float((r * r * w).sum() / n0)


def _wave_grid(dimension: int, centre, half: float, points: int) -> np.ndarray:
    """Wave vectors k l0 on a grid of ``points`` per axis over centre +- half, kept within [0, pi]."""
    axes = [np.clip(np.linspace(c - half, c + half, points), 0.0, math.pi) for c in centre]
    return np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, dimension)


@functools.lru_cache(maxsize=None)
def pressure_wave_limit(dimension: int, re_over_l0: float) -> float:
    """The largest c dt / l0 at which the pressure step (seed eqs. 8-11) is stable on a perfect lattice.

    Linearised about rest, a displacement wave U exp(i k . r) changes n* by i U . S(k), with
    S = sum_j w'(r_j) e_j sin(k . r_j) (e_j = r_j / |r_j|); P = c^2 rho dn / n0 then accelerates it
    by a = (d c^2 / n0^2) G (S . U), G = sum_j w(r_j) / r_j e_j sin(k . r_j) (both gradient forms:
    the level term and P_min are of second order). So omega^2 = d c^2 (-S . G) / (n0 l0)^2. The step
    evaluates P at the predicted r* = r + dt u and moves r* by dt^2 a: a wave's (r, u) maps per step
    by [[1 - q, dt (1 - q)], [-dt omega^2, 1 - q]], q = (omega dt)^2, whose eigenvalues stay inside
    the unit circle up to q = 4/3. Hence c dt / l0 <= (2 / sqrt 3) n0 / sqrt(d max_k (-S . G)), k
    sampled on 33 points per axis of [0, pi / l0] and refined twice around the largest. Below
    re = sqrt(2) l0 this is (2 / sqrt 3) sqrt((re - 1) / re) (k = pi / (2 l0) on every axis); at
    re = 2.1 l0 it is 1.01 in 2D and 1.14 in 3D, so there c dt < l0 (METHOD.md) is the binding one.
    """
    offsets, r, w = _lattice_neighbours(dimension, re_over_l0)
    directions = offsets / r[:, None]
    slope = -re_over_l0 / (r * r)  # w'(r)

    def symbol(waves):
        s = np.sin(waves @ offsets.T)
        return -(((s * slope) @ directions) * ((s * (w / r)) @ directions)).sum(axis=1)

    waves = _wave_grid(dimension, [0.5 * math.pi] * dimension, 0.5 * math.pi, 33)
    step = math.pi / 32
    for _ in range(2):
        values = symbol(waves)
        best = waves[int(values.argmax())]
        waves = _wave_grid(dimension, best, step, 9)
        step /= 4
    peak = float(symbol(waves).max())
    n0 = float(w.sum())
    return 2.0 / math.sqrt(3.0) * n0 / math.sqrt(dimension * peak)


@functools.lru_cache(maxsize=None)
def viscosity_limit(dimension: int, re_over_l0: float) -> float:
    """The largest nu dt / l0^2 at which the explicit viscosity step (seed eqs. 6-7) is stable on
    a perfect lattice: a velocity mode of wave vector k decays per step by nu dt times
    2d / (lambda0 n0) sum_j w_j (1 - cos(k . r_j)), and an explicit step overshoots past 2; the
    largest over k (sampled on 33 points per axis of [0, pi / l0], corners included)."""
    offsets, r, w = _lattice_neighbours(dimension, re_over_l0)
    n0 = w.sum()
    lambda0 = (r * r * w).sum() / n0
    waves = _wave_grid(dimension, [0.5 * math.pi] * dimension, 0.5 * math.pi, 33)  # [0, pi], corners included
    symbol = ((1.0 - np.cos(waves @ offsets.T)) * w).sum(axis=1).max()
    return float(2.0 / (2 * dimension / (lambda0 * n0) * symbol))


def _site_range(lo: float, hi: float, origin: float, l0: float) -> tuple[int, int]:
    """Indices whose site centre lies in [lo, hi] (inclusive of the faces, to rounding)."""
    eps = 1e-6
    first = math.ceil((lo - origin) / l0 - 0.5 - eps)
    last = math.floor((hi - origin) / l0 - 0.5 + eps)
    return first, last + 1


@dataclass
class ParticleCounts:
    fluid: int
    wall: int
    dummy: int

    @property
    def total(self) -> int:
        return self.fluid + self.wall + self.dummy


def _tank_shape(scene: Scene) -> list[int]:
    return [round((scene.tank.max[a] - scene.tank.min[a]) / scene.l0) for a in range(scene.dimension)]


def _shell_count(inner: list[int], layers: int, dim: int) -> int:
    """Sites of the open-topped shell of thickness ``layers`` around an inner box of sites."""
    outer = 1
    for a in range(dim):
        outer *= inner[a] + (layers if a == 1 else 2 * layers)
    return outer - math.prod(inner)


def _box_shape(block, origin, l0: float, dim: int) -> list[int]:
    """Lattice sites a box (fluid block or obstacle) spans along each axis."""
    return [max(0, hi - lo) for lo, hi in (_site_range(block.min[a], block.max[a], origin[a], l0) for a in range(dim))]


def box_site_count(block, origin, l0: float, dim: int) -> int:
    """Lattice sites a box (fluid block or obstacle) spans."""
    return math.prod(_box_shape(block, origin, l0, dim))


def count_particles(scene: Scene) -> ParticleCounts:
    """Particle counts of a scene, computed without generating the particles."""
    d, l0 = scene.dimension, scene.l0
    origin = scene.tank.min
    fluid = len(scene.particle)
    for b in scene.fluid:
        if b.shape == "ball":
            fluid += _ball_site_count(b, origin, l0, d)
            continue
        fluid += box_site_count(b, origin, l0, d)
    inner = _tank_shape(scene)
    walls = scene.tank.wall_layers
    layers = walls + scene.dummy_layers
    wall = _shell_count(inner, walls, d)
    dummy = _shell_count(inner, layers, d) - wall
    for o in scene.obstacle:
        shape = _box_shape(o, origin, l0, d)
        total = math.prod(shape)
        core_w = math.prod(max(0, s - 2 * walls) for s in shape)
        core_d = math.prod(max(0, s - 2 * layers) for s in shape)
        wall += total - core_w
        dummy += core_w - core_d
    return ParticleCounts(fluid, wall, dummy)


@dataclass
class Particles:
    """Initial particles of a scene: positions (N, 3) with z = 0 in 2D, kinds, velocities."""

    positions: np.ndarray
    velocities: np.ndarray
    kinds: np.ndarray

    @property
    def fluid_count(self) -> int:
        return int(np.count_nonzero(self.kinds == FLUID))


def _box_sites(lo_idx, hi_idx, dim):
    axes = [np.arange(lo_idx[a], hi_idx[a]) for a in range(dim)]
    grids = np.meshgrid(*axes, indexing="ij")
    return np.stack([g.ravel() for g in grids], axis=1)


def _in_block(block, sites, origin, l0: float) -> np.ndarray:
    """Which of the lattice sites (indices, within the block's box) a block holds: all of them for
    a box, those in the inscribed ball (ellipse) for ``shape = "ball"``."""
    if getattr(block, "shape", "box") != "ball":
        return np.ones(len(sites), dtype=bool)
    centre = 0.5 * (np.asarray(block.min) + np.asarray(block.max))
    radius = 0.5 * (np.asarray(block.max) - np.asarray(block.min))
    x = np.asarray(origin) + (sites + 0.5) * l0
    return (((x - centre) / radius) ** 2).sum(axis=1) <= 1.0 + 1e-9


def _fluid_sites(block, origin, l0: float, dim: int) -> np.ndarray:
    """Lattice sites of a fluid block: its box, or the ball (ellipse) inscribed in the box."""
    ranges = [_site_range(block.min[a], block.max[a], origin[a], l0) for a in range(dim)]
    sites = _box_sites([r[0] for r in ranges], [r[1] for r in ranges], dim)
    return sites[_in_block(block, sites, origin, l0)]


def _ball_site_count(block, origin, l0: float, dim: int) -> int:
    """How many sites _fluid_sites gives a ball, without building them: per line of sites along
    the last axis, the sites within the ellipse's chord (the same test, to its rounding). Past
    1e7 lines (a ball far beyond any device's memory) the ellipse's volume in sites instead."""
    ranges = [_site_range(block.min[a], block.max[a], origin[a], l0) for a in range(dim)]
    if any(hi <= lo for lo, hi in ranges):
        return 0
    lines = math.prod(hi - lo for lo, hi in ranges[:-1])
    centre = 0.5 * (np.asarray(block.min, dtype=np.float64) + np.asarray(block.max, dtype=np.float64))
    radius = 0.5 * (np.asarray(block.max, dtype=np.float64) - np.asarray(block.min, dtype=np.float64))
    if lines > 10**7:
        return int(math.pi ** (dim / 2) / math.gamma(dim / 2 + 1) * math.prod(radius / l0))
    heads = _box_sites([r[0] for r in ranges[:-1]], [r[1] for r in ranges[:-1]], dim - 1)
    x = np.asarray(origin[:-1]) + (heads + 0.5) * l0
    left = 1.0 + 1e-9 - (((x - centre[:-1]) / radius[:-1]) ** 2).sum(axis=1)
    half = radius[-1] * np.sqrt(np.maximum(left, 0.0))  # the chord's half-length along the last axis
    # sites k of the last axis with |origin + (k + 1/2) l0 - centre| <= half
    u = (centre[-1] - origin[-1]) / l0 - 0.5
    first = np.maximum(np.ceil(u - half / l0 - 1e-9), ranges[-1][0])
    last = np.minimum(np.floor(u + half / l0 + 1e-9), ranges[-1][1] - 1)
    return int(np.where(left >= 0.0, np.maximum(last - first + 1, 0), 0).sum())


def shared_site(a, b, origin, l0: float, dim: int) -> list[float] | None:
    """A lattice site that two blocks (fluid blocks, obstacles: anything with min, max and
    optionally shape) would both fill, as a position [m]; None if they share none. Boxes whose
    faces touch share the sites of the face where it lies on a site centre."""
    ranges = []
    for k in range(dim):
        a0, a1 = _site_range(a.min[k], a.max[k], origin[k], l0)
        b0, b1 = _site_range(b.min[k], b.max[k], origin[k], l0)
        lo, hi = max(a0, b0), min(a1, b1)
        if lo >= hi:
            return None
        ranges.append((lo, hi))
    balls = [block for block in (a, b) if getattr(block, "shape", "box") == "ball"]
    if not balls or math.prod(hi - lo for lo, hi in ranges) > 10**7:
        # two boxes fill every site of their common range (and past 1e7 sites, a ball's
        # bounding face far beyond any device, its first site stands for them)
        common = np.asarray([[lo for lo, _ in ranges]])
    else:
        common = _box_sites([r[0] for r in ranges], [r[1] for r in ranges], dim)
        for block in balls:
            common = common[_in_block(block, common, origin, l0)]
    if len(common) == 0:
        return None
    return [float(v) for v in np.asarray(origin) + (common[0] + 0.5) * l0]


def generate_particles(scene: Scene) -> Particles:
    """Fluid first (block by block, then the hand-placed particles), then wall particles, then dummy particles."""
    d, l0 = scene.dimension, scene.l0
    origin = np.asarray(scene.tank.min, dtype=np.float64)
    inner = np.asarray(_tank_shape(scene))
    walls = scene.tank.wall_layers
    layers = walls + scene.dummy_layers

    fluid_sites, fluid_vel = [], []
    for b in scene.fluid:
        sites = _fluid_sites(b, origin, l0, d)
        fluid_sites.append(sites)
        v = np.zeros(3)
        if b.velocity:
            v[:d] = b.velocity
        fluid_vel.append(np.broadcast_to(v, (len(sites), 3)))

    # Tank: sites in the open-topped shell, classified by how many layers out they are.
    lo = [-layers if a != 1 else -layers for a in range(d)]
    hi = [inner[a] + layers if a != 1 else inner[a] for a in range(d)]
    shell = _box_sites(lo, hi, d)
    depth = np.zeros(len(shell), dtype=np.int64)
    for a in range(d):
        below = np.where(shell[:, a] < 0, -shell[:, a], 0)
        above = np.where(shell[:, a] >= inner[a], shell[:, a] - inner[a] + 1, 0) if a != 1 else 0
        depth = np.maximum(depth, np.maximum(below, above))
    wall_sites = [shell[(depth >= 1) & (depth <= walls)]]
    dummy_sites = [shell[depth > walls]]

    for o in scene.obstacle:
        ranges = [_site_range(o.min[a], o.max[a], origin[a], l0) for a in range(d)]
        sites = _box_sites([r[0] for r in ranges], [r[1] for r in ranges], d)
        # Layers in from the obstacle's faces: 1 at the surface.
        inward = np.full(len(sites), np.iinfo(np.int64).max)
        for a in range(d):
            inward = np.minimum(inward, np.minimum(sites[:, a] - ranges[a][0], ranges[a][1] - 1 - sites[:, a]) + 1)
        wall_sites.append(sites[inward <= walls])
        dummy_sites.append(sites[(inward > walls) & (inward <= layers)])

    no_sites = np.zeros((0, d), dtype=np.int64)
    groups = [(np.concatenate([no_sites, *fluid_sites]), FLUID), (np.concatenate(wall_sites), WALL),
              (np.concatenate(dummy_sites), DUMMY)]
    positions = np.zeros((sum(len(g) for g, _ in groups), 3), dtype=np.float64)
    kinds = np.empty(len(positions), dtype=np.int32)
    start = 0
    for sites, kind in groups:
        positions[start:start + len(sites), :d] = origin + (sites + 0.5) * l0
        kinds[start:start + len(sites)] = kind
        start += len(sites)
    velocities = np.zeros_like(positions)
    nf = len(groups[0][0])
    velocities[:nf] = np.concatenate([np.zeros((0, 3)), *fluid_vel])
    if scene.particle:
        # Hand-placed fluid particles go right after the lattice's, so that fluid still comes first.
        extra_x = np.zeros((len(scene.particle), 3))
        extra_u = np.zeros((len(scene.particle), 3))
        for k, q in enumerate(scene.particle):
            extra_x[k, :d] = q.position
            if q.velocity:
                extra_u[k, :d] = q.velocity
        positions = np.insert(positions, nf, extra_x, axis=0)
        velocities = np.insert(velocities, nf, extra_u, axis=0)
        kinds = np.insert(kinds, nf, np.full(len(scene.particle), FLUID, dtype=np.int32))
    return Particles(positions.astype(np.float32), velocities.astype(np.float32), kinds)
