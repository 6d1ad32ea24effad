"""Observer gain design (Remark 5.4): a stabilising ``L`` that minimises the MDFs.

The MDFs of Theorem 5.3 depend on ``L`` through ``A_cl = A - L C``: the mRPI set
(7)-(8), the steady covariance (9b)-(10) and the fault directions (15)-(17).
:func:`design_gain` searches over the entries of ``L`` directly.

Objectives (``objective``), all relative to the scenario's gain ``L_0``:

``max-ratio`` (default)
    ``max_i MDF_i(L) / MDF_i(L_0)`` over every fault with a finite MDF at ``L_0``:
    no fault gets worse than the ratio, and the design improves the worst one.
``weighted-sum``
    ``sum_i w_i MDF_i(L) / MDF_i(L_0)`` with ``sum_i w_i = 1`` (equal weights by default).
``delay``
    ``max_i MDF_{d,i}(L) / MDF_{d,i}(L_0)``: the delay-MDF at step ``onset + d``
    (fdsim.analysis.transient, steady sets).

Constraints: ``rho(A - L C) <= rho_max`` (default 0.98) and optionally
``max_i MDF_{d,i}(L) / MDF_{d,i}(L_0) <= mdf_d_bound`` at ``d = mdf_d_delay``.

Optimiser.  ``scipy.optimize.minimize(method="Nelder-Mead", adaptive=True)`` over
the ``n_x n_y`` entries of ``L``, a derivative-free simplex method suited to an
objective that is a maximum of MDFs (not differentiable where two faults tie).
Constraints enter as a barrier: a candidate with ``rho > rho_max`` (or violating
the MDF_d bound) is given ``BARRIER * (1 + violation)``, far above any feasible
value, without its MDFs being computed.  Each start runs the simplex, then restarts it (a fresh simplex) at its end
point up to ``restarts`` times while that still gains.  Several starts (``L_0`` and seeded
perturbations of it, each shrunk until it satisfies the spectral-radius bound);
the best feasible end point is kept.  During the search the mRPI set uses the
looser ``search_rtol`` and, for two outputs, a fast evaluation of the same MDFs
(:func:`fast_residual_generators`, :func:`zonotope_norm_2d`: the polygon's
facets in ``O(m log m)``); the reported MDFs are those of
:func:`fdsim.analysis.core.analyse` at the scenario's ``mrpi_rtol``.

Trade-off.  A slower observer (``rho`` near 1) averages the noise over a longer
window, which shrinks ``R`` relative to the steady fault shift, so the steady MDF
favours ``rho -> 1``; but the fault's shift then builds up slowly, so the
delay-MDF at small ``d`` grows.  :func:`tradeoff` designs at several bounds on
``rho`` and reports both.
"""
from __future__ import annotations

import dataclasses
import math
import re
import time
from dataclasses import dataclass, field

import numpy as np
import pandas as pd
from scipy.optimize import minimize

from fdsim.analysis.core import analyse, with_analysis
from fdsim.analysis.gaussian import confidence_zonotope, steady_state
from fdsim.analysis.mdf import FAULT_KINDS, compute_mdf, difference_facets, fault_direction
from fdsim.analysis.transient import delay_directions, delay_mdf
from fdsim.errors import FdsimError, ScenarioError
from fdsim.model.scenario import as_scenario
from fdsim.sets.zonotope import Zonotope

from fdsim.choices import OBJECTIVES  # noqa: E402, F401  (re-exported)
#: Value given to infeasible candidates, times (1 + violation).
BARRIER = 1e6
#: Delays reported in the before/after table.
REPORT_DELAYS = (1, 2, 5, 10, 20)


