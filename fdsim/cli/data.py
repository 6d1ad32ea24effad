"""``fdsim simulate`` (a log of one trajectory of the plant) and ``fdsim detect``
(the detector run on a recorded log); see :mod:`fdsim.study.recorded`."""
from __future__ import annotations

import json

from fdsim.cli.main import _out_dir, add_analysis_options, add_isolation_option, add_scenario_argument, \
    load_scenario_args
from fdsim.errors import FdsimError, ScenarioError

DETECT_FILES = ("detect",)


def _kv(text: str | None, option: str) -> dict[str, str]:
    out = {}
    for part in filter(None, (p.strip() for p in (text or "").split(","))):
        key, sep, value = part.partition("=")
        if not sep or not key.strip() or not value.strip():
            raise ScenarioError(f"{option} must be NAME=COLUMN pairs separated by commas, got {part!r}")
        out[key.strip()] = value.strip()
    return out


def _numbers(text: str | None, option: str):
    if text is None:
        return None
    try:
        return [float(x) for x in text.split(",")]
    except ValueError:
        raise ScenarioError(f"{option} must be numbers separated by commas, got {text!r}") from None


def cmd_simulate(args) -> int:
    """``fdsim simulate``: one trajectory of the plant written as a log (CSV)."""
    from pathlib import Path

    import pandas as pd

    from fdsim.model.config import _cli_float, _cli_int
    from fdsim.study.io import atomic_write_text, shown
    from fdsim.study.recorded import simulate_log

    sc = load_scenario_args(args)
    if not args.out or not args.out.strip():
        raise ScenarioError("--out must name the log file to write, got none")
    out = Path(args.out)
    if out.is_dir():
        raise ScenarioError(f"--out must be a file, got the folder {out}")
    inputs = None
    if args.inputs is not None:
        try:
            inputs = pd.read_csv(args.inputs).to_numpy(dtype=float)
        except (OSError, ValueError) as exc:
            raise ScenarioError(f"--inputs: cannot read {args.inputs}: {' '.join(str(exc).split())}"[:300]) from None
    given = lambda v, conv, option, default: default if v is None else conv(v, option)  # noqa: E731
    log = simulate_log(sc, steps=given(args.steps, _cli_int, "--steps", 200), fault=args.fault,
                       magnitude=given(args.magnitude, _cli_float, "--magnitude", 1.0),
                       fault_onset=given(args.fault_onset, _cli_int, "--fault-onset", 10),
                       disturbance="uniform" if args.disturbance is None else args.disturbance,
                       seed=given(args.seed, _cli_int, "--seed", 0), inputs=inputs)
    text = log.to_csv(index=False, float_format="%.17g", lineterminator="\n")
    header = text.split("\n", 1)[0]
    if out.exists():
        with open(out, encoding="utf-8", errors="replace") as fh:
            if fh.readline().rstrip("\n") != header:
                raise FdsimError(f"{shown(out)} exists and is not a log fdsim simulate wrote; refusing to replace "
                                 f"it (choose another --out)")
    atomic_write_text(out, text)
    print(f"wrote {shown(out)} ({len(log)} steps, fault {args.fault or 'none'})")
    return 0


def cmd_detect(args) -> int:
    """``fdsim detect``: the detector run on a recorded log; writes the detections,
    the summary and the figure, prints the summary; 1 with ``--fail-on-alarm`` after an alarm."""
    from fdsim.analysis.core import analyse_scenario
    from fdsim.model.config import FIELDS, _cli_float, _cli_int, _cli_persistence, check_persistence
    from fdsim.report.detect_figure import caption_detection, figure_detection
    from fdsim.report.figures import save_figure
    from fdsim.study.io import output_dir, shown, write_json
    from fdsim.study.provenance import command_line
    from fdsim.study.recorded import DetectionsWriter, detect

    sc = load_scenario_args(args)
    rule = None if args.persistence is None else check_persistence(
        _cli_persistence(args.persistence, "--persistence"), "--persistence")
    with output_dir(_out_dir(args, sc) / "detect", replaces=None) as out:
        an = analyse_scenario(sc)               # once, for the detector and the figure
        writer = DetectionsWriter(out / "detections.csv")
        with writer:
            res = detect(sc, args.data, analysis=an, columns=_kv(args.columns, "--columns"), x0=_numbers(args.x0, "--x0"),
                         burn_in=None if args.burn_in is None else _cli_int(args.burn_in, "--burn-in"),
                         e0_radius=None if args.e0_radius is None else _cli_float(args.e0_radius, "--e0-radius"),
                         missing=args.missing, command=command_line(), sink=writer.write,
                         isolation=None if args.isolation is None else FIELDS["isolation"][0](args.isolation,
                                                                                             "--isolation"),
                         persistence=rule)
        write_json(out / "summary.json", res.summary)
        title = f"{sc.name}: the log's residuals against R"
        fig = figure_detection(res.detections, an.R, burn_in=res.summary["burn_in"], units=sc.output_units)
        save_figure(fig, out / "figures", "detect", caption=caption_detection(title, res.summary["burn_in"]))
        s = res.summary
        if args.json:
            print(json.dumps(s, indent=2))
        else:
            print(f"{sc.name}: {s['steps']} steps, burn-in {s['burn_in']} ({s['burn_in_rule']})")
            if s["first_alarm"] is None:
                print("no alarm")
            else:
                runs = ", ".join(f"{a}-{b}" if a != b else f"{a}" for a, b in s["alarm_steps"][:8])
                more = " ..." if len(s["alarm_steps"]) > 8 else ""
                print(f"first alarm at k = {s['first_alarm']}; {s['alarms']} alarms (steps {runs}{more}); "
                      f"isolated: {s['isolated']}")
            if s["missing"]:
                print(f"missing samples: {s['missing']} ({s['missing_rule']})")
            if s["extra_columns"]:
                print(f"columns not used: {', '.join(s['extra_columns'])}")
            print(f"wrote {shown(out)}/")
    if args.fail_on_alarm and res.summary["alarms"]:
        return 1
    return 0


