"""The bad-input table: every bad scenario file, option or result file is refused
with exit status 2, a single line on stderr that names the field, and no change
at all to the output folder (its bytes are compared before and after).

The cases run in-process through :func:`fdsim.cli.main.main`; signals and the
console entry point are covered by subprocess tests in ``test_signals.py``.
"""
from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

from fdsim.cli.main import main
from fdsim.study.files import POWER_RATE, RATE

SCENARIOS = Path(__file__).resolve().parents[2] / "scenarios"
VEH_PATH = SCENARIOS / "vehicle.toml"
VEHICLE = VEH_PATH.read_text(encoding="utf-8")
MANIPULATOR = (SCENARIOS / "manipulator.toml").read_text(encoding="utf-8")

A = "A = [[0.7152, 0.0220],\n     [0.2362, 1.3891]]"
B = "B = [[0.1175],\n     [0.3326]]"
C = "C = [[1, 0],\n     [0, 1]]"
G = "G = [[0.8147, 0.1270],\n     [0.9058, 0.9134]]"
P = "P = [[0.9572, 0.8003],\n     [0.4854, 0.1419]]"
K = 'K = "lqr"'
L = "L = [[0.2152, 0.0220],\n     [0.2362, 0.8891]]"
EZ = "E_z = [[0.6324, 0.2785],\n       [0.0975, 0.5469]]"
FZ = "F_z = [[0.4218, 0.7922],\n       [0.9157, 0.9595]]"
WZ = "W_z = { radius = 0.01 }"
VZ = "V_z = { radius = 0.01 }"
EG = "E_g = [[0.9575, 0.1576],\n       [0.9649, 0.9706]]"
FG = "F_g = [[0.6557, 0.8491],\n       [0.0357, 0.9340]]"
WM = "w_mean = [0, 0]"
QW = "Q_w = [[0.001, 0], [0, 0.001]]"
VM = "v_mean = [0, 0]"
QV = "Q_v = [[0.001, 0], [0, 0.001]]"
ALPHA = "alpha = 0.05"
CONF = 'confidence_set = "paper"'
RTOL = "mrpi_rtol = 1e-6"
RUNS = "runs = 20000"
STEPS = "steps = 60"
SEED = "seed = 20240602"
ONSET = "onset = 10 "
DIST = 'disturbance = ["uniform", "vertex", "worst"]'
INIT = 'init = "stationary"'
MODE = 'mode = "error"'
MAGS = "magnitudes = [0.25, 0.5, 0.75, 1.0, 1.25, 1.5, 2.0]"
METHODS = 'methods = ["hybrid", "bounded", "chi2"]'
KAPPA = "kappa = 3.0"
NAME = 'name = "vehicle"'


def edit(old: str, new: str, text: str = VEHICLE) -> str:
    assert text.count(old) == 1, old
    return text.replace(old, new)


def add(extra: str, text: str = VEHICLE) -> str:
    """``extra`` at the end (inside the last table, or a new table)."""
    return text + "\n" + extra + "\n"


def top(extra: str, text: str = VEHICLE) -> str:
    """``extra`` as top-level keys (before the first table)."""
    return extra + "\n" + text


# (id, scenario text or bytes, fragment the single stderr line must contain)
FILE_CASES = [
    ("utf8-one-bad-byte", VEHICLE.encode().replace(b"vehicle", b"veh\xffcle", 1), "not UTF-8"),
    ("utf8-latin1", VEHICLE.replace("Case II", "Cas\u00e9 II").encode("latin-1"), "not UTF-8"),
    ("binary-head", bytes(range(256)) * 12, "not UTF-8"),
    ("binary-zip-like", b"PK\x03\x04" + bytes([0x80, 0xfe, 0xff]) * 900, "not UTF-8"),
    ("nul-byte", VEHICLE.replace("[observer]", "[obs\x00erver]").encode(), "malformed TOML"),
    ("empty-file", b"", "missing plant.A"),
    ("only-comment", b"# nothing here\n", "missing plant.A"),
    ("malformed-equals", edit(ALPHA, "alpha = = 0.05").encode(), "malformed TOML"),
    ("malformed-unclosed-table", edit("[observer]", "[observer").encode(), "malformed TOML"),
    ("malformed-unterminated-string", edit(K, 'K = "lqr').encode(), "malformed TOML"),
    ("malformed-duplicate-key", edit(ALPHA, ALPHA + "\n" + ALPHA).encode(), "malformed TOML"),
    ("malformed-duplicate-table", add("[plant]\nB = 1").encode(), "malformed TOML"),
    ("nested-too-deep", ("x = " + "[" * 3000 + "]" * 3000 + "\n").encode(), "malformed TOML"),
]