@dataclass(frozen=True)
class DesignOptions:
    """Settings of :func:`design_gain` (module docstring).

    Examples
    --------
    >>> DesignOptions(objective="delay", delay=5).validate(n_faults=4).delay
    5
    >>> DesignOptions(rho_max=1.2).validate(n_faults=4)
    Traceback (most recent call last):
    ...
    fdsim.errors.ScenarioError: rho_max must be in (0, 1), got 1.2
    """

    objective: str = "max-ratio"
    rho_max: float = 0.98
    weights: tuple[float, ...] | None = None
    delay: int | None = None
    mdf_d_delay: int | None = None
    mdf_d_bound: float | None = None
    starts: int = 4
    seed: int = 0
    maxfev: int = 1500
    restarts: int = 2
    spread: float = 0.3
    search_rtol: float = 1e-3
    report_delays: tuple[int, ...] = REPORT_DELAYS

    def validate(self, n_faults: int) -> "DesignOptions":
        """Check the options for ``n_faults`` faults; return ``self`` or raise ``ScenarioError``."""
        if self.objective not in OBJECTIVES:
            raise ScenarioError(f"objective must be one of {', '.join(OBJECTIVES)}, got {self.objective!r}")
        if not (0 < self.rho_max < 1):
            raise ScenarioError(f"rho_max must be in (0, 1), got {self.rho_max}")
        if self.objective == "delay" and (self.delay is None or self.delay < 1):
            raise ScenarioError(f"objective 'delay' needs delay >= 1, got {self.delay}")
        if self.weights is not None:
            if len(self.weights) != n_faults:
                raise ScenarioError(f"weights must have one entry per fault ({n_faults}), got {len(self.weights)}")
            if any(not (math.isfinite(w) and w >= 0) for w in self.weights) or sum(self.weights) <= 0:
                raise ScenarioError(f"weights must be finite, >= 0 and not all 0, got {list(self.weights)}")
        if (self.mdf_d_bound is None) != (self.mdf_d_delay is None):
            raise ScenarioError("mdf_d_bound and mdf_d_delay go together: give both or neither")
        if self.mdf_d_delay is not None and (self.mdf_d_delay < 1 or not self.mdf_d_bound > 0):
            raise ScenarioError(f"mdf_d_delay must be >= 1 and mdf_d_bound > 0, got {self.mdf_d_delay}, "
                                f"{self.mdf_d_bound}")
        if self.starts < 1 or self.maxfev < 1:
            raise ScenarioError(f"starts and maxfev must be >= 1, got {self.starts}, {self.maxfev}")
        if not (0 < self.search_rtol < 1):
            raise ScenarioError(f"search_rtol must be in (0, 1), got {self.search_rtol}")
        return self


@dataclass(frozen=True)
class StartResult:
    """One start of the search: where it began and ended."""

    start: int
    value0: float
    value: float
    rho: float
    evaluations: int
    L: np.ndarray = field(repr=False)


@dataclass(frozen=True, eq=False)
class DesignResult:
    """The designed gain, the before/after MDFs and how the search went.

    ``mdf0``/``mdf``: steady MDF per fault label at ``L_0``/``L`` (at the
    scenario's mRPI precision).  ``mdf_d0``/``mdf_d``: label -> MDF_d for
    d in ``options.report_delays``.  ``value0``/``value``: the objective.
    """

    L0: np.ndarray
    L: np.ndarray
    rho0: float
    rho: float
    value0: float
    value: float
    mdf0: dict
    mdf: dict
    mdf_d0: dict
    mdf_d: dict
    options: DesignOptions
    starts: tuple[StartResult, ...]
    evaluations: int
    seconds: float

    def starts_frame(self) -> pd.DataFrame:
        """One row per start: its objective before and after, rho and evaluations."""
        return pd.DataFrame([{"start": r.start, "value_start": r.value0, "value": r.value, "rho": r.rho,
                              "evaluations": r.evaluations,
                              **{f"L_{i + 1}{j + 1}": r.L[i, j] for i in range(r.L.shape[0])
                                 for j in range(r.L.shape[1])}} for r in self.starts])

    def summary(self) -> dict:
        """A JSON-ready summary."""
        fin = lambda v: float(v) if np.isfinite(v) else None  # noqa: E731
        return {"objective": self.options.objective, "rho_max": self.options.rho_max,
                "L0": self.L0.tolist(), "L": self.L.tolist(), "rho0": self.rho0, "rho": self.rho,
                "value0": self.value0, "value": self.value, "feasible": self.feasible,
                "mdf0": {k: fin(v) for k, v in self.mdf0.items()}, "mdf": {k: fin(v) for k, v in self.mdf.items()},
                "report_delays": list(self.options.report_delays),
                "mdf_d0": {k: [fin(v) for v in vs] for k, vs in self.mdf_d0.items()},
                "mdf_d": {k: [fin(v) for v in vs] for k, vs in self.mdf_d.items()},
                "starts": len(self.starts), "evaluations": self.evaluations, "seconds": self.seconds}

    @property
    def feasible(self) -> bool:
        """Whether the designed gain meets ``rho <= rho_max`` and the objective is below the barrier."""
        return self.rho <= self.options.rho_max and self.value < BARRIER

    def to_frame(self) -> pd.DataFrame:
        """The before/after table: one row per fault, then one row for rho."""
        rows = []
        for lab in self.mdf0:
            row = {"quantity": f"mdf_{lab}", "before": self.mdf0[lab], "after": self.mdf[lab]}
            rows.append(row | {"ratio": _ratio(row["after"], row["before"])})
        for lab in self.mdf0:
            for j, d in enumerate(self.options.report_delays):
                b, a = self.mdf_d0[lab][j], self.mdf_d[lab][j]
                rows.append({"quantity": f"mdf_d{d}_{lab}", "before": b, "after": a, "ratio": _ratio(a, b)})
        rows.append({"quantity": "rho", "before": self.rho0, "after": self.rho, "ratio": self.rho / self.rho0})
        rows.append({"quantity": "objective", "before": self.value0, "after": self.value,
                     "ratio": _ratio(self.value, self.value0)})
        return pd.DataFrame(rows)


