"""First-principles QArm dynamics (sympy): derivation, code generation, and the thesis's printed variants.

Run ``python -m adaptarm.models.qarm_derivation`` to regenerate :mod:`adaptarm.models._qarm_generated`
(the numba-compatible kernels used by :mod:`adaptarm.models.qarm`); the tests lambdify the
expressions below and compare them with the generated kernels.

Derivation (in the DH angles theta of ``../shared/reference/qarm.md``): frames
``T_i = Rz(theta_i) Tz(d_i) Tx(a_i) Rx(alpha_i)``, centres of mass and inertias in the local frames,
a point load ``m_L`` at the origin of frame 4, gravity along ``-z0``::

    M(theta) = sum_i m_i Jv_i^T Jv_i + Jw_i^T R_i I_ci R_i^T Jw_i   (+ m_L Jv_4^T Jv_4)
    G(theta) = dP/dtheta,  P = sum_i m_i g z_ci (+ m_L g z_4)
    C from the Christoffel symbols of M.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import sympy as sp

from .qarm_parameters import PARAM_NAMES_4, PHI_NAMES_2, PHI_NAMES_4
from .symbolic import christoffel_coriolis, forward_dynamics_into_source, generated_header


@dataclass(frozen=True)
class QArmSymbolic:
    theta: tuple[sp.Symbol, ...]
    dtheta: tuple[sp.Symbol, ...]
    ddtheta: tuple[sp.Symbol, ...]
    params: dict[str, sp.Symbol]
    inertia: sp.Matrix
    coriolis: sp.Matrix
    gravity: sp.Matrix
    regressor: sp.Matrix
    phi_names: tuple[str, ...]


def _dh(theta: sp.Expr, d: sp.Expr, a: sp.Expr, alpha: sp.Expr) -> sp.Matrix:
    ct, st, ca, sa = sp.cos(theta), sp.sin(theta), sp.cos(alpha), sp.sin(alpha)
    return sp.Matrix([[ct, -st * ca, st * sa, a * ct], [st, ct * ca, -ct * sa, a * st], [0, sa, ca, d], [0, 0, 0, 1]])


def _params() -> dict[str, sp.Symbol]:
    return {name: sp.Symbol(name, real=True) for name in PARAM_NAMES_4}


def _energy_terms(th: tuple[sp.Symbol, ...], p: dict[str, sp.Symbol]) -> tuple[sp.Matrix, sp.Expr]:
    frames = [
        _dh(th[0], p["lambda1"], 0, -sp.pi / 2), _dh(th[1], 0, p["lambda2"], 0),
        _dh(th[2], 0, 0, -sp.pi / 2), _dh(th[3], p["lambda3"], 0, 0),
    ]
    poses = [sp.eye(4)]
    for f in frames:
        poses.append((poses[-1] * f).applyfunc(sp.expand))
    coms = [sp.Matrix([0, p["lc1"], 0]), sp.Matrix([-p["lc2"], 0, 0]), sp.Matrix([0, 0, p["lc3"]]), sp.Matrix([0, 0, -p["lc4"]])]
    # Ic1 = diag(I1L, I1A, I1L): link 1 only turns about z0 = -y1, so I1L never enters; it is left out.
    inertias = [
        sp.diag(0, p["I1A"], 0), sp.diag(p["I2A"], p["I2L"], p["I2L"]),
        sp.diag(p["I3L"], p["I3L"], p["I3A"]), sp.diag(p["I4L"], p["I4L"], p["I4A"]),
    ]
    q = sp.Matrix(th)
    m = sp.zeros(4, 4)
    potential = sp.Integer(0)
    masses = [p["m1"], p["m2"], p["m3"], p["m4"]]
    for i in range(4):
        pose = poses[i + 1]
        rot = pose[:3, :3]
        pos = (pose * sp.Matrix([*coms[i], 1]))[:3, :]
        jv = pos.jacobian(q)
        jw = sp.zeros(3, 4)
        for j in range(i + 1):
            jw[:, j] = poses[j][:3, 2]
        m += masses[i] * jv.T * jv + jw.T * rot * inertias[i] * rot.T * jw
        potential += masses[i] * p["g"] * pos[2]
    load = poses[4][:3, 3]
    jv = load.jacobian(q)
    m += p["m_L"] * jv.T * jv
    potential += p["m_L"] * p["g"] * load[2]
    return m.applyfunc(lambda e: sp.expand(sp.expand_trig(e))), potential


@lru_cache(maxsize=2)
def qarm_symbolic(joints: int = 4) -> QArmSymbolic:
    """M, C, G and regressor of the 4-joint QArm (``joints=4``) or of the shoulder/elbow model
    (``joints=2``: base and wrist held still, the 2x2 block of joints 2 and 3), in DH angles."""
    p = _params()
    th4 = sp.symbols("th1:5", real=True)
    m4, potential = _energy_terms(th4, p)
    g4 = sp.Matrix([sp.diff(potential, v) for v in th4]).applyfunc(sp.expand)
    if joints == 4:
        th, m, g, phi_names = th4, m4, g4, PHI_NAMES_4
    elif joints == 2:
        # M's 2x2 block of joints 2, 3 depends on theta2, theta3 only (rotational symmetry about z0, z4)
        th = th4[1:3]
        m = m4[1:3, 1:3].subs({th4[0]: 0, th4[3]: 0}).applyfunc(sp.trigsimp)
        g = g4[1:3, :]
        phi_names = PHI_NAMES_2
    else:
        raise ValueError("joints must be 2 or 4")
    n = len(th)
    dth = sp.symbols(f"dth1:{n + 1}", real=True)
    ddth = sp.symbols(f"ddth1:{n + 1}", real=True)
    c = christoffel_coriolis(m, th, dth) if n == 2 else _fast_coriolis(m, th, dth)
    tau = m * sp.Matrix(ddth) + c * sp.Matrix(dth) + g
    phi = [p[k] for k in phi_names]
    y = tau.applyfunc(sp.expand).jacobian(sp.Matrix(phi))
    return QArmSymbolic(th, dth, ddth, p, m, c, g, y, phi_names)


def _fast_coriolis(m: sp.Matrix, th: tuple[sp.Symbol, ...], dth: tuple[sp.Symbol, ...]) -> sp.Matrix:
    """Christoffel Coriolis matrix without per-entry simplification (the 4x4 case)."""
    n = len(th)
    dm = [m.diff(v) for v in th]
    c = sp.zeros(n, n)
    for i in range(n):
        for j in range(n):
            c[i, j] = sp.Rational(1, 2) * sum((dm[k][i, j] + dm[j][i, k] - dm[i][j, k]) * dth[k] for k in range(n))
    return c


# ---------------------------------------------------------------------------------------------
# The thesis's printed equations, transcribed as printed, to locate its discrepancies.
# ---------------------------------------------------------------------------------------------


def printed_torques() -> tuple[sp.Expr, sp.Expr, QArmSymbolic]:
    """tau2 (2.5) and tau3 (2.7) as printed (base and wrist still), in the symbols of ``qarm_symbolic(2)``.

    (2.5) prints ``m4 lambda2 + lambda3 - lambda_c4^2`` in the theta2'' coefficient, a typesetting slip for
    the ``m4 (lambda2 + lambda3 - lambda_c4)^2`` of (2.4b)-(2.4c); the latter is used here.
    """
    s = qarm_symbolic(2)
    p = s.params
    m2, m3, m4, ml = p["m2"], p["m3"], p["m4"], p["m_L"]
    l2, l3, lc2, lc3, lc4 = p["lambda2"], p["lambda3"], p["lc2"], p["lc3"], p["lc4"]
    i2l, i3l, i4l, g = p["I2L"], p["I3L"], p["I4L"], p["g"]
    t2, t3 = s.theta
    d2, d3 = s.dtheta
    dd2, dd3 = s.ddtheta
    c2, s3, c3 = sp.cos(t2), sp.sin(t3), sp.cos(t3)
    s23 = sp.sin(t2 + t3)
    m22 = (m2 * (l2 - lc2) ** 2 + i2l + m3 * l2**2 + m3 * lc3**2 - 2 * m3 * l2 * lc3 * s3 + i3l
           + m4 * (l2 + l3 - lc4) ** 2 + i4l + ml * l2**2 + ml * l3**2 - 2 * ml * l2 * l3 * s3)
    m23 = (m3 * lc3**2 - m3 * lc3 * l2 * s3 + i3l + m4 * (l3 - lc4 - l2 * s3) * (l3 - lc4) + i4l
           - ml * (l3**2 - l2 * l3 * s3))
    m33 = m3 * lc3**2 + i3l + m4 * (lc4 - l3) ** 2 + i4l + ml * l3**2
    tau2 = (m22 * dd2 + m23 * dd3
            - (m3 * lc3 * l2 * c3 + m4 * l2 * c3 * (l3 - lc4) - ml * (l2 * l3 * c3)) * d3**2
            - (2 * m3 * l2 * lc3 * c3 + 2 * ml * l2 * l3 * c3) * d2 * d3
            - g * (m2 * (l2 - lc2) * c2 + m3 * (l2 * c2 - lc3 * s23) + m4 * (l2 * c2 - (l3 - lc4) * s23)
                   + ml * (l2 * c2 - l3 * s23)))
    tau3 = (m23 * dd2 + m33 * dd3 + (m3 * l2 * lc3 * c3 + ml * l2 * l3 * c3) * d2**2
            + g * (m3 * lc3 * s23 + m4 * (l3 - lc4) * s23 + ml * l3 * s23))
    return tau2, tau3, s


def printed_regressor(theta1: sp.Expr = sp.Integer(0)) -> tuple[sp.Matrix, QArmSymbolic]:  # noqa: B008 - immutable
    """The regressor (3.7)-(3.11) as printed (2 x 6, columns m2, I2L, m3, I3L, m4, I4L).

    ``theta1`` is the base angle that the printed ``cos(theta1)`` and ``sin(theta1 + theta3)`` refer to.
    """
    s = qarm_symbolic(2)
    p = s.params
    l2, l3, lc2, lc3, lc4, g = p["lambda2"], p["lambda3"], p["lc2"], p["lc3"], p["lc4"], p["g"]
    t2, t3 = s.theta
    d2, d3 = s.dtheta
    dd2, dd3 = s.ddtheta
    s3, c3 = sp.sin(t3), sp.cos(t3)
    a = (dd2 * (l2**2 + lc3**2 - 2 * l2 * lc3 * s3) + dd3 * (lc3**2 - lc3 * l2 * s3) - 2 * d2 * d3 * l2 * lc3 * c3
         - d3**2 * lc3 * l2 * c3 - g * (l2 * sp.cos(theta1) - lc3 * sp.sin(theta1 + t3)))
    b = dd2 * lc3**2 - dd2 * l2 * lc3 * s3 + dd3 * lc3**2 + d2**2 * lc3 * l2 * c3 + g * lc3 * sp.sin(theta1 + t3)
    c = (dd2 * (l2 + l3 - lc4) ** 2 + dd3 * (l3 - lc4 - l2 * s3) * (l3 - lc4) - d3**2 * l2 * c3 * (l3 - lc4)
         - g * (l2 * sp.cos(theta1) - (l3 - lc4) * sp.sin(theta1 + t3)))
    d = dd2 * (-l2 * s3 + l3 - lc4) * (l3 - lc4) + dd3 * (-l3 + lc4) ** 2 + g * (l3 - lc4) * sp.sin(theta1 + t3)
    y_t = sp.Matrix([
        [dd2 * (l2 - lc2) ** 2 - g * (l2 - lc2) * sp.cos(t2), 0],
        [dd2, 0],
        [a, b],
        [dd2 + dd3, dd2 + dd3],
        [c, d],
        [dd2 + dd3, dd2 + dd3],
    ])
    return y_t.T, s


# ---------------------------------------------------------------------------------------------
# Code generation
# ---------------------------------------------------------------------------------------------

GENERATED = Path(__file__).with_name("_qarm_generated.py")


def _kernel_source(name: str, args: str, exprs: sp.Matrix, subs: dict[sp.Symbol, str], *, into: bool = False) -> str:
    """Scalar source of ``name(args)`` computing ``exprs``: returned in a new array, or, with ``into``,
    written into the argument ``out`` (nothing allocated)."""
    from sympy.printing.numpy import NumPyPrinter

    printer = NumPyPrinter()
    replacements, reduced = sp.cse(list(exprs), symbols=sp.numbered_symbols("x"), optimizations="basic")
    lines = [f"def {name}({args}):"]
    for sym, text in subs.items():
        lines.append(f"    {sym} = {text}")
    for sym, expr in replacements:
        lines.append(f"    {sym} = {printer.doprint(expr)}")
    rows, cols = exprs.shape
    if not into:
        lines.append(f"    out = np.empty(({rows}, {cols}))" if cols > 1 else f"    out = np.empty({rows})")
    for k, expr in enumerate(reduced):
        i, j = divmod(k, cols)
        target = f"out[{i}, {j}]" if cols > 1 else f"out[{i}]"
        lines.append(f"    {target} = {printer.doprint(expr)}")
    if not into:
        lines.append("    return out")
    return "\n".join(lines).replace("numpy.", "np.")


def generate() -> str:
    """Source of ``_qarm_generated.py``."""
    parts = generated_header("adaptarm.models.qarm_derivation", [
        "Kernels in DH angles ``th``; ``p`` is the physical parameter vector in the order of",
        "``PARAM_NAMES_4``.  ``qarm*_forward_dynamics_into`` take the hardware's angles ``q`` and the",
        "model's whole ``theta`` (friction and rotor inertias included).  The tests compare these with",
        "the sympy expressions they come from and with the array kernels."])
    parts += ["from .friction import stribeck_joint", ""]
    for joints in (2, 4):
        s = qarm_symbolic(joints)
        params = {sym: f"p[{i}]" for i, sym in enumerate(s.params.values())}
        angle = {v: f"th[{i}]" for i, v in enumerate(s.theta)}
        rate = {v: f"dth[{i}]" for i, v in enumerate(s.dtheta)}
        acc = {v: f"ddth[{i}]" for i, v in enumerate(s.ddtheta)}
        tag = f"qarm{joints}"
        for name, args, expr, maps in (
            (f"{tag}_inertia", "p, th", s.inertia, (params, angle)),
            (f"{tag}_coriolis", "p, th, dth", s.coriolis, (params, angle, rate)),
            (f"{tag}_gravity", "p, th", s.gravity, (params, angle)),
            (f"{tag}_regressor", "p, th, dth, ddth", s.regressor, (params, angle, rate, acc)),
        ):
            parts += ["", "@kernel", _kernel_source(name, args, expr, _used_symbols(expr, maps)), ""]
        parts += ["", "@kernel", _forward_dynamics_source(joints), ""]
        parts += ["", "@kernel", _hardware_into_source(joints, "inertia", "theta, q, out"), ""]
        parts += ["", "@kernel", _hardware_into_source(joints, "regressor", "theta, q, dq, ddq, out"), ""]
    return "\n".join(parts).rstrip() + "\n"


def _hardware_angles(joints: int, s: QArmSymbolic, beta: str) -> dict[sp.Symbol, str]:
    """Each DH angle as source text in the hardware's angles ``q`` (``beta``: the offset's source)."""
    joint_ids = (2, 3) if joints == 2 else (1, 2, 3, 4)
    offsets = {2: f" + {beta} - 0.5 * np.pi", 3: f" - {beta}"}  # DH angle = hardware angle + offset
    return {angle: f"q[{k}]" + offsets.get(j, "") for k, (j, angle) in enumerate(zip(joint_ids, s.theta, strict=True))}


def _hardware_into_source(joints: int, label: str, args: str) -> str:
    """``qarm<joints>_<label>_into(args)``: the rigid body's ``inertia`` or ``regressor`` of the DH-angle
    kernels above in the hardware's angles ``q`` (the model's whole ``theta``), written into ``out``: the
    same expression, with the DH offsets of :func:`adaptarm.models.qarm._dh2` / ``_dh4`` substituted."""
    from .qarm import THETA_NAMES_2, THETA_NAMES_4

    s = qarm_symbolic(joints)
    index = {name: i for i, name in enumerate(THETA_NAMES_2 if joints == 2 else THETA_NAMES_4)}
    params = {sym: f"theta[{i}]" for i, sym in enumerate(s.params.values())}
    angle = _hardware_angles(joints, s, f"theta[{index['beta']}]")
    rate = {v: f"dq[{i}]" for i, v in enumerate(s.dtheta)}
    acc = {v: f"ddq[{i}]" for i, v in enumerate(s.ddtheta)}
    expr = getattr(s, label)
    return _kernel_source(f"qarm{joints}_{label}_into", args, expr, _used_symbols(expr, (params, angle, rate, acc)),
                          into=True)


def _forward_dynamics_source(joints: int) -> str:
    """``qarm<joints>_forward_dynamics_into(theta, q, dq, tau, out)``: the plant's accelerations
    ``(M + diag(jr))^-1 (tau - F(dq) - C dq - G)`` as scalar code, in the hardware's joint angles ``q``
    (the DH offsets and the reflected rotor inertias added here, as the array kernels of
    :mod:`adaptarm.models.qarm` add them; the friction by :func:`adaptarm.models.friction.stribeck_joint`,
    joint by joint)."""
    from .qarm import THETA_NAMES_2, THETA_NAMES_4  # the full parameter layout (the kernels' module)

    s = qarm_symbolic(joints)
    names = THETA_NAMES_2 if joints == 2 else THETA_NAMES_4
    index = {name: i for i, name in enumerate(names)}
    joint_ids = (2, 3) if joints == 2 else (1, 2, 3, 4)
    jr = sp.symbols(" ".join(f"jr{j}" for j in joint_ids), real=True)
    tau = sp.symbols(" ".join(f"tau{j}" for j in joint_ids), real=True)
    inertia = s.inertia + sp.diag(*jr)
    bias = s.coriolis * sp.Matrix(s.dtheta) + s.gravity
    subs: dict[sp.Symbol, str] = {sym: f"theta[{i}]" for i, sym in enumerate(s.params.values())}
    subs.update(_hardware_angles(joints, s, f"theta[{index['beta']}]"))
    subs.update({rate: f"dq[{k}]" for k, rate in enumerate(s.dtheta)})
    subs.update({sym: f"theta[{index[f'jr{j}']}]" for sym, j in zip(jr, joint_ids, strict=True)})
    for k, (sym, j) in enumerate(zip(tau, joint_ids, strict=True)):
        friction = ", ".join(f"theta[{index[name]}]" for name in (f"bv{j}", f"bc{j}", "friction_width", f"bs{j}",
                                                                 "breakaway_velocity"))
        subs[sym] = f"tau[{k}] - stribeck_joint({friction}, dq[{k}])"
    return forward_dynamics_into_source(f"qarm{joints}_forward_dynamics_into", "theta, q, dq, tau, out", inertia, bias,
                                        subs, tau)


def _used_symbols(expr: sp.Matrix, maps: tuple[dict[sp.Symbol, str], ...]) -> dict[sp.Symbol, str]:
    """The symbol-to-source assignments an expression needs (unused parameters are not unpacked)."""
    free = set().union(*(e.free_symbols for e in expr))
    return {k: v for mp in maps for k, v in mp.items() if k in free}


if __name__ == "__main__":
    GENERATED.write_text(generate())
    print(f"wrote {GENERATED}")


def discrepancies() -> dict[str, sp.Expr]:
    """Printed minus derived, for tau2 (2.5), tau3 (2.7) and every entry of the regressor (3.7)-(3.11).

    In the symbols of ``qarm_symbolic(2)``: ``th2, th3`` are the DH shoulder/elbow angles and
    ``dth1, dth2`` (``ddth1, ddth2``) their rates (accelerations).  Zero entries are omitted.
    """
    tau2p, tau3p, s = printed_torques()
    tau = s.inertia * sp.Matrix(s.ddtheta) + s.coriolis * sp.Matrix(s.dtheta) + s.gravity
    out: dict[str, sp.Expr] = {}
    for label, printed, derived in (("tau2 (2.5)", tau2p, tau[0]), ("tau3 (2.7)", tau3p, tau[1])):
        diff = sp.simplify(sp.expand(printed - derived))
        if diff != 0:
            out[label] = sp.factor_terms(diff)
    y_printed, _ = printed_regressor()
    for i in range(2):
        for j, name in enumerate(s.phi_names):
            diff = sp.simplify(sp.expand(y_printed[i, j] - s.regressor[i, j]))
            if diff != 0:
                out[f"Y[{i + 1}, {name}] (3.7)-(3.11)"] = sp.factor_terms(diff)
    return out
