"""Shared fixtures: the two shipped scenarios, their analyses, and a factory of
small random stable models.

The suite runs from the repository root whatever the directory pytest was
started in, so that relative paths such as ``scenarios/vehicle.toml`` resolve.
"""
from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pytest
from threadpoolctl import threadpool_limits

from fdsim.analysis.core import analyse
from fdsim.model.linear import make_model
from fdsim.model.scenario import load_scenario
from fdsim.sets.zonotope import Zonotope
from fdsim.study.result import RUN_FILES

REPO = Path(__file__).resolve().parents[1]
SCENARIOS = REPO / "scenarios"

# At import time, before any test module is collected: module-level code and
# every test then see the repository root as the working directory.
os.chdir(REPO)

# Parallel test workers (-n auto) share the cores: each keeps BLAS to one thread, as
# the engine's worker threads do, and so do the commands the tests start.  Two
# workers with a BLAS thread per core each spin against each other: the manipulator's
# slow isolation test took 191 s as two copies at once, 36 s with one thread each.
if os.environ.get("PYTEST_XDIST_WORKER"):
    for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ[_var] = "1"
    threadpool_limits(limits=1, user_api="blas")


def random_schur(rng: np.random.Generator, n: int, rho: float = 0.7) -> np.ndarray:
    """A random ``n x n`` matrix with spectral radius exactly ``rho``."""
    M = rng.standard_normal((n, n))
    return rho * M / np.max(np.abs(np.linalg.eigvals(M)))


def random_model(
    rng: np.random.Generator,
    n_x: int,
    n_y: int,
    *,
    rho: float = 0.7,
    n_wz: int | None = None,
    n_vz: int | None = None,
    n_wg: int | None = None,
    n_vg: int | None = None,
    n_f: int = 2,
    n_s: int = 2,
    w_radius: float = 0.05,
    v_radius: float = 0.02,
    centres: bool = False,
    means: bool = False,
    **overrides,
):
    """A small random model with ``A - L C`` Schur of spectral radius ``rho``.

    ``A_cl`` is drawn first and ``A = A_cl + L C``, so the observer is stable by
    construction while ``A`` itself may be unstable.  Boxes ``W_z``, ``V_z`` have
    random half-widths around ``w_radius``, ``v_radius`` (and random centres when
    ``centres``).  Any argument of :func:`make_model` can be overridden.
    """
    n_wz = n_x if n_wz is None else n_wz
    n_vz = n_y if n_vz is None else n_vz
    n_wg = n_x if n_wg is None else n_wg
    n_vg = n_y if n_vg is None else n_vg
    A_cl = random_schur(rng, n_x, rho)
    C = rng.standard_normal((n_y, n_x))
    L = 0.5 * rng.standard_normal((n_x, n_y))
    w_c = rng.uniform(-0.1, 0.1, n_wz) if centres else np.zeros(n_wz)
    v_c = rng.uniform(-0.1, 0.1, n_vz) if centres else np.zeros(n_vz)
    Bw = rng.standard_normal((n_wg, n_wg))
    Bv = rng.standard_normal((n_vg, n_vg))
    kw = dict(
        A=A_cl + L @ C,
        C=C,
        L=L,
        E_z=rng.standard_normal((n_x, n_wz)),
        F_z=rng.standard_normal((n_y, n_vz)),
        W_z=Zonotope(w_c, np.diag(w_radius * rng.uniform(0.5, 1.5, n_wz))),
        V_z=Zonotope(v_c, np.diag(v_radius * rng.uniform(0.5, 1.5, n_vz))),
        E_g=rng.standard_normal((n_x, n_wg)),
        F_g=rng.standard_normal((n_y, n_vg)),
        Q_w=0.01 * (Bw @ Bw.T + 0.1 * np.eye(n_wg)),
        Q_v=0.01 * (Bv @ Bv.T + 0.1 * np.eye(n_vg)),
        G=rng.standard_normal((n_x, n_f)),
        P=rng.standard_normal((n_y, n_s)),
        w_mean=rng.uniform(-0.1, 0.1, n_wg) if means else None,
        v_mean=rng.uniform(-0.1, 0.1, n_vg) if means else None,
    )
    kw.update(overrides)
    return make_model(**kw)


@pytest.fixture(scope="session")
def make_random_model():
    """The factory :func:`random_model` (call it with a seeded generator)."""
    return random_model


@pytest.fixture(scope="session")
def manipulator():
    return load_scenario(SCENARIOS / "manipulator.toml")


@pytest.fixture(scope="session")
def vehicle():
    return load_scenario(SCENARIOS / "vehicle.toml")


def run_set(folder: Path) -> dict[str, bytes]:
    """The run files of ``fdsim run`` in ``folder``, by name; ``summary.json`` without
    its provenance (which names the command)."""
    out = {}
    for name in RUN_FILES:
        p = folder / name
        if p.is_file():
            data = p.read_bytes()
            if name == "summary.json":
                doc = json.loads(data)
                assert set(doc["provenance"]) >= {"fdsim", "numpy", "seed"}
                doc.pop("provenance")
                data = json.dumps(doc, sort_keys=True).encode()
            out[name] = data
    return out


def _analyse(sc):
    return analyse(sc.model, sc.alpha, sc.confidence_set, sc.mrpi_rtol, sc.mdf_method)


@pytest.fixture(scope="session")
def manip_analysis(manipulator):
    return _analyse(manipulator)


@pytest.fixture(scope="session")
def vehicle_analysis(vehicle):
    return _analyse(vehicle)


_MODEL_FIELDS = ("A", "B", "C", "G", "P", "L", "E_z", "F_z", "W_z", "V_z", "E_g", "F_g",
                 "w_mean", "Q_w", "v_mean", "Q_v", "K")


def rebuild(model, **changes):
    """The same model through :func:`make_model`, with some fields replaced."""
    kw = {f: getattr(model, f) for f in _MODEL_FIELDS}
    kw.update(changes)
    return make_model(**kw)


@pytest.fixture(scope="session")
def rebuild_model():
    """The helper :func:`rebuild`."""
    return rebuild


def readme_system():
    """The ``fdsim.System`` of the README's Python section, built in code."""
    import fdsim

    return fdsim.System(A=[[0.92, 0], [0.06, 0.95]], C=np.eye(2), L=[[0.5, 0], [0.03, 0.55]],
                        G=[[0.1], [0]], P=np.eye(2), E_z=np.eye(2), F_z=np.eye(2), W_z=0.002, V_z=0.003,
                        E_g=np.eye(2), F_g=np.eye(2), Q_w=1e-6 * np.eye(2), Q_v=4e-6 * np.eye(2))


@pytest.fixture(scope="session")
def readme():
    """The README's System (see :func:`readme_system`)."""
    return readme_system()