def _ratio(a, b):
    return a / b if (np.isfinite(a) and np.isfinite(b) and b > 0) else np.nan


def with_gain(model, L: np.ndarray):
    """``model`` with observer gain ``L`` (unchecked: the caller bounds ``rho``)."""
    L = np.array(L, dtype=float)
    L.setflags(write=False)
    return dataclasses.replace(model, L=L)


def spectral_radius(model, L: np.ndarray) -> float:
    """Spectral radius of ``A - L C``, the observer error dynamics with gain ``L``."""
    return float(np.max(np.abs(np.linalg.eigvals(model.A - L @ model.C))))


class _Objective:
    """The objective with its barrier; counts evaluations."""

    def __init__(self, sc, opts: DesignOptions, rtol: float, fast: bool = False):
        self.sc, self.opts, self.rtol, self.fast = sc, opts, rtol, fast
        self.model = sc.model
        self.shape = self.model.L.shape
        self.n_eval = 0
        base = self.mdfs(self.model.L)
        self.base_steady, self.base_delay, self.base_bound = base
        keep = np.isfinite(self.base_steady) & (self.base_steady > 0)
        if not keep.any():
            raise FdsimError("no fault has a finite MDF at the scenario's gain: nothing to design for")
        self.keep = keep
        w = np.ones(keep.size) if opts.weights is None else np.asarray(opts.weights, float)
        self.w = np.where(keep, w, 0.0) / np.where(keep, w, 0.0).sum()

    def mdfs(self, L):
        """(steady MDFs, MDF_d at the objective delay or None, at the bound delay or None)."""
        m = with_gain(self.model, L)
        if self.fast and m.n_y == 2 and self.sc.confidence_set != "calibrated":
            G = fast_residual_generators(m, self.sc.alpha, self.sc.confidence_set, self.rtol)
            if G is not None:
                return self._fast_mdfs(m, 2.0 * G)
        an = analyse(m, self.sc.alpha, self.sc.confidence_set, self.rtol,
                     "facets" if self.sc.mdf_method == "auto" else self.sc.mdf_method)
        steady = np.array([f.mdf for f in an.faults])
        out = [steady, None, None]
        for slot, d in ((1, self.opts.delay if self.opts.objective == "delay" else None), (2, self.opts.mdf_d_delay)):
            if d is not None:
                out[slot] = _mdf_at_delay(an, d)
        return tuple(out)

    def _fast_mdfs(self, m, D: np.ndarray):
        """The MDFs of :meth:`mdfs` as ``1 / ||lambda||_{R ⊕ -R}`` by :func:`zonotope_norm_2d`."""

        faults = [(k, i) for k in FAULT_KINDS for i in range(1, m.n_faults[k] + 1)]
        with np.errstate(divide="ignore"):
            out = [1.0 / zonotope_norm_2d(D, np.array([fault_direction(m, k, i) for k, i in faults])), None, None]
            for slot, d in ((1, self.opts.delay if self.opts.objective == "delay" else None),
                            (2, self.opts.mdf_d_delay)):
                if d is not None:
                    lam = np.array([delay_directions(m, k, i, d)[-1] for k, i in faults])
                    out[slot] = 1.0 / zonotope_norm_2d(D, lam)
        return tuple(out)

    def __call__(self, x) -> float:
        L = np.asarray(x, float).reshape(self.shape)
        rho = spectral_radius(self.model, L)
        if not rho <= self.opts.rho_max:
            return BARRIER * (1.0 + (rho - self.opts.rho_max))
        self.n_eval += 1
        try:
            steady, dl, bd = self.mdfs(L)
        except FdsimError:
            return BARRIER
        o = self.opts
        if bd is not None:
            viol = np.max(bd[self.keep] / self.base_bound[self.keep]) - o.mdf_d_bound
            if not viol <= 0:
                return BARRIER * (1.0 + (viol if np.isfinite(viol) else 1.0))
        if o.objective == "max-ratio":
            v = np.max(steady[self.keep] / self.base_steady[self.keep])
        elif o.objective == "weighted-sum":
            v = np.sum(self.w[self.keep] * steady[self.keep] / self.base_steady[self.keep])
        else:
            k = np.isfinite(self.base_delay) & (self.base_delay > 0)
            v = np.max(dl[k] / self.base_delay[k])
        return float(v) if np.isfinite(v) else BARRIER


