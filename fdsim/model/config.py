"""One validated configuration of a study, whoever asks for it.

:class:`StudyConfig` holds every setting of a Monte Carlo validation: the
sampling (runs, or ``"auto"`` with a cap), the horizon and seed, the fault
onset, the bounded-disturbance models, the start and mode, the interval level,
the detectors, the fault magnitudes and the power curve, the model mismatch,
the estimator, the significance level and confidence set of the analysis, and
the workers.  It is built by one function per source:

* :func:`config_from_tables` from a scenario file's ``[simulation]`` and
  ``[comparison]`` tables (the scenario loader);
* :func:`config_from_args` from the parsed arguments of ``fdsim run``;
* :func:`config_from_kwargs` from the keyword arguments of :func:`fdsim.validate`.

Each takes the raw values of its source, turns text into values (the command
line only), and passes them to the one checker of each field
(:data:`FIELDS`), whose message names the field as its source spells it
(``simulation.runs``, ``--runs`` or ``runs``), what was expected and what was
found.  The cross-field rules live in :meth:`StudyConfig.check`.
"""
from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, fields, replace
from typing import Any

from fdsim.choices import CONFIDENCE_SETS, DISTURBANCES, ESTIMATORS, INITS, ISOLATIONS, METHODS, MODES
from fdsim.errors import ScenarioError
from fdsim.model.checks import as_choice, as_float, as_int, as_vector
from fdsim.model.persistence import Persistence
from fdsim.model.truth import Truth
from fdsim.stats import AUTO_FIRST_RUNS, AUTO_MAX_RUNS, Looks

__all__ = ["StudyConfig", "FIELDS", "config_from_tables", "config_from_args", "config_from_kwargs",
           "check_alpha", "check_horizon", "check_beta", "check_persistence", "MAX_RUNS", "MAX_STEPS", "MAX_JOBS", "MAX_SEED", "MIN_ALPHA"]

#: Limits of the settings that size a run (and its memory).
MAX_RUNS = 2**53            # counts stay exact integers in a float64 as well
MAX_STEPS = 10**7
MAX_JOBS = 1024
MAX_SEED = 2**128 - 1
#: Below this, ``1 - alpha`` is not resolved in double precision (relative error > 1e-6).
MIN_ALPHA = 1e-10
#: ``max_runs = "auto"``: the cap of the doubling rounds, which the time budget bounds.
BUDGET_MAX_RUNS = 2**30
#: ``max_runs = "auto"`` without a budget: this many seconds.
DEFAULT_BUDGET = 60.0
#: The default magnitudes of the power curve, in MDF units.
DEFAULT_MAGNITUDES = (0.25, 0.5, 0.75, 1.0, 1.25, 1.5, 2.0)


