"""Scenario files (TOML): the boundary where user input becomes a validated model.

A scenario file has the tables ``[plant]``, ``[observer]``, ``[bounded]``,
``[gaussian]``, ``[analysis]``, ``[simulation]``, ``[comparison]``, an optional
array ``[[faults]]`` and an optional ``[truth]`` (a model mismatch for the
simulator, :mod:`fdsim.model.truth`).  See ``scenarios/manipulator.toml`` for a commented example.
Every value is checked here; errors name the field (``plant.C``), what was
expected and what was found.
"""
from __future__ import annotations

import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from fdsim import tolerances as tol
from fdsim.choices import CONFIDENCE_SETS, FAULT_KINDS, METHODS
from fdsim.errors import ScenarioError
from fdsim.model.checks import as_choice, as_float, as_int, as_matrix, as_set, as_vector, check_keys
from fdsim.model.config import StudyConfig, check_alpha, config_from_tables
from fdsim.model.initial import make_initial
from fdsim.model.linear import Model, make_model
from fdsim.model.shipped import resolve_scenario
from fdsim.model.system import System
from fdsim.model.truth import Truth, truth_from_table

FAULT_UNITS = ("mdf", "absolute")
MRPI_MAX_TERMS = tol.MRPI_MAX_TERMS

_TABLES = {
    "plant": ("A", "B", "C", "G", "P", "K"),
    "observer": ("L",),
    "bounded": ("E_z", "F_z", "W_z", "V_z"),
    "gaussian": ("E_g", "F_g", "w_mean", "Q_w", "v_mean", "Q_v"),
    "analysis": ("alpha", "confidence_set", "mrpi_rtol", "mrpi_max_terms", "mdf_method"),
    "simulation": ("runs", "steps", "seed", "onset", "disturbance", "init", "mode", "magnitudes",
                   "u_ref", "jobs", "level", "max_runs", "magnitude", "power", "power_runs", "estimator",
                   "scheduler", "isolation", "horizon", "beta", "persistence"),
    "comparison": ("methods", "kappa", "paper_claim"),
    "reference": ("source", "mdf"),
    "units": ("outputs", "faults"),
    "signals": ("inputs", "outputs"),
    "initial": ("E_0", "mean", "covariance"),
}
_TOP = ("name", "description", *_TABLES, "faults", "truth")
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
        """Short name of the fault: ``f<index>`` (actuator) or ``s<index>`` (sensor)."""
        return f"{'f' if self.kind == 'actuator' else 's'}{self.index}"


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
    mrpi_max_terms: int = MRPI_MAX_TERMS
    #: The study settings of ``[simulation]``, ``[comparison]`` and ``[truth]``.
    config: StudyConfig = field(default_factory=lambda: StudyConfig(methods=METHODS[:3]))
    faults: tuple[FaultSpec, ...] = ()
    reference_source: str = ""
    reference_mdf: dict[str, float] = field(default_factory=dict)
    path: Path | None = None
    #: ``simulation.init = "given"``: the initial law of ``[initial]`` (fdsim.analysis.transient.InitialLaw).
    initial: object = None
    output_units: tuple[str, ...] | None = None
    fault_units: dict[str, str] = field(default_factory=dict)
    #: ``[signals]``: the names of the inputs and the outputs (the columns of a log), or ``None``.
    input_names: tuple[str, ...] | None = None
    output_names: tuple[str, ...] | None = None
    #: ``[comparison] paper_claim``: the paper states its comparison claim (Section 6.2)
    #: for this system; otherwise the comparison is measured and reported, not judged.
    paper_claim: bool = False

    @property
    def simulation(self) -> StudyConfig:
        """The ``[simulation]`` settings: a view of :attr:`config`."""
        return self.config

    @property
    def comparison(self) -> StudyConfig:
        """The ``[comparison]`` settings (``methods``, ``kappa``): a view of :attr:`config`."""
        return self.config

    @property
    def truth(self) -> Truth | None:
        """The model mismatch of the optional ``[truth]`` table (:class:`fdsim.model.truth.Truth`)."""
        return self.config.truth

    @property
    def system(self):
        """The scenario's :class:`fdsim.System` (its model, name and units)."""

        return System.from_model(self.model, name=self.name, output_units=self.output_units,
                                 fault_units=self.fault_units)

    def signal_names(self) -> dict[str, str]:
        """The scenario's name of each signal it names: ``{"u1": ..., "y1": ...}`` (``[signals]``)."""
        out = {}
        for prefix, names in (("u", self.input_names), ("y", self.output_names)):
            out |= {f"{prefix}{i}": n for i, n in enumerate(names or (), start=1)}
        return out

    def all_faults(self) -> tuple[FaultSpec, ...]:
        """The faults to simulate: those listed, or every fault at 1 x MDF."""
        if self.faults:
            return self.faults
        return tuple(FaultSpec(k, i) for k in FAULT_KINDS for i in range(1, self.model.n_faults[k] + 1))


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


