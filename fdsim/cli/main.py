"""fdsim: minimal detectable faults and their Monte Carlo validation.

Sub-commands ``mdf``, ``run``, ``plot`` and ``reproduce``.

Errors in the input become one line on stderr and exit status 2; ``--debug``
shows the traceback instead.
"""
from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

from fdsim import _signals
from fdsim.errors import FdsimError, Interrupted
from fdsim.study.io import ISOLABILITY_FILES, MDF_FILES, inside, output_dir, shown_text
from fdsim.study.io import shown as shown_path


def write_mdf(scenario, analysis, out):
    """:func:`fdsim.report.tables.write_mdf` (imported on use)."""
    from fdsim.report.tables import write_mdf as _write_mdf

    return _write_mdf(scenario, analysis, out)

EXIT_USAGE = 2
#: An unexpected error inside fdsim: never read as a verdict (1 means "violated").
EXIT_INTERNAL = 4
EXIT_INTERRUPTED = 130


def format_table(rows: list[dict], columns: list[str]) -> str:
    """:func:`fdsim._format.format_table` (imported on use: this module loads no numerical module)."""
    from fdsim._format import format_table as _format_table

    return _format_table(rows, columns)


def _out_dir(args, scenario) -> Path:
    """``<--out>/<scenario name>``, never a folder outside ``--out``."""
    out = getattr(args, "out", None)
    if out is not None and not out.strip():
        raise FdsimError("--out must be a folder path, got ''")
    base = Path(out) if out is not None else Path("results")
    return inside(base, scenario.name)


# --------------------------------------------------------------------- options
SCENARIO_HELP = "scenario file, or the name of a shipped scenario (manipulator, vehicle)"


def add_scenario_argument(p) -> None:
    """Add the positional ``scenario`` argument (a file or a shipped name) to the parser ``p``."""
    p.add_argument("scenario", help=SCENARIO_HELP)


def add_analysis_options(p) -> None:
    """``--alpha`` and ``--confidence-set``: override the scenario's ``[analysis]``."""
    from fdsim.choices import CONFIDENCE_SETS

    p.add_argument("--alpha", help="false-alarm bound of the confidence set, in (0, 1) (default: the scenario's "
                                   "analysis.alpha)")
    p.add_argument("--confidence-set", choices=list(CONFIDENCE_SETS), metavar="{" + ",".join(CONFIDENCE_SETS) + "}",
                   help="construction of the Gaussian confidence set (default: the scenario's "
                        "analysis.confidence_set, else paper)")


def add_isolation_option(p) -> None:
    """``--isolation``: the isolation rule of the set-based detectors."""
    from fdsim.choices import ISOLATIONS

    p.add_argument("--isolation", metavar="{" + ",".join(ISOLATIONS) + "}",
                   help="isolation rule: swept (a fault is a candidate at any magnitude from its MDF on) or "
                        "at-mdf (only in its faulty set at exactly the MDF) (default: the scenario's "
                        "simulation.isolation, else swept)")


def analysis_overrides(args) -> dict:
    """``{"alpha": ..., "confidence_set": ...}`` from ``--alpha`` and
    ``--confidence-set`` (only those given), checked by the study configuration's checkers."""
    from fdsim.model.config import FIELDS, _cli_float

    changes = {}
    if getattr(args, "alpha", None) is not None:
        changes["alpha"] = FIELDS["alpha"][0](_cli_float(args.alpha, "--alpha"), "--alpha")
    if getattr(args, "confidence_set", None) is not None:
        changes["confidence_set"] = FIELDS["confidence_set"][0](args.confidence_set, "--confidence-set")
    return changes


def apply_analysis_options(sc, args):
    """The scenario with ``--alpha`` and ``--confidence-set`` applied (validated)."""
    from dataclasses import replace

    changes = analysis_overrides(args)
    return replace(sc, **changes) if changes else sc


def load_scenario_args(args):
    """Load ``args.scenario`` (a path or a shipped name) with the analysis overrides."""
    from fdsim.model.scenario import load_scenario

    return apply_analysis_options(load_scenario(args.scenario), args)


def mission_settings(args) -> dict | None:
    """``--horizon``, ``--beta`` and ``--persistence`` of ``fdsim mdf``, checked by the
    study configuration's checkers (``None`` without ``--horizon``)."""
    from fdsim.model.config import FIELDS, StudyConfig, _cli_float, _cli_int, _cli_persistence

    given = {k: getattr(args, k, None) for k in ("horizon", "beta", "persistence")}
    if all(v is None for v in given.values()):
        return None
    conv = {"horizon": _cli_int, "beta": _cli_float, "persistence": _cli_persistence}
    values = {k: FIELDS[k][0](conv[k](v, FIELDS[k][2]), FIELDS[k][2]) for k, v in given.items() if v is not None}
    StudyConfig(steps=101, onset=0, **values).check({k: FIELDS[k][2] for k in FIELDS})
    return {"horizon": values["horizon"], "beta": values.get("beta", 0.05), "persistence": values.get("persistence")}


