"""Compile and cache the numba kernels once (``make setup`` runs this), so no run pays for it.

numba caches the machine code beside the sources (``__pycache__``); later processes load it in a
fraction of a second. ``python -m robosalmon_ros.core.warmup`` prints the compile time.
"""

import time

import numpy as np

from robosalmon_ros.core import kernel
from robosalmon_ros.core.plant import build_plant_model, initial_state, plant_step


def warm_up() -> float:
    """Run every compiled kernel once; returns the seconds it took."""
    started = time.perf_counter()
    model = build_plant_model()
    state = plant_step(model, initial_state(), 0.1, np.zeros(3), 0.02, 4)
    aux = np.empty(kernel.N_AUX)
    kernel.evaluate(state.x, model.params, model.table, 0.1, 0.0, np.zeros(3), aux)
    out = np.empty(model.table.shape[1])
    kernel.tail_lookup(model.table, model.params, 0.1, out)
    kernel.cross_flow(0.1, 0.05)
    return time.perf_counter() - started


if __name__ == '__main__':
    print(f'robosalmon kernels ready in {warm_up():.2f} s')
