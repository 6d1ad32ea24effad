"""Result sets replaced whole: a failure at any write leaves the old set, no stale
file survives a run that no longer writes it, sets of other commands are kept,
and the swap works without the atomic exchange as well.  Plus the run-size
guards: lazy block seeds with the numbers of ``spawn``, a bounded window of
blocks in flight, and the memory check."""
from __future__ import annotations

import errno
import tracemalloc

import numpy as np
import pytest

from fdsim.study import io
from fdsim.cli.main import main
from fdsim.errors import SimulationError

from test_bad_inputs import VEH, snapshot

RUN = ["run", VEH, "--runs", "100", "--steps", "20", "--disturbance", "uniform"]


def _main(capsys, argv):
    rc = main(argv)
    cap = capsys.readouterr()
    return rc, cap.out, cap.err


@pytest.fixture()
def full_set(tmp_path, capsys):
    """An output folder with mdf.csv and a complete study set with comparisons."""
    out = tmp_path / "out"
    assert _main(capsys, ["mdf", VEH, "--out", str(out)])[0] == 0
    rc, _, err = _main(capsys, [*RUN, "--methods", "hybrid,bounded", "--out", str(out)])
    assert rc == 0, err
    names = {p.name for p in (out / "vehicle").iterdir()}
    assert {"mdf.csv", "comparison.csv", "comparison_per_step.csv", "power.csv", "summary.json"} <= names
    return out


@pytest.mark.parametrize("nth", [1, 3, 6, 8])
def test_a_failed_write_leaves_the_old_set(full_set, capsys, monkeypatch, nth):
    """A full disk at the n-th file: exit 2, one line, and every old file intact."""
    before = snapshot(full_set)
    real = io.atomic_write_bytes
    calls = []

    def failing(path, data):
        calls.append(path)
        if len(calls) == nth:
            raise OSError(errno.ENOSPC, "No space left on device", str(path))
        real(path, data)

    monkeypatch.setattr(io, "atomic_write_bytes", failing)
    rc, _, err = _main(capsys, [*RUN, "--methods", "hybrid,bounded", "--seed", "5", "--out", str(full_set)])
    assert len(calls) == nth
    assert rc == 2 and err.count("\n") == 1 and "No space left on device" in err
    assert ".fdsim-stage-" not in err                  # the message names the final path
    assert snapshot(full_set) == before


def test_no_stale_files(full_set, capsys):
    vdir = full_set / "vehicle"
    mdf = (vdir / "mdf.csv").read_bytes()
    rc, _, _ = _main(capsys, [*RUN, "--methods", "hybrid", "--no-power", "--out", str(full_set)])
    assert rc == 0
    names = {p.name for p in vdir.iterdir()}
    assert "comparison.csv" not in names and "comparison_per_step.csv" not in names   # gone with --methods hybrid
    assert "power.csv" not in names                                                   # gone with --no-power
    assert (vdir / "mdf.csv").read_bytes() == mdf            # another command's set is kept
    assert not [p for p in full_set.iterdir() if p.name.startswith(".")]               # no lock, no staging


def test_mdf_keeps_the_study_set(full_set, capsys):
    before = snapshot(full_set)
    assert _main(capsys, ["mdf", VEH, "--out", str(full_set)])[0] == 0
    after = snapshot(full_set)
    assert after == before           # the same numbers: mdf.csv byte-identical, the rest carried over


def test_swap_without_atomic_exchange(full_set, capsys, monkeypatch):
    """Where renameat2 is missing, three renames do the swap; same outcome."""
    monkeypatch.setattr(io, "_RENAMEAT2", None)
    rc, _, _ = _main(capsys, [*RUN, "--methods", "hybrid", "--out", str(full_set)])
    assert rc == 0
    assert not (full_set / "vehicle" / "comparison.csv").exists()
    assert (full_set / "vehicle" / "mdf.csv").is_file()
    assert not [p for p in full_set.iterdir() if p.name.startswith(".")]


def test_same_seed_same_bytes_for_any_jobs(tmp_path, capsys):
    a, b = tmp_path / "a", tmp_path / "b"
    assert _main(capsys, [*RUN, "--methods", "hybrid,bounded", "--jobs", "1", "--out", str(a)])[0] == 0
    assert _main(capsys, [*RUN, "--methods", "hybrid,bounded", "--jobs", "2", "--out", str(b)])[0] == 0
    sa, sb = snapshot(a), snapshot(b)
    sa.pop("vehicle/summary.json"), sb.pop("vehicle/summary.json")      # holds the timing
    assert sa == sb and len(sa) >= 7


def test_the_output_folder_never_leaves_out(tmp_path):
    from fdsim.errors import FdsimError

    assert io.inside(tmp_path, "vehicle") == tmp_path / "vehicle"
    for bad in ("..", ".", "", "a/b", "../x"):
        with pytest.raises(FdsimError, match="would not be a folder inside"):
            io.inside(tmp_path, bad)


