"""The public system type: plant (1), observer (2) and the hybrid uncertainty.

:class:`System` is the validated, immutable model that the analysis and the
Monte Carlo validation take.  It is a :class:`fdsim.model.linear.Model` (every matrix
converted and checked once by :func:`fdsim.model.linear.make_model`), built from
keyword arguments in the paper's notation, with a short ``repr`` and optional
names and units for the figures.
"""
from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, fields
from typing import Any

import numpy as np

from fdsim.errors import ScenarioError
from fdsim.model.checks import _check_entries, as_matrix, as_vector, check_magnitude
from fdsim.model.linear import Model, make_model
from fdsim.sets.zonotope import Zonotope

__all__ = ["System", "as_set"]

_MODEL_FIELDS = tuple(f.name for f in fields(Model))


def as_set(value: Any, name: str, dim: int) -> Zonotope:
    """A bounded set in ``R^dim`` from a radius, radii, generators or a Zonotope.

    Parameters
    ----------
    value : float, array_like or Zonotope
        A scalar ``r`` is the box of radius ``r`` in every coordinate; a vector
        of length ``dim`` the box with those half-widths; a ``dim x m`` matrix
        the zonotope centred at the origin with those generator columns; a
        :class:`~fdsim.sets.zonotope.Zonotope` is taken as it is.
    name : str
        The argument's name, for error messages.
    dim : int
        The dimension the set must have.

    Returns
    -------
    Zonotope

    Examples
    --------
    >>> as_set(0.5, "W_z", 2).interval_hull()[1].tolist()
    [0.5, 0.5]
    >>> as_set([[1.0, 0.0], [1.0, 1.0]], "W_z", 2).n_generators
    2
    """
    if isinstance(value, Zonotope):
        if value.dim != dim:
            raise ScenarioError(f"{name} must live in R^{dim}, got a zonotope in R^{value.dim}")
        return value
    if isinstance(value, (list, tuple)):
        _check_entries(value, f"{name} generators")           # every entry a number, named as in a file
    try:
        arr = np.asarray(value, dtype=float) if not isinstance(value, (str, bytes, Mapping)) else None
    except (TypeError, ValueError):
        arr = None
    if arr is None or arr.dtype == object:
        raise ScenarioError(f"{name} must be a radius, an array of generators or a Zonotope, got {value!r}"[:200])
    if arr.ndim == 0:
        r = float(arr)
        if not (np.isfinite(r) and r >= 0):
            raise ScenarioError(f"{name} radius must be finite and >= 0, got {r:g}")
        check_magnitude(arr, f"{name} radius")
        return Zonotope(np.zeros(dim), np.eye(dim) * r)
    if arr.ndim == 1:
        r = as_vector(arr, f"{name} radii", dim)
        if np.any(r < 0):
            raise ScenarioError(f"{name} radii must be >= 0, got {r[r < 0][0]:g}")
        return Zonotope(np.zeros(dim), np.diag(r))
    H = as_matrix(arr, f"{name} generators", (dim, None), f"{dim} x number of generators")
    return Zonotope(np.zeros(dim), H)


def _cols(value, name: str) -> int:
    cols = as_matrix(value, name, (None, None)).shape[1]
    if cols == 0:
        raise ScenarioError(f"{name} must have at least one column (the bounded input it maps), got none")
    return cols


