"""Result files read back (``fdsim plot``): refuse damaged ones.

A result file cut short, edited, or written by another scenario (or another
version of fdsim) must not be drawn as if it were the scenario's results.
:func:`check_study_tables` checks the columns, the row counts against
``summary.json``, and that the files come from the scenario being plotted.
"""
from __future__ import annotations

from pathlib import Path

from fdsim.errors import FdsimError

#: The rate and interval columns of ``per_step.csv`` and ``power.csv``.
RATE, LOW, HIGH = "rate", "ci_low", "ci_high"
POWER_RATE = "rate"
#: Columns each result file must have, the single list the checks use (and the
#: figures read).  Rename a column here when the writer renames it.
COLUMNS = {
    "per_step.csv": ("method", "disturbance", "fault", "magnitude", "k", "alarms", "runs", RATE, LOW, HIGH),
    "power.csv": ("method", "disturbance", "fault", "magnitude_mdf", POWER_RATE, LOW, HIGH, "runs"),
    "mdf.csv": ("fault", "kind", "index", "mdf", "method"),
}
#: Keys of ``summary.json`` the checks and the figures read.
SUMMARY_KEYS = ("scenario", "alpha", "runs", "steps", "onset", "false_alarm", "faults")

_FIX = "rerun fdsim run (or fdsim plot --recompute)"


class DamagedResults(FdsimError):
    """A result file is incomplete, inconsistent, or belongs to another scenario."""


def check_columns(path: Path, frame, name: str | None = None) -> None:
    """The columns of ``COLUMNS[name]`` (default: the file's name) are all there."""
    want = COLUMNS[name or Path(path).name]
    missing = [c for c in want if c not in frame.columns]
    if missing:
        raise DamagedResults(f"{path} lacks the column{'s' if len(missing) > 1 else ''} {', '.join(missing)} "
                             f"(damaged, or written by another version); {_FIX}")


def _labels(sc) -> set[str]:
    n = sc.model.n_faults
    return {f"f{i}" for i in range(1, n["actuator"] + 1)} | {f"s{i}" for i in range(1, n["sensor"] + 1)}


def check_summary(path: Path, summary, sc) -> None:
    """``summary.json`` is an object with the keys of :data:`SUMMARY_KEYS`, from this scenario and ``alpha``.

    Also checks that ``runs``, ``steps`` and ``onset`` are non-negative integers
    of a study and that ``false_alarm`` and ``faults`` are lists; raises
    :class:`DamagedResults` otherwise."""
    if not isinstance(summary, dict):
        raise DamagedResults(f"{path} is not a JSON object; {_FIX}")
    missing = [k for k in SUMMARY_KEYS if k not in summary]
    if missing:
        raise DamagedResults(f"{path} lacks {', '.join(missing)} (damaged, or written by another version); {_FIX}")
    if summary["scenario"] != sc.name:
        raise DamagedResults(f"{path} belongs to scenario {summary['scenario']!r}, not {sc.name!r}; {_FIX}")
    alpha = summary["alpha"]
    if not isinstance(alpha, (int, float)) or float(alpha) != sc.alpha:
        raise DamagedResults(f"{path} was computed with alpha = {alpha!r}, but the scenario has analysis.alpha = "
                             f"{sc.alpha:g}: the results belong to another version of the scenario; {_FIX}")
    for key in ("runs", "steps", "onset"):
        if not isinstance(summary[key], int) or isinstance(summary[key], bool) or summary[key] < 0:
            raise DamagedResults(f"{path}: {key} must be a non-negative integer, got {summary[key]!r}; {_FIX}")
    if summary["steps"] <= summary["onset"] or summary["runs"] < 1:
        raise DamagedResults(f"{path}: steps {summary['steps']}, onset {summary['onset']}, runs {summary['runs']} "
                             f"are not those of a study; {_FIX}")
    if not isinstance(summary["false_alarm"], list) or not isinstance(summary["faults"], list):
        raise DamagedResults(f"{path}: false_alarm and faults must be lists; {_FIX}")