@dataclass(frozen=True)
class StudyConfig:
    """Every setting of a validation study (immutable; build it with one of the
    ``config_from_*`` functions, or :meth:`with_` to change a checked one).

    Attributes
    ----------
    runs : int
        Runs per configuration; under sequential sampling (``max_runs`` set) the first round.
    max_runs : int or None
        ``runs = "auto"``: the cap of the doubling rounds (``None``: a fixed number of runs).
    steps, seed, onset : int
        Horizon ``K`` (also the evaluation step), seed of the study, last healthy step.
    disturbances : tuple of str
        Bounded-disturbance models among ``uniform``, ``vertex``, ``worst``.
    init, mode : str
        Initial error (``stationary`` | ``zero`` | ``given``), simulation mode (``error`` | ``plant``).
    level : float
        Confidence level of every interval.
    magnitudes : tuple of float
        The power curve's magnitudes, in MDF units.
    u_ref : tuple of float or None
        The reference input of plant mode.
    jobs : int
        Worker threads (or Dask workers); the results do not depend on it.
    methods : tuple of str
        Detectors: ``hybrid`` and the comparison methods.
    kappa : float
        The bounded-only method's Gaussian enclosure, ``+-kappa sigma``.
    magnitude_scale : float or None
        Every fault at this multiple of its MDF (``None``: the scenario's faults).
    power, power_runs
        Whether to simulate the power curve, and its runs per point (``None``: ``runs / 4``).
    truth : Truth or None
        A model mismatch: what the simulator draws (the detector keeps the nominal model).
    estimator : str
        ``mc`` (plain Monte Carlo) or ``is`` (importance sampling of the steady rates).
    alpha, confidence_set
        The analysis' significance level and confidence set (``None``: the scenario's).
    scheduler : str or None
        ``None``: local threads; ``"local"``: a local Dask cluster of ``jobs`` workers;
        ``"tcp://host:port"``: that Dask cluster.
    budget : float or None
        Seconds: under sequential sampling, no new round starts that would end past
        this time budget (``max_runs = "auto"``: up to :data:`BUDGET_MAX_RUNS` runs
        while it lasts; default 60 s).
    isolation : str
        The isolation rule of the set-based detectors (:data:`fdsim.choices.ISOLATIONS`):
        ``swept`` (a fault is a candidate at any magnitude from its MDF on) or
        ``at-mdf`` (only in the faulty set (18b) at exactly its MDF).

    Examples
    --------
    >>> cfg = config_from_kwargs(runs="auto", max_runs=4000, disturbances=("uniform",))
    >>> cfg.runs, cfg.max_runs, cfg.sequential
    (1000, 4000, True)
    >>> config_from_kwargs(runs=1.5)
    Traceback (most recent call last):
    ...
    fdsim.errors.ScenarioError: runs must be an integer or "auto", got 1.5
    """

    runs: int = 20_000
    max_runs: int | None = None
    steps: int = 100
    seed: int = 0
    onset: int = 10
    disturbances: tuple[str, ...] = DISTURBANCES
    init: str = "stationary"
    mode: str = "error"
    level: float = 0.99
    magnitudes: tuple[float, ...] = DEFAULT_MAGNITUDES
    u_ref: tuple[float, ...] | None = None
    jobs: int = 2
    methods: tuple[str, ...] = ("hybrid",)
    kappa: float = 3.0
    magnitude_scale: float | None = None
    power: bool = True
    power_runs: int | None = None
    truth: Any = None
    estimator: str = "mc"
    alpha: float | None = None
    confidence_set: str | None = None
    scheduler: str | None = None
    budget: float | None = None
    isolation: str = "swept"
    horizon: int | None = None
    beta: float | None = None
    persistence: Persistence | None = None

    # ------------------------------------------------------------ views
    @property
    def sequential(self) -> bool:
        """Sequential sampling (``runs = "auto"``)."""
        return self.max_runs is not None

    @property
    def looks(self):
        """The sample sizes at which every configuration is judged (:class:`fdsim.stats.Looks`)."""

        if self.max_runs is None:
            return Looks.fixed(self.runs, self.level)
        return Looks.doubling(self.runs, self.max_runs, self.level)

    @property
    def disturbance(self) -> tuple[str, ...]:
        """The ``[simulation]`` table's spelling of :attr:`disturbances`."""
        return self.disturbances

    @property
    def magnitude(self) -> float | None:
        """The keyword spelling of :attr:`magnitude_scale`."""
        return self.magnitude_scale

    @property
    def compare(self) -> bool:
        """Whether the paired comparison runs: a comparison method is asked for and
        the model is nominal (the pairing is defined for the nominal model only)."""
        return any(m != "hybrid" for m in self.methods) and self.truth is None and self.estimator == "mc"

    def with_(self, **changes) -> "StudyConfig":
        """This configuration with ``changes`` (Python values, each checked as in
        :func:`config_from_kwargs`), checked again as a whole."""
        values = {f.name: getattr(self, f.name) for f in fields(self)}
        values.update(_checked(changes, _PY))
        return StudyConfig(**values).check()

    # ------------------------------------------------------------ cross-field rules
    def check(self, names: Mapping[str, str] | None = None) -> "StudyConfig":
        """Check the rules between fields and return ``self``; ``names`` spells the
        fields as the source does (``{"steps": "--steps"}``)."""
        nm = lambda k: (names or {}).get(k, k)  # noqa: E731
        if self.steps <= self.onset:
            raise ScenarioError(f"{nm('steps')} must be after the fault onset ({self.onset}), got {self.steps}")
        if self.max_runs is not None and self.max_runs < self.runs:
            raise ScenarioError(f"{nm('max_runs')} must be >= the first round's runs ({self.runs}), "
                                f"got {self.max_runs}")
        if self.horizon is None and (self.beta is not None or self.persistence is not None):
            which = nm("beta") if self.beta is not None else nm("persistence")
            raise ScenarioError(f"{which} needs {nm('horizon')} (the mission's length in steps), got no horizon")
        if self.persistence is not None and self.horizon is not None and self.persistence.n > self.horizon:
            what = "an integer" if self.persistence.consecutive else "m/n with n"
            raise ScenarioError(f"{nm('persistence')} must be {what} <= {nm('horizon')} ({self.horizon}), "
                                f"got {self.persistence}")
        if self.horizon is not None and self.init != "stationary":
            # The window bound is for the stationary Gaussian error and r_z in R_z at every
            # step; from another start neither holds in the transient (fdsim.simulation.mission).
            raise ScenarioError(f"{nm('init')} must be stationary with {nm('horizon')} (the mission's window "
                                f"bound is for the stationary error), got {self.init!r}")
        if self.max_runs == BUDGET_MAX_RUNS and self.budget is None:
            return replace(self, budget=DEFAULT_BUDGET).check(names)
        if self.estimator == "is":
            if self.max_runs is not None:
                raise ScenarioError(f"{nm('estimator')} is needs a fixed number of runs (its interval is not "
                                    f"sequential), got runs = \"auto\"")
            if self.truth is not None:
                raise ScenarioError(f"{nm('estimator')} is simulates the nominal model, got a model mismatch "
                                    f"(truth)")
            if self.init != "stationary" or self.mode != "error":
                raise ScenarioError(f"{nm('estimator')} is needs init = stationary and mode = error, got init "
                                    f"{self.init!r}, mode {self.mode!r}")
        return self


