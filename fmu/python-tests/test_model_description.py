"""modelDescription.xml as an importer reads it (FMPy's parser): capabilities, units with
SI base-unit exponents, structured array names, and the ModelStructure a master uses to
order its calls (controller torque: direct feedthrough from q and q_d of the same joint;
arm outputs: none)."""

import re

import pytest
from fmpy import read_model_description

TORQUE = {"kg": 1, "m": 2, "s": -2}


def base(md, unit_name):
    unit = next(u for u in md.unitDefinitions if u.name == unit_name)
    b = unit.baseUnit
    assert b.factor == 1.0 and b.offset == 0.0, unit_name
    exps = {k: getattr(b, k) for k in ("kg", "m", "s", "A", "K", "mol", "cd", "rad")}
    return {k: v for k, v in exps.items() if v}


def mul(a, b):
    out = dict(a)
    for k, v in b.items():
        out[k] = out.get(k, 0) + v
    return {k: v for k, v in out.items() if v}


@pytest.mark.parametrize("which", ["controller_fmu", "controller3_fmu", "arm_fmu"])
def test_header_and_capabilities(which, request):
    md = read_model_description(request.getfixturevalue(which))
    assert md.fmiVersion == "2.0"
    assert re.fullmatch(r"\{[0-9a-f]{8}-[0-9a-f]{4}-[0-9a-f]{4}-[0-9a-f]{4}-[0-9a-f]{12}\}", md.guid)
    assert md.version and md.generationTool.startswith("ofpid-fmu ")
    assert md.generationTool.endswith(md.version)
    assert md.description
    assert md.variableNamingConvention == "structured"
    cs = md.coSimulation
    assert md.modelExchange is None
    assert cs.needsExecutionTool is False
    assert cs.canHandleVariableCommunicationStepSize is True
    assert cs.canGetAndSetFMUstate is True
    assert cs.canSerializeFMUstate is True
    assert cs.canBeInstantiatedOnlyOncePerProcess is False
    # every declared unit is used, every used unit is declared
    used = {v.unit for v in md.modelVariables if v.unit}
    assert used == {u.name for u in md.unitDefinitions}
    # structured arrays: name[1..n], consecutive, no gaps
    arrays = {}
    for v in md.modelVariables:
        m = re.fullmatch(r"([A-Za-z_][A-Za-z0-9_]*)(?:\[(\d+)\])?", v.name)
        assert m, v.name
        if m.group(2):
            arrays.setdefault(m.group(1), []).append(int(m.group(2)))
    for name, idx in arrays.items():
        assert idx == list(range(1, len(idx) + 1)), name


def test_units_have_their_si_exponents(controller_fmu, arm_fmu):
    for path in (controller_fmu, arm_fmu):
        md = read_model_description(path)
        assert base(md, "rad") == {"rad": 1}
        assert base(md, "N.m") == TORQUE
        assert base(md, "s") == {"s": 1}
    arm = read_model_description(arm_fmu)
    assert base(arm, "rad/s") == {"rad": 1, "s": -1}
    ctrl = read_model_description(controller_fmu)
    unit = {v.name: v.unit for v in ctrl.modelVariables}
    # each gain times its signal is a torque
    for gain, signal in [("kp[1]", "rad"), ("ki[1]", "rad"), ("torque_limit[1]", None)]:
        got = base(ctrl, unit[gain]) if signal is None else mul(base(ctrl, unit[gain]), base(ctrl, signal))
        assert got == TORQUE, gain
    assert mul(base(ctrl, unit["kd[1]"]), {"rad": 1, "s": -1}) == TORQUE
    aunit = {v.name: v.unit for v in arm.modelVariables}
    for name in ("theta6", "theta7"):
        assert mul(base(arm, aunit[name]), base(arm, "rad/s")) == TORQUE, name
    assert {aunit[f"tau[{i}]"] for i in (1, 2)} == {"N.m"}
    assert {aunit[f"q[{i}]"] for i in (1, 2)} == {aunit[f"q_meas[{i}]"] for i in (1, 2)} == {"rad"}
    assert {aunit[f"qdot[{i}]"] for i in (1, 2)} == {"rad/s"}
    assert unit["sample_period"] == "s" and aunit["substep"] == "s"


def names(vs):
    return sorted(v.name for v in vs)


@pytest.mark.parametrize("which,n", [("controller_fmu", 2), ("controller3_fmu", 3)])
def test_controller_model_structure_declares_direct_feedthrough(which, n, request):
    md = read_model_description(request.getfixturevalue(which))
    joints = range(1, n + 1)
    outs = {u.variable.name: u for u in md.outputs}
    expected = [f"{s}[{i}]" for s in ("tau", "v", "integral") for i in joints]
    assert sorted(outs) == sorted(expected)
    for i in joints:
        assert names(outs[f"tau[{i}]"].dependencies) == [f"q[{i}]", f"setpoint[{i}]"]
        # v = qc + B q depends on q directly; the integral of this sample on no input.
        assert names(outs[f"v[{i}]"].dependencies) == [f"q[{i}]"]
        assert names(outs[f"integral[{i}]"].dependencies) == []
    init = {u.variable.name: u for u in md.initialUnknowns}
    assert sorted(init) == sorted(expected)
    for i in joints:
        assert f"b[{i}]" in names(init[f"v[{i}]"].dependencies)
        deps = names(init[f"tau[{i}]"].dependencies)
        for n in (f"q[{i}]", f"setpoint[{i}]", f"kp[{i}]", f"ki[{i}]", "limit_torque", f"torque_limit[{i}]"):
            assert n in deps, (i, n)
        assert all(d.causality in ("input", "parameter") for d in init[f"tau[{i}]"].dependencies)
    for v in md.modelVariables:
        # legal FMI 2.0 combinations (FMPy fills in the default initial="exact")
        assert (v.causality, v.variability, v.initial or "exact") in {
            ("input", "continuous", "exact"),
            ("output", "discrete", "calculated"),
            ("parameter", "fixed", "exact"),
            ("parameter", "tunable", "exact"),
        }, v.name
        assert (v.start is None) == (v.causality == "output"), v.name
    assert md.derivatives == []


def test_arm_outputs_have_no_direct_feedthrough(arm_fmu):
    md = read_model_description(arm_fmu)
    outs = {u.variable.name: u for u in md.outputs}
    assert sorted(outs) == names(v for v in md.modelVariables if v.causality == "output")
    assert sorted(outs) == ["q[1]", "q[2]", "q_meas[1]", "q_meas[2]", "qdot[1]", "qdot[2]"]
    for u in outs.values():
        assert u.dependencies == [], u.variable.name
    init = {u.variable.name: names(u.dependencies) for u in md.initialUnknowns}
    assert init["q[1]"] == ["initial_q[1]"] and init["qdot[2]"] == ["initial_dq[2]"]
    assert init["q_meas[1]"] == ["initial_q[1]", "noise", "seed"]
    # the seed's legal range is declared, so an importer can check it before instantiating
    seed = next(v for v in md.modelVariables if v.name == "seed")
    assert seed.type == "Integer" and int(seed.min) == 0
    assert int(seed.start) >= int(seed.min)