TEXT_CASES = [
    # top level and tables
    ("unknown-top-key", top('colour = "red"'), "unknown key colour"),
    ("unknown-table", edit("[observer]", "[observr]"), "unknown key observr"),
    ("plant-not-table", edit("[plant]", "plant = 3\n[plant_]"), "unknown key plant_"),
    ("analysis-scalar", edit("[analysis]", "analysis = 1\n[analysis_x]"), "unknown key analysis_x"),
    ("faults-not-array", top("faults = 3"), "faults must be an array"),
    ("faults-item-scalar", top("faults = [1]"), "faults[1] must be a table"),
    ("description-number", edit('description = "Case II', 'description = 3\nx_description = "Case II'),
     "unknown key x_description"),
    ("description-not-string", edit('description = "Case II: vehicle model (Section 6.2), two actuator and two '
                                    'sensor faults"', "description = 3"), "description must be a string"),
    # the scenario name (failure 3)
    ("name-dotdot", edit(NAME, 'name = ".."'), "name must be a safe folder name"),
    ("name-dot", edit(NAME, 'name = "."'), "name must be a safe folder name"),
    ("name-empty", edit(NAME, 'name = ""'), "name must be a safe folder name"),
    ("name-slash", edit(NAME, 'name = "a/b"'), "name must be a safe folder name"),
    ("name-up", edit(NAME, 'name = "../x"'), "name must be a safe folder name"),
    ("name-backslash", edit(NAME, 'name = "a\\\\b"'), "name must be a safe folder name"),
    ("name-hidden", edit(NAME, 'name = ".hidden"'), "name must be a safe folder name"),
    ("name-leading-space", edit(NAME, 'name = " vehicle"'), "name must be a safe folder name"),
    ("name-trailing-space", edit(NAME, 'name = "vehicle "'), "name must be a safe folder name"),
    ("name-tab", edit(NAME, 'name = "a\\tb"'), "name must be a safe folder name"),
    ("name-newline", edit(NAME, 'name = "a\\nb"'), "name must be a safe folder name"),
    ("name-too-long", edit(NAME, f'name = "{"v" * 101}"'), "name must be a safe folder name"),
    ("name-colon", edit(NAME, 'name = "c:x"'), "name must be a safe folder name"),
    ("name-star", edit(NAME, 'name = "v*"'), "name must be a safe folder name"),
    ("name-number", edit(NAME, "name = 3"), "name must be a safe folder name"),
    ("name-list", edit(NAME, 'name = ["v"]'), "name must be a safe folder name"),
    # missing fields
    ("missing-A", edit(A + "\n", ""), "missing plant.A"),
    ("missing-C", edit(C + "\n", ""), "missing plant.C"),
    ("missing-L", edit(L + "\n", ""), "missing observer.L"),
    ("missing-E_z", edit(EZ + "\n", ""), "missing bounded.E_z"),
    ("missing-F_z", edit(FZ + "\n", ""), "missing bounded.F_z"),
    ("missing-W_z", edit(WZ + "\n", ""), "missing bounded.W_z"),
    ("missing-V_z", edit(VZ + "\n", ""), "missing bounded.V_z"),
    ("missing-E_g", edit(EG + "\n", ""), "missing gaussian.E_g"),
    ("missing-F_g", edit(FG + "\n", ""), "missing gaussian.F_g"),
    ("missing-Q_w", edit(QW + "\n", ""), "missing gaussian.Q_w"),
    ("missing-Q_v", edit(QV + "\n", ""), "missing gaussian.Q_v"),
    ("missing-alpha", edit(ALPHA + "\n", ""), "missing analysis.alpha"),
    # non-numeric matrix entries (failure 2)
    ("A-string-entry", edit(A, 'A = [["0.7152", 0.0220],\n     [0.2362, 1.3891]]'), "plant.A must contain only numbers"),
    ("A-string-entry-position", edit(A, 'A = [[0.7152, 0.0220],\n     [0.2362, "1.3891"]]'), "at entry (2, 2)"),
    ("A-bool-entry", edit(A, "A = [[true, 0.0220],\n     [0.2362, 1.3891]]"), "plant.A must contain only numbers"),
    ("A-table-entry", edit(A, "A = [[{x = 1}, 0.0220],\n     [0.2362, 1.3891]]"), "plant.A must contain only"),
    ("A-date-entry", edit(A, "A = [[1979-05-27, 0.0220],\n     [0.2362, 1.3891]]"), "plant.A must contain only"),
    ("A-string", edit(A, 'A = "identity"'), "plant.A must be a number or a list"),
    ("A-bool", edit(A, "A = true"), "plant.A must be a number or a list"),
    ("A-table", edit(A, "A = {a = 1}"), "plant.A must be a number or a list"),
    ("A-ragged", edit(A, "A = [[0.7152, 0.0220],\n     [0.2362]]"), "plant.A must be a rectangular array"),
    ("A-3d", edit(A, "A = [[[0.7152], [0.0220]],\n     [[0.2362], [1.3891]]]"), "plant.A must be"),
    ("A-empty", edit(A, "A = []"), "plant.A"),
    ("B-bool-entry", edit(B, "B = [[true],\n     [0.3326]]"), "plant.B must contain only numbers"),
    ("C-string-entry", edit(C, 'C = [[1, "0"],\n     [0, 1]]'), "plant.C must contain only numbers"),
    ("G-string-entry", edit(G, 'G = [[0.8147, "x"],\n     [0.9058, 0.9134]]'), "plant.G must contain only"),
    ("P-bool-entry", edit(P, "P = [[false, 0.8003],\n     [0.4854, 0.1419]]"), "plant.P must contain only"),
    ("L-bool-entry", edit(L, "L = [[0.2152, false],\n     [0.2362, 0.8891]]"), "observer.L must contain only"),
    ("E_z-string-entry", edit(EZ, 'E_z = [["a", 0.2785],\n       [0.0975, 0.5469]]'), "bounded.E_z must contain"),
    ("F_z-bool-entry", edit(FZ, "F_z = [[0.4218, 0.7922],\n       [true, 0.9595]]"), "bounded.F_z must contain"),
    ("E_g-string-entry", edit(EG, 'E_g = [["1", 0.1576],\n       [0.9649, 0.9706]]'), "gaussian.E_g must contain"),
    ("F_g-table-entry", edit(FG, "F_g = [[0.6557, {}],\n       [0.0357, 0.9340]]"), "gaussian.F_g must contain"),
    ("Q_w-string-entry", edit(QW, 'Q_w = [["0.001", 0], [0, 0.001]]'), "gaussian.Q_w must contain only"),
    ("Q_v-bool-entry", edit(QV, "Q_v = [[true, 0], [0, 0.001]]"), "gaussian.Q_v must contain only"),
    ("w_mean-bool", edit(WM, "w_mean = [true, 0]"), "gaussian.w_mean must contain only"),
    ("v_mean-string", edit(VM, 'v_mean = ["0", 0]'), "gaussian.v_mean must contain only"),
    ("K-bool-entry", edit(K, "K = [[true, 0]]"), "plant.K must contain only"),
    ("K-bad-string", edit(K, 'K = "LQR"'), "plant.K must be a matrix or \"lqr\""),
    ("W_z-radius-string", edit(WZ, 'W_z = { radius = "0.01" }'), "bounded.W_z.radius must be a number"),
    ("W_z-radius-bool", edit(WZ, "W_z = { radius = true }"), "bounded.W_z.radius must be a number"),
    ("W_z-center-string", edit(WZ, 'W_z = { radius = 0.01, center = ["0", 0] }'), "bounded.W_z.center must contain"),
    ("V_z-generators-bool", edit(VZ, "V_z = { generators = [[true, 0], [0, 1]] }"), "bounded.V_z.generators must"),
    ("W_z-scalar", edit(WZ, "W_z = 0.01"), "bounded.W_z must be a table"),
    ("W_z-both", edit(WZ, "W_z = { radius = 0.01, generators = [[1, 0], [0, 1]] }"), "bounded.W_z must give either"),
    ("W_z-neither", edit(WZ, "W_z = { center = [0, 0] }"), "bounded.W_z must give radius or generators"),
    ("W_z-unknown-key", edit(WZ, "W_z = { raduis = 0.01 }"), "unknown key bounded.W_z.raduis"),
    # shapes
    ("A-not-square", edit(A, "A = [[0.7152, 0.0220, 0],\n     [0.2362, 1.3891, 0]]"), "plant.A"),
    ("C-wrong-columns", edit(C, "C = [[1, 0, 0],\n     [0, 1, 0]]"), "plant.C must be 2x2"),
    ("L-wrong-shape", edit(L, "L = [[0.2152, 0.0220]]"), "observer.L must be 2x2"),
    ("B-wrong-rows", edit(B, "B = [[0.1175]]"), "plant.B must be 2x"),
    ("G-wrong-rows", edit(G, "G = [[0.8147, 0.1270]]"), "plant.G must be 2x2"),
    ("P-wrong-rows", edit(P, "P = [[0.9572, 0.8003]]"), "plant.P must be 2x2"),
    ("E_z-wrong-rows", edit(EZ, "E_z = [[0.6324, 0.2785]]"), "bounded.E_z must be 2x2"),
    ("F_z-wrong-rows", edit(FZ, "F_z = [[0.4218, 0.7922]]"), "bounded.F_z must be 2x2"),
    ("E_g-wrong-rows", edit(EG, "E_g = [[0.9575, 0.1576]]"), "gaussian.E_g must be 2x2"),
    ("F_g-wrong-rows", edit(FG, "F_g = [[0.6557, 0.8491]]"), "gaussian.F_g must be 2x2"),
    ("Q_w-wrong-shape", edit(QW, "Q_w = [[0.001, 0, 0], [0, 0.001, 0], [0, 0, 1]]"), "gaussian.Q_w must be 2x2"),
    ("Q_v-wrong-shape", edit(QV, "Q_v = [[0.001]]"), "gaussian.Q_v must be 2x2"),
    ("w_mean-length", edit(WM, "w_mean = [0, 0, 0]"), "gaussian.w_mean must be a vector of length 2"),
    ("v_mean-length", edit(VM, "v_mean = [0]"), "gaussian.v_mean must be a vector of length 2"),
    ("W_z-radius-length", edit(WZ, "W_z = { radius = [0.01, 0.01, 0.01] }"), "bounded.W_z.radius must be a vector"),
    ("W_z-center-length", edit(WZ, "W_z = { radius = 0.01, center = [0] }"), "bounded.W_z.center must be a vector"),
    ("V_z-generators-rows", edit(VZ, "V_z = { generators = [[1, 0, 0]] }"), "bounded.V_z.generators must be 2x"),
    ("K-wrong-shape", edit(K, "K = [[1, 0, 0]]"), "plant.K must be 1x2"),
    # values
    ("A-nan", edit(A, "A = [[nan, 0.0220],\n     [0.2362, 1.3891]]"), "plant.A must be finite"),
    ("C-inf", edit(C, "C = [[1, 0],\n     [0, inf]]"), "plant.C must be finite"),
    ("E_z-minus-inf", edit(EZ, "E_z = [[0.6324, -inf],\n       [0.0975, 0.5469]]"), "bounded.E_z must be finite"),
    ("w_mean-inf", edit(WM, "w_mean = [0, inf]"), "gaussian.w_mean must be finite"),
    ("radius-nan", edit(WZ, "W_z = { radius = nan }"), "bounded.W_z.radius must be finite"),
    ("radius-negative", edit(WZ, "W_z = { radius = -0.01 }"), "bounded.W_z.radius must be >= 0"),
    ("radius-vector-negative", edit(VZ, "V_z = { radius = [0.01, -0.02] }"), "bounded.V_z.radius must be >= 0"),
    ("Q_v-not-symmetric", edit(QV, "Q_v = [[0.001, 0.0005], [0, 0.001]]"), "gaussian.Q_v must be symmetric"),
    ("Q_v-not-psd", edit(QV, "Q_v = [[0.001, 0.01], [0.01, 0.001]]"), "gaussian.Q_v must be symmetric positive"),
    ("Q_w-negative", edit(QW, "Q_w = [[-0.001, 0], [0, 0.001]]"), "gaussian.Q_w must be symmetric positive"),
    ("observer-unstable", edit(L, "L = [[0, 0],\n     [0, 0]]"), "observer.L: observer not stable"),
    ("manipulator-misprint", edit("[1.465, -2.229]", "[1.465, -2.29]", MANIPULATOR), "observer.L"),
    # a non-stabilising feedback gain (failure 5)
    ("K-zero-unstable-plant", edit(K, "K = [[0, 0]]"), "plant.K does not stabilise the plant"),
    ("K-destabilising", edit(K, "K = [[-5, -5]]"), "plant.K does not stabilise the plant"),
    # analysis settings
    ("alpha-zero", edit(ALPHA, "alpha = 0"), "analysis.alpha must be in (0, 1)"),
    ("alpha-one", edit(ALPHA, "alpha = 1"), "analysis.alpha must be in (0, 1)"),
    ("alpha-big", edit(ALPHA, "alpha = 1.5"), "analysis.alpha must be in (0, 1)"),
    ("alpha-negative", edit(ALPHA, "alpha = -0.1"), "analysis.alpha must be in (0, 1)"),
    ("alpha-string", edit(ALPHA, 'alpha = "0.05"'), "analysis.alpha must be a number"),
    ("alpha-bool", edit(ALPHA, "alpha = true"), "analysis.alpha must be a number"),
    ("alpha-list", edit(ALPHA, "alpha = [0.05]"), "analysis.alpha must be a number"),
    ("alpha-nan", edit(ALPHA, "alpha = nan"), "analysis.alpha must be finite"),
    ("alpha-1e-300", edit(ALPHA, "alpha = 1e-300"), "analysis.alpha must be at least 1e-10"),
    ("alpha-1e-11", edit(ALPHA, "alpha = 1e-11"), "analysis.alpha must be at least 1e-10"),
    ("confidence-set-bad", edit(CONF, 'confidence_set = "papr"'), "analysis.confidence_set must be one of"),
    ("confidence-set-number", edit(CONF, "confidence_set = 1"), "analysis.confidence_set must be one of"),
    ("mdf-method-bad", edit(ALPHA, ALPHA + '\nmdf_method = "simplex"'), "analysis.mdf_method must be one of"),
    ("mrpi-rtol-zero", edit(RTOL, "mrpi_rtol = 0"), "analysis.mrpi_rtol must be in (0, 1)"),
    ("mrpi-rtol-two", edit(RTOL, "mrpi_rtol = 2"), "analysis.mrpi_rtol must be in (0, 1)"),
    ("mrpi-max-terms-zero", edit(RTOL, RTOL + "\nmrpi_max_terms = 0"), "analysis.mrpi_max_terms must be an integer >= 1"),
    ("mrpi-max-terms-float", edit(RTOL, RTOL + "\nmrpi_max_terms = 5.5"), "analysis.mrpi_max_terms must be an integer"),
    ("mrpi-max-terms-huge", edit(RTOL, RTOL + "\nmrpi_max_terms = 100000000"), "analysis.mrpi_max_terms must be"),
    ("mrpi-no-contraction", edit("mrpi_rtol = 1e-6", "mrpi_rtol = 1e-6\nmrpi_max_terms = 5", MANIPULATOR),
     "raise analysis.mrpi_max_terms (now 5)"),
    ("analysis-unknown-key", edit(ALPHA, "alpah = 0.05"), "unknown key analysis.alpah"),
    # extreme values (failure 7)
    ("A-1e200-lqr", edit(A, "A = [[1e200, 0.0220],\n     [0.2362, 1.3891]]"), "plant.A must have entries of magnitude"),
    ("L-1e200", edit(L, "L = [[0.2152, 1e200],\n     [0.2362, 0.8891]]"), "observer.L must have entries of magnitude"),
    ("E_g-1e160", edit(EG, "E_g = [[1e160, 0.1576],\n       [0.9649, 0.9706]]"), "gaussian.E_g must have entries"),
    ("E_z-1e200", edit(EZ, "E_z = [[1e200, 0.2785],\n       [0.0975, 0.5469]]"), "bounded.E_z must have entries"),
    ("E_z-1e308", edit(EZ, "E_z = [[1e308, 0.2785],\n       [0.0975, 0.5469]]"), "bounded.E_z must have entries"),
    ("E_z-1e16", edit(EZ, "E_z = [[1e16, 0.2785],\n       [0.0975, 0.5469]]"), "bounded.E_z must have entries"),
    ("Q_w-1e200", edit(QW, "Q_w = [[1e200, 0], [0, 0.001]]"), "gaussian.Q_w must have entries"),
    ("Q_v-tiny", edit(QV, "Q_v = [[1e-200, 0], [0, 0.001]]"), "gaussian.Q_v must have entries"),
    ("radius-1e200", edit(WZ, "W_z = { radius = 1e200 }"), "bounded.W_z.radius must be of magnitude"),
    ("center-1e300", edit(WZ, "W_z = { radius = 0.01, center = [1e300, 0] }"), "bounded.W_z.center must have"),
    ("C-1e-300", edit(C, "C = [[1, 1e-300],\n     [0, 1]]"), "plant.C must have entries of magnitude"),
    ("G-minus-1e20", edit(G, "G = [[-1e20, 0.1270],\n     [0.9058, 0.9134]]"), "plant.G must have entries"),
    # [simulation]
    ("runs-zero", edit(RUNS, "runs = 0"), "simulation.runs must be an integer >= 1"),
    ("runs-negative", edit(RUNS, "runs = -5"), "simulation.runs must be an integer >= 1"),
    ("runs-string", edit(RUNS, 'runs = "100"'), "simulation.runs must be an integer"),
    ("runs-float", edit(RUNS, "runs = 100.5"), "simulation.runs must be an integer"),
    ("runs-bool", edit(RUNS, "runs = true"), "simulation.runs must be an integer"),
    ("runs-huge", edit(RUNS, "runs = 9000000000000000000"), "simulation.runs must be an integer <="),
    ("steps-zero", edit(STEPS, "steps = 0"), "simulation.steps must be an integer >= 1"),
    ("steps-before-onset", edit(STEPS, "steps = 10"), "simulation.steps must be after the fault onset"),
    ("steps-huge", edit(STEPS, "steps = 100000000000"), "simulation.steps must be an integer <="),
    ("onset-negative", edit(ONSET, "onset = -1 "), "simulation.onset must be an integer >= 0"),
    ("seed-negative", edit(SEED, "seed = -1"), "simulation.seed must be an integer >= 0"),
    ("seed-string", edit(SEED, 'seed = "abc"'), "simulation.seed must be an integer"),
    ("disturbance-typo", edit(DIST, 'disturbance = ["unifrom"]'), "simulation.disturbance must be one of"),
    ("disturbance-empty", edit(DIST, "disturbance = []"), "simulation.disturbance must be a name or a non-empty"),
    ("disturbance-number", edit(DIST, "disturbance = 3"), "simulation.disturbance must be a name or"),
    ("init-bad", edit(INIT, 'init = "hot"'), "simulation.init must be one of"),
    ("mode-bad", edit(MODE, 'mode = "plnt"'), "simulation.mode must be one of"),
    ("magnitudes-empty", edit(MAGS, "magnitudes = []"), "simulation.magnitudes must be a non-empty list"),
    ("magnitudes-scalar", edit(MAGS, "magnitudes = 1.0"), "simulation.magnitudes must be a non-empty list"),
    ("magnitudes-string", edit(MAGS, 'magnitudes = [0.5, "1"]'), "simulation.magnitudes[2] must be a number"),
    ("magnitudes-negative", edit(MAGS, "magnitudes = [-0.5]"), "simulation.magnitudes[1] must be in [0, inf]"),
    ("jobs-zero", edit(MAGS, MAGS + "\njobs = 0"), "simulation.jobs must be an integer >= 1"),
    ("jobs-huge", edit(MAGS, MAGS + "\njobs = 100000"), "simulation.jobs must be an integer <="),
    ("level-zero", edit(MAGS, MAGS + "\nlevel = 0"), "simulation.level must be in (0, 1)"),
    ("level-one", edit(MAGS, MAGS + "\nlevel = 1"), "simulation.level must be in (0, 1)"),
    ("u_ref-length", edit(MAGS, MAGS + "\nu_ref = [0, 0]"), "simulation.u_ref must be a vector of length 1"),
    ("u_ref-string", edit(MAGS, MAGS + '\nu_ref = ["0"]'), "simulation.u_ref must contain only numbers"),
    ("simulation-unknown-key", edit(RUNS, "rnus = 100"), "unknown key simulation.rnus"),
    # [comparison]
    ("methods-typo", edit(METHODS, 'methods = ["chi3"]'), "comparison.methods must be one of"),
    ("methods-empty", edit(METHODS, "methods = []"), "comparison.methods must be a name or a non-empty list"),
    ("methods-number", edit(METHODS, "methods = 3"), "comparison.methods must be a name or"),
    ("kappa-zero", edit(KAPPA, "kappa = 0"), "comparison.kappa must be in (0, inf]"),
    ("kappa-string", edit(KAPPA, 'kappa = "3"'), "comparison.kappa must be a number"),
    # [[faults]]
    ("fault-kind", add('[[faults]]\nkind = "actuatr"\nindex = 1'), "faults[1].kind must be one of"),
    ("fault-index-zero", add('[[faults]]\nkind = "actuator"\nindex = 0'), "faults[1].index must be an integer >= 1"),
    ("fault-index-high", add('[[faults]]\nkind = "sensor"\nindex = 3'), "faults[1].index must be in 1..2"),
    ("fault-index-string", add('[[faults]]\nkind = "sensor"\nindex = "1"'), "faults[1].index must be an integer"),
    ("fault-magnitude-negative", add('[[faults]]\nkind = "sensor"\nindex = 1\nmagnitude = -1'),
     "faults[1].magnitude must be in [0, inf]"),
    ("fault-unit", add('[[faults]]\nkind = "sensor"\nindex = 1\nunit = "volts"'), "faults[1].unit must be one of"),
    ("fault-missing-kind", add("[[faults]]\nindex = 1"), "missing faults[1].kind"),
    ("fault-missing-index", add('[[faults]]\nkind = "sensor"'), "missing faults[1].index"),
    ("fault-unknown-key", add('[[faults]]\nkind = "sensor"\nindex = 1\nsize = 2'), "unknown key faults[1].size"),
    ("fault-second", add('[[faults]]\nkind = "sensor"\nindex = 1\n[[faults]]\nkind = "sensor"\nindex = 9'),
     "faults[2].index must be in 1..2"),
    # [reference]
    ("reference-mdf-scalar", add("[reference]\nmdf = 3"), "reference.mdf must be a table"),
    ("reference-unknown-fault", add("[reference]\nmdf = { f9 = 1.0 }"), "unknown key reference.mdf.f9"),
    ("reference-negative", add("[reference]\nmdf = { f1 = -1.0 }"), "reference.mdf.f1 must be in [0, inf]"),
    ("reference-source-number", add("[reference]\nsource = 3"), "reference.source must be a string"),
]

