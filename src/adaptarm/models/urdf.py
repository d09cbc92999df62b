"""Models from URDF files: ``from_urdf(path, joints=..., fixed=..., gravity=...)``.

Pinocchio parses the file (``pip install adaptarm[urdf]``; fixed URDF joints are merged into their
parent body, as Pinocchio does) and adaptarm takes the tree from it: each revolute joint's parent,
frame and axis, and each body's ten inertial parameters.  The dynamics are then adaptarm's own
kernels (:mod:`adaptarm.models.tree`), which the compiled engine compiles; the tests compare them
with Pinocchio's ``rnea``, ``crba``, ``computeCoriolisMatrix`` and ``computeJointTorqueRegressor``.

Shipped files (:func:`shipped_urdf`): ``two_link`` (the thesis's chapter 4 arm, equal to
:func:`~adaptarm.models.two_link.two_link_imi` to round-off), ``qarm`` (the Quanser QArm, equal to
:func:`~adaptarm.models.qarm.qarm`), ``planar3`` (a three-joint planar arm) and ``arm7`` (a synthetic
seven-joint arm).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import ParameterError
from . import tree as T
from .base import KernelModel, ModelKernels

TREE_KERNELS = ModelKernels(
    inertia=T.tree_inertia, coriolis=T.tree_coriolis, gravity=T.tree_gravity, friction=T.tree_friction,
    regressor=T.tree_regressor, regressor_parameters=T.tree_regressor_parameters, bias=T.tree_bias,
    forward_dynamics=T.tree_forward_dynamics,
)
REVOLUTE_AXES = {"JointModelRX": (1.0, 0.0, 0.0), "JointModelRY": (0.0, 1.0, 0.0), "JointModelRZ": (0.0, 0.0, 1.0)}
# URDF "continuous" joints as Pinocchio models them: configuration (cos q, sin q), two numbers
UNBOUNDED_REVOLUTE = ("JointModelRUBX", "JointModelRUBY", "JointModelRUBZ", "JointModelRevoluteUnboundedUnaligned")


def shipped_urdf(name: str) -> Path:
    """The path of a URDF file shipped with adaptarm (``planar3``, ``arm7``)."""
    path = Path(str(resources.files("adaptarm.models") / "urdf" / f"{name}.urdf"))
    if not path.exists():
        names = sorted(p.stem for p in path.parent.glob("*.urdf"))
        raise ParameterError("name", f"no shipped URDF {name!r}; available: {', '.join(names)}")
    return path


def _pinocchio() -> Any:
    try:
        import pinocchio
    except ImportError:  # pragma: no cover - the test extra installs it
        raise ParameterError("urdf", "reading URDF needs Pinocchio: pip install 'adaptarm[urdf]'") from None
    return pinocchio


def from_urdf(
    path: str | Path,
    *,
    joints: Sequence[str] | None = None,
    fixed: Mapping[str, float] | None = None,
    gravity: Sequence[float] | None = None,
    friction: Mapping[str, tuple[float, float]] | None = None,
    coulomb_width: float = 0.01,
    rotor_inertia: Mapping[str, float] | None = None,
    estimate_rotor_inertia: bool | None = None,
    name: str | None = None,
) -> KernelModel:
    """A :class:`KernelModel` of the arm in a URDF file.

    Parameters
    ----------
    path : the URDF file.
    joints : the joints the study actuates, in the file's order (default: every movable joint not in
        ``fixed``); the others are locked at 0 or at their ``fixed`` angle.
    fixed : joints locked at a given angle [rad] (inside a revolute joint's limits; any angle for a
        ``continuous`` joint), as the thesis locks the QArm's base and wrist.
    gravity : gravity in the base frame [m/s^2] (default: the file's, -9.81 along z).
    friction : per joint ``(fv, fc)``: viscous [N m s] and Coulomb [N m] friction (default: the
        file's ``<dynamics damping=... friction=...>``, else none).
    coulomb_width : velocity scale [rad/s] of the smooth Coulomb term ``fc tanh(dq / w)``.
    rotor_inertia : per joint, the rotor inertia reflected to it (armature, ``Ia``) [kg m^2], added to
        M's diagonal (default: none; URDF has no tag for it).
    estimate_rotor_inertia : whether the regressor has an ``<joint>.Ia`` column per joint, so the
        adaptive laws estimate the rotor inertias too (default: when ``rotor_inertia`` is given);
        otherwise they are known constants of the model, outside the regressor.
    name : the model's name (default: the robot's).

    Raises
    ------
    ParameterError
        An unreadable or malformed file, an unknown joint name, a locked angle outside its limits, a
        joint that is not revolute; the message names the file or the joint.

    Examples
    --------
    >>> arm = from_urdf(shipped_urdf("planar3"))
    >>> arm.n_joints, arm.parameter_names[:3]
    (3, ('link1.m', 'link1.mx', 'link1.my'))
    """
    pin = _pinocchio()
    p = Path(path)
    if not p.is_file():
        raise ParameterError("path", f"no URDF file at {p}")
    try:
        model = pin.buildModelFromUrdf(str(p))
    except Exception as exc:  # noqa: BLE001 - the parser's errors are ValueError, RuntimeError, ...
        raise ParameterError("path", f"{p} is not a valid URDF: {str(exc).strip()[:300]}") from None
    check_link_inertias(p)
    movable = [model.names[j] for j in range(1, model.njoints)]
    fixed = dict(fixed or {})
    for key in (*fixed, *(joints or ())):
        if key not in movable:
            raise ParameterError("fixed" if key in fixed else "joints",
                                 f"no movable joint {key!r} in {p.name}; joints: {', '.join(movable)}")
    keep = list(joints) if joints is not None else [j for j in movable if j not in fixed]
    overlap = [j for j in keep if j in fixed]
    if overlap:
        raise ParameterError("fixed", f"joint {overlap[0]!r} is both actuated (joints) and locked (fixed)")
    lock = [j for j in movable if j not in keep]
    if lock:
        q_ref = pin.neutral(model)
        for jname in lock:
            jid = model.getJointId(jname)
            idx, nq = model.idx_qs[jid], model.nqs[jid]
            angle = float(fixed.get(jname, 0.0))
            kind = model.joints[jid].shortname()
            if nq == 1:
                lo, hi = model.lowerPositionLimit[idx], model.upperPositionLimit[idx]
                if not (lo <= angle <= hi):
                    raise ParameterError("fixed", f"{jname} = {angle:g} rad is outside its limits [{lo:g}, {hi:g}]")
                q_ref[idx] = angle
            elif kind in UNBOUNDED_REVOLUTE:  # a URDF "continuous" joint: Pinocchio holds (cos, sin) of its angle
                if not np.isfinite(angle):
                    raise ParameterError("fixed", f"{jname} = {angle!r}: a finite angle [rad] is needed")
                q_ref[idx], q_ref[idx + 1] = np.cos(angle), np.sin(angle)
            elif jname in fixed:
                raise ParameterError("fixed", f"{jname} is a {kind} joint: it cannot be locked at an angle (only "
                                              "revolute and continuous joints can)")
        model = pin.buildReducedModel(model, [model.getJointId(j) for j in lock], q_ref)
    n = model.njoints - 1
    if n == 0:
        raise ParameterError("joints", f"{p.name} leaves no movable joint to actuate")
    parents, axes, rotations, origins, bodies, joint_names, body_names = [], [], [], [], [], [], []
    for j in range(1, model.njoints):
        joint = model.joints[j]
        kind = joint.shortname()
        if kind in REVOLUTE_AXES:
            axis = np.array(REVOLUTE_AXES[kind])
        elif kind == "JointModelRevoluteUnaligned":
            axis = np.asarray(joint.extract().axis, dtype=float)
        else:
            raise ParameterError("joints", f"joint {model.names[j]!r} is {kind}; only revolute joints are supported")
        placement = model.jointPlacements[j]
        parents.append(model.parents[j] - 1)
        axes.append(axis / np.linalg.norm(axis))
        rotations.append(np.asarray(placement.rotation, dtype=float))
        origins.append(np.asarray(placement.translation, dtype=float))
        bodies.append(np.asarray(model.inertias[j].toDynamicParameters(), dtype=float))
        joint_names.append(model.names[j])
        body_names.append(_body_name(model, j))
    g = np.asarray(model.gravity.linear if gravity is None else gravity, dtype=float)
    if g.shape != (3,) or not np.all(np.isfinite(g)):
        raise ParameterError("gravity", f"expected 3 finite numbers, got {gravity!r}")
    # the file's <dynamics damping= friction=> per joint, unless ``friction`` gives them
    fv = np.array([float(model.damping[model.idx_vs[j]]) for j in range(1, model.njoints)])
    fc = np.array([float(model.friction[model.idx_vs[j]]) for j in range(1, model.njoints)])
    for jname, pair in (friction or {}).items():
        if jname not in joint_names:
            raise ParameterError("friction", f"no actuated joint {jname!r}; joints: {', '.join(joint_names)}")
        values = np.asarray(pair, dtype=float)
        if values.shape != (2,) or not np.all(np.isfinite(values)) or np.any(values < 0):
            raise ParameterError("friction", f"{jname} needs (fv, fc) >= 0, got {pair!r}")
        fv[joint_names.index(jname)], fc[joint_names.index(jname)] = values
    if not (np.isfinite(coulomb_width) and coulomb_width >= 0):
        raise ParameterError("coulomb_width", f"must be >= 0 (0: sign), got {coulomb_width!r}")
    armature = np.zeros(n)
    for jname, value in (rotor_inertia or {}).items():
        if jname not in joint_names:
            raise ParameterError("rotor_inertia", f"no actuated joint {jname!r}; joints: {', '.join(joint_names)}")
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not (np.isfinite(value) and value >= 0):
            raise ParameterError("rotor_inertia", f"{jname} needs a finite rotor inertia >= 0 [kg m^2], got {value!r}")
        armature[joint_names.index(jname)] = float(value)
    estimated = bool(rotor_inertia) if estimate_rotor_inertia is None else bool(estimate_rotor_inertia)
    theta = T.pack_theta(parents, np.array(axes), np.array(rotations), np.array(origins), np.array(bodies), fv, fc, g,
                         coulomb_width, armature, estimated)
    joints_t, bodies_t = tuple(joint_names), tuple(body_names)
    return KernelModel(
        name=name or model.name or p.stem, n_joints=n, theta_names=T.theta_names(joints_t, bodies_t),
        theta=theta, parameter_names=T.parameter_names(joints_t, bodies_t, armature=estimated), kernels=TREE_KERNELS,
        parameter_units=T.parameter_units(n, armature=estimated),
        # known rotor inertias are outside the regressor (as the QArm model's jr*)
        regressor_excludes=() if estimated else tuple(f"{j}.Ia" for j in joints_t),
    )


def _body_name(model: Any, joint_id: int) -> str:
    """The URDF link moved by the joint (the first body frame attached to it), else the joint's name."""
    for frame in model.frames:
        if frame.parentJoint == joint_id and str(frame.type).endswith("BODY"):
            return str(frame.name)
    return str(model.names[joint_id])


def check_link_inertias(path: Path) -> None:
    """Refuse a URDF whose links' inertial data no body can have, naming the link and the value.

    Each ``<inertial>``: a finite mass ``>= 0``, a finite inertia tensor (about the centre of mass)
    that is positive semi-definite and whose principal moments satisfy the triangle inequality
    (each at most the sum of the other two: the moments of a real mass distribution), and a finite
    ``<origin>``.  A NaN here would otherwise simulate as a link whose mass or rotational inertia is
    simply gone.  (A link without ``<inertial>`` is massless, as the URDF specification says.)
    """
    import xml.etree.ElementTree as ET

    try:
        root = ET.parse(path).getroot()
    except ET.ParseError as exc:
        raise ParameterError("path", f"{path} is not valid XML: {exc}") from None
    for link in root.iter("link"):
        name = link.get("name", "?")
        inertial = link.find("inertial")
        if inertial is None:
            continue

        def number(element: Any, attr: str, what: str, default: str | None = None, link: str = name) -> float:
            text = element.get(attr, default) if element is not None else default
            try:
                value = float(text) if text is not None else float("nan")
            except ValueError:
                value = float("nan")
            if not np.isfinite(value):
                raise ParameterError("path", f"{path.name}: link {link!r} has {what} = {text!r}: a finite number is needed")
            return value

        mass = number(inertial.find("mass"), "value", "mass")
        if mass < 0:
            raise ParameterError("path", f"{path.name}: link {name!r} has mass = {mass:g} kg: it must be >= 0")
        origin = inertial.find("origin")
        if origin is not None:
            for attr in ("xyz", "rpy"):
                for part in (origin.get(attr) or "0 0 0").split():
                    try:
                        ok = np.isfinite(float(part))
                    except ValueError:
                        ok = False
                    if not ok:
                        raise ParameterError("path", f"{path.name}: link {name!r} has inertial origin {attr} = "
                                                     f"{origin.get(attr)!r}: finite numbers are needed")
        tensor = inertial.find("inertia")
        if tensor is None:
            continue
        i = {a: number(tensor, a, a, "0") for a in ("ixx", "ixy", "ixz", "iyy", "iyz", "izz")}
        inertia = np.array([[i["ixx"], i["ixy"], i["ixz"]], [i["ixy"], i["iyy"], i["iyz"]],
                            [i["ixz"], i["iyz"], i["izz"]]])
        moments = np.linalg.eigvalsh(inertia)
        tol = 1e-9 * max(float(np.sum(np.abs(moments))), 1e-300)
        shown = ", ".join(f"{v:.6g}" for v in moments)
        if moments[0] < -tol:
            raise ParameterError("path", f"{path.name}: link {name!r} has an inertia tensor that is not positive "
                                         f"semi-definite (principal moments {shown} kg m^2)")
        if moments[2] > moments[0] + moments[1] + tol:
            raise ParameterError("path", f"{path.name}: link {name!r} has principal moments {shown} kg m^2, which "
                                         "break the triangle inequality (the largest exceeds the sum of the other two): "
                                         "no mass distribution has them")
