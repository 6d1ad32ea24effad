"""The detector on recorded data: a log of a plant's inputs and outputs, the
Luenberger observer (2) run on it, and every residual checked against the
healthy set R (Theorem 5.2), with isolation by the swept sets
``R + {lambda_i f : f >= f_i*}`` (or, with ``isolation="at-mdf"``, by the faulty
sets at the MDFs (18b); see :class:`fdsim.simulation.detectors.SetDetector`).

* :func:`simulate_log` writes one trajectory of the true plant (1) in the shape
  of such a log (``k``, ``u1..``, ``y1..``, then the true ``fault`` and
  ``magnitude``), for examples and tests with a known answer;
* :class:`Monitor` is the streaming form (one sample at a time);
* :func:`detect` runs a whole log (a DataFrame, or a CSV file read in chunks)
  and returns a :class:`Detection` with the detections table, the summary and
  the files of ``fdsim detect``.

**The start.**  The observer starts from ``x0`` (zero by default); the steady set
R is valid once the initial estimation error has decayed.  The detector declares a
burn-in from the decay rate of the error dynamics: ``ceil(log(BURN_IN_DECAY) /
log(rho(A - L C)))`` steps, in which residuals are checked but never raise an
alarm.  Both the burn-in and its reason are in the summary.
"""
from __future__ import annotations

import math
from collections.abc import Mapping
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from fdsim import _jit
from fdsim.analysis.core import analyse_scenario, with_analysis
from fdsim.errors import ScenarioError, SimulationError
from fdsim.model.checks import as_choice, as_float, as_int, as_vector
from fdsim.model.config import FIELDS, check_persistence
from fdsim.model.scenario import as_scenario
from fdsim.simulation.adversary import healthy_target, steady_push
from fdsim.simulation.detectors import SetDetector
from fdsim.simulation.engine import _sqrt_factor
from fdsim.study.io import write_files
from fdsim.study.pipeline import check_analysis
from fdsim.study.provenance import provenance

__all__ = ["simulate_log", "Monitor", "detect", "Detection", "DetectionChunk", "DetectionsWriter", "burn_in_steps",
           "read_log", "MISSING"]

#: Without a bound on the initial error, it is taken as decayed once ``rho(A - L C)^k``
#: is below this.
BURN_IN_DECAY = 1e-3
#: With a bound on the initial error (``e0_radius``): decayed once its largest effect on the
#: residual is below this fraction of the smallest half-width of R.
BURN_IN_FRACTION = 0.01
#: How a missing (empty or NaN) cell is handled: refused, the step skipped (predict
#: only, no check), or the last sample held.
MISSING = ("error", "skip", "hold")
#: The bounded disturbances of :func:`simulate_log`.
DISTURBANCES = ("uniform", "vertex", "worst")
#: Rows of a CSV log read at a time (this bounds the memory of a long log; a few MB of
#: text for a 2-output log).
CHUNK_ROWS = 50_000
#: Cells read as missing.
NA_VALUES = ("", "NaN", "nan", "NA")
#: With a sink, the rows of each chunk kept for the figure besides the alarms (one in 125 of a
#: full chunk: about 80000 rows of a log of 1e7, a few MB).
SHOWN_PER_CHUNK = 400


def burn_in_steps(model, e0_radius: float | None = None, R=None) -> int:
    """Steps after which the observer's initial error no longer matters.

    Without a bound: ``ceil(log(BURN_IN_DECAY) / log(rho))``, ``rho`` the spectral
    radius of ``A - L C``.  With ``e0_radius`` (every entry of the initial error within
    ``+-e0_radius``) and the healthy set ``R``: the first ``k`` at which the largest
    residual effect ``||C (A - L C)^k||_inf e0_radius`` is below
    :data:`BURN_IN_FRACTION` of the smallest half-width of R's interval hull.

    Examples
    --------
    >>> import fdsim
    >>> burn_in_steps(fdsim.load_scenario("vehicle").system)
    10
    """
    rho = model.spectral_radius
    if e0_radius is None:
        return 1 if rho <= 0 else int(math.ceil(math.log(BURN_IN_DECAY) / math.log(rho)))
    e0_radius = as_float(e0_radius, "e0_radius", low=0)
    lo, hi = R.interval_hull()
    limit = BURN_IN_FRACTION * float(np.min(hi - lo) / 2)
    M = np.asarray(model.C, float)
    for k in range(100_000):
        if np.abs(M).sum(axis=1).max() * e0_radius <= limit:
            return k
        M = M @ model.A_cl
    raise SimulationError(f"e0_radius: the initial error of {e0_radius:g} does not decay below "
                          f"{limit:.3g} within 100000 steps")


def _names(prefix: str, n: int) -> list[str]:
    return [f"{prefix}{i}" for i in range(1, n + 1)]