VEH = str(VEH_PATH)
# (id, argv after the command and scenario, fragment)
RUN_OPTION_CASES = [
    ("runs-zero", ["--runs", "0"], "--runs must be an integer >= 1"),
    ("runs-word", ["--runs", "many"], "--runs must be an integer"),
    ("runs-empty", ["--runs", ""], "--runs must be an integer"),
    ("runs-float", ["--runs", "1e3"], "--runs must be an integer"),
    ("runs-huge", ["--runs", "100000000000000000000"], "--runs must be an integer <="),
    ("steps-zero", ["--steps", "0"], "--steps must be an integer >= 1"),
    ("steps-word", ["--steps", "x"], "--steps must be an integer"),
    ("steps-before-onset", ["--steps", "5"], "steps must be after the fault onset"),
    ("steps-huge", ["--steps", "1000000000000"], "--steps must be an integer <="),
    ("seed-negative", ["--seed", "-1"], "--seed must be an integer >= 0"),
    ("seed-word", ["--seed", "s"], "--seed must be an integer"),
    ("jobs-zero", ["--jobs", "0"], "--jobs must be an integer >= 1"),
    ("jobs-huge", ["--jobs", "99999"], "--jobs must be an integer <="),
    ("methods-empty", ["--methods", ""], "--methods must be one of"),
    ("methods-trailing-comma", ["--methods", "hybrid,"], "--methods must be one of"),
    ("methods-typo", ["--methods", "hybird"], "--methods must be one of"),
    ("disturbance-empty", ["--disturbance", ""], "--disturbance must be one of"),
    ("disturbance-typo", ["--disturbance", "worse"], "--disturbance must be one of"),
    ("init-typo", ["--init", "hot"], "--init must be one of"),
    ("mode-typo", ["--mode", "plnt"], "--mode must be one of"),
    ("magnitude-word", ["--magnitude", "big"], "--magnitude must be a number"),
    ("magnitude-negative", ["--magnitude", "-1"], "--magnitude must be in [0, inf], got -1"),
    ("magnitude-nan", ["--magnitude", "nan"], "--magnitude must be finite, got nan"),
    ("kappa-zero", ["--kappa", "0"], "kappa"),
    ("kappa-word", ["--kappa", "x"], "kappa"),
    ("unknown-option", ["--rnus", "10"], "unrecognized arguments: --rnus"),
    ("runs-without-value", ["--runs"], "argument --runs: expected one argument"),
]

