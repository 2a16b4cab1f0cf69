"""The ofpid FMUs through FMPy: validation, simulation, and co-simulation of controller and
arm by independent masters: a hand-written FMU2Slave loop (zero delay, against
`ofpid simulate`), FMPy's SSP runner and OSP libcosim (fixed-step, one-step delay)."""

import json
import math
import os
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest
from fmpy import extract, read_model_description, simulate_fmu
from fmpy.fmi2 import FMU2Slave
from fmpy.ssp.simulation import simulate_ssp
from fmpy.validation import validate_fmu

from conftest import T

FMPY_CLI = [sys.executable, "-m", "fmpy.cli"]


def fmpy_cli(*args):
    exe = Path(sys.executable).with_name("fmpy")
    cmd = [str(exe), *args] if exe.exists() else [*FMPY_CLI, *args]
    return subprocess.run(cmd, capture_output=True, text=True)


@pytest.mark.parametrize("which", ["controller_fmu", "arm_fmu"])
def test_fmpy_validate_reports_no_problems(which, request):
    path = request.getfixturevalue(which)
    assert validate_fmu(path) == []
    run = fmpy_cli("validate", path)
    assert run.returncode == 0, run.stdout + run.stderr
    assert "No problems found" in run.stdout


@pytest.mark.parametrize("which", ["controller_fmu", "arm_fmu"])
def test_fmpy_simulate_cli_runs(which, request, tmp_path):
    path = request.getfixturevalue(which)
    out = tmp_path / "result.csv"
    run = fmpy_cli("simulate", path, "--output-file", str(out))
    assert run.returncode == 0, run.stdout + run.stderr
    assert out.stat().st_size > 0


def test_controller_simulates_with_the_paper_start_values(controller_fmu):
    res = simulate_fmu(controller_fmu, stop_time=0.1, step_size=T, output=["tau[1]", "tau[2]"])
    # q = 0 held, q_d = [pi/4, pi/2]: the first torque is (Kp + Ki) q_d = 155 q_d.
    assert res["tau[1]"][0] == pytest.approx(155 * math.pi / 4, rel=1e-12)
    assert res["tau[2]"][0] == pytest.approx(155 * math.pi / 2, rel=1e-12)
    # The integral grows against the constant error: the torque rises.
    assert res["tau[1]"][-1] > res["tau[1]"][0]


def test_three_joint_controller_from_xtask_joints_3(controller3_fmu):
    assert validate_fmu(controller3_fmu) == []
    md = read_model_description(controller3_fmu)
    names = {v.name for v in md.modelVariables}
    assert {"q[3]", "setpoint[3]", "tau[3]", "kp[3]", "torque_limit[3]"} <= names
    assert "q[4]" not in names
    # Instantiation checks the GUID: this library really is the 3-joint build.
    res = simulate_fmu(controller3_fmu, stop_time=0.01, step_size=T, start_values={"setpoint[3]": 0.5},
                       output=["tau[1]", "tau[2]", "tau[3]"])
    # Default gains on every joint: Kp + Ki = 5 + 150.
    assert res["tau[3]"][0] == pytest.approx(155 * 0.5, rel=1e-12)
    assert res["tau[1]"][0] == 0.0 and res["tau[2]"][0] == 0.0


def test_arm_simulates_a_constant_torque(arm_fmu):
    # 60 N m on joint 1 exceeds its gravity + stiction: it swings up and comes back.
    res = simulate_fmu(arm_fmu, stop_time=0.5, step_size=T, start_values={"tau[1]": 60.0},
                       output=["q[1]", "qdot[1]", "q[2]"])
    assert res["q[1]"][0] == 0.0
    assert max(res["q[1]"]) > 0.1
    assert np.all(np.isfinite(res["q[1]"]))


class Slave:
    """An FMU2Slave with name-based access."""

    def __init__(self, path, name, start=None):
        self.md = read_model_description(path)
        self.vr = {v.name: v.valueReference for v in self.md.modelVariables}
        self.dir = extract(path)
        self.fmu = FMU2Slave(guid=self.md.guid, unzipDirectory=self.dir,
                             modelIdentifier=self.md.coSimulation.modelIdentifier, instanceName=name)
        self.fmu.instantiate()
        self.fmu.setupExperiment(startTime=0.0)
        for k, v in (start or {}).items():
            if isinstance(v, bool):
                self.fmu.setBoolean([self.vr[k]], [v])
            elif isinstance(v, int):
                self.fmu.setInteger([self.vr[k]], [v])
            else:
                self.fmu.setReal([self.vr[k]], [v])
        self.fmu.enterInitializationMode()
        self.fmu.exitInitializationMode()

    def get(self, *names):
        return self.fmu.getReal([self.vr[n] for n in names])

    def set(self, names, values):
        self.fmu.setReal([self.vr[n] for n in names], list(values))

    def close(self):
        self.fmu.terminate()
        self.fmu.freeInstance()
        shutil.rmtree(self.dir, ignore_errors=True)


