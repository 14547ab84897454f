"""Per-particle kernels of the step that need no neighbours."""

import warp as wp

from .common import FLUID, Constants
from .passes import PredictData, predict_particle

wp.set_module_options({"enable_backward": False})


@wp.kernel
def predict(x: wp.array[wp.vec3], kind: wp.array[wp.int32], c: Constants, d: PredictData):
    """Gravity and the temporary position, for scenes without viscosity (seed eq. 6, nu = 0)."""
    i = wp.tid()
    if kind[i] == FLUID:
        predict_particle(c, d, i, x[i], wp.vec3(0.0))