def cmd_mdf(args) -> int:
    """``fdsim mdf``: compute the MDF of every fault and the isolability matrix, write ``mdf.csv`` and
    ``isolability.csv`` (and the delay MDFs with ``--delays``), print the table or JSON (a warning line for
    every pair of faults that can never be isolated); returns the exit status."""
    sc = load_scenario_args(args)          # a bad file fails before the analysis loads
    from fdsim.analysis.core import analyse_scenario
    from fdsim.analysis.isolability import isolability
    from fdsim.report.tables import write_isolability

    horizon = mission_settings(args)
    an = analyse_scenario(sc)
    iso = isolability(sc, analysis=an, warn=False)
    for line in iso.warnings():
        print(f"fdsim: warning: {line}", file=sys.stderr)
    mi = None
    if horizon is not None:
        from fdsim.simulation.mission import mission

        mi = mission(an.model, horizon["horizon"], horizon["beta"], horizon["persistence"], analysis=an,
                     seed=sc.config.seed)
    with output_dir(_out_dir(args, sc), replaces=(*MDF_FILES, *ISOLABILITY_FILES)) as out:
        rows = write_mdf(sc, an, out)
        write_isolability(iso, out)
        if mi is not None:
            from fdsim.study.io import write_csv

            write_csv(out / "mdf_mission.csv", mi.to_frame())
        delay_table = None
        if getattr(args, "delays", None) is not None:
            from fdsim.report.delays import parse_delays, write_delay_mdf

            delay_table = write_delay_mdf(sc, an, out, parse_delays(args.delays))
        m = an.mrpi
        if args.json:
            doc = {
                "scenario": sc.name, "alpha": sc.alpha, "confidence_set": sc.confidence_set,
                "n_y": sc.model.n_y, "R_generators": an.R.n_generators,
                "facets": an.facet_count if an.facets_used else None,
                "mrpi": {"terms": m.terms, "a": m.a, "scale": m.scale, "hausdorff_bound": m.hausdorff_bound,
                         "rtol": m.rtol, "achieved_rtol": m.achieved_rtol, "converged": m.converged,
                         "method": m.method},
                "confidence_probability": an.confidence.probability,
                "faults": [{**r, "mdf": r["mdf"] if math.isfinite(r["mdf"]) else None,
                            "detectable": math.isfinite(r["mdf"])} for r in rows],
                "isolability": [p.to_dict() for p in iso.pairs],
                "isolation_magnitude": {f: (m if math.isfinite(m) else None)
                                        for f, m in ((f, iso.isolation_magnitude(f)) for f in iso.mdf)},
            }
            if mi is not None:
                # Every field of a row describes the horizon set; the other sets' MDFs beside it.
                from fdsim.report.tables import mdf_rows

                doc["horizon"] = mi.document()
                table = mi.to_frame().set_index("fault")
                doc["faults"] = [{**r, "mdf": r["mdf"] if math.isfinite(r["mdf"]) else None,
                                  "detectable": math.isfinite(r["mdf"])} for r in mdf_rows(sc, mi.horizon)]
                for r in doc["faults"]:
                    for col in table.columns.drop(["kind", "index", "mdf"]):
                        v = float(table.at[r["fault"], col])
                        r[col] = v if math.isfinite(v) else None
            if delay_table is not None:
                from fdsim.report.delays import delay_json

                doc["delay_mdf"] = delay_json(delay_table)
            print(json.dumps(doc, indent=2))
            return 0
        print(f"scenario {sc.name}: alpha = {sc.alpha:g}, confidence set = {sc.confidence_set} "
              f"(P(r_g in R_g) = {an.confidence.probability:.4f})")
        print(f"mRPI: {m.terms} terms, a = {m.a:.3g}, scale 1/(1-a) = {m.scale:.6f}, "
              f"Hausdorff bound {m.hausdorff_bound:.3g} (relative {m.achieved_rtol:.2g}, asked {m.rtol:.2g}), "
              f"method {m.method}{'' if m.converged else ', NOT CONVERGED'}")
        if an.facets_used:
            print(f"R: {an.R.n_generators} generators in R^{sc.model.n_y}; {an.facet_count} facets enumerated")
        else:
            print(f"R: {an.R.n_generators} generators in R^{sc.model.n_y}; facet count {an.facet_count} too large, "
                  f"MDF by the zonotope-norm LP only")
        cols = ["fault", "kind", "index", "mdf", "method", "rel_diff", "lambda"]
        if sc.reference_mdf:
            cols += ["reference", "ratio"]
        shown = [{**r, "lambda": "[" + ", ".join(f"{v:.4g}" for v in r["lambda"]) + "]"} for r in rows]
        print(format_table(shown, cols))
        print("(rel_diff: relative difference between the facet enumeration and the zonotope-norm LP; "
              "the facet hit and the faulty set's centre are in mdf.csv)")
        if sc.reference_mdf:
            print(f"reference: {sc.reference_source} of the paper (not reproducible from the printed data; see README)")
        if iso.mdf:
            parts = [f"{f} {m / iso.mdf[f]:.3g}" if math.isfinite(m) else f"{f} never"
                     for f, m in ((f, iso.isolation_magnitude(f)) for f in iso.mdf)]
            print(f"isolation magnitude, x MDF (above it the fault is isolated with probability >= 1 - alpha at "
                  f"steady state): {', '.join(parts)}; "
                  f"the pairs are in isolability.csv")
        print(f"wrote {shown_path(out / 'mdf.csv')} and isolability.csv")
        if mi is not None:
            d = mi.document()
            print(f"mission of T = {mi.T} steps, P(any false alarm) <= beta = {mi.beta:g}: whitened radius per step "
                  f"{d['per_step_radius']:.4f} (Gaussian bound on P(any alarm in T) {d['per_step_any_alarm_bound']:.3f}"
                  f"), Bonferroni {d['bonferroni_radius']:.4f}, horizon {d['set_radius']:.4f} (estimate "
                  f"{d['radius']:.4f}, {d['confidence']:.0%} upper bound {d['radius_ci_high']:.4f} from "
                  f"{d['samples']} Gaussian paths)")
            for p in d.get("persistence", []):
                rule = f"{p['m']} consecutive" if p["n"] == p["m"] else f"{p['m']} of {p['n']}"
                within_n = "" if p["n"] == p["m"] else (f", within {p['n']} steps with probability >= "
                                                        f"{p['detection_within_n']:.4f}")
                print(f"persistence {rule}: radius {p['set_radius']:.4f}; a fault at >= its MDF is alarmed within "
                      f"{p['m']} steps of the steady state with probability >= {p['detection_within_m']:.4f}"
                      f"{within_n}; an alarm comes >= {p['delay_floor']} steps after the first exit")
            frame = mi.to_frame()
            print(format_table(frame.to_dict("records"), list(frame.columns.drop(["kind", "index"]))))
            print(f"wrote {shown_path(out / 'mdf_mission.csv')}")
        if delay_table is not None:
            from fdsim.report.delays import delay_rows

            print(f"MDF within d steps of the onset ({delay_table.sets} sets):")
            print(format_table(*delay_rows(delay_table)))
            print(f"wrote {shown_path(out / 'mdf_delay.csv')} and mdf_delay.png")
        return 0