def _mdf_at_delay(an, d: int) -> np.ndarray:
    """MDF_d of every fault at one delay, steady sets (fdsim.analysis.transient.delay_mdf for one d)."""

    facets, _ = difference_facets(an.R)
    out = []
    for f in an.faults:
        lam = delay_directions(an.model, f.kind, f.index, d)[-1]
        out.append(compute_mdf(an.R, lam, f.kind, f.index, facets=facets, method="facets").mdf)
    return np.array(out)


def _starts(model, opts: DesignOptions, rng: np.random.Generator) -> list[np.ndarray]:
    """``L_0``, then seeded perturbations ``L_0 + spread * max|L_0| * N(0, 1)``, each
    halved towards ``L_0`` until ``rho <= rho_max`` (dropped after 30 halvings)."""
    L0 = np.array(model.L, float)
    scale = max(float(np.abs(L0).max()), 1e-3)
    out = [L0]
    for _ in range(opts.starts - 1):
        dL = opts.spread * scale * rng.standard_normal(L0.shape)
        for _ in range(30):
            if spectral_radius(model, L0 + dL) <= opts.rho_max:
                out.append(L0 + dL)
                break
            dL = 0.5 * dL
    return out


def design_gain(sc, options: DesignOptions | None = None, progress=None) -> DesignResult:
    """Search a gain for scenario ``sc`` (module docstring); ``progress(start, value)``
    is called after each start."""
    n_faults = sum(sc.model.n_faults.values())
    opts = (options or DesignOptions()).validate(n_faults)
    t0 = time.perf_counter()
    model = sc.model
    rho0 = model.spectral_radius
    # A start outside the bound on rho gets barrier values that fall with rho, so the
    # simplex first moves into the feasible set.
    obj = _Objective(sc, opts, opts.search_rtol, fast=True)
    rng = np.random.default_rng(np.random.SeedSequence([int(opts.seed), 0x4C]))
    starts = []
    best_x, best_v = None, math.inf
    for j, L_start in enumerate(_starts(model, opts, rng)):
        x0 = L_start.ravel()
        v0 = obj(x0)
        n_before = obj.n_eval
        x, v = x0, v0
        for _ in range(1 + opts.restarts):
            # A simplex collapses early on a max of MDFs; a fresh simplex at the end point resumes it.
            res = minimize(obj, x, method="Nelder-Mead",
                           options={"maxfev": opts.maxfev, "xatol": 1e-6, "fatol": 1e-7, "adaptive": True})
            gained = v - float(res.fun)
            if res.fun < v:
                x, v = res.x, float(res.fun)
            if not gained > 1e-4 * abs(v):
                break
        L = x.reshape(model.L.shape)
        starts.append(StartResult(j, float(v0), v, spectral_radius(model, L), obj.n_eval - n_before, L))
        if v < best_v:
            best_x, best_v = x, v
        if progress:
            progress(j, v)
    L = best_x.reshape(model.L.shape)
    # Report at the scenario's own precision.
    exact = _Objective(sc, opts, sc.mrpi_rtol)
    value = exact(best_x)
    value0 = exact(model.L.ravel())
    labels = [f"{'f' if k == 'actuator' else 's'}{i}" for k in ("actuator", "sensor")
              for i in range(1, model.n_faults[k] + 1)]
    mdf0 = dict(zip(labels, exact.base_steady))
    an = analyse(with_gain(model, L), sc.alpha, sc.confidence_set, sc.mrpi_rtol, sc.mdf_method)
    an0 = analyse(model, sc.alpha, sc.confidence_set, sc.mrpi_rtol, sc.mdf_method)
    mdf = {f.label: f.mdf for f in an.faults}
    D = max(opts.report_delays)
    t_after, t_before = delay_mdf(an, D), delay_mdf(an0, D)
    pick = lambda t: {lab: [t.mdf(lab)[d - 1] for d in opts.report_delays] for lab in labels}  # noqa: E731
    return DesignResult(np.array(model.L), L, rho0, spectral_radius(model, L), value0, value, mdf0, mdf,
                        pick(t_before), pick(t_after), opts, tuple(starts), obj.n_eval + exact.n_eval,
                        time.perf_counter() - t0)