# (id, argv, fragment): the command line itself
ARGV_CASES = [
    ("no-command", [], "the following arguments are required"),
    ("unknown-command", ["simulation", VEH], "invalid choice"),
    ("mdf-no-scenario", ["mdf"], "the following arguments are required: scenario"),
    ("mdf-missing-file", ["mdf", "nothere.toml"], "cannot read scenario"),
    ("mdf-directory", ["mdf", str(SCENARIOS)], "cannot read scenario"),
    ("plot-scale-word", ["plot", VEH, "--scale", "x"], "--scale must be a number"),
    ("plot-disturbance", ["plot", VEH, "--disturbance", "worse"], "--disturbance must be one of"),
    ("reproduce-no-scenarios", ["reproduce", "--scenarios", ""], "--scenarios must name at least one"),
    ("reproduce-missing", ["reproduce", "--scenarios", "nothere.toml"], "nothere.toml"),
]


# ------------------------------------------------------------------ helpers
def snapshot(folder: Path) -> dict:
    """Every file (hidden ones included) and folder under ``folder``, with its bytes."""
    out = {}
    for p in sorted(folder.rglob("*")):
        rel = p.relative_to(folder).as_posix()
        out[rel] = p.read_bytes() if p.is_file() else None
    return out


def existing_results(tmp_path: Path) -> Path:
    """An output folder that already holds results of an earlier run."""
    out = tmp_path / "out"
    (out / "vehicle").mkdir(parents=True)
    (out / "vehicle" / "mdf.csv").write_bytes(b"fault,mdf\nf1,1.0\n")
    (out / "vehicle" / "summary.json").write_bytes(b'{"scenario": "vehicle"}\n')
    (out / "summary.json").write_bytes(b"not to be overwritten\n")
    return out