# ----------------------------------------------------------------- parser
class _Parser(argparse.ArgumentParser):
    """Usage errors as one line and exit status 2."""

    def error(self, message):
        """Exit with status 2 after printing ``message`` as one usage-error line."""
        self.exit(EXIT_USAGE, f"fdsim: error: {message}\n")


def build_parser() -> argparse.ArgumentParser:
    """The ``fdsim`` argument parser with every sub-command registered."""
    from fdsim import __version__

    p = _Parser(prog="fdsim", description=__doc__.splitlines()[0],
                epilog="Shipped scenarios: manipulator (Case I), vehicle (Case II); give a name or a TOML file.")
    p.add_argument("--version", action="version", version=f"fdsim {__version__}")
    p.add_argument("--debug", action="store_true", help="show tracebacks")
    sub = p.add_subparsers(dest="command", required=True, parser_class=_Parser, metavar="COMMAND")
    m = sub.add_parser("mdf", help="minimal detectable faults of a scenario",
                       description="The MDF of every actuator and sensor fault (Theorem 5.3).")
    add_scenario_argument(m)
    add_analysis_options(m)
    m.add_argument("--json", action="store_true", help="print one JSON object")
    m.add_argument("--out", help="results folder (default: results/)")
    m.add_argument("--horizon", help="also the sets of a mission of T steps with P(any false alarm) <= beta, and "
                                     "their MDFs, in mdf_mission.csv (default: none)")
    m.add_argument("--beta", help="bound on P(any false alarm within T steps), in (0, 1) (default: 0.05)")
    m.add_argument("--persistence", help="also the set of an alarm after m consecutive exits (m, 1 <= m <= T) "
                                         "or after m of the last n (m/n, n <= T) (default: none)")
    m.add_argument("--delays", help="also the MDF within d = 1..DELAYS steps of the onset, in mdf_delay.csv (default: none)")
    m.set_defaults(func=cmd_mdf)
    _extend_parser(sub)
    return p