#: Limits of the settings that size a run (and its memory), and of the name.
MAX_NAME = 100
#: A scenario file larger than this is not a scenario file.
MAX_FILE_BYTES = 64 * 2**20
_UNSAFE_NAME_CHARS = set('/\\:*?"<>|')


def check_name(nm) -> str:
    """A scenario name is a folder name inside the results folder: 1 to
    :data:`MAX_NAME` printable characters, no path separator or character that
    some file systems reserve, not ``.``, ``..`` or hidden (leading ``.``), and no
    space at either end."""
    rule = (f"name must be a safe folder name (1-{MAX_NAME} printable characters, no / \\ : * ? \" < > |, "
            f"not starting with '.', no space at either end)")
    if not isinstance(nm, str):
        raise ScenarioError(f"{rule}, got {nm!r}"[:300])
    if (not nm or len(nm) > MAX_NAME or nm.startswith(".") or nm != nm.strip() or not nm.isprintable()
            or _UNSAFE_NAME_CHARS & set(nm)):
        shown = nm if len(nm) <= 40 else nm[:40] + "..."
        raise ScenarioError(f"{rule}, got {shown!r} ({len(nm)} characters)")
    return nm


def _text(value, name: str) -> str:
    if not isinstance(value, str):
        raise ScenarioError(f"{name} must be a string, got {value!r}"[:300])
    return value


def _model(doc: dict) -> Model:
    plant, obs, bnd, gau = (_table(doc, k) for k in ("plant", "observer", "bounded", "gaussian"))
    A = as_matrix(_need(plant, "A", "plant"), "plant.A", (None, None))
    E_z = _need(bnd, "E_z", "bounded")
    F_z = _need(bnd, "F_z", "bounded")
    E_z_arr = as_matrix(E_z, "bounded.E_z", (A.shape[0], None), "n_x x n_wz")
    C_arr = as_matrix(_need(plant, "C", "plant"), "plant.C", (None, A.shape[0]), "n_y x n_x")
    F_z_arr = as_matrix(F_z, "bounded.F_z", (C_arr.shape[0], None), "n_y x n_vz")
    W_z = as_set(_need(bnd, "W_z", "bounded"), "bounded.W_z", E_z_arr.shape[1])
    V_z = as_set(_need(bnd, "V_z", "bounded"), "bounded.V_z", F_z_arr.shape[1])
    prefix = {k: f"plant.{k}" for k in _TABLES["plant"]}
    prefix |= {"L": "observer.L"} | {k: f"bounded.{k}" for k in _TABLES["bounded"]}
    prefix |= {k: f"gaussian.{k}" for k in _TABLES["gaussian"]}
    return make_model(
        A=A, B=plant.get("B"), C=C_arr, G=plant.get("G"), P=plant.get("P"), K=plant.get("K"),
        L=_need(obs, "L", "observer"), E_z=E_z_arr, F_z=F_z_arr, W_z=W_z, V_z=V_z,
        E_g=_need(gau, "E_g", "gaussian"), F_g=_need(gau, "F_g", "gaussian"),
        Q_w=_need(gau, "Q_w", "gaussian"), Q_v=_need(gau, "Q_v", "gaussian"),
        w_mean=gau.get("w_mean"), v_mean=gau.get("v_mean"), prefix=prefix,
    )