def check_refused(capsys, argv, out: Path, fragment: str, before: dict | None = None, code: int = 2):
    before = snapshot(out) if before is None else before
    rc = main(argv)
    cap = capsys.readouterr()
    lines = cap.err.splitlines()
    assert rc == code, (rc, cap.err, cap.out[-500:])
    assert len(lines) == 1, cap.err
    assert lines[0].startswith("fdsim: error: "), lines[0]
    assert fragment in lines[0], lines[0]
    assert "Traceback" not in cap.err + cap.out
    assert ".fdsim-stage-" not in cap.err
    assert snapshot(out) == before


# ------------------------------------------------------------------ tests
@pytest.mark.parametrize("data, fragment", [c[1:] for c in FILE_CASES], ids=[c[0] for c in FILE_CASES])
def test_bad_file(tmp_path, capsys, data, fragment):
    out = existing_results(tmp_path)
    path = tmp_path / "vehicle.toml"
    path.write_bytes(data)
    check_refused(capsys, ["mdf", str(path), "--out", str(out)], out, fragment)


@pytest.mark.parametrize("text, fragment", [c[1:] for c in TEXT_CASES], ids=[c[0] for c in TEXT_CASES])
def test_bad_scenario_value(tmp_path, capsys, text, fragment):
    out = existing_results(tmp_path)
    path = tmp_path / "vehicle.toml"
    path.write_text(text, encoding="utf-8")
    check_refused(capsys, ["mdf", str(path), "--out", str(out)], out, fragment)


