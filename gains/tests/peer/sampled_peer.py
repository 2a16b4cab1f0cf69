"""`ofpid gains sampled --json` against an outside computation of the same loop.

ofpid linearises the robot with its own dynamics (gravity gradient by finite differences),
discretises the plant with its own matrix exponential and finds eigenvalues with nalgebra.
Here the robot is linearised by Pinocchio (crba for M(q), computeGeneralizedGravityDerivatives
for dG/dq, the URDF's damping), the plant is discretised by SciPy (signal.cont2discrete,
zero-order hold), the regulator is written from the law as the README states it, the closed
loop is assembled in another state order, and NumPy gives the eigenvalues. The largest stable
sample period is found here by a finer scan and bisection of its own.

For every configuration ofpid analysed (q_d and the move's points) the spectral radius must
agree to 1e-7, the continuous-time abscissa to 1e-6 (relative), and the largest stable T to
1e-5 (relative).

Usage: python sampled_peer.py OFPID_BINARY
"""

import json
import os
import subprocess
import sys

import numpy as np
import pinocchio as pin
from scipy.signal import cont2discrete

ROOT = os.path.abspath(os.path.join(os.path.dirname(__file__), "..", "..", ".."))
ARM = os.path.join(ROOT, "plant-model", "data", "arm2.urdf")
UR5 = os.path.join(ROOT, "examples", "ur5.urdf")

# (name, arguments of `ofpid gains sampled`, URDF of the same robot for Pinocchio)
CASES = [
    ("the paper's arm, its gains, T = 1 ms", ["--preset", "paper"], ARM),
    (
        "the paper's arm, joint 2 stiff, T = 2 ms, forward Euler",
        [
            "--preset",
            "paper",
            "--set",
            "controller.kp=[5.0, 2000.0]",
            "--set",
            "controller.sample_period=0.002",
        ],
        ARM,
    ),
    (
        "the paper's arm, zero-order-hold filter, 1 sample of delay",
        [
            "--preset",
            "paper",
            "--set",
            "controller.discretisation=zero-order-hold",
            "--set",
            "actuator.delay_samples=1",
        ],
        ARM,
    ),
    # the UR5 example: six CiA 402 drives, so one sample of bus delay, T = 2 ms
    ("the UR5 example on its bus", ["--config", os.path.join(ROOT, "examples", "ur5.toml")], UR5),
]


def ofpid(binary, args):
    """The analysis as JSON; exit 0 (stable) or 1 (unstable) are both answers."""
    r = subprocess.run(
        [binary, "gains", "sampled", "--json", *args], capture_output=True, text=True, cwd=ROOT
    )
    if r.returncode not in (0, 1):
        raise SystemExit(f"ofpid gains sampled {args} failed ({r.returncode}): {r.stderr}")
    return json.loads(r.stdout)


def vec(v):
    """nalgebra serialises a vector as a flat list; a matrix column by column."""
    return np.array(v, dtype=float)


class Robot:
    """Pinocchio's model of a URDF chain of revolute joints."""

    def __init__(self, urdf):
        self.model = pin.buildModelFromUrdf(urdf)
        self.data = self.model.createData()
        assert self.model.nq == self.model.nv, "revolute joints only"

    def linearise(self, q):
        q = np.asarray(q, dtype=float)
        m = pin.crba(self.model, self.data, q)
        m = np.triu(m) + np.triu(m, 1).T
        kg = pin.computeGeneralizedGravityDerivatives(self.model, self.data, q)
        g = pin.computeGeneralizedGravity(self.model, self.data, q)
        return m, np.array(kg), np.array(self.model.damping), np.array(g)


def regulator_matrices(reg, t):
    """The sampled regulator of the README, per joint, as diagonal matrices at period t."""
    n = len(reg["kp"])
    kp, ki, kd = (np.diag(vec(reg[k])) for k in ("kp", "ki", "kd"))
    a, b = vec(reg["a"]), vec(reg["b"])
    if reg["discretisation"] == "forward-euler":
        phi = 1.0 - a * t
    else:
        phi = np.exp(-a * t)
    # s is linear near 0 with slope delta^(alpha - 1)
    slope = reg["delta"] ** (reg["alpha"] - 1.0)
    return n, kp, ki, kd, np.diag(phi), np.diag((1.0 - phi) * b), np.diag(b), slope


def discrete_loop(lin, reg, t, delay):
    """The closed loop sampled at t, state [u(k-delay) ... u(k-1), I, qc, e, e'] (deviations)."""
    m, kg, d, _ = lin
    n, kp, ki, kd, phi, gamma, b, slope = regulator_matrices(reg, t)
    minv = np.linalg.inv(m)
    ac = np.block([[np.zeros((n, n)), np.eye(n)], [-minv @ kg, -minv @ np.diag(d)]])
    bc = np.vstack([np.zeros((n, n)), minv])
    ad, bd, *_ = cont2discrete((ac, bc, np.eye(2 * n), np.zeros((2 * n, n))), t, method="zoh")
    size = (delay + 4) * n
    # torque of this sample from [I, qc, e, e']: u = -(Kp + Ki) e - Ki I - Kd (qc + B e)
    f_core = np.hstack([-ki, -kd, -(kp + ki) - kd @ b, np.zeros((n, n))])
    f = np.hstack([np.zeros((n, delay * n)), f_core])
    o = delay * n  # offset of I
    z = np.zeros((size, size))
    # I+ = I + T lambda s'(0) e
    z[o : o + n, o : o + n] = np.eye(n)
    z[o : o + n, o + 2 * n : o + 3 * n] = t * reg["lambda"] * slope * np.eye(n)
    # qc+ = phi qc - gamma e
    z[o + n : o + 2 * n, o + n : o + 2 * n] = phi
    z[o + n : o + 2 * n, o + 2 * n : o + 3 * n] = -gamma
    # plant
    z[o + 2 * n :, o + 2 * n :] = ad
    if delay == 0:
        z[o + 2 * n :, :] += bd @ f
    else:
        z[o + 2 * n :, 0:n] += bd  # the oldest torque, u(k - delay)
        # the buffer: u(k-delay+1) moves down, the newest is this sample's
        for i in range(delay - 1):
            z[i * n : (i + 1) * n, (i + 1) * n : (i + 2) * n] = np.eye(n)
        z[(delay - 1) * n : delay * n, :] = f
    return z