@dataclass(frozen=True, eq=False, init=False, repr=False)
class System(Model):
    """A linear system under hybrid Gaussian and bounded uncertainty.

    ``x+ = A x + B u + G f + E_z w_z + E_g w_g``, ``y = C x + P s + F_z v_z + F_g v_g``
    (1), with the Luenberger observer gain ``L`` of (2); ``w_z in W_z``,
    ``v_z in V_z`` bounded, ``w_g ~ N(w_mean, Q_w)``, ``v_g ~ N(v_mean, Q_v)``.
    Every argument is converted and checked once (shapes, finiteness,
    covariances, ``A - L C`` Schur); errors name the argument.

    Parameters
    ----------
    A, C, L : array_like
        Plant, output and observer gain matrices (``n_x x n_x``, ``n_y x n_x``,
        ``n_x x n_y``).
    E_z, F_z : array_like
        How the bounded disturbance and noise enter (``n_x x n_wz``, ``n_y x n_vz``).
    W_z, V_z : float, array_like or Zonotope
        The bounded sets: a radius (a box), a vector of radii, an array of
        generators (columns) centred at the origin, or a Zonotope.
    E_g, F_g : array_like
        How the Gaussian disturbance and noise enter.
    Q_w, Q_v : array_like
        Their covariances (positive semidefinite).
    B, G, P : array_like, optional
        Input, actuator-fault and sensor-fault matrices (no columns by default).
    w_mean, v_mean : array_like, optional
        Gaussian means (zero by default).
    K : array_like or "lqr", optional
        A state-feedback gain, used only in plant-mode simulation.
    name : str
        A name for tables and figure titles.
    output_units : sequence of str, optional
        The unit of each output (``n_y`` strings; ``""`` for none), for axis labels.
    fault_units : mapping, optional
        The unit of each fault magnitude by label (``{"f1": "N m", "s2": "m"}``).

    Examples
    --------
    >>> import fdsim
    >>> s = fdsim.System(A=[[0.5, 0.1], [0.0, 0.6]], C=[[1.0, 0.0], [0.0, 1.0]], L=0.2 * np.eye(2),
    ...                  G=[[1.0], [0.0]], P=np.eye(2), E_z=np.eye(2), F_z=np.eye(2), W_z=0.01, V_z=0.01,
    ...                  E_g=np.eye(2), F_g=np.eye(2), Q_w=1e-4 * np.eye(2), Q_v=1e-4 * np.eye(2))
    >>> s
    System('system', n_x=2, n_y=2, actuator faults 1, sensor faults 2, spectral radius of A - LC 0.4)
    >>> s.A[0, 0] = 1.0
    Traceback (most recent call last):
    ...
    ValueError: assignment destination is read-only
    """

    name: str = "system"
    output_units: tuple[str, ...] | None = None
    fault_units: Mapping[str, str] = field(default_factory=dict)

    def __init__(self, *, A, C, L, E_z, F_z, W_z, V_z, E_g, F_g, Q_w, Q_v, B=None, G=None, P=None,
                 w_mean=None, v_mean=None, K=None, name: str = "system",
                 output_units: Sequence[str] | None = None, fault_units: Mapping[str, str] | None = None,
                 feedback_spec=None, feedback_name: str = "K") -> None:
        # ``feedback_spec``/``feedback_name`` are the stored form of ``K`` (the
        # fields of Model): ``dataclasses.replace`` passes them back in.
        if K is not None and feedback_spec is not None:
            raise ScenarioError("give K or feedback_spec, not both")
        W = as_set(W_z, "W_z", _cols(E_z, "E_z"))
        V = as_set(V_z, "V_z", _cols(F_z, "F_z"))
        m = make_model(A=A, B=B, C=C, G=G, P=P, L=L, E_z=E_z, F_z=F_z, W_z=W, V_z=V, E_g=E_g, F_g=F_g,
                       Q_w=Q_w, Q_v=Q_v, w_mean=w_mean, v_mean=v_mean, K=K if feedback_spec is None else feedback_spec,
                       prefix=None if feedback_name == "K" else {"K": feedback_name})
        self._adopt(m, name, output_units, fault_units)

    def with_(self, **changes: Any) -> "System":
        """This system with some fields replaced, checked again like a new one
        (the same as ``dataclasses.replace(system, **changes)``).

        Examples
        --------
        >>> import fdsim
        >>> s = fdsim.load_scenario("vehicle").system
        >>> float(s.with_(Q_v=16 * s.Q_v).Q_v[0, 0] / s.Q_v[0, 0]), s.with_(Q_v=s.Q_v).name
        (16.0, 'vehicle')
        """

        return dataclasses.replace(self, **changes)

    def _adopt(self, m: Model, name, output_units, fault_units) -> None:
        for f in _MODEL_FIELDS:
            object.__setattr__(self, f, getattr(m, f))
        if not isinstance(name, str) or not name:
            raise ScenarioError(f"name must be a non-empty string, got {name!r}")
        object.__setattr__(self, "name", name)
        if output_units is not None:
            output_units = tuple(str(u) for u in output_units)
            if len(output_units) != m.n_y:
                raise ScenarioError(f"output_units must give {m.n_y} units (one per output), "
                                    f"got {len(output_units)}")
        object.__setattr__(self, "output_units", output_units)
        labels = {f"f{i}" for i in range(1, m.n_faults["actuator"] + 1)}
        labels |= {f"s{i}" for i in range(1, m.n_faults["sensor"] + 1)}
        fu = dict(fault_units or {})
        for k in fu:
            if k not in labels:
                raise ScenarioError(f"fault_units: unknown fault {k!r}; expected one of {', '.join(sorted(labels))}")
        object.__setattr__(self, "fault_units", {k: str(v) for k, v in fu.items()})

    @classmethod
    def from_model(cls, model: Model, *, name: str = "system", output_units: Sequence[str] | None = None,
                   fault_units: Mapping[str, str] | None = None) -> "System":
        """The :class:`System` of an already validated :class:`~fdsim.model.linear.Model`.

        Examples
        --------
        >>> import fdsim
        >>> sc = fdsim.load_scenario("vehicle")
        >>> System.from_model(sc.model, name="vehicle").n_y
        2
        """
        if isinstance(model, System) and name == "system" and output_units is None and fault_units is None:
            return model
        obj = cls.__new__(cls)
        obj._adopt(model, name, output_units, fault_units)
        return obj

    @classmethod
    def from_statespace(cls, ss: Any, *, L, G=None, P=None, **kwargs: Any) -> "System":
        """A :class:`System` from a discrete-time python-control ``StateSpace``.

        ``A``, ``B`` and ``C`` come from ``ss``; its ``D`` must be zero (the model
        (1) has no feedthrough).  The actuator faults enter like the inputs
        (``G = B``) and the sensor faults add to each output (``P = I``) unless
        ``G`` or ``P`` are given.  Every other argument is as for
        :class:`System` (``L``, ``E_z``, ``F_z``, ``W_z``, ``V_z``, ``E_g``,
        ``F_g``, ``Q_w``, ``Q_v``, ...).  Needs the optional extra
        ``fdsim[control]``.

        Examples
        --------
        >>> import control
        >>> ss = control.ss([[0.5, 0.1], [0.0, 0.6]], [[1.0], [0.5]], np.eye(2), np.zeros((2, 1)), dt=0.1)
        >>> s = System.from_statespace(ss, L=0.2 * np.eye(2), E_z=np.eye(2), F_z=np.eye(2), W_z=0.01,
        ...                            V_z=0.01, E_g=np.eye(2), F_g=np.eye(2), Q_w=1e-4 * np.eye(2),
        ...                            Q_v=1e-4 * np.eye(2))
        >>> s.G.ravel().tolist(), s.P.shape
        ([1.0, 0.5], (2, 2))
        """
        for attr in ("A", "B", "C", "D"):
            if not hasattr(ss, attr):
                raise ScenarioError(f"ss must be a python-control StateSpace (with A, B, C, D), got "
                                    f"{type(ss).__name__}")
        dt = getattr(ss, "dt", None)
        if dt is None or dt is False or (not isinstance(dt, bool) and dt == 0):
            raise ScenarioError(f"ss must be a discrete-time system (dt > 0 or True), got dt = {dt!r}")
        D = np.asarray(ss.D, dtype=float)
        if D.size and np.any(D != 0):
            raise ScenarioError("ss.D must be zero: the model has no direct feedthrough from u to y")
        A, B, C = (np.asarray(getattr(ss, k), dtype=float) for k in ("A", "B", "C"))
        G = B if G is None else G
        P = np.eye(C.shape[0]) if P is None else P
        return cls(A=A, B=B, C=C, L=L, G=G, P=P, **kwargs)

    @property
    def model(self) -> Model:
        """The system itself, as a :class:`~fdsim.model.linear.Model` (for code that asks ``.model``)."""
        return self

    def fault_labels(self) -> tuple[str, ...]:
        """``("f1", ..., "s1", ...)``: the actuator then the sensor faults.

        Examples
        --------
        >>> import fdsim
        >>> fdsim.load_scenario("vehicle").system.fault_labels()
        ('f1', 'f2', 's1', 's2')
        """
        return tuple([f"f{i}" for i in range(1, self.n_faults["actuator"] + 1)]
                     + [f"s{i}" for i in range(1, self.n_faults["sensor"] + 1)])

    def __repr__(self) -> str:
        return (f"System({self.name!r}, n_x={self.n_x}, n_y={self.n_y}, actuator faults "
                f"{self.n_faults['actuator']}, sensor faults {self.n_faults['sensor']}, "
                f"spectral radius of A - LC {self.spectral_radius:.3g})")