@pytest.mark.parametrize("opts, fragment", [c[1:] for c in RUN_OPTION_CASES], ids=[c[0] for c in RUN_OPTION_CASES])
def test_bad_run_option(tmp_path, capsys, opts, fragment):
    out = existing_results(tmp_path)
    check_refused(capsys, ["run", VEH, "--out", str(out), *opts], out, fragment)


@pytest.mark.parametrize("argv, fragment", [c[1:] for c in ARGV_CASES], ids=[c[0] for c in ARGV_CASES])
def test_bad_command_line(tmp_path, capsys, monkeypatch, argv, fragment):
    out = existing_results(tmp_path)
    monkeypatch.chdir(tmp_path)
    argv = [*argv, "--out", str(out)] if argv and argv[0] in ("mdf", "plot", "reproduce") and len(argv) > 1 else argv
    check_refused(capsys, argv, out, fragment)


def test_reproduce_refuses_two_scenarios_of_one_name(tmp_path, capsys):
    out = existing_results(tmp_path)
    for d in ("a", "b"):
        (tmp_path / d).mkdir()
        (tmp_path / d / "vehicle.toml").write_text(VEHICLE, encoding="utf-8")
    check_refused(capsys, ["reproduce", "--scenarios", f"{tmp_path / 'a' / 'vehicle.toml'},"
                           f"{tmp_path / 'b' / 'vehicle.toml'}", "--out", str(out)], out,
                  "names two scenarios called 'vehicle'")


