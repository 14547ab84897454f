"""Particles on the lattice: fluid blocks, tank walls, dummy layers, obstacles; n0 and lambda0.

Lattice sites sit at ``tank.min + (index + 1/2) l0``, so the tank's inner faces lie half a
spacing outside the outermost fluid particles and half a spacing inside the first wall layer.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .scene import Scene

FLUID, WALL, DUMMY, RETIRED = 0, 1, 2, 3
KIND_NAMES = {FLUID: "fluid", WALL: "wall", DUMMY: "dummy", RETIRED: "retired"}


def lattice_constants(dimension: int, re_over_l0: float) -> tuple[float, float]:
    """n0 and lambda0 / l0^2 summed over a perfect lattice around an interior particle.

    n0 = sum_j w(|r_ij|), lambda0 = sum_j |r_ij|^2 w / sum_j w, with w(r) = re/r - 1 (METHOD.md).
    """
    reach = int(math.ceil(re_over_l0))
    axis = np.arange(-reach, reach + 1, dtype=np.float64)
    grids = np.meshgrid(*([axis] * dimension), indexing="ij")
    r = np.sqrt(sum(g * g for g in grids)).ravel()
    r = r[(r > 0.0) & (r < re_over_l0)]
    w = re_over_l0 / r - 1.0
    n0 = float(w.sum())
    return n0, float((r * r * w).sum() / n0)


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


def count_particles(scene: Scene) -> ParticleCounts:
    """Particle counts of a scene, computed without generating the particles (balls excepted)."""
    d, l0 = scene.dimension, scene.l0
    origin = scene.tank.min
    fluid = len(scene.particle)
    for b in scene.fluid:
        if b.shape == "ball":
            fluid += len(_fluid_sites(b, origin, l0, d))
            continue
        fluid += math.prod(max(0, hi - lo) for lo, hi in
                           (_site_range(b.min[a], b.max[a], origin[a], l0) for a in range(d)))
    inner = _tank_shape(scene)
    walls = scene.tank.wall_layers
    layers = walls + scene.dummy_layers
    wall = _shell_count(inner, walls, d)
    dummy = _shell_count(inner, layers, d) - wall
    for o in scene.obstacle:
        shape = [max(0, hi - lo) for lo, hi in
                 (_site_range(o.min[a], o.max[a], origin[a], l0) for a in range(d))]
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


def _fluid_sites(block, origin, l0: float, dim: int) -> np.ndarray:
    """Lattice sites of a fluid block: its box, or the ball (ellipse) inscribed in the box."""
    ranges = [_site_range(block.min[a], block.max[a], origin[a], l0) for a in range(dim)]
    sites = _box_sites([r[0] for r in ranges], [r[1] for r in ranges], dim)
    if block.shape == "ball":
        centre = 0.5 * (np.asarray(block.min) + np.asarray(block.max))
        radius = 0.5 * (np.asarray(block.max) - np.asarray(block.min))
        x = np.asarray(origin) + (sites + 0.5) * l0
        sites = sites[(((x - centre) / radius) ** 2).sum(axis=1) <= 1.0 + 1e-9]
    return sites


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
