"""How a master's scheduling changes the controller + arm loop, measured.

The controller's torque has direct feedthrough from q (declared in ModelStructure). A master
that evaluates in dependency order (Gauss-Seidel: arm outputs -> controller inputs ->
controller outputs -> arm inputs, then both step) reproduces `ofpid simulate` exactly. A
master that steps all FMUs in parallel from the last outputs (Jacobi: ecos, OSP libcosim,
parallel containers) turns the feedthrough into a delay of one communication step h: at
h = T the loop differs from `ofpid simulate` by about 8e-2 rad; with h = T / k only the first
of the k communication steps in each sample gets a stale torque, so the difference shrinks
with k. This test measures max |q - q_simulate| for each scheme and writes the table to
OFPID_SCHEDULING_OUT (default target/fmu/scheduling.md), quoted in fmu/README.md:

    .venv/bin/python -m pytest -s fmu/python-tests/test_scheduling.py
"""

import math
import os
from pathlib import Path

import numpy as np
import pytest

from conftest import ROOT, T
from test_fmpy import QM, Q, TAU, Slave, zero_delay_cosim

KS = [1, 2, 5, 10]
SAMPLES = 2000  # 2 s


def jacobi(controller_fmu, arm_fmu, k, samples=SAMPLES):
    """Parallel stepping at h = T / k: every slave steps from the outputs of the previous
    communication point (initial outputs exchanged first, as libcosim does). Returns q at
    t = (m + 1) T, m = 0 .. samples - 1."""
    h = T / k
    ctrl = Slave(controller_fmu, "controller")
    arm = Slave(arm_fmu, "arm")
    try:
        cq = arm.get(*QM)
        ctrl.set(Q, cq)
        atau = ctrl.get(*TAU)
        q = []
        for n in range(samples * k):
            t = n * h
            ctrl.set(Q, cq)
            ctrl.fmu.doStep(t, h)
            ctau = ctrl.get(*TAU)
            arm.set(TAU, atau)
            arm.fmu.doStep(t, h)
            cq, atau = arm.get(*QM), ctau
            if (n + 1) % k == 0:
                q.append(arm.get(*Q))
    finally:
        ctrl.close()
        arm.close()
    return np.array(q)


def libcosim(controller_fmu, arm_fmu, k, samples=SAMPLES):
    """OSP libcosim, fixed-step (parallel) algorithm, h = T / k."""
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimObserver import CosimObserver
    from libcosimpy.CosimSlave import CosimLocalSlave

    log_output_level(CosimLogLevel.WARNING)
    ex = CosimExecution.from_step_size(step_size=int(round(T * 1e9)) // k)  # ns
    c = ex.add_local_slave(CosimLocalSlave(fmu_path=controller_fmu, instance_name="controller"))
    a = ex.add_local_slave(CosimLocalSlave(fmu_path=arm_fmu, instance_name="arm"))
    cv = {v.name.decode(): v.reference for v in ex.slave_variables(c)}
    av = {v.name.decode(): v.reference for v in ex.slave_variables(a)}
    for j in (1, 2):
        assert ex.connect_real_variables(a, av[f"q_meas[{j}]"], c, cv[f"q[{j}]"]) == 0
        assert ex.connect_real_variables(c, cv[f"tau[{j}]"], a, av[f"tau[{j}]"]) == 0
    obs = CosimObserver.create_last_value()
    assert ex.add_observer(obs)
    q = []
    for _ in range(samples):
        assert ex.step(k)
        q.append(obs.last_real_values(a, [av["q[1]"], av["q[2]"]]))
    return np.array(q)


def deviation(q, reference):
    """max |q - q_simulate| over both joints, q at t = (m + 1) T."""
    ref = np.column_stack([reference[0.0]["q1"], reference[0.0]["q2"]])[1 : len(q) + 1]
    return float(np.max(np.abs(q - ref)))


def test_scheduling_figures(controller_fmu, arm_fmu, reference):
    rows = []
    gs = zero_delay_cosim(controller_fmu, arm_fmu, SAMPLES + 1, 0.0)
    q_gs = np.column_stack([gs["q1"], gs["q2"]])[1:]  # q read before each step: shift by one
    ref = np.column_stack([reference[0.0]["q1"], reference[0.0]["q2"]])
    dev_gs = float(np.max(np.abs(q_gs - ref[1 : len(q_gs) + 1])))
    rows.append(("dependency order (Gauss-Seidel)", "T", dev_gs))
    assert dev_gs <= 1e-9
    devs = []
    for k in KS:
        q = jacobi(controller_fmu, arm_fmu, k)
        dev = deviation(q, reference)
        devs.append(dev)
        rows.append(("parallel (Jacobi), this test's master", "T" if k == 1 else f"T/{k}", dev))
        # The loop still settles at the setpoint.
        assert abs(q[-1, 0] - math.pi / 4) < 1e-2 and abs(q[-1, 1] - math.pi / 2) < 1e-2
        qc = libcosim(controller_fmu, arm_fmu, k)
        assert np.max(np.abs(qc - q)) <= 1e-12, f"libcosim at T/{k} is the same Jacobi scheme"
        rows.append(("parallel, OSP libcosim fixed-step", "T" if k == 1 else f"T/{k}", deviation(qc, reference)))
    assert 1e-3 < devs[0] < 0.1, "one step of delay at h = T"
    assert all(a > b for a, b in zip(devs, devs[1:])), f"smaller h, smaller delay: {devs}"
    out = Path(os.environ.get("OFPID_SCHEDULING_OUT", ROOT / "target" / "fmu" / "scheduling.md"))
    out.parent.mkdir(parents=True, exist_ok=True)
    lines = ["| master scheduling | h | max abs(q - q_simulate) (rad) |", "|---|---|---|"]
    lines += [f"| {m} | {h} | {d:.2e} |" for m, h, d in rows]
    out.write_text("\n".join(lines) + "\n")
    print("\n" + "\n".join(lines))
