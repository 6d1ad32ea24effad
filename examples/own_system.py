"""Your own system in code: its minimal detectable faults, a Monte Carlo check
of the detector, and a figure.  Uses only the public API of fdsim.

A two-tank level process sampled at 1 s: states are the two levels (m), the
input is the pump flow, one actuator fault on the pump and a sensor fault on
each level sensor.  The bounded disturbance (inflow) and measurement error are
boxes; the Gaussian noise is small.

    python examples/own_system.py --runs 20000 --out example-results
"""
import argparse
from pathlib import Path

import numpy as np

import fdsim


def build_system() -> fdsim.System:
    A = np.array([[0.92, 0.00],
                  [0.06, 0.95]])
    B = np.array([[0.10],
                  [0.00]])
    C = np.eye(2)
    L = np.array([[0.50, 0.00],
                  [0.03, 0.55]])         # A - L C has eigenvalues 0.42 and 0.40
    return fdsim.System(
        A=A, B=B, C=C, L=L,
        G=B,                            # actuator fault: a pump flow offset
        P=np.eye(2),                    # sensor faults: level offsets
        E_z=np.eye(2), F_z=np.eye(2),
        W_z=[0.002, 0.001],             # box of inflow disturbances (radii)
        V_z=0.003,                      # box of measurement errors
        E_g=np.eye(2), F_g=np.eye(2),
        Q_w=1e-6 * np.eye(2), Q_v=4e-6 * np.eye(2),
        name="two tanks", output_units=("m", "m"), fault_units={"f1": "m³/s", "s1": "m", "s2": "m"},
    )


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=20000, help="runs per configuration (default: 20000)")
    ap.add_argument("--out", default="example-results", help="output folder (default: example-results)")
    args = ap.parse_args(argv)

    system = build_system()
    print(system)
    an = fdsim.analyse(system, alpha=0.05)
    print(an.mdf[["fault", "kind", "mdf", "method"]].to_string(index=False))

    res = fdsim.validate(system, alpha=0.05, runs=args.runs, seed=1, steps=60,
                         disturbances=("uniform", "worst"), analysis=an, progress=False)
    print(res)
    print(res.verdicts[["verdict", "check", "disturbance", "fault", "ci_high"]].to_string(index=False))

    out = Path(args.out)
    res.to_files(out)
    fdsim.plot.save(fdsim.plot.coverage(res), out, "coverage")
    fdsim.plot.save(fdsim.plot.separation(an, kind="sensor"), out, "separation_sensor")
    print(f"wrote {out}/")
    return 0 if set(res.verdicts["verdict"]) <= {"holds", "inconclusive"} else 1


if __name__ == "__main__":
    raise SystemExit(main())