# -- plant mode needs a stabilising gain, computed only then (failure 5) -----
PLANT_CASES = [
    ("lqr-with-B-zero", edit(B, "B = [[0],\n     [0]]"), "plant.K"),
    ("unstable-without-K", edit(K + "\n", ""), "plant.K is not set"),
]


@pytest.mark.parametrize("text, fragment", [c[1:] for c in PLANT_CASES], ids=[c[0] for c in PLANT_CASES])
def test_plant_mode_refuses_a_non_stabilising_feedback(tmp_path, capsys, text, fragment):
    out = existing_results(tmp_path)
    path = tmp_path / "vehicle.toml"
    path.write_text(text, encoding="utf-8")
    check_refused(capsys, ["run", str(path), "--mode", "plant", "--runs", "50", "--steps", "20", "--methods",
                           "hybrid", "--no-power", "--out", str(out)], out, fragment)


def test_lqr_is_not_computed_for_mdf(tmp_path, capsys):
    """``K = "lqr"`` with B = 0 has no LQR gain, but the MDF does not need one."""
    path = tmp_path / "vehicle.toml"
    path.write_text(edit(B, "B = [[0],\n     [0]]"), encoding="utf-8")
    assert main(["mdf", str(path), "--out", str(tmp_path / "o")]) == 0
    assert capsys.readouterr().err == ""


def test_lqr_refusal_names_the_spectral_radius():
    from fdsim.errors import StabilityError
    from fdsim.model.scenario import scenario_from_dict
    import tomllib

    sc = scenario_from_dict(tomllib.loads(edit(B, "B = [[0],\n     [0]]")))
    with pytest.raises(StabilityError, match=r"^plant\.K = \"lqr\"") as info:
        sc.model.K
    assert "spectral radius" in str(info.value) or "Riccati" in str(info.value)
    ok = scenario_from_dict(tomllib.loads(VEHICLE))                  # negative control
    K_ = ok.model.K
    import numpy as np

    assert np.max(np.abs(np.linalg.eigvals(ok.model.A - ok.model.B @ K_))) < 1


# -- output folders -----------------------------------------------------------
def test_out_is_a_file(tmp_path, capsys):
    out = tmp_path / "out"
    out.write_bytes(b"a file\n")
    rc = main(["mdf", VEH, "--out", str(out)])
    err = capsys.readouterr().err
    assert rc == 2 and err.count("\n") == 1 and "cannot write" in err and str(out) in err
    assert out.read_bytes() == b"a file\n"


def test_locked_output_is_refused(tmp_path, capsys):
    from fdsim.study import io

    out = existing_results(tmp_path)
    before = snapshot(out)
    fd = io._lock(out, "vehicle")                # another command holds the results
    try:
        rc = main(["mdf", VEH, "--out", str(out)])
        err = capsys.readouterr().err
        assert rc == 2 and err.count("\n") == 1
        assert "being written by another fdsim command" in err and "vehicle" in err
    finally:
        io._unlock(out, "vehicle", fd)
    assert snapshot(out) == before
    assert main(["mdf", VEH, "--out", str(out)]) == 0          # negative control: free again
    capsys.readouterr()
    assert (out / "vehicle" / "mdf.csv").read_bytes() != before["vehicle/mdf.csv"]