def register(sub) -> None:
    """Add ``simulate`` and ``detect`` to the sub-parsers ``sub``."""
    p = sub.add_parser("simulate", help="one trajectory of the plant, written as a log",
                       description="One trajectory of the true plant (1) with the scenario's noise models, written "
                                   "as a CSV log: k, the inputs, the outputs (named as in the scenario's [signals], "
                                   "else u1.., y1..), the true fault and its magnitude.")
    add_scenario_argument(p)
    p.add_argument("--fault", help="fault label, e.g. f1 or s2 (default: none)")
    p.add_argument("--magnitude", help="fault magnitude in MDF units (default: 1)")
    p.add_argument("--fault-onset", help="last healthy step (default: 10)")
    p.add_argument("--steps", help="steps of the log (default: 200)")
    p.add_argument("--disturbance", help="bounded disturbances: uniform (in their sets), vertex (a random vertex of "
                                         "their boxes at each step) or worst (the adversary that pushes the "
                                         "residual toward the boundary of R at every step, along the vertex of "
                                         "R_z of smallest healthy coverage) (default: uniform)")
    p.add_argument("--seed", help="seed (default: 0)")
    p.add_argument("--inputs", help="CSV file of the inputs, one row per step (default: the feedback, else zero)")
    p.add_argument("--out", required=True, help="the log file to write (CSV; required, no default)")
    add_analysis_options(p)
    p.set_defaults(func=cmd_simulate)

    d = sub.add_parser("detect", help="run the detector on a recorded log",
                       description="The scenario's observer run on the logged inputs and outputs; each residual "
                                   "checked against R, alarms isolated by the swept sets R + lambda_i [f_i*, inf) "
                                   "(or, with --isolation at-mdf, by the faulty sets at the MDFs).",
                       epilog="exit status: 0 processed; 1 with --fail-on-alarm when an alarm was raised; 2 bad "
                              "input; 4 an internal error")
    add_scenario_argument(d)
    d.add_argument("data", help="the log: a CSV file with u1.., y1.. or the scenario's [signals] names (and "
                                "optionally k)")
    d.add_argument("--columns", help="signal=column pairs, e.g. y1=angle,u1=torque (a signal is y1 or its "
                                     "[signals] name; default: the scenario's names, else u1.., y1..)")
    d.add_argument("--x0", help="the observer's initial estimate, comma-separated (default: zero)")
    d.add_argument("--burn-in", help="steps without alarms at the start (default: from the decay rate of A - L C)")
    d.add_argument("--e0-radius", help="a bound on every entry of the initial estimation error: the burn-in is "
                                       "then the steps until it moves the residual by under 1%% of R (default: "
                                       "from the decay rate alone)")
    d.add_argument("--missing", default="error", choices=("error", "skip", "hold"),
                   help="empty or NaN cells: refuse, skip the step (predict only) or hold the last sample "
                        "(default: error)")
    d.add_argument("--out", help="results folder (default: results/; the files go to <out>/<scenario>/detect/)")
    d.add_argument("--json", action="store_true", help="print the summary as one JSON object")
    d.add_argument("--fail-on-alarm", action="store_true", help="exit with status 1 when an alarm was raised")
    d.add_argument("--persistence", help="the alarm rule: m (an alarm after m consecutive exits of R) or m/n (m of "
                                         "the last n) (default: 1, every exit)")
    add_analysis_options(d)
    add_isolation_option(d)
    d.set_defaults(func=cmd_detect)