def _analysis(ana: dict) -> dict:
    """The keyword arguments of :class:`Scenario` from ``[analysis]``."""
    return dict(
        alpha=check_alpha(_need(ana, "alpha", "analysis"), "analysis.alpha"),
        confidence_set=as_choice(ana.get("confidence_set", "paper"), "analysis.confidence_set", CONFIDENCE_SETS),
        mrpi_rtol=as_float(ana.get("mrpi_rtol", tol.MRPI_RTOL), "analysis.mrpi_rtol", low=0, high=1,
                           low_open=True, high_open=True),
        mrpi_max_terms=as_int(ana.get("mrpi_max_terms", MRPI_MAX_TERMS), "analysis.mrpi_max_terms", low=1,
                              high=10**7),
        mdf_method=as_choice(ana.get("mdf_method", "auto"), "analysis.mdf_method", ("auto", "facets", "lp")),
    )


def _study(sim: dict, cmp_: dict, truth, model: Model) -> StudyConfig:
    """``[simulation]``, ``[comparison]`` and ``[truth]`` as the scenario's :class:`StudyConfig`."""
    if "u_ref" in sim:
        sim = {**sim, "u_ref": as_vector(sim["u_ref"], "simulation.u_ref", model.B.shape[1])}
    return config_from_tables(sim, cmp_, truth)


def _faults(raw, model: Model) -> tuple[FaultSpec, ...]:
    faults = []
    if not isinstance(raw, list):
        raise ScenarioError("faults must be an array of tables [[faults]]")
    for j, f in enumerate(raw, start=1):
        where = f"faults[{j}]"
        if not isinstance(f, dict):
            raise ScenarioError(f"{where} must be a table, got {f!r}"[:300])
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
    return tuple(faults)


def _reference(ref: dict, model: Model) -> dict:
    ref_mdf = ref.get("mdf", {})
    if not isinstance(ref_mdf, dict):
        raise ScenarioError(f"reference.mdf must be a table {{f1 = ..., s1 = ...}}, got {ref_mdf!r}"[:300])
    labels = [f"f{i}" for i in range(1, model.n_faults["actuator"] + 1)]
    labels += [f"s{i}" for i in range(1, model.n_faults["sensor"] + 1)]
    check_keys(ref_mdf, labels, "reference.mdf")
    return dict(reference_source=_text(ref.get("source", ""), "reference.source"),
                reference_mdf={k: as_float(v, f"reference.mdf.{k}", low=0) for k, v in ref_mdf.items()})


#: Column names of a log that are not signals (``fdsim simulate``).
RESERVED_COLUMNS = ("k", "fault", "magnitude")


def _signals(doc: dict, model: Model) -> dict:
    """The optional ``[signals]`` table: ``inputs`` and ``outputs``, the names of the
    columns of a log (``fdsim simulate`` writes them, ``fdsim detect`` expects them)."""
    table = _table(doc, "signals")
    out, seen = {}, {}
    for key, n, what in (("inputs", model.B.shape[1], "input"), ("outputs", model.n_y, "output")):
        names = table.get(key)
        if names is None:
            out[f"{key[:-1]}_names"] = None
            continue
        rule = (f"signals.{key} must be a list of {n} names (one per {what}; distinct, not k, fault or magnitude, "
                f"no comma, quote or space at either end)")
        if not isinstance(names, list) or len(names) != n or not all(isinstance(x, str) for x in names):
            raise ScenarioError(f"{rule}, got {names!r}"[:300])
        for x in names:
            if (not x or x != x.strip() or not x.isprintable() or set(x) & set(',"\'') or x in RESERVED_COLUMNS
                    or x in seen):
                again = f" (also in signals.{seen[x]})" if x in seen else ""
                raise ScenarioError(f"{rule}, got {x!r}{again}"[:300])
            seen[x] = key
        out[f"{key[:-1]}_names"] = tuple(names)
    return out


def _units(doc: dict, model: Model) -> dict:
    """The optional ``[units]`` table: axis labels for outputs and faults."""
    labels = [f"f{i}" for i in range(1, model.n_faults["actuator"] + 1)]
    labels += [f"s{i}" for i in range(1, model.n_faults["sensor"] + 1)]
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
    return dict(output_units=out_units, fault_units=dict(fault_units))