# ------------------------------------------------------------ one checker per field
def _runs(v, name):
    return as_int(v, name, low=1, high=MAX_RUNS)


def _names(choices):
    def check(v, name):
        items = [v] if isinstance(v, str) else v
        if isinstance(items, (list, tuple)) and items:
            return tuple(as_choice(x, name, choices) for x in items)
        raise ScenarioError(f"{name} must be a name or a non-empty list of names among {', '.join(choices)}, "
                            f"got {v!r}"[:300])
    return check


def _magnitudes(v, name):
    if not isinstance(v, (list, tuple)) or not v:
        raise ScenarioError(f"{name} must be a non-empty list of numbers, got {v!r}"[:300])
    return tuple(as_float(m, f"{name}[{i}]", low=0) for i, m in enumerate(v, start=1))


def _bool(v, name):
    if not isinstance(v, bool):
        raise ScenarioError(f"{name} must be true or false, got {v!r}"[:300])
    return v


def _optional(check):
    return lambda v, name: None if v is None else check(v, name)


def _scheduler(v, name):
    if not isinstance(v, str) or not (v == "local" or v.startswith("tcp://") or v.startswith("tls://")):
        raise ScenarioError(f"{name} must be \"local\" or a Dask scheduler address tcp://host:port, got {v!r}"[:300])
    return v


def check_alpha(v, name: str = "alpha") -> float:
    """A significance level in ``[MIN_ALPHA, 1)``."""
    a = v if isinstance(v, float) and 0 < v < MIN_ALPHA else as_float(v, name, low=0, high=1, low_open=True,
                                                                        high_open=True)
    if a < MIN_ALPHA:
        raise ScenarioError(f"{name} must be at least {MIN_ALPHA:g} (1 - alpha is not resolved in double "
                            f"precision below that), got {a:g}")
    return a


def check_horizon(v, name: str = "horizon") -> int:
    """A mission length: a positive integer number of steps."""
    return as_int(v, name, low=1, high=MAX_STEPS)


def check_beta(v, name: str = "beta") -> float:
    """A bound on the probability of any false alarm in the window, in ``(0, 1)``."""
    return check_alpha(v, name)


