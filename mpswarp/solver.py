"""The explicit MPS step (METHOD.md, seed eqs. 5-11) as a recipe of kernel launches."""

from __future__ import annotations

import contextlib
import os
import threading
import weakref

import numpy as np
import warp as wp

from .kernels import grid as grid_kernels
from .kernels import integrate
from .kernels.common import (
    MASK_FLUID,
    STATUS_ESCAPED_COUNT,
    STATUS_MARGIN_COUNT,
    STATUS_NAN_COUNT,
    STATUS_SIZE,
    STATUS_STEP,
)
from .kernels.neighbors import (PASSES, STAGE_BLOCK, STAGE_CAPACITY, neighbor_kernels, stage_runs,
                                staged_kernels)
from .kernels import team as team_kernels
from .kernels.team import SYNC_STRIDE, SYNC_TIMED_OUT, Team, solo_team, sync_header
from .kernels.passes import (
    CollisionData,
    CountData,
    DensityData,
    GradientData,
    PminData,
    PredictData,
)
from .checks import check_choice, check_flag, check_integer
from .errors import SceneError
from .model import KERNEL_INDEX_MAX, Model, State, list_index_end
from .scene import GRIDS, SEARCHES, VELOCITY_COURANT_LIMIT

_INT_MAX = np.iinfo(np.int32).max
# Slots that record the first offending particle and step start at INT_MAX (atomic_min).
_STATUS_INIT = np.array([0, _INT_MAX, _INT_MAX, 0, _INT_MAX, _INT_MAX, 0, _INT_MAX, _INT_MAX, 0],
                        dtype=np.int32)
assert len(_STATUS_INIT) == STATUS_SIZE
# The CPU's insertion sort gives up after this many moves per particle (Solver.sort_keys).
INSERTION_BUDGET = 8
# On CUDA the split layout is the default from this many particles on. NVIDIA H100, dam_break_3d,
# A/B in one run (ms per step from rest / in mid-flow): 2.53 / 4.05 against 2.72 / 4.41 at
# 2,680,576 particles; 0.530 / 0.740 against 0.570 / 0.727 at 478,016; 0.287 / 0.327 against
# 0.270 / 0.301 at 98,536, where its second span per row costs more than the walls' sort saves.
CUDA_SPLIT_MIN_PARTICLES = 1_000_000
# Threads per block of the neighbour passes on CUDA (Solver.block_dim; benchmarks/gpu_step.py and
# benchmarks/register_caps.py compare others): BLOCK_DIM, and SMALL_BLOCK_DIM from
# CUDA_SMALL_BLOCK_MIN_PARTICLES particles on. dam_break_3d, ms per step with 256 against 128: at
# 2,680,576 particles 1.637 / 2.607 against 1.589 / 2.540 from rest / in mid-flow (NVIDIA H200),
# 1.779 against 1.732 from rest (NVIDIA H100, padded copies on); from the flow state at T* = 2.8,
# 0.534 against 0.522 at 478,016 (H200; H100: 0.562 against 0.552), but 0.199 against 0.209 at
# 98,536 (H200; H100: 0.209 against 0.217). The threshold lies between the two sizes measured.
BLOCK_DIM = 256
SMALL_BLOCK_DIM = 128
CUDA_SMALL_BLOCK_MIN_PARTICLES = 250_000
_TARGETS = {spec.name: spec.targets for spec in PASSES}
_FLAG_SLOTS = (STATUS_MARGIN_COUNT, STATUS_ESCAPED_COUNT, STATUS_NAN_COUNT)  # count, first particle, first step


def _check_index_range(entries: int, what: str, instead: str) -> None:
    """Refuse an array whose indices (up to ``entries``) the kernels' 32-bit index arithmetic would
    overflow, before it is allocated."""
    if entries > KERNEL_INDEX_MAX:
        raise SceneError("particle_spacing", f"{what} take indices up to {entries:,}, past the int32 range of the "
                                             f"kernels' index arithmetic: a coarser particle_spacing, {instead}")


def default_block_dim(device, particles: int) -> int:
    """Threads per block of the neighbour passes for ``particles`` on ``device`` (the CPU ignores it)."""
    return SMALL_BLOCK_DIM if device.is_cuda and particles >= CUDA_SMALL_BLOCK_MIN_PARTICLES else BLOCK_DIM


class _HandOff:
    """Threads that each run one job per hand-off: the CPU threads' share of a step.

    A pair of locks per thread: a hand-off and its completion cost ~18 us on the 2-core
    development machine, against ~58 us through a ThreadPoolExecutor's futures; a step hands off
    once (its passes meet at spinning barriers, kernels/team.py). The threads end when this
    object is collected.
    """

    def __init__(self, count: int):
        self._slots = []
        for _ in range(count):
            slot = {"go": threading.Lock(), "done": threading.Lock(), "job": None, "error": None}
            slot["go"].acquire()
            slot["done"].acquire()
            threading.Thread(target=_HandOff._serve, args=(slot,), daemon=True).start()
            self._slots.append(slot)
        weakref.finalize(self, _HandOff._stop, self._slots)

    @staticmethod
    def _serve(slot) -> None:
        while True:
            slot["go"].acquire()
            job = slot["job"]
            if job is None:
                return
            try:
                job()
            except BaseException as exc:  # re-raised by wait() on the calling thread
                slot["error"] = exc
            slot["done"].release()

    @staticmethod
    def _stop(slots) -> None:
        for slot in slots:
            slot["job"] = None
            slot["go"].release()

    def start(self, jobs) -> None:
        """Hand job k to thread k (at most one job per thread at a time)."""
        for slot, job in zip(self._slots, jobs):
            slot["job"] = job
            slot["go"].release()

    def wait(self, count: int) -> None:
        """Wait for the first ``count`` threads' jobs; re-raise the first error among them."""
        error = None
        for slot in self._slots[:count]:
            slot["done"].acquire()
            if slot["error"] is not None and error is None:
                error = slot["error"]
            slot["error"] = None
        if error is not None:
            raise error


# Items per task (kernel thread) on the CPU device, which is also the chunk its threads claim.
# Warp's CPU launch calls a kernel once per task and, for each array argument, sets up its view
# on every call: ~9 ns a call for the gather's 17 arrays, against ~8 ns of work per slot. A task
# looping over a chunk pays it once per chunk (the gather: 58 against 119 us for 6,962 slots,
# one thread). The passes over the lists (a particle: ~0.1-0.3 us in 2D) take smaller chunks,
# which even out the threads' shares more finely.
CPU_SLOTS_PER_THREAD = 64
CPU_PARTICLES_PER_CHUNK = 16
# Stages a recorded CPU step may have (a claim counter each, in Solver._sync).
_MAX_STAGES = 64
# What a failed thread sets the stage counters to, so that no other thread waits for it.
_RELEASED = np.iinfo(np.int32).max


