"""Property-based fuzzing of the scenario loader and the analysis.

Whatever the input, the loader and the analysis either return a result or raise
fdsim's own error class (:class:`fdsim.errors.FdsimError`): never a bare
``ValueError``, ``LinAlgError``, ``TypeError``, ``OverflowError`` or a silently
non-finite answer.  The default run has a fixed, derandomised example budget;
the ``slow`` run a much larger one.
"""
from __future__ import annotations

import copy
import math
import tomllib
import warnings
from pathlib import Path

import numpy as np
import pytest

hypothesis = pytest.importorskip("hypothesis")
from hypothesis import HealthCheck, event, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

from fdsim.analysis.core import analyse_scenario  # noqa: E402
from fdsim.errors import FdsimError  # noqa: E402
from fdsim.model.scenario import load_scenario, scenario_from_dict  # noqa: E402

SCENARIOS = Path(__file__).resolve().parents[2] / "scenarios"
BASE = tomllib.loads((SCENARIOS / "vehicle.toml").read_text(encoding="utf-8"))
BASE["simulation"]["runs"] = 100

#: Examples per property in the default run, and in the slow run.
BUDGET = 40
SLOW_BUDGET = 1500


def _settings(n):
    return settings(max_examples=n, derandomize=True, deadline=None, database=None,
                    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large,
                                           HealthCheck.function_scoped_fixture])


def _paths(doc, prefix=()):
    """Every key path of the document (tables and leaves)."""
    out = []
    for k, v in doc.items():
        out.append(prefix + (k,))
        if isinstance(v, dict):
            out += _paths(v, prefix + (k,))
    return out


PATHS = _paths(BASE)

numbers = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.floats(min_value=-2.0, max_value=2.0),
    st.sampled_from([0.0, -0.0, 1e-300, 1e-160, 1e-150, 1e15, 1e16, 1e200, 1e308, -1e308, 5e-324]),
    st.integers(min_value=-2**70, max_value=2**70),
)
scalars = st.one_of(numbers, st.booleans(), st.text(max_size=8), st.sampled_from(["lqr", "paper", "uniform"]))


def _matrix(rows, cols, elems=numbers):
    return st.lists(st.lists(elems, min_size=cols, max_size=cols), min_size=rows, max_size=rows)


values = st.one_of(
    scalars,
    st.lists(numbers, max_size=4),
    st.integers(0, 4).flatmap(lambda r: st.integers(0, 4).flatmap(lambda c: _matrix(r, c))),
    _matrix(2, 2, st.one_of(numbers, st.text(max_size=3), st.booleans())),
    st.lists(st.lists(st.lists(numbers, max_size=2), max_size=2), max_size=2),
    st.dictionaries(st.sampled_from(["radius", "center", "generators", "x"]),
                    st.one_of(numbers, st.lists(numbers, max_size=3)), max_size=3),
)
mutations = st.lists(
    st.tuples(st.sampled_from(PATHS), st.sampled_from(["set", "set", "set", "delete", "scale"]), values,
              st.sampled_from([1e-8, 1e-3, 10.0, 1e6, 1e14])),
    min_size=1, max_size=3)


def _mutate(doc, muts):
    doc = copy.deepcopy(doc)
    for path, action, value, factor in muts:
        parent = doc
        for k in path[:-1]:
            parent = parent.get(k) if isinstance(parent, dict) else None
            if not isinstance(parent, dict):
                break
        else:
            key = path[-1]
            if action == "delete":
                parent.pop(key, None)
            elif action == "scale" and key in parent:
                parent[key] = _scaled(parent[key], factor)
            else:
                parent[key] = value
    return doc


def _scaled(v, f):
    if isinstance(v, bool) or isinstance(v, str):
        return v
    if isinstance(v, (int, float)):
        return v * f
    if isinstance(v, list):
        return [_scaled(x, f) for x in v]
    if isinstance(v, dict):
        return {k: _scaled(x, f) for k, x in v.items()}
    return v


def check_outcome(doc):
    """A scenario and its analysis, or FdsimError; the analysis is finite."""
    try:
        sc = scenario_from_dict(doc)
    except FdsimError:
        return "refused"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)          # mRPI not converged is a warning by design
        try:
            an = analyse_scenario(sc)
        except FdsimError:
            return "refused by the analysis"
    assert np.all(np.isfinite(an.R.generators)) and np.all(np.isfinite(an.R.center))
    for f in an.faults:
        assert f.mdf == math.inf or (math.isfinite(f.mdf) and f.mdf >= 0), f
    if getattr(sc.model, "feedback_spec", None) is not None:
        try:
            K = sc.model.K
        except FdsimError:
            return "feedback refused"
        assert np.max(np.abs(np.linalg.eigvals(sc.model.A - sc.model.B @ K))) < 1
    return "analysed"


