"""Per-particle kernels of the step that need no neighbours."""

import warp as wp

from .common import FLUID, Constants
from .passes import PredictData, predict_particle
from .team import Team, team_done, team_next

wp.set_module_options({"enable_backward": False})


@wp.kernel
def predict(x: wp.array[wp.vec3], kind: wp.array[wp.int32], c: Constants, d: PredictData, team: Team):
    """Gravity and the temporary position, for scenes without viscosity (seed eq. 6, nu = 0)."""
    t = wp.tid()
    lo, hi = team_next(team, t, -1)
    while lo < hi:
        k = lo
        while k < hi:
            i = team.first + k * team.stride
            if kind[i] == FLUID:
                predict_particle(c, d, i, x[i], wp.vec3(0.0))
            k += 1
        lo, hi = team_next(team, t, hi)
    team_done(team, t)