def tradeoff(sc, rho_bounds, options: DesignOptions | None = None, delays=(1, 2, 5, 10, 20, 50)) -> pd.DataFrame:
    """Design at each bound on ``rho`` and tabulate the steady MDF ratio and the
    delay-MDF of the designed gains (the trade-off of the module docstring)."""
    base = options or DesignOptions()
    rows = []
    an0 = analyse(sc.model, sc.alpha, sc.confidence_set, sc.mrpi_rtol, sc.mdf_method)
    t0 = delay_mdf(an0, max(delays))
    for rb in rho_bounds:
        res = design_gain(sc, dataclasses.replace(base, rho_max=float(rb), report_delays=tuple(delays)))
        for lab in res.mdf0:
            row = {"rho_max": float(rb), "rho": res.rho, "fault": lab, "mdf": res.mdf[lab],
                   "mdf_ratio": _ratio(res.mdf[lab], res.mdf0[lab])}
            for j, d in enumerate(delays):
                row[f"mdf_d{d}"] = res.mdf_d[lab][j]
                row[f"mdf_d{d}_ratio"] = _ratio(res.mdf_d[lab][j], t0.mdf(lab)[d - 1])
            rows.append(row)
    return pd.DataFrame(rows)


# ------------------------------------------------------------ scenario output
def settling_steps(model, rtol: float = 1e-3, cap: int = 100_000) -> int:
    """Smallest ``d`` after which every fault's residual shift stays within
    ``rtol`` (relative) of its steady value: the steps a run needs after the onset
    for the steady MDF to apply at its last step."""

    rho = float(np.max(np.abs(np.linalg.eigvals(model.A_cl))))
    D = int(min(cap, 50 + 3 * math.ceil(math.log(rtol) / math.log(max(rho, 1e-12)))))
    need = 1
    for kind in ("actuator", "sensor"):
        for i in range(1, model.n_faults[kind] + 1):
            lam = fault_direction(model, kind, i)
            nrm = float(np.linalg.norm(lam))
            if nrm == 0:
                continue
            err = np.linalg.norm(delay_directions(model, kind, i, D) - lam, axis=1) / nrm
            bad = np.nonzero(err > rtol)[0]
            need = max(need, int(bad[-1]) + 2 if bad.size else 1)
    return need


