"""``fdsim design``: an observer gain that minimises the MDFs (Remark 5.4).

``fdsim design SCENARIO`` writes, in ``results/<name>/design/``:

* ``<name>_designed.toml``: the scenario with the designed ``L`` (and a horizon
  long enough for the slower observer's fault transient);
* ``design.csv``: the before/after table (every steady MDF, MDF_d at the report
  delays, rho and the objective);
* ``design_starts.csv``: every start of the search;
* with ``--tradeoff r1,r2,...``: ``tradeoff.csv`` and ``tradeoff.png``/``.pdf``.

The result files are written by :mod:`fdsim.report.design`; the delay-MDF files
of ``fdsim mdf --delays`` by :mod:`fdsim.report.delays`.
"""
from __future__ import annotations

import json
import math
import time
from pathlib import Path

from fdsim.cli.main import _out_dir, format_table
from fdsim.errors import ScenarioError
from fdsim.study.io import output_dir, write_csv


def _floats(text: str, name: str) -> tuple[float, ...]:
    try:
        vals = tuple(float(v) for v in text.split(",") if v.strip())
    except ValueError:
        raise ScenarioError(f"{name} must be comma-separated numbers, got {text!r}") from None
    if not vals:
        raise ScenarioError(f"{name} must give at least one number, got {text!r}")
    return vals


def _int(text, name: str, low: int) -> int:
    try:
        v = int(text)
    except (TypeError, ValueError):
        raise ScenarioError(f"{name} must be an integer, got {text!r}") from None
    if v < low:
        raise ScenarioError(f"{name} must be >= {low}, got {v}")
    return v


def _float(text, name: str) -> float:
    try:
        v = float(text)
    except (TypeError, ValueError):
        raise ScenarioError(f"{name} must be a number, got {text!r}") from None
    if not math.isfinite(v):
        raise ScenarioError(f"{name} must be finite, got {text!r}")
    return v


def options_from_args(args):
    """The :class:`~fdsim.analysis.design.DesignOptions` of ``fdsim design``, from the parsed arguments (validated;
    options not given keep their defaults)."""
    from fdsim.model.checks import as_choice
    from fdsim.analysis.design import DesignOptions
    from fdsim.choices import OBJECTIVES

    kw = {"objective": as_choice(args.objective, "--objective", OBJECTIVES)}
    if args.rho_max is not None:
        kw["rho_max"] = _float(args.rho_max, "--rho-max")
    if args.weights:
        kw["weights"] = _floats(args.weights, "--weights")
    if args.delay is not None:
        kw["delay"] = _int(args.delay, "--delay", 1)
    if args.mdf_d_bound:
        d, _, b = args.mdf_d_bound.partition(":")
        if not b:
            raise ScenarioError(f"--mdf-d-bound must be D:RATIO (e.g. 5:1.5), got {args.mdf_d_bound!r}")
        kw["mdf_d_delay"] = _int(d, "--mdf-d-bound delay", 1)
        kw["mdf_d_bound"] = _float(b, "--mdf-d-bound ratio")
    for name in ("starts", "maxfev"):
        if getattr(args, name) is not None:
            kw[name] = _int(getattr(args, name), f"--{name}", 1)
    if args.restarts is not None:
        kw["restarts"] = _int(args.restarts, "--restarts", 0)
    if args.seed is not None:
        kw["seed"] = _int(args.seed, "--seed", 0)
    return DesignOptions(**kw)


def cmd_design(args) -> int:
    """``fdsim design``: optimise the observer gain of a scenario, write the designed scenario and its tables, print
    a summary; returns the exit status."""
    from fdsim.analysis.design import tradeoff
    from fdsim.model.scenario import load_scenario
    from fdsim.report.design import write_design

    sc = load_scenario(args.scenario)
    opts = options_from_args(args).validate(sum(sc.model.n_faults.values()))
    rho_bounds = _floats(args.tradeoff, "--tradeoff") if args.tradeoff else ()
    for rb in rho_bounds:
        if not 0 < rb < 1:
            raise ScenarioError(f"--tradeoff bounds must be in (0, 1), got {rb:g}")
    t0 = time.perf_counter()
    with output_dir(_out_dir(args, sc) / "design") as out:
        res, _ = write_design(sc, out, opts)
        name = f"{sc.name}_designed"
        frame = res.to_frame()
        if rho_bounds:
            from fdsim.report.figures import save_figure
            from fdsim.report.transient_figures import figure_tradeoff

            tr = tradeoff(sc, rho_bounds, opts)
            write_csv(out / "tradeoff.csv", tr)
            save_figure(figure_tradeoff(tr), out, "tradeoff",
                        caption=f"{sc.name}: steady MDF against speed of detection. The steady MDF (left) and the "
                                f"MDF within 5 steps (right) of the gain designed under each bound on rho(A - LC), "
                                f"relative to those of the scenario's gain L0.")
        seconds = time.perf_counter() - t0
        if args.json:
            print(json.dumps(res.summary() | {"seconds_total": seconds}, indent=2))
            return 0
        print(f"scenario {sc.name}: objective {opts.objective}, rho(A - LC) <= {opts.rho_max:g}, "
              f"{len(res.starts)} starts, {res.evaluations} MDF evaluations, {res.seconds:.1f} s")
        print(f"rho: {res.rho0:.4f} -> {res.rho:.4f}; objective {res.value0:.4g} -> {res.value:.4g}")
        print(format_table(frame.to_dict("records"), ["quantity", "before", "after", "ratio"]))
        print(f"wrote {out / (name + '.toml')}, design.csv, design_starts.csv"
              + (", tradeoff.csv, tradeoff.png" if rho_bounds else "") + f" ({seconds:.1f} s)")
    return 0


def register(sub) -> None:
    """Add the ``design`` sub-command to the sub-parsers ``sub``."""
    from fdsim.choices import OBJECTIVES

    p = sub.add_parser("design", help="an observer gain L that minimises the MDFs (Remark 5.4)")
    p.add_argument("scenario", help="scenario file, or the name of a shipped scenario (manipulator, vehicle)")
    p.add_argument("--objective", default="max-ratio", help=f"{'|'.join(OBJECTIVES)} (default max-ratio)")
    p.add_argument("--rho-max", help="bound on the spectral radius of A - L C (default 0.98)")
    p.add_argument("--weights", help="weighted-sum objective: one weight per fault, comma-separated (default: equal weights)")
    p.add_argument("--delay", help="delay objective: the d of MDF_d (default: none; required with --objective delay)")
    p.add_argument("--mdf-d-bound", help="constraint D:RATIO, MDF_D(L) <= RATIO * MDF_D(L0) for every fault (default: none)")
    p.add_argument("--starts", help="starts of the search (default 4)")
    p.add_argument("--maxfev", help="objective evaluations per simplex run (default 1500)")
    p.add_argument("--restarts", help="fresh simplexes at a start's end point (default 2)")
    p.add_argument("--seed", help="seed of the perturbed starts (default 0)")
    p.add_argument("--tradeoff", help="also design at these bounds on rho, comma-separated, and tabulate (default: none)")
    p.add_argument("--out", help="results folder (default: results/)")
    p.add_argument("--json", action="store_true", help="print the result as one JSON object")
    p.set_defaults(func=cmd_design)