Q = ["q[1]", "q[2]"]
QM = ["q_meas[1]", "q_meas[2]"]
TAU = ["tau[1]", "tau[2]"]


def zero_delay_cosim(controller_fmu, arm_fmu, samples, noise):
    """Master that reads before it steps: at each communication point (step T) the arm's
    measured position goes to the controller and the controller's torque (direct
    feedthrough) to the arm, then both step. The same loop as the in-process simulation."""
    ctrl = Slave(controller_fmu, "controller")
    arm = Slave(arm_fmu, "arm", {"noise": noise, "seed": 1})
    out = {"q1": [], "q2": [], "tau1": [], "tau2": [], "q_meas1": [], "q_meas2": []}
    try:
        for k in range(samples):
            t = k * T
            q, qm = arm.get(*Q), arm.get(*QM)
            ctrl.set(Q, qm)
            tau = ctrl.get(*TAU)
            arm.set(TAU, tau)
            for name, v in zip(["q1", "q2", "q_meas1", "q_meas2", "tau1", "tau2"], [*q, *qm, *tau]):
                out[name].append(v)
            ctrl.fmu.doStep(t, T)
            arm.fmu.doStep(t, T)
    finally:
        ctrl.close()
        arm.close()
    return {k: np.array(v) for k, v in out.items()}


@pytest.mark.parametrize("noise", [0.0, 0.01])
def test_fmu2slave_cosim_matches_in_process_simulation(controller_fmu, arm_fmu, reference, noise):
    ref = reference[noise]
    n = len(ref["t"])
    assert n == 2001
    got = zero_delay_cosim(controller_fmu, arm_fmu, n, noise)
    for col in ["q1", "q2", "q_meas1", "q_meas2"]:
        err = np.max(np.abs(got[col] - np.array(ref[col])))
        assert err <= 1e-9, f"{col}: max deviation {err} rad"
    for col in ["tau1", "tau2"]:
        err = np.max(np.abs(got[col] - np.array(ref[col])))
        assert err <= 1e-6, f"{col}: max deviation {err} N m"
    # And the loop does what the paper claims: the arm reaches q_d.
    if noise == 0.0:
        assert abs(got["q1"][-1] - math.pi / 4) < 1e-2
        assert abs(got["q2"][-1] - math.pi / 2) < 1e-2


SSD = """<?xml version="1.0" encoding="UTF-8"?>
<ssd:SystemStructureDescription xmlns:ssc="http://ssp-standard.org/SSP1/SystemStructureCommon"
    xmlns:ssd="http://ssp-standard.org/SSP1/SystemStructureDescription" version="1.0" name="ofpid-loop">
  <ssd:System name="loop">
    <ssd:Elements>
      <ssd:Component name="controller" type="application/x-fmu-sharedlibrary" source="resources/OfpidController.fmu">
        <ssd:Connectors>
          <ssd:Connector name="q[1]" kind="input"><ssc:Real/></ssd:Connector>
          <ssd:Connector name="q[2]" kind="input"><ssc:Real/></ssd:Connector>
          <ssd:Connector name="tau[1]" kind="output"><ssc:Real/></ssd:Connector>
          <ssd:Connector name="tau[2]" kind="output"><ssc:Real/></ssd:Connector>
        </ssd:Connectors>
      </ssd:Component>
      <ssd:Component name="arm" type="application/x-fmu-sharedlibrary" source="resources/OfpidArm2.fmu">
        <ssd:Connectors>
          <ssd:Connector name="tau[1]" kind="input"><ssc:Real/></ssd:Connector>
          <ssd:Connector name="tau[2]" kind="input"><ssc:Real/></ssd:Connector>
          <ssd:Connector name="q_meas[1]" kind="output"><ssc:Real/></ssd:Connector>
          <ssd:Connector name="q_meas[2]" kind="output"><ssc:Real/></ssd:Connector>
          <ssd:Connector name="q[1]" kind="output"><ssc:Real/></ssd:Connector>
          <ssd:Connector name="q[2]" kind="output"><ssc:Real/></ssd:Connector>
        </ssd:Connectors>
      </ssd:Component>
    </ssd:Elements>
    <ssd:Connections>
      <ssd:Connection startElement="arm" startConnector="q_meas[1]" endElement="controller" endConnector="q[1]"/>
      <ssd:Connection startElement="arm" startConnector="q_meas[2]" endElement="controller" endConnector="q[2]"/>
      <ssd:Connection startElement="controller" startConnector="tau[1]" endElement="arm" endConnector="tau[1]"/>
      <ssd:Connection startElement="controller" startConnector="tau[2]" endElement="arm" endConnector="tau[2]"/>
    </ssd:Connections>
  </ssd:System>
</ssd:SystemStructureDescription>
"""


