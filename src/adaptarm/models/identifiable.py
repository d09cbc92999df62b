"""Base (identifiable) parameters: the fewest combinations of a model's regressor parameters that
determine its dynamics, found numerically, with the regrouping map.

Many of the ten inertial parameters per body never act on the joints (the inertia of the first link
about axes other than its joint's) or act only in fixed combinations (a link's mass together with its
children's).  :func:`base_parameters` stacks the regressor at random states, takes a rank-revealing
QR factorisation with column pivoting and keeps the independent columns; each dependent column is
an exact combination of them, which gives the regrouping ``beta = K phi`` with
``Y(q, dq, ddq) phi = Y_b(q, dq, ddq) beta`` for every state.
"""

from __future__ import annotations

import weakref
from dataclasses import dataclass

import numpy as np

from .._validation import FloatArray
from ..errors import ParameterError
from .base import KernelModel


@dataclass(frozen=True)
class BaseParameters:
    """The base parameters of a model's regressor.

    Attributes
    ----------
    columns : indices of the independent regressor columns (``Y_b = Y[:, columns]``)
    regrouping : ``K`` (b x p), ``beta = K phi``
    names : the full parameters' names
    """

    columns: tuple[int, ...]
    regrouping: FloatArray
    names: tuple[str, ...]

    @property
    def n_base(self) -> int:
        return len(self.columns)

    def beta(self, phi: FloatArray) -> FloatArray:
        """The base parameters of the full parameter vector ``phi``."""
        return self.regrouping @ np.asarray(phi, dtype=float)

    def reduce(self, y: FloatArray) -> FloatArray:
        """The base regressor ``Y_b`` from the full ``Y`` (its independent columns)."""
        return np.asarray(y)[..., list(self.columns)]

    def describe(self, digits: int = 4) -> list[str]:
        """Each base parameter as its combination of the full ones, e.g. ``link2.Izz + 0.129 link3.m``."""
        out = []
        for row in self.regrouping:
            terms = [(c, self.names[j]) for j, c in enumerate(row) if abs(c) > 10.0 ** (-digits - 2)]
            out.append(" + ".join(name if abs(c - 1.0) < 1e-12 else f"{c:.{digits}g} {name}" for c, name in terms)
                       .replace("+ -", "- "))
        return out


def base_parameters(model: KernelModel, *, samples: int = 200, seed: int = 0, tolerance: float = 1e-9,
                    q_range: float = np.pi, rate_range: float = 2.0) -> BaseParameters:
    """The base parameters of ``model``'s regressor, from ``samples`` random states.

    Parameters
    ----------
    model : any model with a regressor (``Y @ model.parameters`` = inverse dynamics).
    samples : random states stacked (each gives ``n`` rows); at least ``p / n`` plus margin.
    seed : of the numpy Generator that draws the states.
    tolerance : a pivot below ``tolerance`` times the largest one counts as zero.
    q_range, rate_range : states uniform in ``[-q_range, q_range]`` and velocities and accelerations
        in ``[-rate_range, rate_range]``.

    Examples
    --------
    >>> from adaptarm.models.urdf import from_urdf, shipped_urdf
    >>> base = base_parameters(from_urdf(shipped_urdf("two_link")))
    >>> base.n_base  # four inertial groups (the thesis's p1, p2, p3, and m2 y2, zero in its arm), fv, fc
    8
    """
    n, p = model.n_joints, model.n_parameters
    if not (isinstance(samples, int) and samples * n >= p):
        raise ParameterError("samples", f"need samples * n_joints >= {p} parameters, got {samples}")
    rng = np.random.default_rng(seed)
    rows = []
    for _ in range(samples):
        q = rng.uniform(-q_range, q_range, n)
        dq, ddq = rng.uniform(-rate_range, rate_range, n), rng.uniform(-rate_range, rate_range, n)
        rows.append(model.regressor(q, dq, ddq))
    return regrouping(np.vstack(rows), tuple(model.parameter_names), tolerance=tolerance)