# ------------------------------------------------------------------ simulate a log
def simulate_log(source: Any, *, steps: int = 200, fault: str | None = None, magnitude: float = 1.0,
                 fault_onset: int = 10, disturbance: str = "uniform", seed: int = 0,
                 inputs: np.ndarray | None = None) -> pd.DataFrame:
    """One trajectory of the true plant (1) in the shape of a recorded log.

    The bounded disturbance and noise are drawn per step (``uniform`` in their
    sets, or ``vertex``: at a random vertex of the generator box), or ``worst``:
    the adversary that pushes the residual toward the boundary of R at every step,
    along the direction ``d`` of the vertex of ``R_z`` where the healthy coverage is
    smallest (:func:`fdsim.simulation.adversary.healthy_target`): both held at the
    vertex of their boxes that moves the steady residual furthest along ``d``
    (:func:`fdsim.simulation.adversary.steady_push`).  The Gaussian parts are drawn
    from their laws; the plant starts at ``x = 0``.  ``fault`` (``f1``,
    ``s2``, ...) enters from step ``fault_onset + 1`` at ``magnitude`` times its
    MDF.  The input is ``inputs`` (``steps x n_u``), or the scenario's feedback
    ``u = u_ref - K x_hat`` with the observer's estimate when the plant has a
    gain ``K``, else zero.

    Returns
    -------
    DataFrame
        ``k`` (1..steps), ``u1..``, ``y1..`` (or the names of the scenario's
        ``[signals]``), ``fault`` (the label, ``none`` before the onset) and
        ``magnitude`` (absolute).

    Examples
    --------
    >>> import fdsim
    >>> log = simulate_log(fdsim.load_scenario("vehicle"), steps=50, fault="f1", magnitude=2, seed=1)
    >>> list(log.columns), len(log)
    (['k', 'u1', 'y1', 'y2', 'fault', 'magnitude'], 50)
    """
    sc = as_scenario(source)
    m = sc.model
    steps = as_int(steps, "steps", low=1, high=10**8)
    fault_onset = as_int(fault_onset, "fault_onset", low=0)
    seed = as_int(seed, "seed", low=0)
    disturbance = as_choice(disturbance, "disturbance", DISTURBANCES)
    magnitude = as_float(magnitude, "magnitude", low=0)
    labels = {f"f{i}": ("actuator", i) for i in range(1, m.n_faults["actuator"] + 1)}
    labels |= {f"s{i}": ("sensor", i) for i in range(1, m.n_faults["sensor"] + 1)}
    shift_x, shift_y, size = np.zeros(m.n_x), np.zeros(m.n_y), 0.0
    if fault is not None:
        fault = as_choice(fault, "fault", tuple(labels))
        kind, index = labels[fault]
        mdf = next(f.mdf for f in analyse_scenario(sc).faults if f.label == fault)
        if not math.isfinite(mdf):
            raise SimulationError(f"fault {fault} has an infinite MDF (it does not move the steady residual); "
                                  f"give another fault")
        size = magnitude * mdf
        col = m.fault_column(kind, index) * size
        shift_x, shift_y = (col, shift_y) if kind == "actuator" else (shift_x, col)
    n_u = m.B.shape[1]
    if inputs is not None:
        inputs = np.asarray(inputs, dtype=float)
        if inputs.size != steps * n_u or not np.isfinite(inputs).all():
            raise ScenarioError(f"inputs must be {steps} rows of {n_u} finite numbers (one row per step), got "
                                f"shape {inputs.shape}")
        inputs = inputs.reshape(steps, n_u)
    K = m.K if inputs is None else None
    u_ref = np.zeros(n_u) if sc.config.u_ref is None else np.asarray(sc.config.u_ref, float)
    if inputs is None and K is None and np.max(np.abs(np.linalg.eigvals(m.A))) >= 1:
        raise SimulationError("the open-loop plant is unstable: give plant.K (a gain or \"lqr\") or the inputs")
    rng = np.random.Generator(np.random.SFC64(np.random.SeedSequence([seed, 0x10C])))

    if disturbance == "worst":
        an = analyse_scenario(sc)
        push = dict(zip(("w", "v"), steady_push(m, an, healthy_target(an).direction)))

    def bounded(Z, n, which):
        if disturbance == "worst":
            xi = np.broadcast_to(push[which], (n, Z.generators.shape[1]))
        else:
            xi = rng.uniform(-1, 1, (n, Z.generators.shape[1])) if disturbance == "uniform" else \
                rng.choice([-1.0, 1.0], (n, Z.generators.shape[1]))
        return Z.center + xi @ Z.generators.T

    def gaussian(mean, Q, n):
        S = _sqrt_factor(Q)                     # the engine's factor: S S^T = Q
        return mean + rng.standard_normal((n, S.shape[1])) @ S.T

    wz, vz = bounded(m.W_z, steps, "w"), bounded(m.V_z, steps, "v")
    wg, vg = gaussian(m.w_mean, m.Q_w, steps), gaussian(m.v_mean, m.Q_v, steps)
    x, xh = np.zeros(m.n_x), np.zeros(m.n_x)
    U, Y = np.empty((steps, n_u)), np.empty((steps, m.n_y))
    for j in range(steps):
        on = j + 1 > fault_onset
        u = inputs[j] if inputs is not None else (u_ref - K @ xh if K is not None else np.zeros(n_u))
        y = m.C @ x + (shift_y if on else 0.0) + m.F_z @ vz[j] + m.F_g @ vg[j]
        xh = m.A @ xh + m.B @ u + m.L @ (y - m.C @ xh)
        x = m.A @ x + m.B @ u + (shift_x if on else 0.0) + m.E_z @ wz[j] + m.E_g @ wg[j]
        U[j], Y[j] = u, y
    k = np.arange(1, steps + 1)
    frame = {"k": k}
    frame |= {c: U[:, i] for i, c in enumerate(sc.input_names or _names("u", n_u))}
    frame |= {c: Y[:, i] for i, c in enumerate(sc.output_names or _names("y", m.n_y))}
    frame["fault"] = np.where(k > fault_onset, fault, "none") if fault else "none"
    frame["magnitude"] = np.where(k > fault_onset, size, 0.0)
    return pd.DataFrame(frame)


