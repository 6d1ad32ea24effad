"""The examples in the docstrings of the public modules run, and give what they say."""
from __future__ import annotations

import doctest
import importlib

import matplotlib
import pytest

matplotlib.use("Agg")

#: Modules whose docstrings carry examples of the public API.
PUBLIC = ("fdsim", "fdsim.model.system", "fdsim.model.shipped", "fdsim.model.scenario", "fdsim.analysis.core", "fdsim.study.result",
          "fdsim.study.progress", "fdsim.study.provenance", "fdsim.plot", "fdsim.report.terminal", "fdsim.report.reproduce",
          "fdsim.sets.zonotope", "fdsim.study.pipeline", "fdsim.model.config", "fdsim.model.truth",
          "fdsim.study.recorded", "fdsim.analysis.design", "fdsim.analysis.transient",
          "fdsim.simulation.mission")


@pytest.mark.parametrize("name", PUBLIC)
def test_docstring_examples(name):
    mod = importlib.import_module(name)
    finder = doctest.DocTestFinder(exclude_empty=True)
    runner = doctest.DocTestRunner(optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE)
    import numpy as np

    tests = finder.find(mod, name, globs={"np": np, **vars(mod)})
    for t in tests:
        runner.run(t)
    res = runner.summarize(verbose=False)
    assert res.failed == 0, f"{res.failed} of {res.attempted} examples failed in {name}"
    if name != "fdsim.sets.zonotope":
        assert res.attempted > 0, f"{name} has no examples"


def test_every_public_name_has_a_docstring_with_an_example():
    import inspect

    import fdsim
    import fdsim.plot

    missing = []
    for name in fdsim.__all__:
        if name.startswith("__"):
            continue
        obj = getattr(fdsim, name)
        if not (inspect.isclass(obj) or inspect.isfunction(obj)):
            continue
        doc = inspect.getdoc(obj) or ""
        if issubclass(obj, Exception) if inspect.isclass(obj) else False:
            if not doc:
                missing.append(name)
            continue
        if ">>>" not in doc:
            missing.append(name)
    for name in fdsim.plot.__all__:
        if ">>>" not in (inspect.getdoc(getattr(fdsim.plot, name)) or ""):
            missing.append(f"plot.{name}")
    assert not missing, f"no example in the docstring of {', '.join(missing)}"