def radius(lin, reg, t, delay):
    return max(abs(np.linalg.eigvals(discrete_loop(lin, reg, t, delay))))


def continuous_abscissa(lin, reg):
    m, kg, d, _ = lin
    n, kp, ki, kd, _, _, b, slope = regulator_matrices(reg, 1.0)
    a = np.diag(vec(reg["a"]))
    minv = np.linalg.inv(m)
    # state [e, e', qc, I]: qc' = -A qc - A B e, I' = lambda s'(0) e
    u_e = -(kp + ki) - kd @ b
    top = np.hstack([np.zeros((n, n)), np.eye(n), np.zeros((n, 2 * n))])
    acc = np.hstack([minv @ (u_e - kg), -minv @ np.diag(d), minv @ (-kd), minv @ (-ki)])
    qc = np.hstack([-a @ b, np.zeros((n, n)), -a, np.zeros((n, n))])
    integ = np.hstack([reg["lambda"] * slope * np.eye(n), np.zeros((n, 3 * n))])
    return max(np.linalg.eigvals(np.vstack([top, acc, qc, integ])).real)


def largest_period(lin, reg, t0, delay):
    """The end of the stable interval from t0/1000 up (None: unstable there), scanned at 2 %."""
    lo = t0 / 1000.0
    if radius(lin, reg, lo, delay) >= 1.0:
        return None
    while lo < 1000.0 * t0:
        hi = lo * 1.02
        if radius(lin, reg, hi, delay) >= 1.0:
            for _ in range(60):
                mid = np.sqrt(lo * hi)
                if radius(lin, reg, mid, delay) < 1.0:
                    lo = mid
                else:
                    hi = mid
            return lo
        lo = hi
    return float("inf")


def main():
    binary = sys.argv[1]
    failures = []
    for name, args, urdf in CASES:
        out = ofpid(binary, args)
        reg, t, delay = out["regulator"], out["sample_period"], out["delay_samples"]
        robot = Robot(urdf)
        print(f"{name}: T = {t} s, delay {delay}, {len(out['points'])} configurations")
        for p in out["points"]:
            q = vec(p["linearisation"]["q"])
            lin = robot.linearise(q)
            r = radius(lin, reg, t, delay)
            c = continuous_abscissa(lin, reg)
            tmax = largest_period(lin, reg, t, delay)
            ours = p["largest_period"]
            where = p["at"]["kind"] + (
                f" {p['at']['fraction']:.2f}" if p["at"]["kind"] == "Move" else ""
            )
            print(
                f"  {where:<10} radius ofpid {p['radius']:.12f} peer {r:.12f}; "
                f"continuous {p['continuous_abscissa']:.6f} / {c:.6f}; "
                f"largest T {ours} / {tmax}"
            )
            if abs(p["radius"] - r) > 1e-7:
                failures.append(f"{name} {where}: radius {p['radius']} vs {r}")
            if abs(p["continuous_abscissa"] - c) > 1e-6 * max(1.0, abs(c)):
                failures.append(f"{name} {where}: abscissa {p['continuous_abscissa']} vs {c}")
            if ours["kind"] == "Bounded":
                if tmax is None or abs(ours["period"] - tmax) > 1e-5 * tmax:
                    failures.append(f"{name} {where}: largest T {ours['period']} vs {tmax}")
            elif ours["kind"] == "None":
                if tmax is not None:
                    failures.append(f"{name} {where}: ofpid finds no stable T, the peer {tmax}")
            elif tmax is not None and tmax < ours["period"] * (1 - 1e-5):
                failures.append(f"{name} {where}: stable to {ours['period']}, the peer {tmax}")
            # the model's inputs themselves: M and dG/dq as Pinocchio has them
            m_ours = vec(p["linearisation"]["mass"]).reshape(-1, len(q)).T
            kg_ours = vec(p["linearisation"]["gravity_gradient"]).reshape(-1, len(q)).T
            if not np.allclose(m_ours, lin[0], rtol=1e-9, atol=1e-12):
                failures.append(f"{name} {where}: M(q) differs from Pinocchio's")
            if not np.allclose(kg_ours, lin[1], rtol=1e-6, atol=1e-6):
                failures.append(
                    f"{name} {where}: dG/dq differs from Pinocchio's by "
                    f"{np.max(np.abs(kg_ours - lin[1]))}"
                )
    if failures:
        print("DISAGREEMENTS:\n  " + "\n  ".join(failures))
        sys.exit(1)
    print("the sampled-data figures agree with Pinocchio + SciPy + NumPy")


if __name__ == "__main__":
    main()
