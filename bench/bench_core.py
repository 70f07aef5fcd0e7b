"""Benchmark of the pure core: closed-loop speed and the cost of each stage of a plant step.

Prints, all measured in this run on this machine:
* the square mission (full tail model, default dt_s) as ticks/s, RK4 steps/s and real-time factor;
* nanoseconds per call of each stage inside compiled loops (derivative, tail chain, thrust, hull
  drag) and the ratio of a full RK4 step to a bare 6-DOF rigid-body RK4 step (the baseline);
* the exact tail chain in Python against the tabulated one;
* the same closed loop with the JIT disabled (plain Python), and numba's compile and cache-load
  times, so the choice of numba is measured, not assumed.

Run: .venv/bin/python bench/bench_core.py [--quick]
"""

import argparse
import math
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numba
import numpy as np

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

from robosalmon_ros.core import kernel  # noqa: E402
from robosalmon_ros.core.plant import build_plant_model  # noqa: E402
from robosalmon_ros.core.runner import run_scenario, scenario_plant_model  # noqa: E402
from robosalmon_ros.core.tail import tail_geometry, tail_pose  # noqa: E402
from robosalmon_ros.interface.config import load_scenario  # noqa: E402

SQUARE = REPO / 'config' / 'scenarios' / 'square_mission.yaml'


@numba.njit(cache=True)
def rigid_derivative(x: np.ndarray, m: np.ndarray, dx: np.ndarray) -> None:
    """Bare 6-DOF rigid body: M nu_dot = -C_RB(nu) nu - D nu - g, eta_dot = J nu (baseline)."""
    phi, theta, psi = x[3], x[4], x[5]
    u, v, w, p, q, r = x[6], x[7], x[8], x[9], x[10], x[11]
    mass, ix, iy, iz = 4.88, 0.0067, 0.297, 0.297
    cphi, sphi = math.cos(phi), math.sin(phi)
    cth, sth = math.cos(theta), math.sin(theta)
    cpsi, spsi = math.cos(psi), math.sin(psi)
    dx[6] = (-mass * (w * q - v * r) - 0.5 * u) / m[0]
    dx[7] = (-mass * (u * r - w * p) - 0.5 * v) / m[1]
    dx[8] = (-mass * (v * p - u * q) - 0.5 * w) / m[2]
    dx[9] = (-(iz - iy) * q * r - 0.05 * p - 0.957 * cth * sphi) / m[3]
    dx[10] = (-(ix - iz) * r * p - 0.05 * q - 0.957 * sth) / m[4]
    dx[11] = (-(iy - ix) * p * q - 0.05 * r) / m[5]
    dx[0] = cpsi * cth * u + (-spsi * cphi + cpsi * sth * sphi) * v + (
        spsi * sphi + cpsi * cphi * sth) * w
    dx[1] = spsi * cth * u + (cpsi * cphi + sphi * sth * spsi) * v + (
        -cpsi * sphi + sth * spsi * cphi) * w
    dx[2] = -sth * u + cth * sphi * v + cth * cphi * w
    tth = sth / cth
    dx[3] = p + sphi * tth * q + cphi * tth * r
    dx[4] = cphi * q - sphi * r
    dx[5] = (sphi * q + cphi * r) / cth


@numba.njit(cache=True)
def rigid_rk4(x: np.ndarray, m: np.ndarray, dt: float, n: int) -> None:
    k1 = np.empty(12)
    k2 = np.empty(12)
    k3 = np.empty(12)
    k4 = np.empty(12)
    xt = np.empty(12)
    for _ in range(n):
        rigid_derivative(x, m, k1)
        for j in range(12):
            xt[j] = x[j] + 0.5 * dt * k1[j]
        rigid_derivative(xt, m, k2)
        for j in range(12):
            xt[j] = x[j] + 0.5 * dt * k2[j]
        rigid_derivative(xt, m, k3)
        for j in range(12):
            xt[j] = x[j] + dt * k3[j]
        rigid_derivative(xt, m, k4)
        for j in range(12):
            x[j] += dt / 6.0 * (k1[j] + 2.0 * k2[j] + 2.0 * k3[j] + k4[j])