def jacobi_cosim(controller_fmu, arm_fmu, samples, exchange_at_start):
    """The fixed-step Jacobi scheme of a master that exchanges values only after all slaves
    stepped: over [kT, (k+1)T) the controller runs sample k with q_meas(kT), and the arm gets
    the torque read after the previous step, which used the measurement one step older. So
    the arm sees a one-step delay. FMPy's SSP runner starts with all connections at 0
    (`exchange_at_start=False`); libcosim exchanges the initial outputs first (`True`)."""
    ctrl = Slave(controller_fmu, "controller")
    arm = Slave(arm_fmu, "arm")
    cq, atau = [0.0, 0.0], [0.0, 0.0]
    if exchange_at_start:
        cq = arm.get(*QM)
        ctrl.set(Q, cq)
        atau = ctrl.get(*TAU)
    q_after = []
    try:
        for k in range(samples):
            t = k * T
            ctrl.set(Q, cq)
            ctrl.fmu.doStep(t, T)
            ctau = ctrl.get(*TAU)
            arm.set(TAU, atau)
            arm.fmu.doStep(t, T)
            cq, atau = arm.get(*QM), ctau
            q_after.append(arm.get(*Q))
    finally:
        ctrl.close()
        arm.close()
    return np.array(q_after)


def assert_close_to_zero_delay_loop(q, reference):
    """A one-step delay changes the transient (about 0.07 rad on the light, stiff joint 2),
    but the loop stays close to the zero-delay in-process one (q at t = (k+1) T) and still
    reaches the setpoint."""
    ref = np.column_stack([reference[0.0]["q1"], reference[0.0]["q2"]])[1:]
    m = min(len(q), len(ref))
    dev = np.max(np.abs(q[:m] - ref[:m]))
    assert 1e-6 < dev < 0.1, f"deviation from the zero-delay loop {dev} rad"
    assert abs(q[-1, 0] - math.pi / 4) < 1e-2
    assert abs(q[-1, 1] - math.pi / 2) < 1e-2


def test_ssp_runner_cosimulates_with_one_step_delay(controller_fmu, arm_fmu, reference, tmp_path):
    ssp = tmp_path / "loop.ssp"
    with zipfile.ZipFile(ssp, "w") as z:
        z.writestr("SystemStructure.ssd", SSD)
        z.write(controller_fmu, "resources/OfpidController.fmu")
        z.write(arm_fmu, "resources/OfpidArm2.fmu")
    stop = 2.0
    res = simulate_ssp(str(ssp), stop_time=stop, step_size=T)
    # Rows are labelled with the step's start time and hold the values after the step.
    q_ssp = np.column_stack([res["arm.q[1]"], res["arm.q[2]"]])
    n = len(q_ssp)
    assert n in (2000, 2001)  # `while time < stop` with accumulated float time
    expected = jacobi_cosim(controller_fmu, arm_fmu, n, exchange_at_start=False)
    assert np.max(np.abs(q_ssp - expected)) <= 1e-12
    assert_close_to_zero_delay_loop(q_ssp, reference)