def test_result_sets_commit_several_entries_together(tmp_path):
    base = tmp_path / "r"
    with io.result_sets(base, ["a", "REPORT.md"]) as stage:       # an earlier set fdsim wrote
        (stage / "a").mkdir()
        (stage / "a" / "old.txt").write_text("old a")
        (stage / "REPORT.md").write_text("old report")
    with io.result_sets(base, ["a", "b", "REPORT.md"]) as stage:
        (stage / "a").mkdir()
        (stage / "a" / "new.txt").write_text("new a")
        (stage / "b").mkdir()
        (stage / "REPORT.md").write_text("new report")
        assert (base / "a" / "old.txt").is_file()           # nothing visible before the commit
    assert sorted(p.name for p in base.iterdir() if p.name[0] != ".") == ["REPORT.md", "a", "b"]
    assert [p.name for p in (base / "a").iterdir() if p.name[0] != "."] == ["new.txt"]
    assert (base / "REPORT.md").read_text() == "new report"
    with pytest.raises(RuntimeError):
        with io.result_sets(base, ["a", "REPORT.md"]) as stage:
            (stage / "REPORT.md").write_text("newer")
            raise RuntimeError("fails mid-way")
    assert (base / "REPORT.md").read_text() == "new report"
    assert sorted(p.name for p in base.iterdir() if p.name[0] != ".") == ["REPORT.md", "a", "b"]


# -- run size --------------------------------------------------------------------
def test_lazy_block_seeds_give_the_spawned_numbers():
    from fdsim.simulation.engine import BLOCK_RUNS, block_seeds

    for seed in (0, [20240602, 12345], [7, 2**31 + 5]):
        n = 23
        spawned = np.random.SeedSequence(seed).spawn(n)
        lazy = block_seeds(seed, n * BLOCK_RUNS - 3)
        assert len(lazy) == n and lazy[-1][2] == BLOCK_RUNS - 3
        for b in range(n):
            ss, first, _ = lazy[b]
            assert first == b * BLOCK_RUNS
            assert np.array_equal(ss.generate_state(4), spawned[b].generate_state(4))
            g1 = np.random.Generator(np.random.SFC64(ss)).standard_normal(3)
            g2 = np.random.Generator(np.random.SFC64(spawned[b])).standard_normal(3)
            assert np.array_equal(g1, g2)


def test_block_seeds_memory_does_not_grow_with_runs():
    from fdsim.simulation.engine import block_seeds

    tracemalloc.start()
    seeds = block_seeds([1, 2], 10**12)
    last = seeds[len(seeds) - 1]
    size, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    assert len(seeds) == 61_035_157 and last[2] > 0
    assert peak < 200_000, peak                    # a list of 61 million seeds would be ~23 GB


def test_blocks_in_flight_are_bounded():
    """Blocks are taken from the (lazy) sequence as earlier ones finish: at most
    2 x jobs ahead, whatever the number of blocks."""
    from fdsim.simulation.engine import map_blocks

    state = {"pulled": 0, "done": 0, "ahead": 0}

    class Blocks:
        def __len__(self):
            return 500

        def __iter__(self):
            for i in range(500):
                state["pulled"] += 1
                state["ahead"] = max(state["ahead"], state["pulled"] - state["done"])
                yield None, i, 1

    got = []

    def on_result(x):
        state["done"] += 1
        got.append(x)

    map_blocks(lambda seed, first, n: first, Blocks(), 2, on_result)
    assert sorted(got) == list(range(500))
    assert state["ahead"] <= 2 * 2 + 1, state


def test_memory_check_refuses_with_the_numbers(monkeypatch, tmp_path, capsys):
    from fdsim.simulation import budget

    need = budget.run_memory(steps=10**7, onset=10, n_x=4, n_y=2, p_draws=8, n_labels=6, n_vertices=10,
                             n_detectors=3, runs=10**6, jobs=2, block_runs=16384)
    assert need > 10**9
    with pytest.raises(SimulationError, match=r"would need about \d.* GB of memory .*10000000 steps"):
        budget.check_run_memory(need, steps=10**7, runs=10**6, jobs=2, available=2 * 10**9)
    budget.check_run_memory(10**6, steps=10, runs=10, jobs=1, available=2 * 10**9)       # fits: no error
    monkeypatch.setattr(budget, "available_memory", lambda: 10_000)
    out = tmp_path / "out"
    rc, _, err = _main(capsys, [*RUN, "--methods", "hybrid", "--out", str(out)])
    assert rc == 2 and err.count("\n") == 1 and "would need about" in err and "GB available" in err
    assert not out.exists()