def designed_scenario(sc, res: DesignResult, name: str) -> str:
    """The text of ``sc``'s scenario file with the designed gain (see
    :func:`designed_scenario_text`); the horizon ``simulation.steps`` grows to
    ``onset + settling_steps`` when the slower observer needs it."""
    if sc.path is None:
        raise ScenarioError("the scenario has no file to rewrite (it was not loaded from one)")
    text = sc.path.read_text(encoding="utf-8")
    fmt = lambda d: ", ".join(f"{k} {v:.4g}" for k, v in d.items())  # noqa: E731
    L0 = np.array2string(res.L0, separator=", ", max_line_width=200).replace("\n", "")
    note = "\n".join([
        f"DESIGNED by fdsim design (objective {res.options.objective}, rho(A - L C) <= {res.options.rho_max:g}):",
        f"rho = {res.rho:.4f} (was {res.rho0:.4f}); steady MDFs {fmt(res.mdf)}",
        f"(with the original gain: {fmt(res.mdf0)}).",
        f"Original L = {L0}",
    ])
    need = sc.simulation.onset + settling_steps(with_gain(sc.model, res.L))
    return designed_scenario_text(text, res.L, name, note, steps=need if need > sc.simulation.steps else None)


def _matrix_toml(M: np.ndarray, indent: str) -> str:
    rows = [", ".join(repr(float(v)) for v in r) for r in np.asarray(M)]
    return "[[" + ("],\n" + indent + " [").join(rows) + "]]"


def designed_scenario_text(text: str, L: np.ndarray, name: str, note: str, steps: int | None = None) -> str:
    """The scenario file ``text`` with ``[observer] L`` replaced by ``L``, the
    top-level ``name`` set to ``name``, ``note`` (one comment block) above ``L``
    and, when ``steps`` is given, ``[simulation] steps`` set to it."""
    m = re.search(r"(?m)^\[observer\][^\n]*\n", text)
    if m is None:
        raise ScenarioError("scenario file has no [observer] table to rewrite")
    nxt = re.search(r"(?m)^\[", text[m.end():])
    sec_end = m.end() + (nxt.start() if nxt else len(text) - m.end())
    sec = text[m.end():sec_end]
    lm = re.search(r"(?m)^L\s*=\s*", sec)
    if lm is None:
        raise ScenarioError("scenario file has no observer.L to rewrite")
    i = lm.end()
    depth, j = 0, i
    while j < len(sec):
        depth += sec[j] == "["
        depth -= sec[j] == "]"
        j += 1
        if depth == 0:
            break
    comment = "".join(f"# {line}\n" if line else "#\n" for line in note.splitlines())
    new_sec = sec[:lm.start()] + comment + "L = " + _matrix_toml(L, "    ") + sec[j:]
    out = text[:m.end()] + new_sec + text[sec_end:]
    if steps is not None:
        sm = re.search(r"(?m)^\[simulation\][^\n]*\n", out)
        if sm is None:
            out += f"\n[simulation]\nsteps = {steps}\n"
        else:
            nxt = re.search(r"(?m)^\[", out[sm.end():])
            end = sm.end() + (nxt.start() if nxt else len(out) - sm.end())
            body = out[sm.end():end]
            line = f"steps = {steps}   # long enough for the designed observer's fault transient"
            body = re.sub(r"(?m)^steps\s*=.*$", line, body, count=1) if re.search(r"(?m)^steps\s*=", body) \
                else line + "\n" + body
            out = out[:sm.end()] + body + out[end:]
    if re.search(r"(?m)^name\s*=", out):
        out = re.sub(r'(?m)^name\s*=.*$', f'name = "{name}"', out, count=1)
    else:
        out = f'name = "{name}"\n' + out
    return out


# ---------------------------------------------------- fast MDF for the search
#: The search checks the mRPI contraction every this many terms (the analysis
#: checks every term; the outer approximation is valid either way).
CONTRACTION_STRIDE = 8