@_settings(BUDGET)
@given(mutations)
def test_mutated_scenarios(muts):
    event(check_outcome(_mutate(BASE, muts)))


@pytest.mark.slow
@_settings(SLOW_BUDGET)
@given(mutations)
def test_mutated_scenarios_long(muts):
    event(check_outcome(_mutate(BASE, muts)))


# -- random small systems, stable by construction -------------------------------
@st.composite
def systems(draw):
    n = draw(st.integers(1, 4))
    ny = draw(st.integers(1, 3))
    seed = draw(st.integers(0, 2**32 - 1))
    rng = np.random.default_rng(seed)
    rho = draw(st.sampled_from([0.0, 0.3, 0.9, 0.999]))
    scale = draw(st.sampled_from([1e-9, 1e-3, 1.0, 1e3, 1e7]))
    M = rng.standard_normal((n, n))
    A_cl = rho * M / max(np.max(np.abs(np.linalg.eigvals(M))), 1e-300)
    C = rng.standard_normal((ny, n)) * draw(st.sampled_from([0.0, 1.0, 1e4]))
    L = rng.standard_normal((n, ny))
    nw, nv = draw(st.integers(0, 3)), draw(st.integers(0, 3))
    doc = {
        "plant": {"A": (A_cl + L @ C).tolist(), "C": C.tolist(), "G": rng.standard_normal((n, 1)).tolist(),
                  "P": rng.standard_normal((ny, 1)).tolist()},
        "observer": {"L": L.tolist()},
        "bounded": {"E_z": (scale * rng.standard_normal((n, nw))).tolist() if nw else [[]] * n,
                    "F_z": rng.standard_normal((ny, nv)).tolist() if nv else [[]] * ny,
                    "W_z": {"radius": draw(st.sampled_from([0.0, 0.01, 1.0]))},
                    "V_z": {"radius": draw(st.sampled_from([0.0, 0.01]))}},
        "gaussian": {"E_g": (scale * rng.standard_normal((n, 1))).tolist(), "F_g": rng.standard_normal((ny, 1)).tolist(),
                     "Q_w": [[draw(st.sampled_from([0.0, 1e-6, 1.0]))]], "Q_v": [[draw(st.sampled_from([0.0, 1e-4]))]]},
        "analysis": {"alpha": draw(st.sampled_from([1e-10, 1e-3, 0.05, 0.5, 0.999])),
                     "confidence_set": draw(st.sampled_from(["paper", "exact-box"])),
                     "mdf_method": draw(st.sampled_from(["auto", "lp", "facets"]))},
    }
    return doc


@_settings(BUDGET)
@given(systems())
def test_random_systems(doc):
    event(check_outcome(doc))


@pytest.mark.slow
@_settings(SLOW_BUDGET // 3)
@given(systems())
def test_random_systems_long(doc):
    event(check_outcome(doc))


# -- raw files ------------------------------------------------------------------
TEXT = (SCENARIOS / "vehicle.toml").read_bytes()


@st.composite
def damaged_files(draw):
    data = bytearray(TEXT)
    for _ in range(draw(st.integers(1, 6))):
        i = draw(st.integers(0, len(data) - 1))
        how = draw(st.sampled_from(["byte", "cut", "insert"]))
        if how == "byte":
            data[i] = draw(st.integers(0, 255))
        elif how == "cut":
            del data[i:i + draw(st.integers(1, 200))]
        else:
            data[i:i] = draw(st.binary(min_size=1, max_size=8))
        if not data:
            break
    return bytes(data)


@_settings(BUDGET)
@given(damaged_files())
def test_damaged_files(tmp_path_factory, data):
    path = tmp_path_factory.mktemp("fuzz") / "s.toml"
    path.write_bytes(data)
    try:
        sc = load_scenario(path)
    except FdsimError:
        event("refused")
        return
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        try:
            analyse_scenario(sc)
            event("analysed")
        except FdsimError:
            event("refused by the analysis")


@pytest.mark.slow
@_settings(SLOW_BUDGET)
@given(damaged_files())
def test_damaged_files_long(tmp_path_factory, data):
    test_damaged_files.hypothesis.inner_test(tmp_path_factory, data)