def check_per_step(path: Path, frame, summary, sc) -> None:
    """Every configuration of the summary has the rows k = 1..K, once each."""
    import numpy as np  # deferred: the command line loads this module before any numerical one

    check_columns(path, frame, "per_step.csv")
    K, runs = summary["steps"], summary["runs"]
    configs = len(summary["false_alarm"]) + len(summary["faults"])
    if len(frame) != configs * K:
        raise DamagedResults(f"{path} has {len(frame)} rows, but summary.json describes {configs} configurations "
                             f"x {K} steps = {configs * K}; the file is incomplete or from another run; {_FIX}")
    bad_labels = set(frame["fault"].astype(str)) - _labels(sc) - {"none"}
    if bad_labels:
        raise DamagedResults(f"{path} has faults {', '.join(sorted(bad_labels))} that scenario {sc.name!r} "
                             f"does not have; {_FIX}")
    for col in ("k", "alarms", "runs", RATE, LOW, HIGH):
        v = np.asarray(frame[col], dtype=object)
        try:
            x = v.astype(float)
        except (TypeError, ValueError):
            raise DamagedResults(f"{path}: column {col} holds non-numbers; {_FIX}") from None
        if not np.all(np.isfinite(x)):
            raise DamagedResults(f"{path}: column {col} holds missing or infinite values; {_FIX}")
    rates = frame[[RATE, LOW, HIGH]].to_numpy(dtype=float)
    if np.any(rates < 0) or np.any(rates > 1):
        raise DamagedResults(f"{path}: rates must lie in [0, 1]; {_FIX}")
    sampling = summary.get("sampling") if isinstance(summary.get("sampling"), dict) else {}
    allowed = {runs}
    if sampling.get("mode") == "auto" and isinstance(sampling.get("looks"), list):
        allowed = set(sampling["looks"])             # sequential: each configuration stops at one look
    used = set(frame["runs"].to_numpy(dtype=float).tolist())
    if not used <= {float(r) for r in allowed}:
        raise DamagedResults(f"{path}: runs differ from the {sorted(allowed)} of summary.json; {_FIX}")
    keys = ["method", "disturbance", "fault", "magnitude"]
    want = np.arange(1, K + 1)
    groups = frame.groupby(keys, sort=False)["k"]
    if groups.ngroups != configs:
        raise DamagedResults(f"{path} has {groups.ngroups} configurations, summary.json {configs}; {_FIX}")
    if frame.groupby(keys, sort=False)["runs"].nunique().max() > 1:
        raise DamagedResults(f"{path}: runs vary within a configuration; {_FIX}")
    for key, ks in groups:
        if not np.array_equal(np.sort(ks.to_numpy(dtype=float)), want):
            raise DamagedResults(f"{path}: configuration {'/'.join(map(str, key))} does not have the steps "
                                 f"k = 1..{K} once each; {_FIX}")


def check_power(path: Path, frame, sc) -> None:
    """``power.csv`` (if present and non-empty) has the expected columns, the scenario's faults,
    finite numbers, rates in [0, 1] and runs >= 1; raises :class:`DamagedResults` otherwise."""
    import numpy as np  # deferred: the command line loads this module before any numerical one

    if frame is None or len(frame) == 0:
        return
    check_columns(path, frame, "power.csv")
    bad_labels = set(frame["fault"].astype(str)) - _labels(sc)
    if bad_labels:
        raise DamagedResults(f"{path} has faults {', '.join(sorted(bad_labels))} that scenario {sc.name!r} "
                             f"does not have; {_FIX}")
    try:
        x = frame[["magnitude_mdf", POWER_RATE, LOW, HIGH, "runs"]].to_numpy(dtype=float)
    except (TypeError, ValueError):
        raise DamagedResults(f"{path}: non-numbers in numeric columns; {_FIX}") from None
    if not np.all(np.isfinite(x)) or np.any(x[:, 1:4] < 0) or np.any(x[:, 1:4] > 1) or np.any(x[:, 4] < 1):
        raise DamagedResults(f"{path}: rates must lie in [0, 1] and runs be >= 1; {_FIX}")


def check_study_tables(sc, out: Path, tables: dict) -> None:
    """All checks on the tables :func:`fdsim.cli.plot.read_study_tables` returns."""
    out = Path(out)
    check_summary(out / "summary.json", tables["summary"], sc)
    check_per_step(out / "per_step.csv", tables["per_step"], tables["summary"], sc)
    check_power(out / "power.csv", tables.get("power"), sc)

