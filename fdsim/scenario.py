"""Scenario files (TOML): the boundary where user input becomes a validated model.

A scenario file has the tables ``[plant]``, ``[observer]``, ``[bounded]``,
``[gaussian]``, ``[analysis]``, ``[simulation]``, ``[comparison]``, an optional
array ``[[faults]]`` and an optional ``[truth]`` (a model mismatch for the
simulator, :mod:`fdsim.truth`).  See ``scenarios/manipulator.toml`` for a commented example.
Every value is checked here; errors name the field (``plant.C``), what was
expected and what was found.
"""
from __future__ import annotations

import tomllib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from fdsim import tolerances as tol
from fdsim.choices import DISTURBANCES, INITS, METHODS, MODES
from fdsim._validate import as_choice, as_float, as_int, as_matrix, as_vector, check_keys
from fdsim.errors import ScenarioError
from fdsim.analysis.gaussian import CONFIDENCE_SETS
from fdsim.analysis.mdf import FAULT_KINDS
from fdsim.model import Model, make_model
from fdsim.sets.zonotope import Zonotope
from fdsim.stats import AUTO_FIRST_RUNS, AUTO_MAX_RUNS
from fdsim.truth import Truth, truth_from_table

FAULT_UNITS = ("mdf", "absolute")

_TABLES = {
    "plant": ("A", "B", "C", "G", "P", "K"),
    "observer": ("L",),
    "bounded": ("E_z", "F_z", "W_z", "V_z"),
    "gaussian": ("E_g", "F_g", "w_mean", "Q_w", "v_mean", "Q_v"),
    "analysis": ("alpha", "confidence_set", "mrpi_rtol", "mdf_method"),
    "simulation": ("runs", "steps", "seed", "onset", "disturbance", "init", "mode", "magnitudes",
                   "u_ref", "jobs", "level", "max_runs"),
    "comparison": ("methods", "kappa"),
    "reference": ("source", "mdf"),
    "units": ("outputs", "faults"),
}
_TOP = ("name", "description", *_TABLES, "faults", "truth")
_SET_KEYS = ("radius", "center", "generators")
_FAULT_KEYS = ("kind", "index", "magnitude", "unit")


@dataclass(frozen=True)
class FaultSpec:
    """A single step fault: ``kind`` actuator/sensor, 1-based ``index``,
    ``magnitude`` in ``unit`` (``mdf``: multiples of that fault's MDF)."""

    kind: str
    index: int
    magnitude: float = 1.0
    unit: str = "mdf"

    @property
    def label(self) -> str:
        return f"{'f' if self.kind == 'actuator' else 's'}{self.index}"


@dataclass(frozen=True)
class SimulationSettings:
    runs: int = 20_000
    steps: int = 100
    seed: int = 0
    onset: int = 10
    disturbance: tuple[str, ...] = DISTURBANCES
    init: str = "stationary"
    mode: str = "error"
    magnitudes: tuple[float, ...] = (0.25, 0.5, 0.75, 1.0, 1.25, 1.5, 2.0)
    u_ref: tuple[float, ...] | None = None
    jobs: int = 2
    level: float = 0.99
    #: ``runs = "auto"``: ``runs`` is the first round and this the cap (None: fixed runs).
    max_runs: int | None = None


@dataclass(frozen=True)
class ComparisonSettings:
    methods: tuple[str, ...] = METHODS
    kappa: float = 3.0