def check_persistence(v, name: str = "persistence", horizon: int | None = None) -> Persistence:
    """The alarm rule: ``m`` consecutive exits (an integer) or ``m`` of the last ``n``
    (``"m/n"``, ``(m, n)``), ``n`` at most ``horizon`` (:class:`fdsim.model.persistence.Persistence`)."""
    return Persistence.of(v, name, horizon)


def _truth(v, name):
    if not isinstance(v, Truth):
        raise ScenarioError(f"{name} must be a Truth (made from the model with the scenario), got {v!r}"[:300])
    return v


#: field -> (checker, TOML key, command-line option).  The checker takes a Python
#: value and the field's name as the source spells it.
FIELDS: dict[str, tuple[Callable, str, str]] = {
    "runs": (_runs, "simulation.runs", "--runs"),
    "max_runs": (_optional(_runs), "simulation.max_runs", "--max-runs"),
    "steps": (lambda v, n: as_int(v, n, low=1, high=MAX_STEPS), "simulation.steps", "--steps"),
    "seed": (lambda v, n: as_int(v, n, low=0, high=MAX_SEED), "simulation.seed", "--seed"),
    "onset": (lambda v, n: as_int(v, n, low=0, high=MAX_STEPS), "simulation.onset", "--onset"),
    "disturbances": (_names(DISTURBANCES), "simulation.disturbance", "--disturbance"),
    "init": (lambda v, n: as_choice(v, n, INITS), "simulation.init", "--init"),
    "mode": (lambda v, n: as_choice(v, n, MODES), "simulation.mode", "--mode"),
    "level": (lambda v, n: as_float(v, n, low=0, high=1, low_open=True, high_open=True), "simulation.level",
              "--level"),
    "magnitudes": (_magnitudes, "simulation.magnitudes", "--magnitudes"),
    "u_ref": (_optional(lambda v, n: tuple(float(x) for x in as_vector(v, n, None))), "simulation.u_ref", "--u-ref"),
    "jobs": (lambda v, n: as_int(v, n, low=1, high=MAX_JOBS), "simulation.jobs", "--jobs"),
    "methods": (_names(METHODS), "comparison.methods", "--methods"),
    "kappa": (lambda v, n: as_float(v, n, low=0, low_open=True), "comparison.kappa", "--kappa"),
    "magnitude_scale": (_optional(lambda v, n: as_float(v, n, low=0)), "simulation.magnitude", "--magnitude"),
    "power": (_bool, "simulation.power", "--no-power"),
    "power_runs": (_optional(_runs), "simulation.power_runs", "--power-runs"),
    "truth": (_optional(_truth), "truth", "--truth"),
    "estimator": (lambda v, n: as_choice(v, n, ESTIMATORS), "simulation.estimator", "--estimator"),
    "alpha": (_optional(check_alpha), "analysis.alpha", "--alpha"),
    "confidence_set": (_optional(lambda v, n: as_choice(v, n, CONFIDENCE_SETS)), "analysis.confidence_set",
                       "--confidence-set"),
    "scheduler": (_optional(_scheduler), "simulation.scheduler", "--scheduler"),
    "budget": (_optional(lambda v, n: as_float(v, n, low=0, low_open=True)), "simulation.budget", "--budget"),
    "isolation": (lambda v, n: as_choice(v, n, tuple(ISOLATIONS)), "simulation.isolation", "--isolation"),
    "horizon": (_optional(check_horizon), "simulation.horizon", "--horizon"),
    "beta": (_optional(check_beta), "simulation.beta", "--beta"),
    "persistence": (_optional(check_persistence), "simulation.persistence", "--persistence"),
}
_TOML, _CLI, _PY = 1, 2, 0


def _label(field: str, source: int) -> str:
    if source == _PY:
        return {"magnitude_scale": "magnitude"}.get(field, field)
    return FIELDS[field][source]


def _checked(values: Mapping[str, Any], source: int) -> dict:
    out = {}
    for k, v in values.items():
        if k not in FIELDS:
            raise ScenarioError(f"unknown setting {k!r}; expected one of {', '.join(FIELDS)}")
        out[k] = FIELDS[k][0](v, _label(k, source))
    return out


