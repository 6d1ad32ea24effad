"""The Python boundary is as strict as the scenario file: every bad argument of a
public function is refused with one of fdsim's own errors, whose one-line message
names the argument, what was expected and what was found; nothing runs."""
from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import fdsim
from fdsim.errors import FdsimError

MATS = dict(A=[[0.5, 0.1], [0.0, 0.6]], C=np.eye(2), L=0.2 * np.eye(2), G=[[1.0], [0.0]], P=np.eye(2),
            E_z=np.eye(2), F_z=np.eye(2), W_z=0.01, V_z=0.01, E_g=np.eye(2), F_g=np.eye(2),
            Q_w=1e-4 * np.eye(2), Q_v=1e-4 * np.eye(2))


@pytest.fixture(scope="module")
def S():
    return fdsim.System(**MATS, name="toy")


def _validate(**kw):
    return lambda S: fdsim.validate(S, progress=False, **kw)


#: (id, call on the system S, message regex)
CASES = [
    # counts and seeds
    ("runs-float", _validate(runs=1.5), r'^runs must be an integer or "auto", got 1\.5$'),
    ("runs-bool", _validate(runs=True), r'^runs must be an integer or "auto", got True$'),
    ("runs-str", _validate(runs="10"), r"^runs must be an integer or \"auto\", got '10'$"),
    ("runs-zero", _validate(runs=0), r"^runs must be an integer >= 1, got 0$"),
    ("runs-2**60", _validate(runs=2**60), r"^runs must be an integer <= 9007199254740992, got 1152921504606846976$"),
    ("max-runs-alone", _validate(max_runs=100), r'^max_runs needs runs = "auto"'),
    ("max-runs-small", _validate(runs="auto", max_runs=0), r"^max_runs must be an integer >= 1, got 0$"),
    ("seed-float", _validate(seed=1.5), r"^seed must be an integer, got 1\.5$"),
    ("seed-negative", _validate(seed=-1), r"^seed must be an integer >= 0, got -1$"),
    ("seed-str", _validate(seed="x"), r"^seed must be an integer, got 'x'$"),
    # settings
    ("onset-negative", _validate(onset=-1), r"^onset must be an integer >= 0, got -1$"),
    ("steps-before-onset", _validate(steps=10), r"^steps must be after the fault onset \(10\), got 10$"),
    ("level-above-1", _validate(level=1.5), r"^level must be in \(0, 1\), got 1\.5$"),
    ("jobs-str", _validate(jobs="2"), r"^jobs must be an integer, got '2'$"),
    ("power-runs-zero", _validate(power_runs=0), r"^power_runs must be an integer >= 1, got 0$"),
    ("power-runs-negative", _validate(power_runs=-5), r"^power_runs must be an integer >= 1, got -5$"),
    ("power-not-bool", _validate(power="yes"), r"^power must be true or false, got 'yes'$"),
    ("magnitude-negative", _validate(magnitude=-1), r"^magnitude must be in \[0, inf\], got -1$"),
    ("kappa-zero", _validate(kappa=0), r"^kappa must be in \(0, inf\], got 0$"),
    ("estimator", _validate(estimator="fast"), r"^estimator must be one of mc, is, got 'fast'$"),
    ("scheduler", _validate(scheduler="localhost"), r"^scheduler must be \"local\" or a Dask scheduler address"),
    ("is-with-auto", _validate(runs="auto", estimator="is"), r"^estimator is needs a fixed number of runs"),
    ("is-in-plant-mode", _validate(estimator="is", mode="plant"), r"^estimator is needs init = stationary and "
                                                                  r"mode = error"),
    # empty or mistyped lists
    ("disturbances-empty", _validate(disturbances=()), r"^disturbances must be a name or a non-empty list of names"),
    ("methods-empty", _validate(methods=()), r"^methods must be a name or a non-empty list of names"),
    ("disturbances-typo", _validate(disturbances=("unifrom",)), r"^disturbances must be one of uniform, vertex, "
                                                                r"worst, got 'unifrom' \(did you mean 'uniform'\?\)$"),
    ("methods-typo", _validate(methods="hybird"), r"^methods must be one of hybrid, bounded, chi2, chi2-gauss-only, "
                                                  r"got 'hybird'"),
    ("disturbances-number", _validate(disturbances=3), r"^disturbances must be a name or a non-empty list"),
    # the analysis passed in
    ("analysis-other-system", lambda S: fdsim.validate(S, runs=20, progress=False,
                                                       analysis=fdsim.analyse(fdsim.load_scenario("vehicle"))),
     r"^analysis was made for another system"),
    ("analysis-other-alpha", lambda S: fdsim.validate(S, runs=20, alpha=0.001, progress=False,
                                                      analysis=fdsim.analyse(S, alpha=0.05)),
     r"^analysis was made for alpha = 0\.05, confidence set 'paper'; the study asks for alpha = 0\.001"),
    ("analysis-not-one", _validate(analysis="an"), r"^analysis must be a fdsim Analysis"),
    # ranges the scenario file enforces
    ("alpha-1e-12", _validate(alpha=1e-12), r"^alpha must be at least 1e-10"),
    ("alpha-1e-17", lambda S: fdsim.analyse(S, alpha=1e-17), r"^alpha must be at least 1e-10"),
    ("alpha-1", lambda S: fdsim.analyse(S, alpha=1), r"^alpha must be in \(0, 1\), got 1$"),
    ("mrpi-rtol", lambda S: fdsim.analyse(S, mrpi_rtol=-1), r"^mrpi_rtol must be in \(0, 1\), got -1$"),
    ("mrpi-terms", lambda S: fdsim.analyse(S, mrpi_max_terms=1.5), r"^mrpi_max_terms must be an integer, got 1\.5$"),
    ("confidence-set", lambda S: fdsim.analyse(S, confidence_set="box"), r"^confidence_set must be one of paper"),
    ("W_z-huge", lambda S: fdsim.System(**{**MATS, "W_z": 1e200}), r"^W_z radius must be of magnitude 0 or between"),
    ("W_z-negative", lambda S: fdsim.System(**{**MATS, "W_z": -1}), r"^W_z radius must be finite and >= 0"),
    ("A-vector", lambda S: fdsim.System(**{**MATS, "A": [1.0, 2.0]}), r"^A must be a matrix, a list of rows \(rows x "
                                                                    r"columns\), got a vector of 2 entries$"),
    ("E_z-empty", lambda S: fdsim.System(**{**MATS, "E_z": np.zeros((2, 0))}), r"^E_z must have at least one column"),
    ("name-empty", lambda S: S.with_(name=""), r"^name must be a non-empty string"),
    # calls that do not name their argument
    ("analyse-str", lambda S: fdsim.analyse("vehicle"), r"^model must be a fdsim\.System, a Model or a Scenario"),
    ("validate-str", lambda S: fdsim.validate("vehicle", progress=False), r"^system must be a fdsim\.System"),
    ("coverage-none", lambda S: fdsim.plot.coverage(None), r"^res must be the result of fdsim\.validate"),
    ("mdf-plot-none", lambda S: fdsim.plot.mdf(None), r"^analysis must be the result of fdsim\.analyse"),
    ("to-files-none", lambda S: fdsim.validate(S, runs=20, steps=15, disturbances="uniform",
                                               progress=False).to_files(None), r"^out must be a folder path, got None"),
    ("load-none", lambda S: fdsim.load_scenario(None), r"^scenario must be a file path or a shipped name"),
    ("load-empty", lambda S: fdsim.load_scenario(""), r"^scenario must be a file path or a shipped name"),
    ("truth-not-table", _validate(truth=4), r"^truth must be a Truth or a table of KEY = VALUE"),
    ("truth-unknown-key", _validate(truth={"Q_x_scale": 2}), r"^unknown key truth\.Q_x_scale"),
    ("design-option", lambda S: fdsim.design(S, rho=0.9), r"^unknown design option 'rho'"),
    ("mdf-within-delays", lambda S: fdsim.mdf_within(S, 0), r"^delays must be an integer >= 1, got 0$"),
    ("mdf-within-given", lambda S: fdsim.mdf_within(S, 3, init="given"), r'^simulation\.init = "given" needs an '
                                                                          r"initial law"),
    # messages that say enough
    ("calibrated-singular", lambda S: fdsim.analyse(S.with_(Q_w=np.zeros((2, 2)), Q_v=np.zeros((2, 2))),
                                                    confidence_set="calibrated"),
     r"needs a positive definite residual covariance Q"),
]