@dataclass(frozen=True, eq=False)
class Scenario:
    """A validated scenario file: the model, the analysis, simulation and
    comparison settings, the faults and the published reference values.

    Examples
    --------
    >>> import fdsim
    >>> sc = fdsim.load_scenario("manipulator")
    >>> sc.name, sc.system.n_y, [f.label for f in sc.all_faults()][:2]
    ('manipulator', 2, ['f1', 'f2'])
    """

    name: str
    description: str
    model: Model
    alpha: float
    confidence_set: str = "paper"
    mrpi_rtol: float = tol.MRPI_RTOL
    mdf_method: str = "auto"
    simulation: SimulationSettings = field(default_factory=SimulationSettings)
    comparison: ComparisonSettings = field(default_factory=ComparisonSettings)
    faults: tuple[FaultSpec, ...] = ()
    reference_source: str = ""
    reference_mdf: dict[str, float] = field(default_factory=dict)
    path: Path | None = None
    #: Model mismatch of the optional ``[truth]`` table (:class:`fdsim.truth.Truth`).
    truth: Truth | None = None
    output_units: tuple[str, ...] | None = None
    fault_units: dict[str, str] = field(default_factory=dict)

    @property
    def system(self):
        """The scenario's :class:`fdsim.System` (its model, name and units)."""
        from fdsim.system import System

        return System.from_model(self.model, name=self.name, output_units=self.output_units,
                                 fault_units=self.fault_units)

    def all_faults(self) -> tuple[FaultSpec, ...]:
        """The faults to simulate: those listed, or every fault at 1 x MDF."""
        if self.faults:
            return self.faults
        return tuple(FaultSpec(k, i) for k in FAULT_KINDS for i in range(1, self.model.n_faults[k] + 1))


def _set(value, name: str, dim: int) -> Zonotope:
    """A bounded set: ``{radius = r}`` (box, scalar or vector) or ``{center, generators}``."""
    if not isinstance(value, dict):
        raise ScenarioError(f"{name} must be a table {{radius = ...}} or {{center = ..., generators = ...}}, got {value!r}")
    check_keys(value, _SET_KEYS, name)
    if "radius" in value:
        if "generators" in value:
            raise ScenarioError(f"{name} must give either radius or generators, got both")
        r = value["radius"]
        r = np.full(dim, as_float(r, f"{name}.radius")) if np.isscalar(r) else as_vector(r, f"{name}.radius", dim)
        if np.any(r < 0):
            raise ScenarioError(f"{name}.radius must be >= 0, got {r[r < 0][0]:g}")
        c = as_vector(value.get("center", np.zeros(dim)), f"{name}.center", dim)
        return Zonotope(c, np.diag(r))
    if "generators" not in value:
        raise ScenarioError(f"{name} must give radius or generators, got neither")
    H = as_matrix(value["generators"], f"{name}.generators", (dim, None), f"{dim} x number of generators")
    c = as_vector(value.get("center", np.zeros(dim)), f"{name}.center", dim)
    return Zonotope(c, H)


def _need(table: dict, key: str, where: str):
    if key not in table:
        raise ScenarioError(f"missing {where}.{key}")
    return table[key]


def _table(doc: dict, name: str) -> dict:
    t = doc.get(name, {})
    if not isinstance(t, dict):
        raise ScenarioError(f"{name} must be a table, got {type(t).__name__}")
    check_keys(t, _TABLES[name], name)
    return t


def _str_list(value, name: str, choices) -> tuple[str, ...]:
    items = [value] if isinstance(value, str) else value
    if not isinstance(items, list) or not items:
        raise ScenarioError(f"{name} must be a name or a non-empty list of names, got {value!r}")
    return tuple(as_choice(v, f"{name}", choices) for v in items)