# -- fdsim plot on damaged results (failure 12) -------------------------------
@pytest.fixture(scope="module")
def study_results(tmp_path_factory):
    """Genuine results of a small study, to damage."""
    base = tmp_path_factory.mktemp("results")
    argv = ["run", VEH, "--runs", "120", "--steps", "30", "--methods", "hybrid", "--disturbance", "uniform",
            "--out", str(base)]
    assert main(argv) == 0
    assert main(["mdf", VEH, "--out", str(base)]) == 0
    return base


def _lines(path: Path) -> list[str]:
    return path.read_text(encoding="utf-8").splitlines(keepends=True)


def _cut(path: Path, n: int) -> None:
    path.write_text("".join(_lines(path)[:n]), encoding="utf-8")


def _drop_column(path: Path, col: str) -> None:
    rows = [line.rstrip("\n").split(",") for line in _lines(path)]
    j = rows[0].index(col)
    path.write_text("".join(",".join(r[:j] + r[j + 1:]) + "\n" for r in rows), encoding="utf-8")


def _set_cell(path: Path, row: int, col: str, value: str) -> None:
    rows = [line.rstrip("\n").split(",") for line in _lines(path)]
    rows[row][rows[0].index(col)] = value
    path.write_text("".join(",".join(r) + "\n" for r in rows), encoding="utf-8")


def _edit_summary(path: Path, **changes) -> None:
    doc = json.loads(path.read_text(encoding="utf-8"))
    doc.update(changes)
    path.write_text(json.dumps(doc), encoding="utf-8")


PLOT_CASES = [
    ("per-step-cut-to-4-lines", lambda d: _cut(d / "per_step.csv", 4), "per_step.csv has 3 rows"),
    ("per-step-header-only", lambda d: _cut(d / "per_step.csv", 1), "per_step.csv has 0 rows"),
    ("per-step-lost-last-row", lambda d: _cut(d / "per_step.csv", len(_lines(d / "per_step.csv")) - 1),
     "per_step.csv has"),
    ("per-step-no-rate-column", lambda d: _drop_column(d / "per_step.csv", RATE), "per_step.csv lacks the column"),
    ("per-step-no-k-column", lambda d: _drop_column(d / "per_step.csv", "k"), "per_step.csv lacks the column"),
    ("per-step-rate-above-1", lambda d: _set_cell(d / "per_step.csv", 5, RATE, "1.5"), "rates must lie in [0, 1]"),
    ("per-step-rate-missing", lambda d: _set_cell(d / "per_step.csv", 5, RATE, ""), f"per_step.csv: column {RATE}"),
    ("per-step-rate-word", lambda d: _set_cell(d / "per_step.csv", 5, RATE, "high"), f"per_step.csv: column {RATE}"),
    ("per-step-foreign-fault", lambda d: _set_cell(d / "per_step.csv", 40, "fault", "f9"), "faults f9"),
    ("per-step-duplicate-step", lambda d: _set_cell(d / "per_step.csv", 2, "k", "1"), "k = 1..30 once each"),
    ("per-step-runs-differ", lambda d: _set_cell(d / "per_step.csv", 3, "runs", "7"), "runs differ"),
    ("summary-other-scenario", lambda d: _edit_summary(d / "summary.json", scenario="manipulator"),
     "belongs to scenario 'manipulator'"),
    ("summary-other-alpha", lambda d: _edit_summary(d / "summary.json", alpha=0.01), "alpha = 0.01"),
    ("summary-no-steps", lambda d: _edit_summary(d / "summary.json", steps=None), "steps must be a non-negative"),
    ("summary-truncated", lambda d: (d / "summary.json").write_text('{"scenario": "veh', encoding="utf-8"),
     "cannot read the results"),
    ("summary-not-object", lambda d: (d / "summary.json").write_text("[1, 2]", encoding="utf-8"),
     "summary.json is not a JSON object"),
    ("power-no-runs-column", lambda d: _drop_column(d / "power.csv", "runs"), "power.csv lacks the column"),
    ("power-rate-negative", lambda d: _set_cell(d / "power.csv", 1, POWER_RATE, "-0.1"), "power.csv: rates"),
    ("mdf-other-value", lambda d: _set_cell(d / "mdf.csv", 1, "mdf", "123.0"), "MDF of f1 is 123"),
    ("mdf-no-row", lambda d: _cut(d / "mdf.csv", 2), "has no row for fault f2"),
]


@pytest.mark.parametrize("damage, fragment", [c[1:] for c in PLOT_CASES], ids=[c[0] for c in PLOT_CASES])
def test_plot_refuses_damaged_results(tmp_path, capsys, study_results, damage, fragment):
    out = tmp_path / "out"
    shutil.copytree(study_results, out)
    damage(out / "vehicle")
    check_refused(capsys, ["plot", VEH, "--out", str(out)], out, fragment)


def test_plot_checks_pass_on_genuine_results(study_results):
    """Negative control: the checks accept the files a run wrote."""
    import pandas as pd

    from fdsim.cli.plot import read_study_tables
    from fdsim.study.files import check_study_tables
    from fdsim.model.scenario import load_scenario

    tables = read_study_tables(study_results / "vehicle")
    assert tables is not None and len(tables["power"]) > 0
    check_study_tables(load_scenario(VEH), study_results / "vehicle", tables)
    assert isinstance(tables["per_step"], pd.DataFrame)


def test_table_size():
    n = (len(FILE_CASES) + len(TEXT_CASES) + len(RUN_OPTION_CASES) + len(ARGV_CASES) + len(PLANT_CASES)
         + len(PLOT_CASES) + 3)
    assert n >= 150, n
