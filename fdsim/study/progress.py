"""Progress of a Monte Carlo study: one bar across every configuration.

The study engine reports ``progress(label, done, total)`` per configuration
(cumulative runs ``done`` of ``total`` for the configuration ``label``).
:class:`ProgressBar` adds these up on one ``tqdm.auto`` bar (a widget in a
notebook, a text bar on a terminal), with the rate, the elapsed time and, when
the total number of runs is known, the ETA.
"""
from __future__ import annotations

import math
from typing import Any

__all__ = ["ProgressBar", "study_runs"]


def study_runs(scenario: Any, analysis: Any, opts: Any, comparison: bool = False) -> int:
    """The number of simulated runs of a study (the bar's total).

    Healthy runs per disturbance model, each simulable fault per model, the
    power curve (``power_runs`` per fault and magnitude) and, with
    ``comparison``, the paired runs of the comparison (one healthy and two
    faulty configurations per fault).

    Examples
    --------
    >>> import fdsim
    >>> from fdsim.study.core import options_from_scenario
    >>> sc = fdsim.load_scenario("vehicle")
    >>> an = fdsim.analyse(sc)
    >>> study_runs(sc, an, options_from_scenario(sc, runs=100, power=False, disturbances=("uniform",)))
    500
    """
    mdf = {(f.kind, f.index): f.mdf for f in analysis.faults}
    faults = [s for s in scenario.all_faults() if math.isfinite(mdf.get((s.kind, s.index), math.inf))]
    n_dist = len(opts.disturbances)
    total = opts.runs * n_dist * (1 + len(faults))
    if opts.power and opts.magnitudes:
        total += (opts.power_runs or max(1, opts.runs // 4)) * len(faults) * len(opts.magnitudes)
    if comparison:
        from fdsim.study.core import shared_configurations  # deferred: core loads numpy and pandas, the bar need not

        # The study takes the configurations both simulate from the comparison.
        total += opts.runs * (1 + 2 * len(faults) - shared_configurations(scenario, analysis, opts))
    return int(total)


class ProgressBar:
    """A ``progress(label, done, total)`` callback drawing one ``tqdm.auto`` bar.

    Parameters
    ----------
    total : int, optional
        Runs over all configurations (see :func:`study_runs`); without it the
        bar shows the count and the rate but no ETA.
    desc : str
        Text in front of the bar.
    enabled : bool or None
        ``False`` silences it; ``None`` shows it on a terminal only.
    file : file-like, optional
        Where to draw (standard error by default).

    Examples
    --------
    >>> import io
    >>> bar = ProgressBar(200, enabled=False)
    >>> bar("healthy/uniform", 100, 100); bar("f1/uniform", 50, 100); bar("f1/uniform", 100, 100)
    >>> bar.done_runs, bar.done_configs
    (200, ['healthy/uniform', 'f1/uniform'])
    >>> bar.close()
    """

    def __init__(self, total: int | None = None, *, desc: str = "", enabled: bool | None = True,
                 file: Any = None) -> None:
        from tqdm.auto import tqdm  # deferred: tqdm.auto probes for a notebook when first used

        self.bar = tqdm(total=total, desc=desc or None, unit="run", unit_scale=True, dynamic_ncols=True,
                        disable=None if enabled is None else not enabled, file=file, leave=False,
                        mininterval=0.2)
        self._open: dict[str, int] = {}
        self.done_runs = 0
        self.done_configs: list[str] = []

    def __call__(self, label: str, done: int, total: int) -> None:
        prev = self._open.get(label, 0)
        step = max(0, int(done) - prev)
        self.done_runs += step
        self.bar.update(step)
        self.bar.set_postfix_str(label, refresh=False)
        if done >= total:
            self._open.pop(label, None)          # the same label may come again (another stage)
            self.done_configs.append(label)
        else:
            self._open[label] = int(done)

    def add_total(self, runs: int) -> None:
        """Extend the total by ``runs`` (a stage decided later)."""
        if self.bar.total is not None:
            self.bar.total += int(runs)
            self.bar.refresh()

    def close(self) -> None:
        """Remove the bar."""
        self.bar.close()

    def __enter__(self) -> "ProgressBar":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