def _split_runs(runs, max_runs, source: int, base_sequential: bool = False) -> tuple[Any, Any]:
    """(first round, cap) from ``runs`` (an integer or ``"auto"``) and ``max_runs``;
    ``runs=None`` with a cap keeps the base's ``"auto"`` (``base_sequential``)."""
    rl, ml = _label("runs", source), _label("max_runs", source)
    if runs is None and max_runs is not None and not isinstance(max_runs, str):
        if not base_sequential:
            raise ScenarioError("--max-runs needs --runs auto (or runs = \"auto\" in [simulation]), got neither"
                                if source == _CLI else f"{ml} needs {rl} = \"auto\", got a fixed number of runs")
        runs = "auto"
    if isinstance(max_runs, str):
        if max_runs.strip().lower() != "auto":
            raise ScenarioError(f"{ml} must be an integer or \"auto\" (bounded by the time budget), got "
                                f"{max_runs!r}"[:300])
        max_runs = BUDGET_MAX_RUNS
        runs = "auto" if runs is None else runs
    if isinstance(runs, str):
        if runs.strip().lower() != "auto":
            raise ScenarioError(f"{rl} must be an integer or \"auto\", got {runs!r}"[:300])
        cap = AUTO_MAX_RUNS if max_runs is None else _runs(max_runs, ml)
        return min(AUTO_FIRST_RUNS, cap), cap
    if max_runs is not None and runs is not None:
        if source == _CLI:
            raise ScenarioError(f"{ml} needs {rl} auto, got {rl} {runs}"[:300])
        raise ScenarioError(f"{ml} needs {rl} = \"auto\", got {rl} = {runs!r}"[:300])
    if runs is not None and (isinstance(runs, bool) or not isinstance(runs, int) and not hasattr(runs, "__index__")):
        raise ScenarioError(f"{rl} must be an integer or \"auto\", got {runs!r}"[:300])
    return runs, max_runs


def _build(base: StudyConfig, values: dict, source: int) -> StudyConfig:
    names = {k: _label(k, source) for k in FIELDS}
    return replace(base, **_checked(values, source)).check(names)


# ------------------------------------------------------------ the three sources
def config_from_tables(simulation: Mapping, comparison: Mapping, truth=None) -> StudyConfig:
    """The configuration of a scenario file: its ``[simulation]`` and ``[comparison]``
    tables (raw TOML values) and its ``[truth]`` (a checked :class:`~fdsim.model.truth.Truth`)."""
    sim = dict(simulation)
    values = {}
    if "runs" in sim or "max_runs" in sim:
        runs, cap = _split_runs(sim.pop("runs", StudyConfig.runs), sim.pop("max_runs", None), _TOML)
        values.update(runs=runs, max_runs=cap)
    key = {"disturbance": "disturbances", "magnitude": "magnitude_scale"}
    values.update({key.get(k, k): v for k, v in sim.items()})
    values.update(comparison)
    values["truth"] = truth
    return _build(StudyConfig(methods=METHODS[:3]), values, _TOML)


def config_from_kwargs(base: StudyConfig | None = None, **kwargs) -> StudyConfig:
    """The configuration of a Python call: ``base`` (a scenario's; the defaults when
    ``None``) with the keyword arguments that are not ``None``.

    ``runs`` is an integer or ``"auto"`` (with ``max_runs``, the cap); ``magnitude`` is
    every fault's magnitude in MDF units; ``truth`` a :class:`~fdsim.model.truth.Truth`.
    An explicit integer ``runs`` turns off the base's ``"auto"``.

    Examples
    --------
    >>> cfg = config_from_kwargs(runs=500, methods=("hybrid", "bounded"), magnitude=1.5)
    >>> cfg.runs, cfg.methods, cfg.magnitude_scale, cfg.compare
    (500, ('hybrid', 'bounded'), 1.5, True)
    >>> config_from_kwargs(cfg, level=1.5)
    Traceback (most recent call last):
    ...
    fdsim.errors.ScenarioError: level must be in (0, 1), got 1.5
    """
    base = StudyConfig() if base is None else base
    kw = {k: v for k, v in kwargs.items() if v is not None}
    if "magnitude" in kw:
        kw["magnitude_scale"] = kw.pop("magnitude")
    if "runs" in kw or "max_runs" in kw:
        kw["runs"], kw["max_runs"] = _split_runs(kw.pop("runs", None), kw.pop("max_runs", None), _PY,
                                                 base.sequential)
    return _build(base, kw, _PY)