@numba.njit(cache=True)
def loop_derivative(n: int, x: np.ndarray, p: np.ndarray, tab: np.ndarray) -> float:
    dx = np.empty(x.size)
    aux = np.empty(kernel.N_AUX)
    tl = np.empty(tab.shape[1])
    vcn = np.zeros(3)
    acc = 0.0
    for i in range(n):
        x[12] = 0.3 * math.sin(0.001 * i)
        kernel.derivative(x, p, tab, 0.1, 0.0, vcn, dx, aux, tl)
        acc += dx[6]
    return acc


@numba.njit(cache=True)
def loop_rigid(n: int, x: np.ndarray, m: np.ndarray) -> float:
    dx = np.empty(12)
    acc = 0.0
    for i in range(n):
        x[11] = 0.1 * math.sin(0.001 * i)
        rigid_derivative(x, m, dx)
        acc += dx[6]
    return acc


@numba.njit(cache=True)
def loop_lookup(n: int, p: np.ndarray, tab: np.ndarray) -> float:
    out = np.empty(tab.shape[1])
    acc = 0.0
    for i in range(n):
        kernel.tail_lookup(tab, p, 0.6 * math.sin(0.001 * i), out)
        acc += out[2]
    return acc


@numba.njit(cache=True)
def loop_thrust(n: int, p: np.ndarray) -> float:
    acc = 0.0
    for i in range(n):
        s = math.sin(0.001 * i)
        fx, fy, _ = kernel.lighthill_force(p, 0.19, 0.01, 0.05, -0.41, 0.09 * s, 0.4 * s,
                                           0.01, 0.5 * s)
        acc += fx + fy
    return acc


@numba.njit(cache=True)
def loop_hull(n: int, p: np.ndarray) -> float:
    acc = 0.0
    for i in range(n):
        s = math.sin(0.001 * i)
        out = kernel.hull_damping(p, 0.19, 0.02 * s, 0.001, 0.01, 0.002, 0.1 * s)
        acc += out[1] + out[5]
    return acc


@numba.njit(cache=True)
def loop_rk4_full(n: int, x: np.ndarray, p: np.ndarray, tab: np.ndarray, dt: float) -> None:
    vcn = np.zeros(3)
    for i in range(n):
        kernel.rk4_tick(x, p, tab, 0.3 * math.sin(0.01 * i), 0.0, vcn, dt, 1)


def per_call_ns(func, n: int, *args: object) -> float:  # type: ignore[no-untyped-def]
    func(10, *args)  # compile / warm
    best = math.inf
    for _ in range(3):
        start = time.perf_counter()
        func(n, *args)
        best = min(best, time.perf_counter() - start)
    return best / n * 1e9


def closed_loop(quick: bool) -> tuple[float, float, int, int]:
    scenario = load_scenario(SQUARE)
    model = scenario_plant_model(scenario)
    run_scenario(scenario, model=model)  # warm
    best = math.inf
    result = None
    for _ in range(1 if quick else 3):
        start = time.perf_counter()
        result = run_scenario(scenario, model=model)
        best = min(best, time.perf_counter() - start)
    assert result is not None
    start = time.perf_counter()
    run_scenario(scenario)  # including building the plant model (tail table)
    with_build = time.perf_counter() - start
    ticks = len(result.log)
    return best, with_build, ticks, ticks * scenario.substeps