def _extend_parser(sub) -> None:
    """Sub-commands defined in other modules register here."""
    for name in ("run", "plot", "reproduce", "design", "data"):
        try:
            mod = __import__(f"fdsim.cli.{name}", fromlist=["register"])
        except ModuleNotFoundError as exc:
            if exc.name != f"fdsim.cli.{name}":
                raise
            continue
        mod.register(sub)


def _warning_line(message, category, filename, lineno, file=None, line=None):
    """Warnings as one line on stderr, without the source location."""
    print(f"fdsim: warning: {message}", file=sys.stderr if file is None else file)


def main(argv=None) -> int:
    """The command line.  Exit status 0 on success, 2 for bad input (one line on
    stderr), 130 after SIGINT and 143 after SIGTERM (nothing written); ``--debug``
    shows tracebacks instead."""
    import warnings

    for stream in (sys.stdout, sys.stderr):  # a path or a name the terminal cannot show: escaped, not a crash
        if hasattr(stream, "reconfigure"):
            try:
                stream.reconfigure(errors="backslashreplace")
            except (ValueError, OSError):
                pass
    previous = _signals.install()
    show = warnings.showwarning
    warnings.showwarning = _warning_line
    try:
        return _main(argv)
    except KeyboardInterrupt as exc:
        print(f"fdsim: interrupted ({_signal_name(exc)}); existing results are unchanged", file=sys.stderr)
        return _signals.exit_code(exc)
    finally:
        warnings.showwarning = show
        _signals.restore(previous)


def _signal_name(exc=None) -> str:
    import signal

    signum = getattr(exc, "signum", None) or _signals.received() or signal.SIGINT
    return signal.Signals(signum).name


def _main(argv) -> int:
    try:
        parser = build_parser()            # imports the commands: FDSIM_JIT is checked here
    except FdsimError as exc:
        if "--debug" in (sys.argv[1:] if argv is None else argv):
            raise
        print(f"fdsim: error: {_one_line(exc)}", file=sys.stderr)
        return EXIT_USAGE
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:              # a usage error: one line, status 2 (--help and --version exit 0)
        if exc.code in (0, None):
            raise
        return EXIT_USAGE
    debug = args.debug
    try:
        code = int(args.func(args) or 0)
    except Interrupted as exc:
        msg = _one_line(exc)
        if msg.startswith("interrupted"):
            msg = f"interrupted ({_signal_name()})" + msg[len("interrupted"):]
        print(f"fdsim: {msg}", file=sys.stderr)
        return _signals.exit_code()
    except FdsimError as exc:
        if debug:
            raise
        print(f"fdsim: error: {_one_line(exc)}", file=sys.stderr)
        return EXIT_USAGE
    except MemoryError:
        if debug:
            raise
        print("fdsim: error: out of memory; use fewer --runs, --steps or --jobs", file=sys.stderr)
        return EXIT_USAGE
    except OSError as exc:
        if debug:
            raise
        where = f" {shown_path(exc.filename)}" if exc.filename else ""
        print(f"fdsim: error: cannot write{where}: {exc.strerror or exc}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt as exc:
        if debug:
            raise
        print(f"fdsim: interrupted ({_signal_name(exc)}); no result file was written or changed", file=sys.stderr)
        return _signals.exit_code(exc)
    except Exception as exc:               # a bug, not a verdict: its own status, one line, nothing written
        if debug:
            raise
        where = getattr(exc, "fdsim_step", None) or f"fdsim {getattr(args, 'command', None) or 'command'}"
        print(f"fdsim: internal error in {where}: {type(exc).__name__}: {_one_line(exc)}; no result file was "
              f"written or changed (--debug shows the traceback)"[:600], file=sys.stderr)
        return EXIT_INTERNAL
    if _signals.interrupted():
        # The interruption was swallowed somewhere ("Exception ignored ..."); any
        # result set was refused at its commit, so nothing changed.
        print(f"fdsim: interrupted ({_signal_name()}); no result file was written or changed", file=sys.stderr)
        return _signals.exit_code()
    return code


def _one_line(exc: BaseException) -> str:
    text = shown_text(" ".join(str(exc).split("\n")))
    return text if len(text) <= 1000 else text[:997] + "..."


if __name__ == "__main__":  # pragma: no cover
    from fdsim.cli import console

    console()