def _matrix_cases():
    """Every argument of fdsim.System with the wrong shape, a NaN, a string and a string entry."""
    out = []
    for key in MATS:
        gen = "( generators)?"
        for kind, bad, msg in (
                ("shape", np.eye(3), rf"^{'C' if key == 'A' else key}{gen} must be \d+x\d+"),
                ("nan", np.full((2, 2), np.nan), rf"^{key}{gen} must be finite, got nan at entry \(1, 1\)$"),
                ("text", "x", rf"^{key} must be (a number or a list of numbers|a radius, an array of generators)"),
                ("text-entry", [[1, "a"], [0, 1]], rf"^{key}{gen} must contain only numbers, got a string 'a' at "
                                                   rf"entry \(1, 2\)$")):
            out.append((f"System-{key}-{kind}", lambda S, key=key, bad=bad: fdsim.System(**{**MATS, key: bad}), msg))
    return out


CASES += _matrix_cases()


@pytest.mark.parametrize("call, message", [c[1:] for c in CASES], ids=[c[0] for c in CASES])
def test_a_bad_call_is_one_line_of_fdsims_own(S, call, message):
    with pytest.raises(FdsimError, match=message) as info:
        call(S)
    assert "\n" not in str(info.value) and len(str(info.value)) < 400


def test_a_single_name_is_a_one_element_list(S):
    res = fdsim.validate(S, runs=30, steps=15, disturbances="uniform", methods="hybrid", progress=False)
    assert res.config.disturbances == ("uniform",) and res.config.methods == ("hybrid",)