def test_libcosim_cosimulates_with_one_step_delay(controller_fmu, arm_fmu, reference):
    """OSP libcosim (libcosimpy), fixed-step algorithm, step T, the same connections."""
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimObserver import CosimObserver
    from libcosimpy.CosimSlave import CosimLocalSlave

    log_output_level(CosimLogLevel.WARNING)
    ex = CosimExecution.from_step_size(step_size=int(round(T * 1e9)))  # ns
    c = ex.add_local_slave(CosimLocalSlave(fmu_path=controller_fmu, instance_name="controller"))
    a = ex.add_local_slave(CosimLocalSlave(fmu_path=arm_fmu, instance_name="arm"))
    cv = {v.name.decode(): v.reference for v in ex.slave_variables(c)}
    av = {v.name.decode(): v.reference for v in ex.slave_variables(a)}
    for j in (1, 2):
        assert ex.connect_real_variables(a, av[f"q_meas[{j}]"], c, cv[f"q[{j}]"]) == 0  # C success
        assert ex.connect_real_variables(c, cv[f"tau[{j}]"], a, av[f"tau[{j}]"]) == 0
    obs = CosimObserver.create_last_value()
    assert ex.add_observer(obs)
    q = []
    for _ in range(2000):
        assert ex.step(1)
        q.append(obs.last_real_values(a, [av["q[1]"], av["q[2]"]]))
    q = np.array(q)
    expected = jacobi_cosim(controller_fmu, arm_fmu, len(q), exchange_at_start=True)
    assert np.max(np.abs(q - expected)) <= 1e-12
    assert_close_to_zero_delay_loop(q, reference)


def test_variable_communication_steps_keep_the_sample_clock(controller_fmu):
    """h need not be a multiple of T: the torque after an irregular sequence of steps equals
    the torque after the same time in steps of T."""
    a = Slave(controller_fmu, "regular")
    b = Slave(controller_fmu, "irregular")
    try:
        q = [0.1, -0.2]
        a.set(Q, q)
        b.set(Q, q)
        for k in range(100):
            a.fmu.doStep(k * T, T)
        t = 0.0
        for h in [0.25 * T, 0.75 * T, 2.5 * T, 0.5 * T, 96 * T]:
            b.fmu.doStep(t, h)
            t += h
        assert t == pytest.approx(100 * T, abs=1e-15)
        assert b.get(*TAU) == a.get(*TAU)
    finally:
        a.close()
        b.close()


RESUME = r"""
import json, sys
sys.path.insert(0, {here!r})
import numpy as np
from test_fmpy import Slave, Q, QM, TAU, T
ctrl_fmu, arm_fmu, ctrl_file, arm_file = sys.argv[1:5]
ctrl, arm = Slave(ctrl_fmu, "controller-b"), Slave(arm_fmu, "arm-b")
for s, f in ((ctrl, ctrl_file), (arm, arm_file)):
    state = s.fmu.deSerializeFMUstate(open(f, "rb").read())
    s.fmu.setFMUstate(state)
    s.fmu.freeFMUstate(state)
rows = []
for k in range(400, 900):
    qm = arm.get(*QM)
    ctrl.set(Q, qm)
    tau = ctrl.get(*TAU)
    arm.set(TAU, tau)
    ctrl.fmu.doStep(k * T, T)
    arm.fmu.doStep(k * T, T)
    rows.append(list(arm.get(*Q)) + list(tau))
print(json.dumps(rows))
"""


def test_fmu_state_saved_in_one_process_restores_in_another(controller_fmu, arm_fmu, tmp_path):
    ctrl = Slave(controller_fmu, "controller-a")
    arm = Slave(arm_fmu, "arm-a", {"noise": 0.01, "seed": 7})
    rows = []
    try:
        for k in range(900):
            if k == 400:
                for s, name in ((ctrl, "ctrl.state"), (arm, "arm.state")):
                    state = s.fmu.getFMUstate()
                    (tmp_path / name).write_bytes(s.fmu.serializeFMUstate(state))
                    s.fmu.freeFMUstate(state)
            qm = arm.get(*QM)
            ctrl.set(Q, qm)
            tau = ctrl.get(*TAU)
            arm.set(TAU, tau)
            ctrl.fmu.doStep(k * T, T)
            arm.fmu.doStep(k * T, T)
            if k >= 400:
                rows.append(list(arm.get(*Q)) + list(tau))
    finally:
        ctrl.close()
        arm.close()
    here = str(Path(__file__).resolve().parent)
    script = tmp_path / "resume.py"
    script.write_text(RESUME.format(here=here))
    run = subprocess.run([sys.executable, str(script), controller_fmu, arm_fmu,
                          str(tmp_path / "ctrl.state"), str(tmp_path / "arm.state")],
                         capture_output=True, text=True, cwd=here)
    assert run.returncode == 0, run.stderr
    resumed = json.loads(run.stdout.strip().splitlines()[-1])
    assert resumed == rows, "the other process continues bit for bit"