def subprocess_seconds(code: str, env_extra: dict[str, str]) -> float:
    env = dict(os.environ, **env_extra)
    done = subprocess.run([sys.executable, '-c', code], env=env, capture_output=True,
                          text=True, check=True, cwd=REPO)
    return float(done.stdout.strip().splitlines()[-1])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--quick', action='store_true', help='fewer repetitions')
    args = parser.parse_args()
    n = 200_000 if args.quick else 1_000_000

    print('== closed loop: square mission, full tail model, default step ==')
    wall, with_build, ticks, steps = closed_loop(args.quick)
    sim_s = ticks / 50.0
    print(f'sim time            {sim_s:9.1f} s   ({ticks} ticks, {steps} RK4 steps)')
    print(f'wall time           {wall:9.3f} s   (+ tail table build: {with_build:.3f} s in all)')
    print(f'ticks per second    {ticks / wall:9.0f}')
    print(f'RK4 steps per sec.  {steps / wall:9.0f}')
    print(f'real-time factor    {sim_s / wall:9.0f} x   (target >= 200 x; '
          f'{sim_s / with_build:.0f} x with the model build)')

    print('\n== stage costs inside compiled loops (ns per call) ==')
    model = build_plant_model()
    p, tab = model.params, model.table
    x = np.zeros(kernel.N_STATE)
    x[6] = 0.19
    m_diag = p[kernel.P_M11:kernel.P_M11 + 6].copy()
    t_full = per_call_ns(loop_derivative, n, x.copy(), p, tab)
    t_rigid = per_call_ns(loop_rigid, n, x[:12].copy(), m_diag)
    t_tail = per_call_ns(loop_lookup, n, p, tab)
    t_thrust = per_call_ns(loop_thrust, n, p)
    t_hull = per_call_ns(loop_hull, n, p)
    print(f'full derivative     {t_full:8.1f}   (servo + tail + thrust + hull + 6-DOF body)')
    print(f'bare 6-DOF body     {t_rigid:8.1f}   (baseline)')
    print(f'tail chain (table)  {t_tail:8.1f}')
    print(f'Lighthill thrust    {t_thrust:8.1f}')
    print(f'hull drag (closed)  {t_hull:8.1f}')
    print(f'derivative / bare   {t_full / t_rigid:8.2f}')

    xr = x.copy()
    loop_rk4_full(10, xr, p, tab, 0.005)
    start = time.perf_counter()
    loop_rk4_full(n // 4, xr, p, tab, 0.005)
    t_rk4_full = (time.perf_counter() - start) / (n // 4) * 1e9
    xb = x[:12].copy()
    rigid_rk4(xb, m_diag, 0.005, 10)
    start = time.perf_counter()
    rigid_rk4(xb, m_diag, 0.005, n // 4)
    t_rk4_rigid = (time.perf_counter() - start) / (n // 4) * 1e9
    print(f'RK4 step, full      {t_rk4_full:8.1f}')
    print(f'RK4 step, bare body {t_rk4_rigid:8.1f}')
    print(f'full / bare step    {t_rk4_full / t_rk4_rigid:8.2f}')

    print('\n== the tail chain: exact D-H chain in Python against the table ==')
    geom = tail_geometry(model.vehicle)
    reps = 2000 if args.quick else 10000
    start = time.perf_counter()
    for i in range(reps):
        tail_pose(geom, 0.6 * math.sin(0.001 * i))
    t_exact = (time.perf_counter() - start) / reps * 1e9
    print(f'exact, Python       {t_exact:8.0f} ns   table / exact = 1 / {t_exact / t_tail:.0f}')

    print('\n== numba: plain-Python run and compile / cache-load times ==')
    code_loop = (
        'import time; from pathlib import Path\n'
        'from robosalmon_ros.interface.config import load_scenario\n'
        'from robosalmon_ros.core.runner import run_scenario, scenario_plant_model\n'
        f'sc = load_scenario(Path({str(SQUARE)!r}))\n'
        'import dataclasses; sc = dataclasses.replace(sc, duration_s=4.0)\n'
        'm = scenario_plant_model(sc); t = time.perf_counter(); r = run_scenario(sc, model=m)\n'
        'print((time.perf_counter() - t) / len(r.log))\n'
    )
    per_tick_py = subprocess_seconds(code_loop, {'ROBOSALMON_NO_JIT': '1'})
    per_tick_jit = wall / ticks
    print(f'plain Python        {per_tick_py * 1e6:9.0f} us per tick  '
          f'({0.02 / per_tick_py:.1f} x real time)')
    print(f'numba               {per_tick_jit * 1e6:9.1f} us per tick  '
          f'(speed-up {per_tick_py / per_tick_jit:.0f} x)')
    code_warm = ('import time; t = time.perf_counter()\n'
                 'from robosalmon_ros.core.warmup import warm_up; warm_up()\n'
                 'print(time.perf_counter() - t)\n')
    with tempfile.TemporaryDirectory() as cache:
        cold = subprocess_seconds(code_warm, {'NUMBA_CACHE_DIR': cache})
        warm = subprocess_seconds(code_warm, {'NUMBA_CACHE_DIR': cache})
    print(f'compile (cold cache) {cold:8.2f} s   (once, in make setup)')
    print(f'load (warm cache)    {warm:8.2f} s   (every process; includes the table build)')


if __name__ == '__main__':
    main()