class _Program:
    """A CPU step, or a pass outside one, as one list of calls per thread of the solver.

    A parallel stage is one launch per thread over the same items, which the threads claim in
    chunks (kernels/team.py); a serial stage is host calls on the main thread, which first waits
    for the others to finish the stage before it. Stages are numbered from 1; each thread's
    counter in ``sync`` is the last stage it finished (the main thread's: every stage, the
    others': the parallel ones). Running it hands the other threads their lists once, and they
    meet at spinning barriers in the launches themselves. A step's program is captured
    (:meth:`capture`): each thread's list becomes one graph replay.
    """

    def __init__(self, solver: "Solver"):
        self.solver = solver
        self.members = solver.workers
        self.calls = [[] for _ in range(self.members)]
        self.stage = 0  # the last stage recorded
        self.parallel = 0  # the last parallel stage recorded
        self.serial = False  # whether stage `stage` is serial
        self.waiting = False  # whether the main thread has waited for the others since `parallel`
        self.signalled = True  # whether the main thread's counter has reached `stage`

    def _team(self, member: int, count: int, chunk: int, need_others: int) -> Team:
        team = solo_team(count, chunk=chunk)
        if self.members == 1:
            return team
        team.member, team.members, team.sync = member, self.members, self.solver._sync
        team.need_main = self.stage - 1
        team.need_others = need_others
        team.done = self.stage
        team.claim = sync_header(self.members) + (self.stage - 1) * self.members * SYNC_STRIDE
        team.tasks = 1  # which claims chunks until none is left
        return team

    def launch(self, kernel, count: int, args, chunk: int, block_dim: int, ranges=None) -> None:
        """A parallel stage: ``args(thread)`` gives the launch's (inputs, outputs); its Team is
        appended to the inputs. ``ranges``: a kernel of one item per task, which thread w runs
        over its ranges[w], a list of (first, stride, count); otherwise the threads claim
        ``count`` items in chunks of ``chunk``."""
        dev = self.solver.model.device
        self._close_serial()
        before = self.parallel  # the other threads' last stage with work
        self.stage += 1
        if self.stage > _MAX_STAGES:
            raise RuntimeError(f"a CPU step of more than {_MAX_STAGES} stages")
        self.parallel = self.stage
        for w in range(self.members):
            inputs, outputs = args(w)
            if ranges is None:
                teams = [self._team(w, count, chunk, before)]
            else:  # launches on their own, between barriers
                teams = [solo_team(n, first=first, stride=stride) for first, stride, n in ranges[w] if n > 0]
                if self.members > 1:
                    self._barrier(member=w, need_main=self.stage - 1, need_others=before)
            for team in teams:
                self.calls[w].append(wp.launch(kernel, dim=team.tasks, device=dev, inputs=[*inputs, team],
                                               outputs=list(outputs), block_dim=block_dim, record_cmd=True).launch)
            if ranges is not None and self.members > 1:
                self._barrier(member=w, done=self.stage)
        self.serial = False
        self.waiting = False
        self.signalled = True

    def host(self, fn, beside: bool = False) -> None:
        """A main-thread call after every thread's work so far (a serial stage). ``beside``: it
        reads only what the main thread wrote since, and may run while the others start the
        next parallel stage, which waits for it."""
        if self.members > 1:
            if not self.serial and not beside:
                self.stage += 1
                self.serial, self.signalled = True, False
            if not beside:
                self._wait_for_others()
            if beside:  # the serial stage ends before it: a later host call opens another
                self._close_serial()
                self.serial = False
        self.calls[0].append(fn)

    def _wait_for_others(self) -> None:
        """The main thread waits for the others' last parallel stage (once since it)."""
        if not self.waiting and self.parallel > 0:
            self._barrier(need_others=self.parallel)
            self.waiting = True

    def _close_serial(self) -> None:
        if self.members > 1 and not self.signalled:
            self._barrier(done=self.stage)
            self.signalled = True

    def _barrier(self, need_others: int = 0, done: int = 0, member: int = 0, need_main: int = 0) -> None:
        team = solo_team(1)
        team.member, team.members, team.sync = member, self.members, self.solver._sync
        team.need_main, team.need_others, team.done = need_main, need_others, done
        self.calls[member].append(wp.launch(team_kernels.team_barrier, dim=1, device=self.solver.model.device,
                                            inputs=[team], record_cmd=True).launch)

    def finish(self) -> "_Program":
        """End the program: the main thread waits for the others at its end."""
        if self.members > 1:
            self._wait_for_others()
        return self

    def capture(self) -> "_Program":
        """Replace each thread's list by one call that replays it as a CPU graph (Warp's capture:
        the launches run from a byte stream in C++, with no Python between them). For a step's
        program, which runs many times: every call in it must be a launch or an array fill."""
        dev = self.solver.model.device
        for calls in self.calls:
            wp.capture_begin(device=dev)
            try:
                for call in calls:
                    call()
            finally:
                graph = wp.capture_end(device=dev)
            calls[:] = [lambda graph=graph: wp.capture_launch(graph)]
        return self

    def run(self) -> None:
        solver = self.solver
        if self.members == 1:
            for call in self.calls[0]:
                call()
            return
        solver._join()
        sync = solver._sync_host
        sync[:] = 0
        release = solver._release
        jobs = []
        for calls in self.calls[1:]:
            def job(calls=calls):
                try:
                    for call in calls:
                        call()
                except BaseException:
                    release()
                    raise
            jobs.append(job)
        solver._pool.start(jobs)
        solver._pending = len(jobs)
        try:
            for call in self.calls[0]:
                call()
        except BaseException:
            release()
            solver._join()
            raise
        # The main thread's last barrier saw every thread finish its launches, so the results are
        # complete; the threads' own return is joined at the next run or read_status (no wait for
        # them to wake this one), unless one failed (it released the barriers).
        if (sync[:self.members] == _RELEASED).any() or sync[self.members + SYNC_TIMED_OUT]:
            solver._join()
            raise RuntimeError("a CPU thread of the solver waited minutes at a barrier for another "
                               "that never came")


def _struct_copy(value):
    """A new Warp struct instance with the same field values (arrays shared, not copied)."""
    copy = type(value)()
    for name in value._cls.vars:
        setattr(copy, name, getattr(value, name))
    return copy