def scenario_from_dict(doc: dict, name: str = "scenario", path: Path | None = None) -> Scenario:
    """Validate a parsed scenario document."""
    check_keys(doc, _TOP, "")
    plant, obs, bnd, gau = (_table(doc, k) for k in ("plant", "observer", "bounded", "gaussian"))
    ana, sim, cmp_ = (_table(doc, k) for k in ("analysis", "simulation", "comparison"))
    A = as_matrix(_need(plant, "A", "plant"), "plant.A", (None, None))
    E_z = _need(bnd, "E_z", "bounded")
    F_z = _need(bnd, "F_z", "bounded")
    E_z_arr = as_matrix(E_z, "bounded.E_z", (A.shape[0], None), "n_x x n_wz")
    C_arr = as_matrix(_need(plant, "C", "plant"), "plant.C", (None, A.shape[0]), "n_y x n_x")
    F_z_arr = as_matrix(F_z, "bounded.F_z", (C_arr.shape[0], None), "n_y x n_vz")
    W_z = _set(_need(bnd, "W_z", "bounded"), "bounded.W_z", E_z_arr.shape[1])
    V_z = _set(_need(bnd, "V_z", "bounded"), "bounded.V_z", F_z_arr.shape[1])
    prefix = {k: f"plant.{k}" for k in _TABLES["plant"]}
    prefix |= {"L": "observer.L"} | {k: f"bounded.{k}" for k in _TABLES["bounded"]}
    prefix |= {k: f"gaussian.{k}" for k in _TABLES["gaussian"]}
    model = make_model(
        A=A, B=plant.get("B"), C=C_arr, G=plant.get("G"), P=plant.get("P"), K=plant.get("K"),
        L=_need(obs, "L", "observer"), E_z=E_z_arr, F_z=F_z_arr, W_z=W_z, V_z=V_z,
        E_g=_need(gau, "E_g", "gaussian"), F_g=_need(gau, "F_g", "gaussian"),
        Q_w=_need(gau, "Q_w", "gaussian"), Q_v=_need(gau, "Q_v", "gaussian"),
        w_mean=gau.get("w_mean"), v_mean=gau.get("v_mean"), prefix=prefix,
    )
    alpha = as_float(_need(ana, "alpha", "analysis"), "analysis.alpha", low=0, high=1, low_open=True, high_open=True)
    conf = as_choice(ana.get("confidence_set", "paper"), "analysis.confidence_set", CONFIDENCE_SETS)
    rtol = as_float(ana.get("mrpi_rtol", tol.MRPI_RTOL), "analysis.mrpi_rtol", low=0, high=1, low_open=True, high_open=True)
    mdf_method = as_choice(ana.get("mdf_method", "auto"), "analysis.mdf_method", ("auto", "facets", "lp"))

    d = SimulationSettings()
    steps = as_int(sim.get("steps", d.steps), "simulation.steps", low=1)
    onset = as_int(sim.get("onset", d.onset), "simulation.onset", low=0)
    if steps <= onset:
        raise ScenarioError(f"simulation.steps must be after the fault onset ({onset}), got {steps}")
    mags = sim.get("magnitudes", list(d.magnitudes))
    if not isinstance(mags, list) or not mags:
        raise ScenarioError(f"simulation.magnitudes must be a non-empty list of numbers, got {mags!r}")
    runs, max_runs = sim.get("runs", d.runs), None
    if "max_runs" in sim:
        max_runs = as_int(sim["max_runs"], "simulation.max_runs", low=1)
    if runs == "auto":
        max_runs = max_runs or AUTO_MAX_RUNS
        runs = min(AUTO_FIRST_RUNS, max_runs)
    elif max_runs is not None:
        raise ScenarioError(f"simulation.max_runs needs runs = \"auto\", got runs = {runs!r}")
    elif isinstance(runs, str):
        raise ScenarioError(f"simulation.runs must be an integer or \"auto\", got {runs!r}")
    else:
        runs = as_int(runs, "simulation.runs", low=1)
    settings = SimulationSettings(max_runs=max_runs,
        runs=runs,
        steps=steps,
        seed=as_int(sim.get("seed", d.seed), "simulation.seed", low=0),
        onset=onset,
        disturbance=_str_list(sim.get("disturbance", list(d.disturbance)), "simulation.disturbance", DISTURBANCES),
        init=as_choice(sim.get("init", d.init), "simulation.init", INITS),
        mode=as_choice(sim.get("mode", d.mode), "simulation.mode", MODES),
        magnitudes=tuple(as_float(m, "simulation.magnitudes", low=0) for m in mags),
        u_ref=None if "u_ref" not in sim else tuple(as_vector(sim["u_ref"], "simulation.u_ref", model.B.shape[1])),
        jobs=as_int(sim.get("jobs", d.jobs), "simulation.jobs", low=1),
        level=as_float(sim.get("level", d.level), "simulation.level", low=0, high=1, low_open=True, high_open=True),
    )
    dc = ComparisonSettings()
    comparison = ComparisonSettings(
        methods=_str_list(cmp_.get("methods", list(dc.methods)), "comparison.methods", METHODS),
        kappa=as_float(cmp_.get("kappa", dc.kappa), "comparison.kappa", low=0, low_open=True),
    )
    faults = []
    raw = doc.get("faults", [])
    if not isinstance(raw, list):
        raise ScenarioError("faults must be an array of tables [[faults]]")
    for j, f in enumerate(raw, start=1):
        where = f"faults[{j}]"
        if not isinstance(f, dict):
            raise ScenarioError(f"{where} must be a table, got {f!r}")
        check_keys(f, _FAULT_KEYS, where)
        kind = as_choice(_need(f, "kind", where), f"{where}.kind", FAULT_KINDS)
        n = model.n_faults[kind]
        idx = as_int(_need(f, "index", where), f"{where}.index", low=1)
        if idx > n:
            col = "G" if kind == "actuator" else "P"
            raise ScenarioError(f"{where}.index must be in 1..{n} (columns of plant.{col}), got {idx}")
        faults.append(FaultSpec(kind, idx,
                                as_float(f.get("magnitude", 1.0), f"{where}.magnitude", low=0),
                                as_choice(f.get("unit", "mdf"), f"{where}.unit", FAULT_UNITS)))
    ref = _table(doc, "reference")
    ref_mdf = ref.get("mdf", {})
    if not isinstance(ref_mdf, dict):
        raise ScenarioError(f"reference.mdf must be a table {{f1 = ..., s1 = ...}}, got {ref_mdf!r}")
    labels = [f"f{i}" for i in range(1, model.n_faults["actuator"] + 1)]
    labels += [f"s{i}" for i in range(1, model.n_faults["sensor"] + 1)]
    check_keys(ref_mdf, labels, "reference.mdf")
    ref_mdf = {k: as_float(v, f"reference.mdf.{k}", low=0) for k, v in ref_mdf.items()}
    units = _table(doc, "units")
    out_units = units.get("outputs")
    if out_units is not None:
        if not isinstance(out_units, list) or len(out_units) != model.n_y or \
                not all(isinstance(u, str) for u in out_units):
            raise ScenarioError(f"units.outputs must be a list of {model.n_y} strings (one per output), "
                                f"got {out_units!r}")
        out_units = tuple(out_units)
    fault_units = units.get("faults", {})
    if not isinstance(fault_units, dict):
        raise ScenarioError(f"units.faults must be a table {{f1 = \"...\", s1 = \"...\"}}, got {fault_units!r}")
    check_keys(fault_units, labels, "units.faults")
    for k, v in fault_units.items():
        if not isinstance(v, str):
            raise ScenarioError(f"units.faults.{k} must be a string, got {v!r}")
    nm = doc.get("name", name)
    if not isinstance(nm, str) or not nm or any(ch in nm for ch in "/\\"):
        raise ScenarioError(f"name must be a non-empty string without path separators, got {nm!r}")
    return Scenario(name=nm, description=str(doc.get("description", "")), model=model, alpha=alpha,
                    confidence_set=conf, mrpi_rtol=rtol, mdf_method=mdf_method, simulation=settings,
                    comparison=comparison, faults=tuple(faults),
                    reference_source=str(ref.get("source", "")), reference_mdf=ref_mdf, path=path,
                    truth=truth_from_table(doc.get("truth"), model),
                    output_units=out_units, fault_units=dict(fault_units))


def load_scenario(path: str | Path) -> Scenario:
    """Read and validate a scenario file, given by path or by shipped name.

    Parameters
    ----------
    path : str or Path
        A TOML file, or the name of a shipped scenario (``"manipulator"``,
        ``"vehicle"``; see :mod:`fdsim.shipped`).

    Returns
    -------
    Scenario
        The validated scenario; ``.system`` is its :class:`fdsim.System`.

    Examples
    --------
    >>> import fdsim
    >>> sc = fdsim.load_scenario("vehicle")
    >>> sc.name, sc.alpha, sc.system.n_y
    ('vehicle', 0.05, 2)
    """
    from fdsim.shipped import resolve_scenario

    path = resolve_scenario(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise ScenarioError(f"cannot read scenario {path}: {exc.strerror}") from None
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"{path.name}: malformed TOML: {exc}") from None
    return scenario_from_dict(doc, name=path.stem, path=path)