def scenario_from_dict(doc: dict, name: str = "scenario", path: Path | None = None) -> Scenario:
    """Validate a parsed scenario document.

    One helper per table (``_model``, ``_analysis``, ``_simulation``, ...): a new
    table is a new entry of ``_TABLES`` and one more helper.
    """
    if not isinstance(doc, dict):
        raise ScenarioError(f"a scenario must be a table of tables, got {type(doc).__name__}")
    check_keys(doc, _TOP, "")
    nm = check_name(doc.get("name", name))
    ana, sim, cmp_ = (_table(doc, k) for k in ("analysis", "simulation", "comparison"))
    model = _model(doc)
    claimed = cmp_.get("paper_claim", False)
    if not isinstance(claimed, bool):
        raise ScenarioError(f"comparison.paper_claim must be true or false, got {claimed!r}"[:300])
    cmp_ = {k: v for k, v in cmp_.items() if k != "paper_claim"}
    settings = _study(sim, cmp_, truth_from_table(doc.get("truth"), model), model)
    return Scenario(name=nm, description=_text(doc.get("description", ""), "description"), model=model,
                    **_analysis(ana), config=settings,
                    faults=_faults(doc.get("faults", []), model), **_reference(_table(doc, "reference"), model),
                    path=path, **_units(doc, model), **_signals(doc, model),
                    initial=_initial(doc, model, settings.init),
                    paper_claim=claimed)


def _initial(doc: dict, model: Model, init: str):
    """``[initial]``, the law that ``simulation.init = "given"`` (or ``--init given``)
    draws the initial error from: ``E_0`` a set like ``W_z``
    (the bounded part of the initial error), ``mean`` and ``covariance`` of its
    Gaussian part (default 0).  See fdsim.analysis.transient."""
    if "initial" not in doc:
        if init == "given":
            raise ScenarioError('simulation.init = "given" needs a table [initial] with E_0 (and optionally '
                                'mean, covariance), got none')
        return None

    t = _table(doc, "initial")
    E0 = as_set(_need(t, "E_0", "initial"), "initial.E_0", model.n_x)
    return make_initial(model, E0, t.get("mean"), t.get("covariance"))


def load_scenario(path: str | Path) -> Scenario:
    """Read and validate a scenario file, given by path or by shipped name.

    Parameters
    ----------
    path : str or Path
        A TOML file, or the name of a shipped scenario (``"manipulator"``,
        ``"vehicle"``; see :mod:`fdsim.model.shipped`).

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

    path = resolve_scenario(path)
    try:
        with open(path, "rb") as fh:
            data = fh.read(MAX_FILE_BYTES + 1)
    except OSError as exc:
        raise ScenarioError(f"cannot read scenario {path}: {exc.strerror or exc}") from None
    if len(data) > MAX_FILE_BYTES:
        raise ScenarioError(f"cannot read scenario {path}: larger than {MAX_FILE_BYTES // 2**20} MB, "
                            f"not a scenario file")
    if data.startswith(b"\xef\xbb\xbf"):              # a UTF-8 byte-order mark, as some editors write
        data = data[3:]
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = data.count(b"\n", 0, exc.start) + 1
        raise ScenarioError(f"cannot read scenario {path}: not UTF-8 text (byte 0x{data[exc.start]:02x} at "
                            f"line {line}, offset {exc.start}); a scenario is a UTF-8 TOML file") from None
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"{path.name}: malformed TOML: {str(exc).splitlines()[0] if str(exc) else exc}") from None
    except RecursionError:
        raise ScenarioError(f"{path.name}: malformed TOML: arrays or tables nested too deeply") from None
    return scenario_from_dict(doc, name=path.stem, path=path)


def as_scenario(system: Any, *, name: str | None = None, config: StudyConfig | None = None,
                alpha: float = 0.05, confidence_set: str = "paper") -> Scenario:
    """A :class:`~fdsim.model.scenario.Scenario` around a system defined in code
    (a scenario is returned as it is).  A system's study defaults to the hybrid
    detector alone.

    Examples
    --------
    >>> import fdsim
    >>> sc = as_scenario(fdsim.load_scenario("vehicle").system, alpha=0.01)
    >>> sc.name, sc.alpha, len(sc.all_faults()), sc.config.methods
    ('vehicle', 0.01, 4, ('hybrid',))
    """
    if isinstance(system, Scenario):
        return system
    if not hasattr(system, "A_cl"):
        raise ScenarioError(f"system must be a fdsim.System, a Model or a Scenario, got {type(system).__name__}")
    return Scenario(name=name or getattr(system, "name", "system"), description="", model=system, alpha=alpha,
                    confidence_set=confidence_set, config=config or StudyConfig())