def cpu_workers() -> int:
    """Cores this process may use: the CPU device splits each neighbour pass over them."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not on Linux
        return max(1, os.cpu_count() or 1)


class Solver:
    """Explicit MPS with a neighbour grid built once per step.

    Args:
        model: The scene's model.
        grid: ``"dense"`` or ``"hash"``; defaults to the scene's.
        search: ``"particle-loop"``, ``"cell-loop"`` or ``"all-pairs"``; defaults to the scene's.
        workers: CPU device only: threads that share each pass, an integer >= 1 (default: the
            cores this process may use; more than the cores would spin against each other). Warp runs a CPU launch
            on one thread and releases Python's lock while it runs, so each pass is launched on
            every thread at once, and the threads claim its particles in chunks; results do not
            depend on the number (every particle's sums run in the same order).
        neighbor_list: Record neighbour lists in the density pass (default True; see
            :meth:`set_neighbor_list`).
        split_layout: Dense grid: keep the walls and dummies in fixed slots after the fluid and
            sort only the fluid each step (see ``kernels/neighbors.py``); otherwise every particle
            is sorted each step and a row is one span. Default: on for the CPU device, and on CUDA
            from ``CUDA_SPLIT_MIN_PARTICLES`` particles on (``benchmarks/gpu_step.py`` compares).
            The results differ only by summation order.

    Everything is allocated here, nothing in :meth:`step`, so that a step can be captured in a
    CUDA graph.
    """

    def __init__(self, model: Model, grid: str | None = None, search: str | None = None,
                 workers: int | None = None, neighbor_list: bool | None = None,
                 split_layout: bool | None = None):
        self.model = model
        num = model.scene.numerics
        self.grid = check_choice(num.grid if grid is None else grid, "grid", GRIDS)
        self.search = check_choice(num.search if search is None else search, "search", SEARCHES)
        if workers is not None:
            workers = check_integer(workers, "workers", 1, default="the cores this process may use")
        neighbor_list = check_flag(neighbor_list, "neighbor_list")
        split_layout = check_flag(split_layout, "split_layout")
        if self.search == "cell-loop" and self.grid != "dense":
            raise ValueError("the cell loop walks the cells of the dense grid: use grid='dense'")
        source = "all-pairs" if self.search == "all-pairs" else self.grid
        loop = "cell-loop" if self.search == "cell-loop" else "particle-loop"
        self._kernel_form = (source, loop)
        self.staged = False  # the cell loop's staged form (set_staged_cells)
        self._stage_capacity = STAGE_CAPACITY
        phys = model.scene.physics
        self.viscous = model.scene.effective_viscosity > 0.0  # physical or artificial
        self.pmin = phys.pressure_gradient == "pmin"
        self.collision = phys.collision_distance_over_l0 > 0.0

        dev = model.device
        n = model.particle_count
        self.x_star = wp.array(model.initial_x, dtype=wp.vec3, device=dev)
        self.u_star = wp.zeros(n, dtype=wp.vec3, device=dev)
        self.x_corr = wp.array(model.initial_x, dtype=wp.vec3, device=dev)
        self.u_corr = wp.zeros(n, dtype=wp.vec3, device=dev)
        self.p_min = wp.zeros(n if self.pmin else 1, dtype=float, device=dev)
        self.neighbor_count = wp.zeros(n, dtype=wp.int32, device=dev)
        self.cell_key = wp.zeros(2 * n, dtype=wp.int32, device=dev)
        self.sorted_index = wp.zeros(2 * n, dtype=wp.int32, device=dev)
        # the bins' first slots: the sorted particles', then (split layout) the walls' and dummies'
        self.bin_start = wp.zeros(2 * (model.bin_count + 1), dtype=wp.int32, device=dev)
        # CUDA's counting sort (sort_keys): the bins' counts, each slot's place in its bin, and
        # the retired slots' flags
        dense = self.grid == "dense"
        self._bin_fill = wp.zeros(model.bin_count + 1 if dense else 1, dtype=wp.int32, device=dev)
        self._bin_rank = wp.zeros(n if dense else 1, dtype=wp.int32, device=dev)
        self._retired = wp.zeros(n if dense else 1, dtype=wp.int32, device=dev)
        self.status = wp.array(_STATUS_INIT, dtype=wp.int32, device=dev)
        self._over_budget = wp.zeros(1, dtype=wp.int32, device=dev)
        self.reorder = self.grid == "dense" and self.search != "all-pairs"
        # The split layout: walls and dummies keep their slots (the model's cell order) in every
        # buffer, and each step bins, sorts and gathers the fluid only (slots [0, fluid_count)).
        if split_layout is None:
            split_layout = not dev.is_cuda or n >= CUDA_SPLIT_MIN_PARTICLES
        self.split = self.reorder and bool(split_layout)
        self.sort_count = model.fluid_count if self.split else n  # the slots the step sorts
        self._programs = {}  # CPU: recorded steps by (state_in, state_out, dt)
        self._recording = None
        self.workers = 1 if dev.is_cuda else (cpu_workers() if workers is None else workers)
        # slots per thread of the chunked grid kernels (binning, the gather into cell order)
        self.slots_per_thread = 1 if dev.is_cuda else CPU_SLOTS_PER_THREAD
        self._pool = _HandOff(self.workers - 1) if self.workers > 1 else None
        # The CPU threads' stage counters, timed-out flag and claim counters (_Program), which the
        # host zeroes before each run through a view of the same memory.
        self._sync = wp.zeros(sync_header(self.workers) + _MAX_STAGES * self.workers * SYNC_STRIDE,
                              dtype=wp.int32, device=dev)
        self._sync_host = None if dev.is_cuda else self._sync.numpy()
        self._pending = 0  # CPU threads whose last job may not have returned yet (_join)
        self._solo_teams = {}  # CUDA: a launch's Team by its thread count
        # Warp's CPU atomics are plain read-modify-writes: each worker raises its flags in its own
        # status array (kept at the same step count), and read_status merges them.
        self.worker_status = [self.status] + [wp.array(_STATUS_INIT, dtype=wp.int32, device=dev)
                                              for _ in range(self.workers - 1)]
        self.identity = wp.array(np.arange(n, dtype=np.int32), dtype=wp.int32, device=dev)
        # The dense grid sorts the particles into cell order every step (coalesced neighbour
        # reads): the viscosity pass predicts r* and u* in the last step's slots, and the sort
        # gathers them into x_star and u_star. The other grids predict into those directly.
        self.x_pred = wp.array(model.initial_x, dtype=wp.vec3, device=dev) if self.reorder else self.x_star
        self.u_pred = wp.zeros(n, dtype=wp.vec3, device=dev) if self.reorder else self.u_star
        self.x4_star = self.x4_corr = self.x4_final = self.u4_final = None  # (set_padded_copies)
        self._select_kernels()
        self._primed = True  # the step now running started from a state no step wrote (_prime)
        # The state whose positions the grid (and the lists) were last built from by a step (at
        # its r*), for the next step's viscosity pass; None: the next step builds one first.
        self._grid_state = None

        g = model.grid_struct()
        g.bin_start = self.bin_start
        g.sorted_index = self.sorted_index
        if model.row_split > 1 and self.search == "cell-loop":
            raise ValueError("the cell loop walks whole cells: it needs row_split = 1")
        g.in_cell_order = 0
        g.split = 0
        g.static_pass = 0
        # Cell loop: one thread per cube on the CPU; on a GPU a group of lanes per cube, about as
        # many as a cube holds particles (cube side 2.3 l0: ~5 in 2D, ~12 in 3D).
        g.cell_lanes = 1 if not dev.is_cuda else (8 if model.dimension == 2 else 16)
        self.hash_grid = None
        if self.grid == "hash" and self.search != "all-pairs":
            dims = model.grid_dims
            self.hash_grid = wp.HashGrid(dims[0], dims[1], dims[2], device=dev)
            self.hash_grid.reserve(n)
            g.hash_id = self.hash_grid.id
        self.neighbor_grid = g
        self.block_dim = default_block_dim(dev, n)
        g.particle_lanes = 1
        g.list_stale = wp.ones(model.cell_count, dtype=wp.int32, device=dev)
        self.set_neighbor_list(True if neighbor_list is None else neighbor_list)
        self.set_particle_lanes(1)
        g.static_n = wp.zeros(n if self.split else 1, dtype=float, device=dev)
        g.static_near = wp.array(model.static_near_cells() if self.split else np.zeros(1, np.int32),
                                 dtype=wp.int32, device=dev)
        if self.split:
            self._sum_static_density()

    def set_padded_copies(self, on: bool) -> None:
        """Keep the step's positions padded to 16 bytes as well (the dense grid's cell order; off by
        default: on an H100 the step ran 0.3-4 % slower with them, benchmarks/results/gpu_step_cuda0.md,
        from rest and in mid-flow at 2.68M particles and at l0 = 0.01 and 0.005 m, and they take 64
        bytes a particle), which the passes over the lists and the recording pass then read
        their candidates from, one load each instead of three (kernels/common.py,
        load_candidate): r* (``x4_star``), the corrected positions (``x4_corr``), and the step's
        final positions and velocities (``x4_final``, ``u4_final``), which the next step's
        viscosity pass reads. The gather into cell order writes x4_star and the walls' and
        dummies' slots of the others, the gradient and collision passes the fluid's; in the split
        layout the static slots hold the model's positions from here on. Off (on CUDA the
        kernels' plain form) the passes read x and u themselves; the results are the same bit for
        bit (benchmarks/gpu_step.py times both). The CPU tests turn them on to
        hold the copies to what they copy (the CPU's looped kernels then read the velocity copy
        only, its kernels in their CUDA form all of them). The next step reads the grid, as a
        first step does: a step's viscosity pass reads the copies only from a state the last
        step wrote (with every list stale otherwise, its padded list loads never run)."""
        m = self.model
        if on and not self.reorder:
            raise ValueError("the padded copies are of the dense grid's cell order: grid = 'dense'")
        self.x4_star = self.x4_corr = self.x4_final = self.u4_final = None
        if on:
            padded = np.zeros((m.particle_count, 4), dtype=np.float32)
            padded[:, :3] = m.initial_x
            self.x4_star, self.x4_corr, self.x4_final = (wp.array(padded, dtype=wp.vec4, device=m.device)
                                                         for _ in range(3))
            self.u4_final = wp.zeros(m.particle_count, dtype=wp.vec4, device=m.device)
        if m.device.is_cuda:  # (the CPU's looped form reads x either way; tests swap in CUDA's)
            self._select_kernels()
        self._grid_state = None
        self.invalidate()

    def _sum_static_density(self) -> None:
        """The split layout's fixed part: the walls' and dummies' bins, and each wall's number
        density from the other walls and the dummies (the step's density pass adds the fluid's).

        Summed once by the density kernel itself, over the walls and dummies only (the pairs the
        step would sum, in the order it reads them)."""
        m, g = self.model, self.neighbor_grid
        nf, n, dev = m.fluid_count, m.particle_count, m.device
        wp.copy(self.bin_start, wp.array(m.static_bin_start(), dtype=wp.int32, device=dev),
                dest_offset=m.bin_count + 1)
        data = DensityData()
        data.n, data.p = g.static_n, wp.zeros(n, dtype=float, device=dev)
        with self._kept_grid_fields("split", "in_cell_order", "static_pass"):
            g.split, g.in_cell_order, g.static_pass = 1, 1, 1
            block_dim = self.block_dim
            if self.search == "cell-loop":
                (dim, block_dim), first = self._cell_items(), 0
            else:
                dim, first = n - nf, nf
            if dim > 0:
                team = solo_team(dim, first=first)
                wp.launch(self.kernels["density"], dim=team.tasks, device=dev, block_dim=block_dim,
                          inputs=[g, self.x_star, m.particle_kind, m.constants, data, team])

    def _cell_items(self) -> tuple[int, int]:
        """The cell loop's items and threads per block: a group of cell_lanes threads per cube, or
        (staged) a block per run of cubes, one thread per run on the CPU."""
        m, g = self.model, self.neighbor_grid
        if not self.staged:
            return m.cell_count * g.cell_lanes, self.block_dim
        block = STAGE_BLOCK[m.dimension] if m.device.is_cuda else 1
        return stage_runs(m.grid_dims, m.dimension) * block, block

    def set_staged_cells(self, on: bool, capacity: int | None = None) -> None:
        """Run the cell loop in its staged form (``kernels/neighbors.py``, _make_staged_kernel):
        a thread block per run of cubes along x, which copies its neighbour cubes' positions
        into shared memory once and whose threads then read their candidates from there. Off
        (the default) the cell loop runs a group of ``cell_lanes`` threads per cube, which
        share their neighbour cubes through the L1 cache. The results are the same bit for bit
        (the same pairs in the same order). ``capacity``: positions staged per neighbour row
        (default ``STAGE_CAPACITY``; a smaller one reads more of them from global memory).

        On the CPU device a block is one thread and Warp's tiles share one buffer per process,
        so the staged form needs ``workers=1`` there (the tests run it so)."""
        on = bool(on)
        if capacity is not None:
            capacity = check_integer(capacity, "capacity", 1, default=f"{STAGE_CAPACITY}")
        if on and self.search != "cell-loop":
            raise ValueError("the staged form is the cell loop's: search = 'cell-loop'")
        if on and not self.model.device.is_cuda and self.workers != 1:
            raise ValueError("Warp's CPU tiles share one buffer per process: the staged cell loop "
                             f"runs on one CPU thread (workers=1), not {self.workers}")
        self.staged = on
        self._stage_capacity = capacity or STAGE_CAPACITY
        self._select_kernels()
        self.invalidate()

    def _select_kernels(self) -> None:
        """The pass kernels of the solver's configuration: the staged cell loop's, or the
        configuration's module in the device's form (CUDA: with or without the padded copies;
        the CPU's looped form reads x, whichever)."""
        m = self.model
        if self.staged:
            self.kernels = staged_kernels(m.dimension, self._stage_capacity)
        else:
            cuda = m.device.is_cuda
            self.kernels = neighbor_kernels(*self._kernel_form, looped=not cuda,
                                            padded=not cuda or self.x4_star is not None)

    @contextlib.contextmanager
    def _kept_grid_fields(self, *names: str):
        """Put the grid struct's fields ``names`` back as they were after a launch outside a step:
        the CPU's recorded steps read the struct's fields when they replay, not when packed."""
        g = self.neighbor_grid
        kept = [(name, getattr(g, name)) for name in names]
        try:
            yield
        finally:
            for name, value in kept:
                setattr(g, name, value)

    def set_neighbor_list(self, on: bool, layout: str | None = None) -> None:
        """Record neighbour lists in the density pass (default on) for the dense particle loop.

        The density pass sums over the grid's stencil at r* as usual and lists, for each fluid
        particle, the j within re + LIST_SKIN l0, in the order it read them; P_min and the
        gradient, at the same r*, the collision model and the next step's viscosity pass (whose
        pairs provably lie in it, see ``kernels/neighbors.py``) then read that list (on the 3D
        lattice 32 entries instead of the stencil's 170 candidates). Their sums are bit for bit
        the grid loop's (same pairs, same order). The capacity is fixed
        (``Model.list_capacity``, 1.6x a lattice neighbourhood); a particle with more neighbours
        reads the grid instead, so nothing is ever dropped. Binning also marks the cells that hold
        fluid, and the density pass leaves out the walls with no such cell among their 3^d (n = 0,
        P = 0: no fluid particle can read their pressure). Other grids and loops ignore the setting.

        ``layout``: ``"slot-major"`` (entry k of every particle together: a warp's 32 threads read
        32 consecutive entries; the default on a GPU) or ``"particle-major"`` (each particle's list
        contiguous; the default on the CPU). The layout changes no result. (Two other layouts were
        measured and left out, NVIDIA H200, 2.68M particles, ms per step from rest / in mid-flow,
        against 1.58-1.59 / 2.52-2.55 for production: tiles of a warp's 32 slots, each tile's
        lists one block, 1.585 / 2.537 against 1.595 / 2.556 for slot-major in the same build; in
        such tiles a slot's entries in groups of four, each group one 16-byte load and stored by
        the recording pass once full, which read the indices alone 2.5 times faster
        (``benchmarks/pass_floor.py``) but made the step slower, 1.656 / 2.649, the recording
        pass slower by the group it holds.)
        """
        g, dev, m = self.neighbor_grid, self.model.device, self.model
        layout = layout or ("slot-major" if dev.is_cuda else "particle-major")
        if layout not in ("slot-major", "particle-major"):
            raise ValueError(f"list layout must be 'slot-major' or 'particle-major', got {layout!r}")
        on = bool(on) and self.reorder and self.search == "particle-loop"
        if on and g.particle_lanes > 1:
            raise ValueError("neighbour lists and several lanes per particle exclude each other")
        n = m.particle_count
        cap = m.list_capacity if on else 0
        _check_index_range(list_index_end(n, cap), f"the neighbour lists of {n:,} particles, {cap} entries each",
                           "or Simulation(..., neighbor_list=False), which keeps none")
        g.list_capacity = cap
        g.list_index = wp.zeros(max(1, n * cap), dtype=wp.int32, device=dev)
        g.list_count = wp.zeros(n if on else 1, dtype=wp.int32, device=dev)
        g.list_stride_i, g.list_stride_k = (1, n) if layout == "slot-major" else (cap, 1)
        self.list_layout = layout
        g.wall_skip = 1 if on else 0
        g.cell_fluid = wp.zeros(m.cell_count if on else 1, dtype=wp.int32, device=dev)
        g.list_stale.fill_(1)  # no lists yet: the next viscosity pass reads the grid
        self.neighbor_list = on
        # The collision pass reads the lists only where they provably hold its pairs (see
        # kernels/neighbors.py, _make_list_kernel): collision distance + 2 margins < re.
        reach = (m.scene.physics.collision_distance_over_l0 + 2.0 * VELOCITY_COURANT_LIMIT) * m.l0
        self.collision_reads_list = on and reach < m.re
        self.invalidate()

    def set_particle_lanes(self, lanes: int) -> None:
        """Use ``lanes`` threads per particle in the dense particle loop (default 1: one thread
        finishes its particle).

        Several lanes share each particle's stencil rows (one per row: 3^(d-1)) and their partial
        sums are combined in lane order, so the results do not depend on thread timing. Meant for
        small scenes on a GPU, which have few particles to hide memory latency with (25,000 fluid
        particles are ~6 warps per streaming multiprocessor). Measured on an H100
        (benchmarks/gpu_step.py, lists off in both), 9 lanes are slower than one at 98k and 478k
        particles (0.687 against 0.356 ms, 3.55 against 0.831 ms per step): one stays the default.
        Needs the neighbour lists off.
        """
        lanes = check_integer(lanes, "lanes", 1)
        if lanes > 1 and (self.grid != "dense" or self.search != "particle-loop"):
            raise ValueError("several lanes per particle need the dense grid's particle loop")
        if lanes > 1 and self.neighbor_list:
            raise ValueError("several lanes per particle read the grid: turn the neighbour lists off "
                             "first (set_neighbor_list(False))")
        g, dev = self.neighbor_grid, self.model.device
        size = self.model.particle_count * lanes if lanes > 1 else 1
        _check_index_range(size, f"the partial sums of {self.model.particle_count:,} particles, {lanes} lanes each",
                           "or fewer lanes")
        g.partial_f = wp.zeros(size, dtype=float, device=dev)
        g.partial_v = wp.zeros(size, dtype=wp.vec3, device=dev)
        g.partial_i = wp.zeros(size, dtype=wp.int32, device=dev)
        g.particle_lanes = lanes
        self.invalidate()

    # -- the step ------------------------------------------------------------------------
    def step(self, state_in: State, state_out: State, dt: float) -> None:
        """Advance state_in by dt into state_out (METHOD.md, "One time step").

        On the CPU device the first step for a given (state_in, state_out, dt) records its
        launches, one list per thread, and captures each list as a Warp CPU graph, which that
        step and the later ones replay: no Python between the passes (Warp's per-launch argument
        packing costs ~25 us a launch). Anything that changes the recipe
        (:meth:`set_particle_lanes`, :meth:`invalidate`) drops the recordings.

        A step builds its grid (and lists) at r*, and the next step's viscosity pass reads them at
        its start positions. A step from a state that no step of this solver produced last (the
        first step, or one after a diagnostic :meth:`build_grid`) first builds the grid at the
        state's positions, and the dense grid also gathers the state into that cell order (the
        slots change; the ids follow).
        """
        self._primed = self._grid_state is not state_in
        if self._primed:
            self._prime(state_in)
            if self.x4_final is not None:  # a recorded CPU step from this state read the copies
                self.invalidate()
        self._grid_state = None  # until the step has run
        self._run_step(state_in, state_out, dt)
        self._grid_state = state_out

    def built_by_last_step(self, state: State) -> bool:
        """Whether this solver's last step produced ``state`` (and built the grid and lists that
        a step from it reads), so that a captured step from it may replay."""
        return self._grid_state is state

    def replayed(self, state_out: State) -> None:
        """A captured step into ``state_out`` was replayed: the grid and lists are that step's."""
        self._grid_state = state_out

    def _run_step(self, state_in: State, state_out: State, dt: float) -> None:
        if self.model.device.is_cuda:
            self._step(state_in, state_out, dt)
            return
        key = (id(state_in), id(state_out), dt)
        entry = self._programs.get(key)
        if entry is None:
            self._recording = _Program(self)
            try:
                self._step(state_in, state_out, dt)
                program = self._recording.finish().capture()
            finally:
                self._recording = None
            if len(self._programs) >= 2:  # a simulation alternates between two states
                self._programs.clear()
            # The entry holds the states themselves, so their ids cannot be reused while it lives.
            entry = self._programs[key] = (state_in, state_out, program)
        entry[2].run()

    def _join(self) -> None:
        """Wait for the CPU threads' last jobs to return; re-raise the first one's error."""
        pending, self._pending = self._pending, 0
        if pending:
            self._pool.wait(pending)

    def _release(self) -> None:
        """Let every CPU thread pass every barrier of the running program (one has failed)."""
        self._sync_host[:self.workers] = _RELEASED

    def _prime(self, state: State) -> None:
        """Build the grid at the state's own positions for the next step's viscosity pass, which
        then reads the grid, not the lists (none describe these positions)."""
        m = self.model
        if m.device.is_cuda and m.device.is_capturing:
            raise RuntimeError("a captured step must follow the step that this solver last took")
        self._build_grid(state.particle_x, state.particle_kind, state.particle_id, self.sort_count)
        if self.reorder:  # into the grid's cell order, through scratch the step overwrites anyway:
            # its r* buffers, the sort keys (already turned into bin starts) and the neighbour counts
            x, u, kind, ids = self.x_star, self.u_star, self.cell_key, self.neighbor_count
            self._launch_ranges(grid_kernels.permute_to_cells, self.sort_count, lambda w: (
                [self.sorted_index, state.particle_x, state.particle_u, state.particle_x, state.particle_kind,
                 state.particle_id], [x, u, kind, ids, x, x, x, u, u, u, None, None, None, None]),
                chunk=self.slots_per_thread)
            count = self.sort_count
            for src, dst in ((x, state.particle_x), (u, state.particle_u), (kind, state.particle_kind),
                             (ids, state.particle_id)):
                wp.copy(dst, src, count=count)
        self.neighbor_grid.list_stale.fill_(1)
        self.neighbor_grid.cell_fluid.zero_()  # the step's binning marks its own

    def invalidate(self) -> None:
        """Forget the recorded CPU steps (after changing the solver's settings)."""
        self._programs = {}

    def _call(self, fn, beside: bool = False) -> None:
        """Run fn on this thread now or, while a CPU step is being recorded, at each of its runs,
        after every thread's work so far (``beside``: see _Program.host)."""
        if self._recording is not None:
            self._recording.host(fn, beside)
        else:
            fn()

    def _launch(self, kernel, dim: int, inputs: list, outputs: list = ()) -> None:
        """A launch on this thread alone (CPU: after every thread's work so far)."""
        m = self.model
        if m.device.is_cuda:
            wp.launch(kernel, dim=dim, device=m.device, inputs=inputs, outputs=list(outputs))
        else:
            cmd = wp.launch(kernel, dim=dim, device=m.device, inputs=inputs, outputs=list(outputs),
                            record_cmd=True)
            self._call(cmd.launch)

    def _step(self, state_in: State, state_out: State, dt: float) -> None:
        m = self.model
        g = self.neighbor_grid
        x_corr, u_corr = (self.x_corr, self.u_corr) if self.collision else (state_out.particle_x, state_out.particle_u)
        x_in, u_in = state_in.particle_x, state_in.particle_u
        # the padded copies of the corrected positions: the final ones without a collision model
        x4_corr = self.x4_corr if self.collision else self.x4_final
        kind_in, ids_in = state_in.particle_kind, state_in.particle_id
        # With neighbour lists, density records them; P_min, the gradient and the collision model
        # read them, and so does the next step's viscosity pass.
        listed = ":list" if self.neighbor_list else ""

        # Eqs. 7 and 6 at the step's start, over the last step's grid and lists (built at its r*,
        # the state's slots): the prediction r*, u* in those slots.
        predict = PredictData()
        predict.u, predict.ids, predict.x_star, predict.u_star = u_in, ids_in, self.x_pred, self.u_pred
        predict.status, predict.dt = self.status, dt
        if not self._primed:  # the last step's padded copies are of this state
            predict.x4, predict.u4 = self.x4_final, self.u4_final
        if self.viscous:
            self.gather("viscosity" + listed, x_in, predict, kind_in, self.reorder)
        else:
            self._launch_ranges(integrate.predict, self.sort_count, lambda w: (  # eq. 6, nu = 0 (fluid first)
                [x_in, kind_in, m.constants, predict], ()), chunk=self.slots_per_thread)
        # Read by now: the gradient and collision passes raise it afresh (cleared after binning,
        # beside the sort, with every thread's viscosity pass done).
        serial = (g.list_stale.zero_,) if self.neighbor_list else ()

        # Cubes of side re + 0.2 l0, built once per step at r*; with the dense grid the particles
        # are also gathered into cell order, so that neighbours are contiguous in memory. Binning
        # marks the cells that hold fluid (wall_skip) in cell_fluid, which the last step cleared.
        self._build_grid(self.x_pred, kind_in, ids_in, self.sort_count, x_rest=x_in, serial=serial)
        kind, ids = state_out.particle_kind, state_out.particle_id
        if self.reorder:
            outputs = [self.x_star, self.u_star, kind, ids, x_corr, state_out.particle_x, x_corr, u_corr,
                       state_out.particle_u, u_corr, self.x4_star, x4_corr, self.x4_final, self.u4_final]
            self._launch_ranges(grid_kernels.permute_to_cells, self.sort_count, lambda w: (
                [self.sorted_index, self.x_pred, self.u_pred, x_in, kind_in, ids_in], outputs),
                chunk=self.slots_per_thread)
        else:
            self._call(lambda: (wp.copy(kind, kind_in), wp.copy(ids, ids_in)))

        density = DensityData()
        density.n, density.p, density.x4 = state_out.particle_n, state_out.particle_p, self.x4_star
        self.gather("density" + listed, self.x_star, density, kind, self.reorder)  # eqs. 9 and 8
        if self.pmin:
            pmin = PminData()
            pmin.p, pmin.p_min, pmin.x4 = state_out.particle_p, self.p_min, self.x4_star
            self.gather("pmin" + listed, self.x_star, pmin, kind, self.reorder)
        grad = GradientData()
        grad.p, grad.p_min, grad.u_star = state_out.particle_p, self.p_min, self.u_star
        grad.ids, grad.x_out, grad.u_out = ids, x_corr, u_corr
        grad.status, grad.stale, grad.dt = self.status, g.list_stale, dt
        grad.x4, grad.x4_out = self.x4_star, x4_corr
        grad.u4_out = None if self.collision else self.u4_final
        self.gather("gradient" + listed, self.x_star, grad, kind, self.reorder)  # eqs. 10 and 11
        if self.collision:
            col = CollisionData()
            col.kind, col.u, col.x_ref, col.ids = kind, u_corr, self.x_star, ids
            col.x_out, col.u_out = state_out.particle_x, state_out.particle_u
            col.status, col.stale, col.dt = self.status, g.list_stale, dt
            col.x4, col.x4_out, col.u4_out = self.x4_corr, self.x4_final, self.u4_final
            self.gather("collision" + (":list" if self.collision_reads_list else ""), x_corr, col, kind,
                        self.reorder)  # METHOD.md step 6
        if g.wall_skip:  # for the next step's binning, now that density has read it
            self._call(g.cell_fluid.zero_)
        for status in self.worker_status:
            self._launch(grid_kernels.advance_step_counter, 1, inputs=[status])

    def build_grid(self, x: wp.array, kind: wp.array | None = None, ids: wp.array | None = None,
                   count: int | None = None) -> None:
        """Check and bin the particles, then build the neighbour structure on the device.

        Leaves ``sorted_index`` holding the cell order of the slots (dense grid). ``count``: bin
        and sort only the leading slots (the step's fluid, in the split layout); by default
        every particle, in any slot order (diagnostics). The next step builds its own grid first.
        """
        self._grid_state = None
        self._build_grid(x, kind, ids, count)

    def _build_grid(self, x: wp.array, kind: wp.array | None = None, ids: wp.array | None = None,
                    count: int | None = None, x_rest: wp.array | None = None, serial=()) -> None:
        """build_grid; ``x_rest``: where the particles other than the fluid are (default x);
        ``serial``: calls to make once every thread has binned (on the CPU, beside the sort)."""
        m = self.model
        n = m.particle_count if count is None else count
        kind = m.particle_kind if kind is None else kind
        ids = self.identity if ids is None else ids
        # split over the CPU's workers, each raising flags in its own status array
        self._launch_ranges(grid_kernels.bin_particles, n, lambda w: (
            [x, x if x_rest is None else x_rest, m.constants, self.neighbor_grid, m.bin_count, ids],
            [kind, self.cell_key, self.sorted_index, self.worker_status[w]]), chunk=self.slots_per_thread)
        for fn in serial:
            self._call(fn)
        if self.search == "all-pairs":
            return
        if self.grid == "dense":
            if m.device.is_cuda:  # the counting sort gives the bins' starts too
                self.sort_keys(n)
            else:  # the insertion sort, then one walk over the sorted keys, while the other
                # threads start on the gather into cell order, which reads only the order
                for launch in self._pack_cpu_sort(n):
                    self._call(launch.launch)
                self._call(self._pack_cpu_bin_bounds(n).launch, beside=True)
        else:
            self._call(lambda: self.hash_grid.build(x, m.cell_size))

    def _pack_cpu_bin_bounds(self, count: int):
        """The CPU's bin starts of the leading ``count`` sorted slots: one walk over the keys."""
        m = self.model
        return wp.launch(grid_kernels.bin_bounds_serial, 1, device=m.device, record_cmd=True,
                         inputs=[self.cell_key, count, m.bin_count], outputs=[self.bin_start])

    def cpu_bin_bounds(self, count: int) -> None:
        """bin_start from the sorted keys of the leading ``count`` slots, on the CPU device."""
        self._pack_cpu_bin_bounds(count).launch()

    def _pack_cpu_sort(self, count: int):
        """The CPU's sort of the leading ``count`` slots, packed: the insertion sort, then the merge
        sort that runs only where it ran over its budget."""
        n, dev = self.model.particle_count, self.model.device
        budget = min(INSERTION_BUDGET * count, 2**30)
        return [wp.launch(grid_kernels.sort_nearly_sorted, 1, device=dev, record_cmd=True,
                          inputs=[self.cell_key, self.sorted_index, count, budget, self._over_budget]),
                wp.launch(grid_kernels.merge_sort_over_budget, 1, device=dev, record_cmd=True,
                          inputs=[self.cell_key, self.sorted_index, count, self._over_budget,
                                  self.cell_key[n:n + count], self.sorted_index[n:n + count]])]

    def sort_keys(self, count: int | None = None) -> None:
        """Sort the slots stably by their binned keys (dense grid): ``sorted_index`` holds the
        order and ``cell_key`` the sorted keys.

        CUDA: a counting sort (:meth:`counting_sort`), which also fills the bins' starts. CPU: an
        insertion sort, since the keys come nearly sorted (the particles are in the last step's
        cell order; 0.05 against 0.2 ms for dam_break_2d's 9,354 particles), and a merge sort
        only where that ran over its budget of moves (the first step), both on the device. All
        give the one stable order. ``count``: the leading slots to sort (default ``sort_count``,
        the step's: the fluid in the split layout).
        """
        m = self.model
        count = self.sort_count if count is None else int(count)
        if m.device.is_cuda:
            self.counting_sort(count)
            return
        for launch in self._pack_cpu_sort(count):
            launch.launch()

    def counting_sort(self, count: int) -> None:
        """Stable counting sort of the leading ``count`` slots by ``cell_key``, and the bins'
        starts in ``bin_start`` (CUDA's sort; it runs on the CPU device too, on one thread).

        Count each bin (the counts start at 0), giving each slot a place in its bin in the order
        the atomics come; scan the counts into the bins' starts, and the retired slots' flags into
        their places after the last bin; scatter, setting the counts back to 0; then order each
        bin's few slots by slot, which makes the result the stable sort's, the same on every run.
        It replaces a radix sort and a binary search per row and per cell for the starts (0.14 +
        0.13 ms per step at 2.68M particles on an NVIDIA H200).
        """
        m = self.model
        dev, bins, n = m.device, m.bin_count, m.particle_count
        keys, order = self.cell_key[:count], self.sorted_index[:count]
        placed_index, placed_key = self.sorted_index[n:n + count], self.cell_key[n:n + count]
        rank, retired = self._bin_rank[:count], self._retired[:count]
        starts = self.bin_start[:bins + 1]
        # (the counts are all 0 here: allocated so, and place_in_bins sets the ones it counted back)
        wp.launch(grid_kernels.count_bins, count, inputs=[keys, bins], outputs=[self._bin_fill, rank, retired],
                  device=dev)
        wp.utils.array_scan(self._bin_fill, starts, inclusive=False)
        wp.utils.array_scan(retired, order, inclusive=False)  # scratch until the last pass
        wp.launch(grid_kernels.place_in_bins, count, inputs=[keys, rank, order, starts, bins],
                  outputs=[placed_index, placed_key, self._bin_fill], device=dev)
        wp.launch(grid_kernels.order_within_bins, count, inputs=[placed_index, placed_key, starts, bins],
                  outputs=[order, keys], device=dev)

    def gather(self, name: str, x: wp.array, data, kind: wp.array | None = None, cell_order: bool = False) -> None:
        """Launch neighbour pass ``name`` over positions x (a grid for x must have been built).

        ``cell_order``: x and the pass's arrays are in the grid's sorted order (the step's), so
        neighbours are read by slot without the ``sorted_index`` indirection.
        """
        m = self.model
        kind = m.particle_kind if kind is None else kind
        g = self.neighbor_grid
        # (A CPU launch recorded for replay reads the struct's fields when it runs, not when it was
        # packed: every pass of a step sets these two alike, and a call outside a step restores
        # them, _kept_grid_fields.)
        g.in_cell_order = 1 if cell_order else 0
        # The step's passes read the split layout; a pass over fluid targets then needs only the
        # fluid's slots (they come first).
        g.split = 1 if cell_order and self.split else 0
        dim, block_dim = m.particle_count, self.block_dim
        if self.search == "cell-loop":
            dim, block_dim = self._cell_items()
        elif g.split and _TARGETS[name.split(":")[0]] == MASK_FLUID:
            dim = m.fluid_count
        # The step's passes over the lists claim their particles in chunks; the others take one
        # item per task (kernels/team.py), and on the CPU each thread takes its share of the fluid
        # and its share of the walls (which cost a fraction of a fluid particle: their static
        # part is summed once), or every W-th cube for the cell loop (cubes hold their particles
        # unevenly: the top of the box is mostly empty).
        claims = name.endswith(":list")
        split_at = m.fluid_count if g.split and self.search != "cell-loop" and dim > m.fluid_count else None
        lanes = g.particle_lanes
        if lanes > 1:  # never with the lists (set_particle_lanes)
            self._run(self.kernels[name], dim * lanes, [g, x, kind, m.constants, data], False,
                      split_at and split_at * lanes)
            self._run(self.kernels[name + ":combine"], dim, [g, x, kind, m.constants, data], False, split_at)
        else:
            self._run(self.kernels[name], dim, [g, x, kind, m.constants, data], claims, split_at, block_dim)

    def _run(self, kernel, dim: int, inputs: list, claims: bool, split_at: int | None,
             block_dim: int | None = None) -> None:
        """Launch a pass kernel over items [0, dim) (particles, or cubes for the cell loop), shared
        on the CPU by the solver's threads: claimed in chunks, or in fixed ranges (of
        [0, split_at) and of [split_at, dim) each, if given; strided for the cell loop). Each
        thread raises its flags in its own status array (see read_status)."""
        data = inputs[-1]
        flags = getattr(data, "status", None)

        def args(w):
            d = data
            if flags is not None and w > 0:
                # A launch reads its struct arguments when it runs (a recorded one at every replay),
                # so each thread gets a struct of its own rather than the one with its status swapped.
                d = _struct_copy(data)
                d.status = self.worker_status[w]
            return [*inputs[:-1], d], ()

        ranges = None
        if not claims:
            ranges = [[] for _ in range(self.workers)]
            for w in range(self.workers):
                if self.search == "cell-loop":
                    ranges[w].append((w, self.workers, len(range(w, dim, self.workers))))
                    continue
                for lo, hi in ((0, split_at), (split_at, dim)) if split_at else ((0, dim),):
                    a, b = lo + (hi - lo) * w // self.workers, lo + (hi - lo) * (w + 1) // self.workers
                    ranges[w].append((a, 1, b - a))
        self._launch_ranges(kernel, dim, args, chunk=CPU_PARTICLES_PER_CHUNK,
                            block_dim=block_dim or self.block_dim, ranges=ranges)

    def _launch_ranges(self, kernel, dim: int, args, chunk: int = 1, block_dim: int = 256, ranges=None) -> None:
        """Launch a kernel that takes a Team after its inputs over items [0, dim): on CUDA a thread
        per item; on the CPU a launch on each of the solver's threads, which claim the items in
        chunks of ``chunk`` (kernels/team.py), or with ``ranges`` take fixed ranges (see
        _Program.launch). ``args(thread)`` gives (inputs, outputs)."""
        m = self.model
        if m.device.is_cuda:
            inputs, outputs = args(0)
            team = self._solo_teams.get(dim)
            if team is None:  # kept: a launch packs its struct arguments by value
                team = self._solo_teams[dim] = solo_team(dim)
            wp.launch(kernel, dim=dim, device=m.device, inputs=[*inputs, team], outputs=list(outputs),
                      block_dim=block_dim)
            return
        if dim <= 0:
            return
        if self._recording is not None:
            self._recording.launch(kernel, dim, args, chunk, block_dim, ranges)
        else:
            program = _Program(self)
            program.launch(kernel, dim, args, chunk, block_dim, ranges)
            program.finish().run()

    # -- diagnostics ---------------------------------------------------------------------
    def count_neighbors(self, x: wp.array) -> np.ndarray:
        """Neighbours within re of every particle (dummies included), with a fresh grid.

        x is in the model's slot layout (as ``Model.initial_x``), with the model's initial kinds.
        """
        self.build_grid(x)
        data = CountData()
        data.count = self.neighbor_count
        with self._kept_grid_fields("in_cell_order", "split"):  # as the steps set them
            self.gather("count", x, data)
        return self.neighbor_count.numpy()

    def read_status(self) -> np.ndarray:
        """The device's check counters (one host synchronisation), the workers' merged."""
        if not self.model.device.is_cuda:
            self._join()
        status = self.status.numpy()
        for other in self.worker_status[1:]:
            more = other.numpy()
            for slot in _FLAG_SLOTS:
                status[slot] += more[slot]
                status[slot + 1: slot + 3] = np.minimum(status[slot + 1: slot + 3], more[slot + 1: slot + 3])
        return status

    def clear_flags(self) -> None:
        """Reset the check counters, keeping the device step counter."""
        init = _STATUS_INIT.copy()
        init[STATUS_STEP] = self.status.numpy()[STATUS_STEP]
        for status in self.worker_status:
            status.assign(init)

    def check_positions(self, state: State) -> None:
        """Run the escape and NaN checks on positions that no step has binned yet."""
        m = self.model
        g = _struct_copy(self.neighbor_grid)
        g.wall_skip = 0  # marks no cell: the next step's binning marks cell_fluid afresh
        wp.launch(grid_kernels.bin_particles, dim=m.particle_count, device=m.device,
                  inputs=[state.particle_x, state.particle_x, m.constants, g, m.bin_count,
                          state.particle_id, solo_team(m.particle_count)],
                  outputs=[state.particle_kind, self.cell_key, self.sorted_index, self.status])