def _cli_int(text, option):
    try:
        return int(str(text).strip())
    except ValueError:
        raise ScenarioError(f"{option} must be an integer, got {text!r}"[:300]) from None


def _cli_persistence(text, option):
    """``m`` (an integer) or ``m/n`` (checked by :func:`check_persistence`)."""
    t = str(text).strip()
    if "/" in t:
        return t
    if not t.isdigit():
        raise ScenarioError(f"{option} must be m or m/n (an alarm after m of the last n exits), got {text!r}"[:300])
    return int(t)


def _cli_float(text, option):
    try:
        return float(str(text).strip())
    except ValueError:
        raise ScenarioError(f"{option} must be a number, got {text!r}"[:300]) from None


def _cli_seconds(text, option):
    """``60``, ``60s``, ``2m`` or ``1h`` as seconds."""
    t = str(text).strip().lower()
    factor = {"s": 1.0, "m": 60.0, "h": 3600.0}.get(t[-1:], None)
    try:
        return float(t[:-1] if factor else t) * (factor or 1.0)
    except ValueError:
        raise ScenarioError(f"{option} must be a time such as 60s, 2m or 1h, got {text!r}"[:300]) from None


def _cli_list(text):
    return [x.strip() for x in str(text).split(",")]


def config_from_args(base: StudyConfig, args, truth=None) -> StudyConfig:
    """The configuration of ``fdsim run``: the scenario's ``base`` with the options
    given in the parsed arguments ``args`` (text, turned into values here and checked
    by the same checkers as the scenario file).  ``truth`` is the merged model
    mismatch of the scenario and ``--truth``."""
    g = lambda k: getattr(args, k, None)  # noqa: E731
    text = lambda v, option: v  # noqa: E731   (a name, checked as it is)
    kw: dict[str, Any] = {}
    # argparse attribute -> (field, how its text becomes a value); "" is refused, not ignored.
    for attr, (fld, conv) in {"steps": ("steps", _cli_int), "seed": ("seed", _cli_int), "jobs": ("jobs", _cli_int),
                              "onset": ("onset", _cli_int), "power_runs": ("power_runs", _cli_int),
                              "kappa": ("kappa", _cli_float), "magnitude": ("magnitude_scale", _cli_float),
                              "alpha": ("alpha", _cli_float), "level": ("level", _cli_float),
                              "horizon": ("horizon", _cli_int), "beta": ("beta", _cli_float),
                              "persistence": ("persistence", _cli_persistence),
                              "budget": ("budget", _cli_seconds),
                              "disturbance": ("disturbances", lambda v, o: _cli_list(v)),
                              "methods": ("methods", lambda v, o: _cli_list(v)),
                              "init": ("init", text), "mode": ("mode", text), "estimator": ("estimator", text),
                              "confidence_set": ("confidence_set", text), "scheduler": ("scheduler", text),
                              "isolation": ("isolation", text)}.items():
        if g(attr) is not None:
            kw[fld] = conv(g(attr), FIELDS[fld][2])
    if g("dask"):
        if g("scheduler"):
            raise ScenarioError("--dask and --scheduler exclude each other, got both")
        kw["scheduler"] = "local"
    if g("no_power"):
        kw["power"] = False
    if g("runs") is not None or g("max_runs") is not None:
        runs, cap = g("runs"), g("max_runs")
        if cap is not None and str(cap).strip().lower() != "auto":
            cap = _cli_int(cap, "--max-runs")
        if runs is not None and str(runs).strip().lower() != "auto":
            try:
                runs = int(str(runs).strip())
            except ValueError:
                raise ScenarioError(f"--runs must be an integer or \"auto\", got {runs!r}"[:300]) from None
        kw["runs"], kw["max_runs"] = _split_runs(runs, cap, _CLI, base.sequential)
    kw["truth"] = truth
    return _build(base, kw, _CLI)