def test_the_table_can_fail():
    # Negative control: a good call raises nothing, so a case that stopped raising would fail.
    S = fdsim.System(**MATS)
    with pytest.raises(pytest.fail.Exception):
        with pytest.raises(FdsimError):
            fdsim.analyse(S, alpha=0.05)


ANY = st.one_of(st.none(), st.booleans(), st.integers(-3, 3), st.floats(allow_nan=True, allow_infinity=True),
                st.text(max_size=4), st.lists(st.integers(0, 2), max_size=3),
                st.lists(st.lists(st.one_of(st.integers(-2, 2), st.text(max_size=1), st.none()), max_size=2),
                         max_size=2),
                st.dictionaries(st.text(max_size=2),
                                                                                            st.integers(), max_size=2))
KEYWORDS = ("runs", "seed", "steps", "onset", "level", "jobs", "methods", "disturbances", "kappa", "magnitude",
            "power", "power_runs", "estimator", "alpha", "confidence_set", "init", "mode", "truth", "max_runs")


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(key=st.sampled_from(KEYWORDS), value=ANY)
def test_random_argument_types_give_only_fdsims_errors(S, key, value):
    # Any value of any type: either it is valid (then a tiny study runs) or fdsim refuses it.
    kw = {"runs": 20, "steps": 15, "disturbances": "uniform", "power": False}
    kw[key] = value
    try:
        fdsim.validate(S, progress=False, **kw)
    except FdsimError as exc:
        assert "\n" not in str(exc)


@settings(max_examples=40, deadline=None)
@given(key=st.sampled_from(("alpha", "confidence_set", "mrpi_rtol", "mdf_method", "max_facets", "mrpi_max_terms")),
       value=ANY)
def test_random_analyse_arguments_give_only_fdsims_errors(key, value):
    try:
        fdsim.analyse(fdsim.System(**MATS), **{key: value})
    except FdsimError as exc:
        assert "\n" not in str(exc)


@settings(max_examples=40, deadline=None)
@given(key=st.sampled_from(tuple(MATS)), value=ANY)
def test_random_system_arguments_give_only_fdsims_errors(key, value):
    try:
        fdsim.System(**{**MATS, key: value})
    except FdsimError as exc:
        assert "\n" not in str(exc)