def zonotope_norm_2d(G: np.ndarray, X: np.ndarray) -> np.ndarray:
    """``||x||_Z`` for the centred planar zonotope ``Z = <0, G>`` and each row of ``X``.

    The polygon's edges are the generators sorted by angle (folded to the upper
    half-plane); edge ``j`` starts at ``v_j = -sum_i g_i + 2 sum_{i<j} g_i`` and has
    outward normal ``n_j = (g_j,y, -g_j,x)``, offset ``h_j = n_j . v_j``, so
    ``||x||_Z = max_j |n_j . x| / h_j`` (the facets of Lemma 2.1, in O(m log m)).
    """
    G = G[:, np.abs(G).sum(axis=0) > 0]
    flip = (G[1] < 0) | ((G[1] == 0) & (G[0] < 0))
    G = np.where(flip, -G, G)
    G = G[:, np.argsort(np.arctan2(G[1], G[0]), kind="stable")]
    starts = -G.sum(axis=1, keepdims=True) + 2.0 * (np.cumsum(G, axis=1) - G)
    N = np.stack([G[1], -G[0]])
    h = np.einsum("ij,ij->j", N, starts)
    ok = h > 0
    return np.max(np.abs(np.asarray(X, float) @ N[:, ok]) / h[ok], axis=1)


def fast_residual_generators(model, alpha: float, confidence_set: str, rtol: float) -> np.ndarray | None:
    """Generators of ``R`` (18a) in the residual space for the search: the mRPI
    outer approximation of Rakovic et al. (``(1 - a)^{-1} F_s``, contraction checked
    every :data:`CONTRACTION_STRIDE` terms), mapped by ``C``, with ``F_z V_z`` and
    ``R_g`` (Theorem 5.1).  ``None`` when ``W`` is not full-dimensional."""

    A_cl, C = model.A_cl, model.C
    H_W = np.hstack([model.E_z @ model.W_z.generators, -(model.L @ model.F_z) @ model.V_z.generators])
    n = A_cl.shape[0]
    if np.linalg.matrix_rank(H_W) < n:
        return None
    A_h, b_h = Zonotope(np.zeros(n), H_W).halfspaces()
    blocks, Ai = [], H_W
    a = math.inf
    for s in range(1, 20_001):
        blocks.append(C @ Ai)
        Ai = A_cl @ Ai
        if s % CONTRACTION_STRIDE == 0:
            a = float(np.max(np.abs(A_h @ Ai).sum(axis=1) / b_h))          # A^s W ⊆ a W
            if a < 1 and a / (1 - a) <= rtol:
                break
    if not a < 1:
        return None
    gss = steady_state(model)
    conf = confidence_zonotope(gss.mu, gss.Q, alpha, confidence_set)
    return np.hstack([np.hstack(blocks) / (1 - a), model.F_z @ model.V_z.generators, conf.set.generators])


def design(system, *, alpha: float | None = None, confidence_set: str | None = None, progress=None,
           **options) -> DesignResult:
    """Design an observer gain ``L`` that minimises the MDFs of ``system`` (``fdsim design``).

    ``system`` is a :class:`fdsim.System` or a scenario; ``alpha`` and
    ``confidence_set`` override its analysis (a system: 0.05, ``paper``); every other
    keyword is a field of :class:`DesignOptions` (``objective``, ``rho_max``,
    ``weights``, ``delay``, ``mdf_d_delay``, ``mdf_d_bound``, ``starts``, ``seed``, ...).

    Examples
    --------
    >>> import fdsim
    >>> res = fdsim.design(fdsim.load_scenario("vehicle").system, starts=1, maxfev=60, restarts=0)
    >>> res.rho < 0.98, res.value <= res.value0
    (True, True)
    """

    sc = with_analysis(as_scenario(system), alpha, confidence_set)
    unknown = sorted(set(options) - set(DesignOptions.__dataclass_fields__))
    if unknown:
        raise ScenarioError(f"unknown design option {unknown[0]!r}; expected one of "
                            f"{', '.join(DesignOptions.__dataclass_fields__)}")
    return design_gain(sc, DesignOptions(**options), progress=progress)
