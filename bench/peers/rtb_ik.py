"""Peer measurement: the C++ ik_LM of the Python Robotics Toolbox on a UR10, on this machine.

Install: pip install roboticstoolbox-python  (PyPI)
Run:     python3 bench/peers/rtb_ik.py
Prints p50 / p99 / p99.9 of the time per solve (µs), warm-started along a smooth path and from a
random start, and the success counts. Timed from Python (perf_counter_ns around each call).
"""
import time
import numpy as np
import roboticstoolbox as rtb

N = 20000
robot = rtb.models.DH.UR10()  # standard DH, metres (the URDF model needs a download)
ets = robot.ets()
rng = np.random.default_rng(1)


def pct(v):
    v = np.sort(np.array(v)) / 1e3
    return "p50 %8.2f µs  p99 %8.2f µs  p99.9 %8.2f µs" % (np.percentile(v, 50), np.percentile(v, 99), np.percentile(v, 99.9))


q0 = np.array([0.4, -1.2, 1.3, -1.6, 1.2, 0.3])
path = [q0 + np.array([0.3 * np.sin(s), 0.2 * np.sin(1.3 * s), -0.2 * np.sin(0.7 * s), 0.3 * np.cos(s) - 0.3, 0.2 * np.sin(0.9 * s), 0.5 * np.sin(s)])
        for s in np.arange(N) * 2e-4]
targets = [ets.eval(q) for q in path]
for _ in range(2):
    times, ok, prev = [], 0, q0
    for T in targets:
        t = time.perf_counter_ns()
        sol = ets.ik_LM(T, q0=prev, ilimit=30, slimit=1, tol=1e-10)
        times.append(time.perf_counter_ns() - t)
        if sol.success:
            ok += 1
            prev = sol.q
    print("rtb ik_LM warm start   ", pct(times), " success %d/%d" % (ok, N))

cases = [ets.eval(rng.uniform(-3.1, 3.1, 6)) for _ in range(N)]
for _ in range(2):
    times, ok = [], 0
    for T in cases:
        t = time.perf_counter_ns()
        sol = ets.ik_LM(T, ilimit=30, slimit=100, tol=1e-10)
        times.append(time.perf_counter_ns() - t)
        ok += int(sol.success)
    print("rtb ik_LM random start ", pct(times), " success %d/%d" % (ok, N))