# ------------------------------------------------------------------ the monitor
@dataclass
class Monitor:
    """The detector of ``system`` applied one sample at a time (a live plant, a notebook).

    ``update(y, u)`` runs one step of the observer (2) and checks the residual
    ``r_k = y_k - C x_hat_k`` against R; an exit is ``r_k`` outside R after the
    burn-in, and an alarm needs ``persistence`` of them: ``m`` consecutive exits, or
    ``"m/n"``, ``m`` of the last ``n`` (:class:`fdsim.Persistence`; default: every exit).  Isolation names the candidate faults of ``r_k`` by the rule ``isolation``:
    ``swept`` (default), the faults whose swept set ``R + {lambda_i f : f >= f_i*}``
    holds ``r_k``; ``at-mdf``, those whose faulty set at exactly the MDF holds it (default:
    the scenario's ``simulation.isolation``, else ``swept``).

    Examples
    --------
    >>> import fdsim
    >>> mon = fdsim.Monitor(fdsim.load_scenario("vehicle").system)
    >>> rec = mon.update([0.0, 0.0], u=[0.0])
    >>> rec["k"], rec["inside"], rec["alarm"]
    (1, True, False)
    """

    system: Any
    alpha: float | None = None
    confidence_set: str | None = None
    x0: Any = None
    burn_in: int | None = None
    analysis: Any = None
    isolation: str | None = None
    persistence: Any = None
    k: int = field(default=0, init=False)

    def __post_init__(self) -> None:
        sc = with_analysis(as_scenario(self.system), self.alpha, self.confidence_set)
        self.scenario = sc
        self.model = sc.model
        if self.analysis is None:
            self.analysis = analyse_scenario(sc)
        check_analysis(self.analysis, sc)
        self.isolation = sc.config.isolation if self.isolation is None else \
            FIELDS["isolation"][0](self.isolation, "isolation")
        self.detector = SetDetector.from_sets("hybrid", self.analysis.R, self.analysis.faults,
                                              isolation=self.isolation,
                                              persistence=1 if self.persistence is None else
                                              check_persistence(self.persistence))
        self.persistence = self.detector.persistence
        self.alarm_state = self.persistence.start(1)
        self.burn_in = burn_in_steps(self.model) if self.burn_in is None else as_int(self.burn_in, "burn_in", low=0)
        self.x_hat = np.zeros(self.model.n_x) if self.x0 is None else \
            np.array(as_vector(self.x0, "x0", self.model.n_x), dtype=float)
        m = self.model
        # The same compiled step as detect(), on buffers kept between samples.
        self._mats = tuple(np.ascontiguousarray(M, dtype=float) for M in (m.A, m.B, m.C, m.L))
        self._U, self._Y = np.zeros((1, m.B.shape[1])), np.zeros((1, m.n_y))
        self._R, self._skip = np.zeros((1, m.n_y)), np.zeros(1, dtype=bool)
        self._inside = np.zeros(1, dtype=bool)
        self._kernel = _jit.observer_kernel()

    def _step(self, skip: bool = False) -> np.ndarray:
        """One step of the observer on the sample in the buffers ``_U``, ``_Y``."""
        self._skip[0] = skip
        self._kernel(*self._mats, self._U, self._Y, self.x_hat, self._skip, self._R)
        self.k += 1
        return self._R[0].copy()

    @staticmethod
    def _load(v, buf: np.ndarray, name: str) -> None:
        """One sample into ``buf[0]``: ``n`` finite numbers (the cheap check of the streaming path)."""
        n = buf.shape[1]
        try:
            a = np.asarray(v, dtype=float)
        except (TypeError, ValueError):
            raise ScenarioError(f"{name} must be {n} numbers, got {v!r}"[:200]) from None
        if a.shape != (n,):
            a = a.reshape(-1)
        if a.size != n or not all(map(math.isfinite, a.tolist())):
            raise ScenarioError(f"{name} must be {n} finite numbers, got {v!r}"[:200])
        buf[0] = a

    def predict(self, u=None) -> None:
        """A step without a measurement (``--missing skip``): the estimate is propagated, nothing
        checked (the step counts as no exit for the alarm rule)."""
        if u is None:
            self._U[0] = 0.0
        else:
            self._load(u, self._U, "u")
        self._step(skip=True)
        self.alarm_state.feed(np.zeros(1, bool))

    def update(self, y, u=None) -> dict:
        """One sample: ``{"k", "residual", "inside", "alarm", "candidates"}``."""
        self._load(y, self._Y, "y")
        if u is None:
            self._U[0] = 0.0
        else:
            self._load(u, self._U, "u")
        r = self._step()
        inside = bool(self.detector.oracle.contains(self._R.T, out=self._inside)[0])
        alarm = bool(self.alarm_state.feed(np.array([(not inside) and self.k > self.burn_in]))[0])
        cand = _candidate_labels(self.detector, r[:, None], np.array([inside]))[0] if alarm else ""
        return {"k": self.k, "residual": r, "inside": inside, "alarm": alarm, "candidates": cand}

    def run(self, frame: pd.DataFrame, **kw) -> pd.DataFrame:
        """The detections table of a whole log (see :func:`detect`), continuing from this
        monitor's state (its estimate, its step count and what is left of its burn-in)."""
        res = detect(self.scenario, frame, x0=self.x_hat, burn_in=max(0, self.burn_in - self.k),
                     analysis=self.analysis, isolation=self.isolation, persistence=self.persistence,
                     alarm_state=self.alarm_state, **kw)
        self.x_hat = res.state
        self.k += len(res.detections)
        return res.detections


