"""Benchmark of the kinematic forest against the pydrake calls it replaces.

:func:`bench_forest`: for the lwr_hand (four fingertip points) and ANYmal (four feet), the
median µs per call of :func:`primo.systems.dynamics.forest_kernels.forest_dynamics_kernel` and of
the
pydrake calls of the controller tick's Drake path (set the state, ``CalcMassMatrix``,
``CalcBiasTerm`` − ``CalcGravityGeneralizedForces``, per point
``CalcJacobianSpatialVelocity`` + ``CalcBiasSpatialAcceleration`` + ``CalcPoseInWorld``, and the
free body's pose), alternated on the same seeded states so that the VM's drift hits both.
"""

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import time  # noqa: E402

import numpy as np  # noqa: E402

from primo import models  # noqa: E402
from primo.systems.dynamics.forest_kernels import forest_dynamics_kernel
from primo.systems.dynamics.kinematic_forest import KinematicForest

_CASES = {
    "lwr_hand": ([f"arm{i}.fingertip" for i in range(4)], "object"),
    "anymal": ([f"{leg}_FOOT" for leg in ("LF", "RF", "LH", "RH")], "base"),
}


def _median_us(function, states, rounds: int) -> float:
    times = np.empty(rounds)
    for k in range(rounds):
        x = states[k % len(states)]
        start = time.perf_counter()
        function(x)
        times[k] = time.perf_counter() - start
    return float(np.median(times) * 1e6)


def bench_forest(repeats: int = 5000, seed: int = 0) -> dict:
    """Median µs per call: forest kernel vs the Drake calls, per model, and their ratio."""
    from pydrake.multibody.tree import JacobianWrtVariable

    rng = np.random.default_rng(seed)
    results = {}
    for name, (frame_names, body_name) in _CASES.items():
        model = models.load(name)
        plant = model.plant
        context = plant.CreateDefaultContext()
        forest = KinematicForest.from_plant(plant)
        frames = [model.frame(f) for f in frame_names]
        points = forest.points(frames)
        nq, nv, b = plant.num_positions(), plant.num_velocities(), len(frames)
        states = np.tile(np.r_[model.default_q, np.zeros(nv)], (64, 1))
        states[:, nq:] = rng.normal(size=(64, nv))
        M, h = np.zeros((nv, nv)), np.zeros(nv)
        J, Jdot_v, X_WP = np.zeros((3 * b, nv)), np.zeros(3 * b), np.zeros((b, 3, 4))
        W, body = plant.world_frame(), plant.GetBodyByName(body_name)
        kv, origin = JacobianWrtVariable.kV, np.zeros(3)

        def kernel(x):
            forest_dynamics_kernel(
                *forest.arrays, x[:nq], x[nq:], points.bodies, points.p_BP, points.R_BF,
                M, h, J, Jdot_v, X_WP,
            )  # fmt: skip

        def drake(x):
            plant.SetPositionsAndVelocities(context, x)
            plant.CalcMassMatrix(context)
            plant.CalcBiasTerm(context) - plant.CalcGravityGeneralizedForces(context)
            for frame in frames:
                plant.CalcJacobianSpatialVelocity(context, kv, frame, origin, W, W)
                plant.CalcBiasSpatialAcceleration(context, kv, frame, origin, W, W)
                frame.CalcPoseInWorld(context)
            plant.EvalBodyPoseInWorld(context, body)

        for function in (kernel, drake):  # warm-up (the kernel's cache load on first use)
            _median_us(function, states, 200)
        kernel_us, drake_us = [], []
        for _ in range(5):  # alternated blocks
            kernel_us.append(_median_us(kernel, states, repeats // 5))
            drake_us.append(_median_us(drake, states, repeats // 5))
        k, d = float(np.median(kernel_us)), float(np.median(drake_us))
        results[name] = {
            "points": b,
            "forest_kernel_median_us": k,
            "drake_calls_median_us": d,
            "speedup": d / k,
        }
    results["load_average_1min"] = os.getloadavg()[0]
    return results