def regrouping(w: FloatArray, names: tuple[str, ...], *, tolerance: float = 1e-9) -> BaseParameters:
    """The base parameters of the columns of a stacked regressor ``w`` (rows: equations, columns:
    the parameters ``names``): rank-revealing QR with column pivoting on the column-normalised matrix;
    each dependent column is regrouped onto the independent ones."""
    from scipy.linalg import lstsq, qr

    p = w.shape[1]
    if len(names) != p:
        raise ParameterError("names", f"has {len(names)} entries for {p} columns")
    scale = np.linalg.norm(w, axis=0)
    scale[scale == 0.0] = 1.0  # a column that never acts: dependent (on nothing)
    _, r, piv = qr(w / scale, mode="economic", pivoting=True)
    diag = np.abs(np.diag(r))
    rank = int(np.sum(diag > tolerance * diag[0]))
    independent, dependent = np.sort(piv[:rank]), piv[rank:]
    k = np.zeros((rank, p))
    k[np.arange(rank), independent] = 1.0
    if dependent.size:
        coef, *_ = lstsq(w[:, independent], w[:, dependent])
        k[:, dependent] = coef
    return BaseParameters(tuple(int(i) for i in independent), k, tuple(names))


def base_model(model: KernelModel, base: BaseParameters | None = None) -> KernelModel:
    """The same arm with its regressor reduced to the base parameters: ``Y_b beta = Y phi``, so that an
    adaptive law given this model estimates the fewest parameters that determine the dynamics (the
    plant stays the full model).  For models from URDF files (:func:`~adaptarm.models.urdf.from_urdf`).

    A base parameter is named after its independent column; ``_r`` marks one that regroups others
    (``base.describe()`` gives the combination).  M, C, G and F are the full model's.

    Examples
    --------
    >>> from adaptarm.models.urdf import from_urdf, shipped_urdf
    >>> arm = from_urdf(shipped_urdf("planar3"))
    >>> reduced = base_model(arm)
    >>> arm.n_parameters, reduced.n_parameters
    (36, 15)
    """
    from . import tree as T
    from .urdf import TREE_KERNELS

    if model.kernels.regressor is not T.tree_regressor:
        raise ParameterError("model", f"base_model needs a model from a URDF file (tree kernels); {model.name!r} "
                                      "has its own regressor")
    base = base or base_parameters(model)
    names, units = [], []
    for row, col in zip(base.regrouping, base.columns, strict=True):
        regrouped = int(np.sum(np.abs(row) > 1e-12)) > 1
        names.append(base.names[col] + ("_r" if regrouped else ""))
        units.append(model.parameter_units[col] if model.parameter_units else "")
    beta = base.beta(model.parameters)
    b = base.n_base
    tail = np.concatenate((np.asarray(base.columns, float), beta, [float(b)]))
    kernels = TREE_KERNELS._replace(regressor=T.base_regressor, regressor_parameters=T.base_regressor_parameters)
    reduced = KernelModel(
        name=f"{model.name}-base", n_joints=model.n_joints,
        theta_names=(*model.theta_names, *(f"base.column{j}" for j in range(b)), *(f"base.{name}" for name in names),
                     "base.count"),
        theta=np.concatenate((model.theta, tail)), parameter_names=tuple(names), kernels=kernels,
        regressor_excludes=model.regressor_excludes, parameter_units=tuple(units) if model.parameter_units else (),
    )
    _REGROUPINGS[reduced] = base
    return reduced


_REGROUPINGS: weakref.WeakKeyDictionary[KernelModel, BaseParameters] = weakref.WeakKeyDictionary()


def parameters_in(controller_model: KernelModel, plant: KernelModel) -> FloatArray:
    """The plant's true parameters in the controller model's coordinates: ``beta = K phi`` for a
    :func:`base_model` of the plant's arm, else the plant's own (models with as many parameters,
    taken in order) -- what the estimates are compared with, in the Lyapunov function and the plots.
    A base model copied with ``with_theta`` (or pickled) has lost its map: build a new one."""
    base = _REGROUPINGS.get(controller_model)
    if base is not None and tuple(base.names) == tuple(plant.parameter_names):
        return base.beta(plant.parameters)
    if controller_model.n_parameters == plant.n_parameters:  # the same parametrisation (names may differ)
        return plant.parameters
    raise ParameterError("controller", f"its model {controller_model.name!r} has other parameters than the plant "
                                       f"{plant.name!r}, and no map between them")