def _candidate_labels(det: SetDetector, r: np.ndarray, inside: np.ndarray) -> np.ndarray:
    """The isolation decision of each column of ``r`` as text: a fault label, ``unknown``
    (in no faulty set) or ``ambiguous`` (in several); empty inside R."""
    labels = np.array(["", *det.fault_labels, "unknown", "ambiguous"], dtype=object)
    return labels[det.decide(r, inside)]


def _observer(model, U: np.ndarray, Y: np.ndarray, x0: np.ndarray, skip: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Residuals of the observer (2) on the log (steps along the first axis), and the
    estimate after it (one compiled loop: :func:`fdsim._jit.observer`)."""
    f = lambda M: np.ascontiguousarray(M, dtype=float)  # noqa: E731
    U = f(U) if U.size else np.zeros((Y.shape[0], model.B.shape[1]))
    R = np.zeros((Y.shape[0], model.n_y))
    x = f(x0).copy()
    _jit.observer(f(model.A), f(model.B), f(model.C), f(model.L), U, f(Y), x, np.ascontiguousarray(skip, bool), R)
    return R, x


# ------------------------------------------------------------------ reading a log
def _map_columns(columns: Mapping[str, str] | None, want: list[str], have: list[str],
                 names: Mapping[str, str] | None = None) -> dict[str, str]:
    """Signal (``u1``, ``y2``, ...) -> column of the log: the one given in ``columns``
    (keyed by the signal or by its name), else the scenario's name of the signal
    (``names``, from ``[signals]``) when the log has it, else the signal itself."""
    names = dict(names or {})
    shown = [names.get(w, w) for w in want]
    mapping = {w: names[w] if w in names and (names[w] in have or w not in have) else w for w in want}
    alias = {n: w for w, n in names.items()}
    for key, col in (columns or {}).items():
        key = alias.get(key, key)
        if key not in mapping:
            raise ScenarioError(f"--columns: unknown signal {key!r}; expected one of {', '.join(dict.fromkeys(want + shown))}")
        mapping[key] = col
    missing = [f"{names.get(w, w)} (column {c!r})" if c != names.get(w, w) else c for w, c in mapping.items()
               if c not in have]
    if missing:
        raise ScenarioError(f"the log lacks the columns {', '.join(missing)}; expected {', '.join(shown)} "
                            f"(map others with --columns y1=name,...), found {', '.join(have) or 'none'}"[:400])
    return mapping


def read_log(frame: pd.DataFrame, model, *, columns: Mapping[str, str] | None = None, missing: str = "error",
             first_row: int = 2, first_k: int | None = None, last: np.ndarray | None = None,
             names: Mapping[str, str] | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray, dict]:
    """``(U, Y, skipped, info)`` of a log chunk: checked numbers, the steps to skip
    (``missing = "skip"``), and counts; errors name the file row and the column.
    ``names``: the scenario's names of the signals (:meth:`Scenario.signal_names`), the
    columns expected by default (``u1``, ``y1``, ... are accepted too).
    ``first_row``: the file row of the chunk's first line (the header is row 1);
    ``last``: the previous chunk's last sample ``[u, y]``, held under ``missing = "hold"``."""
    missing = as_choice(missing, "missing", MISSING)
    n_u = model.B.shape[1]
    want_u, want_y = _names("u", n_u), _names("y", model.n_y)
    mapping = _map_columns(columns, want_u + want_y, list(frame.columns), names)
    info = {"rows": len(frame), "missing": 0, "extra_columns": sorted(set(frame.columns) - set(mapping.values())
                                                                      - {"k", "fault", "magnitude"})}
    if "k" in frame.columns:
        k = pd.to_numeric(frame["k"], errors="coerce").to_numpy()
        start = first_k if first_k is not None else (k[0] if len(k) else 0)
        expected = start + np.arange(len(k))
        bad = np.flatnonzero(~(k == expected))
        if bad.size:
            i = int(bad[0])
            raise ScenarioError(f"row {first_row + i}, column k: k must increase by one from {int(start)}, got "
                                f"{frame['k'].iloc[i]!r} (expected {int(expected[i])})")
    out = []
    for signals in (want_u, want_y):
        cols = []
        for name in signals:
            raw = frame[mapping[name]]
            if raw.dtype.kind in "fiu":
                vals = raw.to_numpy(dtype=float)
                bad = np.zeros(0, dtype=np.intp)
            else:                                       # text somewhere in the column: find the first
                vals = pd.to_numeric(raw, errors="coerce").to_numpy(dtype=float)
                holes = np.flatnonzero(np.isnan(vals))
                text = raw.iloc[holes]
                bad = holes[(text.notna() & ~text.astype(str).str.strip().isin(NA_VALUES)).to_numpy()]
            if bad.size:
                i = int(bad[0])
                raise ScenarioError(f"row {first_row + i}, column {mapping[name]}: not a number, got "
                                    f"{raw.iloc[i]!r}"[:300])
            inf = np.flatnonzero(np.isinf(vals))
            if inf.size:
                i = int(inf[0])
                raise ScenarioError(f"row {first_row + i}, column {mapping[name]}: must be finite, got {vals[i]}")
            cols.append(vals)
        out.append(np.column_stack(cols) if cols else np.zeros((len(frame), 0)))
    U, Y = out
    holes = np.isnan(U).any(axis=1) | np.isnan(Y).any(axis=1)
    skipped = np.zeros(len(frame), dtype=bool)
    if holes.any():
        i = int(np.flatnonzero(holes)[0])
        col = next(mapping[n] for n, v in zip(want_u + want_y, np.hstack([U, Y])[i]) if np.isnan(v))
        if missing == "error":
            raise ScenarioError(f"row {first_row + i}, column {col}: empty or NaN; give --missing skip (predict "
                                f"only at that step) or --missing hold (repeat the last sample)")
        info["missing"] = int(holes.sum())
        if missing == "skip":
            skipped = holes
            U = np.where(np.isnan(U), 0.0, U)
        else:                                         # hold the last sample, column by column
            M = np.hstack([U, Y])
            if last is not None:
                M = np.vstack([last, M])
            M = pd.DataFrame(M).ffill().to_numpy()[0 if last is None else 1:]
            if np.isnan(M).any():
                raise ScenarioError(f"row {first_row + i}, column {col}: empty or NaN with no earlier sample "
                                    f"to hold")
            U, Y = M[:, :n_u], M[:, n_u:]
    return U, Y, skipped, info


def _csv_chunks(path: Path):
    """The rows of a CSV log, :data:`CHUNK_ROWS` at a time (pandas' C parser: its memory
    is bounded by the chunk, and :func:`read_log` checks its cells one column at a time).
    The next chunk is parsed on a background thread (the parser releases the interpreter
    lock) while the current one goes through the observer."""
    try:
        # Spaces after the commas are allowed: the numbers parse through them, the column
        # names are stripped below and read_log strips text cells (pandas' own
        # skipinitialspace makes the parse measurably slower).
        reader = pd.read_csv(path, chunksize=CHUNK_ROWS, keep_default_na=False, na_values=list(NA_VALUES))
    except pd.errors.EmptyDataError:
        raise ScenarioError(f"the log {path} is empty (it needs a header and rows)") from None
    with reader, ThreadPoolExecutor(1, thread_name_prefix="fdsim-log") as pool:
        ahead = pool.submit(next, reader, None)
        while (chunk := ahead.result()) is not None:
            ahead = pool.submit(next, reader, None)
            if any(isinstance(c, str) and c != c.strip() for c in chunk.columns):
                chunk.columns = [c.strip() if isinstance(c, str) else c for c in chunk.columns]
            yield chunk


# ------------------------------------------------------------------ the detection
@dataclass(frozen=True, eq=False)
class Detection:
    """The detector run on a log: the detections table (one row per step: ``k``,
    the residual, ``inside``, ``alarm``, ``candidates``), the summary and the files."""

    scenario: Any
    detections: pd.DataFrame
    summary: dict
    #: The observer's estimate after the last sample (to continue from).
    state: np.ndarray = None
    #: The alarm rule's memory after the last sample (:class:`fdsim.model.persistence.AlarmState`).
    alarm_state: Any = None

    def files(self) -> dict[str, Any]:
        """``detections.csv`` and ``summary.json``."""
        return {"detections.csv": self.detections, "summary.json": self.summary}

    def write_into(self, folder) -> list[Path]:
        """Write :meth:`files` into ``folder``, each atomically; returns the paths."""
        return write_files(folder, self.files())

    def __repr__(self) -> str:
        s = self.summary
        return (f"Detection({self.scenario.name!r}, {s['steps']} steps, first alarm {s['first_alarm']}, "
                f"{s['alarms']} alarms, isolated {s['isolated']!r})")


@dataclass(frozen=True, eq=False)
class DetectionChunk:
    """The detections of consecutive steps, as arrays: ``k``, the residuals ``R``
    (steps x n_y), ``inside``, ``alarm``, ``skipped`` and the isolation decision
    ``code`` (an index into ``labels``: ``""`` inside R or in the burn-in, a fault,
    ``unknown``, ``ambiguous``)."""

    k: np.ndarray
    R: np.ndarray
    inside: np.ndarray
    alarm: np.ndarray
    code: np.ndarray
    skipped: np.ndarray
    labels: tuple[str, ...]

    def __len__(self) -> int:
        return len(self.k)

    def frame(self, rows: np.ndarray | None = None) -> pd.DataFrame:
        """The detections table (of the ``rows`` given, else all): ``k``, ``r1..``,
        ``inside``, ``alarm``, ``candidates``, ``skipped``."""
        sel = slice(None) if rows is None else rows
        out = {"k": self.k[sel]}
        out |= {f"r{i + 1}": self.R[sel, i] for i in range(self.R.shape[1])}
        out |= {"inside": self.inside[sel], "alarm": self.alarm[sel],
                "candidates": np.array(self.labels, dtype=object)[self.code[sel]], "skipped": self.skipped[sel]}
        return pd.DataFrame(out)

    def csv(self) -> memoryview:
        """The rows as CSV text (UTF-8), as Arrow's CSV writer writes the table of
        :meth:`frame`: the floats in their shortest exact form, ``true``/``false``,
        the candidates quoted.  Each column is formatted whole; the boolean and label
        columns together come from a table of their few combinations."""
        import pyarrow as pa  # deferred: the command line starts without it
        import pyarrow.compute as pc  # deferred: as above

        text = lambda a: pc.cast(pa.array(a), pa.string())  # noqa: E731
        word = ("false", "true")
        tails = pa.array([f'{word[i]},{word[a]},"{lab}",{word[s]}\n' for lab in self.labels
                          for i in (0, 1) for a in (0, 1) for s in (0, 1)])
        combo = ((self.code * 2 + self.inside) * 2 + self.alarm) * 2 + self.skipped
        lines = pc.binary_join_element_wise(text(self.k), *(text(self.R[:, i]) for i in range(self.R.shape[1])),
                                            pc.take(tails, pa.array(combo)), ",")
        offsets = np.frombuffer(lines.buffers()[1], dtype=np.int32)[lines.offset:lines.offset + len(lines) + 1]
        return memoryview(lines.buffers()[2])[offsets[0]:offsets[-1]]

    @staticmethod
    def header(n_y: int) -> str:
        """The header line of :meth:`csv`."""
        return ",".join(f'"{c}"' for c in ["k", *_names("r", n_y), "inside", "alarm", "candidates", "skipped"]) + "\n"


class DetectionsWriter:
    """``detections.csv`` written chunk by chunk (a context manager; the sink of
    :func:`detect`).  Each chunk is formatted and written on a background thread while
    the next is read and checked (at most :attr:`IN_FLIGHT` chunks queued, so the memory
    stays bounded; one thread writes them in order)."""

    #: Chunks formatted or waiting on the writer thread at most.
    IN_FLIGHT = 2

    def __init__(self, path) -> None:
        self.path = Path(path)
        self._fh = None
        self._pool = None
        self._pending: list = []

    def _write(self, part: DetectionChunk) -> None:
        if self._fh.tell() == 0:
            self._fh.write(DetectionChunk.header(part.R.shape[1]).encode())
        self._fh.write(part.csv())

    def write(self, part: DetectionChunk) -> None:
        """Append the detections of one chunk of the log."""
        if self._fh is None:
            self._fh = open(self.path, "wb")
            self._pool = ThreadPoolExecutor(1, thread_name_prefix="fdsim-detections")
        if len(self._pending) >= self.IN_FLIGHT:
            self._pending.pop(0).result()
        self._pending.append(self._pool.submit(self._write, part))

    def __enter__(self) -> DetectionsWriter:
        return self

    def __exit__(self, *exc) -> None:
        if self._fh is None:
            return
        try:
            for fut in self._pending:
                fut.result()
        finally:
            self._pool.shutdown()
            self._fh.close()


def _runs_of(steps: np.ndarray) -> list[list[int]]:
    """Run-length encoding of sorted alarm steps: ``[[first, last], ...]``."""
    if steps.size == 0:
        return []
    breaks = np.flatnonzero(np.diff(steps) != 1)
    starts = np.r_[steps[0], steps[breaks + 1]]
    ends = np.r_[steps[breaks], steps[-1]]
    return [[int(a), int(b)] for a, b in zip(starts, ends)]


def detect(system: Any, data: Any, *, alpha: float | None = None, confidence_set: str | None = None,
           columns: Mapping[str, str] | None = None, x0: Any = None, burn_in: int | None = None,
           e0_radius: float | None = None, missing: str = "error", analysis: Any = None,
           command: str | None = None, sink: Any = None, isolation: str | None = None,
           persistence: Any = None, alarm_state: Any = None) -> Detection:
    """Run the detector of ``system`` on a recorded log and return a :class:`Detection`.

    Parameters
    ----------
    system : System or Scenario
        The plant, observer and sets (the scenario's ``alpha`` and confidence set unless given).
    data : DataFrame, or path of a CSV file
        Columns ``u1..u{n_u}``, ``y1..y{n_y}``, or the names of the scenario's
        ``[signals]`` table, or those of ``columns``; optionally ``k`` (then it must
        increase by one); a CSV file is read in chunks.
    columns : mapping, optional
        Signal (``y1``, or its name in ``[signals]``) -> column name, e.g. ``{"y1": "angle"}``.
    x0 : array_like, optional
        The observer's initial estimate (zero).
    burn_in : int, optional
        Steps in which no alarm is raised (default: :func:`burn_in_steps`).
    e0_radius : float, optional
        A bound on every entry of the initial estimation error, for the burn-in.
    sink : callable, optional
        ``sink(frame)`` receives the detections chunk by chunk (a long log then never
        sits in memory whole); :attr:`Detection.detections` keeps a thinned copy for the
        figure: per chunk, rows at an even stride (about :data:`SHOWN_PER_CHUNK`) and the
        alarms, in order, at most ``2 * SHOWN_PER_CHUNK`` of them.
    missing : str
        ``error`` (default), ``skip`` (predict only at that step) or ``hold`` (the last sample).
    isolation : str
        ``swept`` (the default unless the scenario's ``simulation.isolation`` says otherwise): the candidates of an alarm are the faults whose swept set
        ``R + {lambda_i f : f >= f_i*}`` holds the residual; ``at-mdf``: those whose
        faulty set at exactly the MDF holds it.
    persistence : int, str or Persistence, optional
        The alarm rule: ``m`` consecutive exits of R, or ``"m/n"``, ``m`` of the last ``n``
        (default: every exit).  The ``inside`` column stays the membership of each residual;
        ``alarm`` is the rule's (:meth:`fdsim.model.persistence.AlarmState.feed`).
    alarm_state : AlarmState, optional
        The rule's memory to continue from (:meth:`Monitor.run`); default: no exit yet.

    Examples
    --------
    >>> import fdsim
    >>> sc = fdsim.load_scenario("vehicle")
    >>> log = fdsim.simulate_log(sc, steps=200, fault="f1", magnitude=1, fault_onset=100, seed=2)
    >>> res = fdsim.detect(sc, log)
    >>> res.summary["alarm_steps"][-1][1], res.summary["isolated"]
    (200, 'f1')
    """
    sc = with_analysis(as_scenario(system), alpha, confidence_set)
    model = sc.model
    if analysis is not None:
        check_analysis(analysis, sc)
    an = analysis if analysis is not None else analyse_scenario(sc)
    isolation = sc.config.isolation if isolation is None else FIELDS["isolation"][0](isolation, "isolation")
    det = SetDetector.from_sets("hybrid", an.R, an.faults, isolation=isolation,
                                persistence=1 if persistence is None else check_persistence(persistence))
    rule = det.persistence
    state = rule.start(1) if alarm_state is None else alarm_state
    b = burn_in_steps(model, e0_radius, an.R) if burn_in is None else as_int(burn_in, "burn_in", low=0)
    x = np.zeros(model.n_x) if x0 is None else np.array(as_vector(x0, "x0", model.n_x), dtype=float)
    if isinstance(data, pd.DataFrame):
        chunks, source = [data], None
    elif isinstance(data, (str, Path)):
        source = Path(data)
        if not source.is_file():
            raise ScenarioError(f"cannot read the log {source}: no such file")
        chunks = _csv_chunks(source)
    else:
        raise ScenarioError(f"data must be a DataFrame or the path of a CSV file, got {type(data).__name__}")
    parts, info_all, row, k0 = [], {"rows": 0, "missing": 0, "extra_columns": []}, 2, None
    alarm_runs: list[list[int]] = []
    named: dict[str, int] = {}
    first = None
    alarms = 0
    last = None
    labels = ("", *det.fault_labels, "unknown", "ambiguous")        # the codes of SetDetector.decide
    try:
        for chunk in chunks:
            U, Y, skip, info = read_log(chunk, model, columns=columns, missing=missing, first_row=row,
                                        first_k=k0, last=last, names=sc.signal_names())
            if len(chunk) == 0:
                continue
            last = np.hstack([U[-1], Y[-1]])[None]
            R, x = _observer(model, U, Y, x, skip)
            ks = (pd.to_numeric(chunk["k"]).to_numpy().astype(np.int64) if "k" in chunk.columns else
                  info_all["rows"] + 1 + np.arange(len(chunk), dtype=np.int64))
            k0 = int(ks[-1]) + 1
            inside = det.inside(np.ascontiguousarray(R.T))
            inside[skip] = True
            step = info_all["rows"] + np.arange(1, len(chunk) + 1)      # steps since the observer started
            alarm = state.feed(~inside & (step > b))          # the alarm rule (fdsim.model.persistence)
            code = np.zeros(len(chunk), dtype=np.int64)
            if alarm.any():
                code[alarm] = det.decide(np.ascontiguousarray(R[alarm].T), np.zeros(int(alarm.sum()), bool))
                alarm_k, alarm_code = ks[alarm], code[alarm]
                for run in _runs_of(alarm_k):          # run-length encoding, merged across chunks
                    if alarm_runs and run[0] == alarm_runs[-1][1] + 1:
                        alarm_runs[-1][1] = run[1]
                    else:
                        alarm_runs.append(run)
                counted = alarm_code[1:] if first is None else alarm_code
                for c, n in zip(*np.unique(counted, return_counts=True)):
                    named[labels[c]] = named.get(labels[c], 0) + int(n)
                if first is None:
                    first, first_label = int(alarm_k[0]), labels[alarm_code[0]]
                alarms += int(alarm.sum())
            part = DetectionChunk(ks, R, inside, alarm, code, skip, labels)
            if sink is None:
                parts.append(part.frame())
            else:
                sink(part)
                stride = max(1, len(ks) // SHOWN_PER_CHUNK)
                keep = np.flatnonzero((np.arange(len(ks)) % stride == 0) | alarm)[: SHOWN_PER_CHUNK * 2]
                parts.append(part.frame(keep))
            info_all["rows"] += info["rows"]
            info_all["missing"] += info["missing"]
            info_all["extra_columns"] = info["extra_columns"]
            row += len(chunk)
    except pd.errors.ParserError as exc:
        raise ScenarioError(f"the log {source}: malformed CSV ({' '.join(str(exc).split())})"[:300]) from None
    if info_all["rows"] == 0:
        raise ScenarioError(f"the log {source or 'frame'} has no rows")
    if info_all["rows"] <= b:
        raise ScenarioError(f"the log has {info_all['rows']} rows, not more than the burn-in of {b} steps "
                            f"(the observer's initial error decays in that time); give a longer log or --burn-in")
    detections = pd.concat(parts, ignore_index=True)
    isolated = None
    if first is not None:
        # The decision named in the most alarms after the first (the first alone when it is the only
        # one): a fault, "unknown" (in no faulty set) or "ambiguous" (in several, or a tie).
        counts = sorted((named or {first_label: 1}).items(), key=lambda kv: -kv[1])
        isolated = str(counts[0][0]) if len(counts) == 1 or counts[0][1] > counts[1][1] else "ambiguous"
    summary = {"scenario": sc.name, "alpha": sc.alpha, "confidence_set": sc.confidence_set, "steps": int(info_all["rows"]),
               "first_alarm": first, "alarms": alarms, "alarm_steps": alarm_runs,
               "isolated": isolated, "isolation": isolation, "persistence": str(rule), "burn_in": b,
               "burn_in_rule": ("given" if burn_in is not None else
                                f"steps until rho(A - L C)^k < {BURN_IN_DECAY:g}, rho = {model.spectral_radius:.4g}"
                                if e0_radius is None else
                                f"steps until an initial error within +-{e0_radius:g} moves the residual by less "
                                f"than {BURN_IN_FRACTION:g} of R's smallest half-width"),
               "missing": info_all["missing"], "missing_rule": missing, "extra_columns": info_all["extra_columns"],
               "provenance": provenance(scenario_path=sc.path, model=model, command=command)}
    return Detection(sc, detections, summary, x, state)
