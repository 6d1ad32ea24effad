"""No file of a user's is ever deleted: what fdsim wrote (listed in the manifest of
its result folder), it may replace; what it did not write, it refuses with exit 2
and one line naming the path, and nothing changes on disk."""
from __future__ import annotations

import pytest

import fdsim
from fdsim.cli.main import main
from fdsim.study import io

VEH = "scenarios/vehicle.toml"
SMALL = ["--runs", "60", "--steps", "20", "--disturbance", "uniform", "--methods", "hybrid", "--no-power"]


def _main(capsys, argv):
    rc = main(argv)
    cap = capsys.readouterr()
    return rc, cap.out, cap.err


def _tree(folder):
    return {p.relative_to(folder).as_posix(): (p.read_bytes() if p.is_file() else None)
            for p in sorted(folder.rglob("*"))}


@pytest.mark.parametrize("command", [["mdf", VEH], ["run", VEH, *SMALL]])
def test_a_user_file_where_the_result_folder_goes_is_refused(tmp_path, capsys, command):
    out = tmp_path / "Y"
    out.mkdir()
    (out / "vehicle").write_text("notes\n")
    before = _tree(out)
    rc, _, err = _main(capsys, [*command, "--out", str(out)])
    assert rc == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "vehicle is a file, not a result folder, which fdsim did not write" in lines[0]
    assert _tree(out) == before


def test_a_user_folder_where_the_report_goes_is_refused(tmp_path, capsys):
    out = tmp_path / "Z"
    (out / "REPORT.md").mkdir(parents=True)
    (out / "REPORT.md" / "notes.txt").write_text("n\n")
    before = _tree(out)
    rc, _, err = _main(capsys, ["reproduce", "--scenarios", "vehicle", "--runs", "50", "--out", str(out)])
    assert rc == 2 and "REPORT.md is a folder, which fdsim did not write" in err
    assert _tree(out) == before


def test_a_user_file_named_figures_is_refused_by_plot(tmp_path, capsys):
    out = tmp_path / "out"
    assert _main(capsys, ["mdf", VEH, "--out", str(out)])[0] == 0
    (out / "vehicle" / "figures").write_text("my figures\n")
    before = _tree(out)
    rc, _, err = _main(capsys, ["plot", VEH, "--runs", "40", "--out", str(out)])
    assert rc == 2 and "figures is in the result folder, which fdsim did not write" in err
    assert _tree(out) == before


def test_what_fdsim_wrote_it_replaces_and_a_users_notes_are_kept(tmp_path, capsys):
    out = tmp_path / "out"
    assert _main(capsys, ["run", VEH, *SMALL, "--out", str(out)])[0] == 0
    listed = (out / "vehicle" / io.MANIFEST).read_text().split()
    assert "summary.json" in listed and "per_step.csv" in listed
    (out / "vehicle" / "notes.txt").write_text("mine\n")
    assert _main(capsys, ["run", VEH, *SMALL, "--seed", "5", "--out", str(out)])[0] == 0
    assert (out / "vehicle" / "notes.txt").read_text() == "mine\n"
    assert "notes.txt" not in (out / "vehicle" / io.MANIFEST).read_text().split()
    # reproduce replaces the whole folder: the notes are not fdsim's, so it refuses
    rc, _, err = _main(capsys, ["reproduce", "--scenarios", VEH, "--runs", "50", "--out", str(out)])
    assert rc == 2 and "notes.txt is in the result folder, which fdsim did not write" in err
    assert (out / "vehicle" / "notes.txt").read_text() == "mine\n"


def test_a_folder_of_an_earlier_version_without_manifest_is_replaced(tmp_path, capsys):
    out = tmp_path / "out"
    assert _main(capsys, ["run", VEH, *SMALL, "--out", str(out)])[0] == 0
    (out / "vehicle" / io.MANIFEST).unlink()       # as an earlier version left it
    assert _main(capsys, ["run", VEH, *SMALL, "--seed", "4", "--out", str(out)])[0] == 0
    # negative control: the same folder with a user's file of an fdsim-like name that the
    # manifest does not list is refused
    (out / "vehicle" / "per_step.csv").write_text("user's\n")
    listed = (out / "vehicle" / io.MANIFEST).read_text().replace("per_step.csv\n", "")
    (out / "vehicle" / io.MANIFEST).write_text(listed)
    rc, _, err = _main(capsys, ["run", VEH, *SMALL, "--out", str(out)])
    assert rc == 2 and "per_step.csv is in the result folder" in err
    assert (out / "vehicle" / "per_step.csv").read_text() == "user's\n"


def test_to_files_replaces_the_whole_run_set(tmp_path, capsys):
    out = tmp_path / "out"
    assert _main(capsys, ["run", VEH, *SMALL[:-3], "--methods", "hybrid,bounded", "--out", str(out)])[0] == 0
    assert (out / "vehicle" / "comparison.csv").is_file() and (out / "vehicle" / "power.csv").is_file()
    res = fdsim.validate(fdsim.load_scenario(VEH), runs=50, steps=20, disturbances=("uniform",),
                         methods=("hybrid",), power=False, progress=False)
    paths = res.to_files(out / "vehicle")
    names = {p.name for p in (out / "vehicle").iterdir()}
    assert names == {p.name for p in paths} | {io.MANIFEST}
    assert "comparison.csv" not in names and "power.csv" not in names


@pytest.mark.parametrize("name", ["../evil", "a/b", "", ".."])
def test_plot_save_refuses_a_name_that_leaves_its_folder(tmp_path, name):
    an = fdsim.analyse(fdsim.load_scenario("vehicle"))
    fig = fdsim.plot.mdf(an, kind="sensor")
    with pytest.raises(fdsim.FdsimError, match="name must be a plain file name inside"):
        fdsim.plot.save(fig, tmp_path / "figs", name)
    assert not (tmp_path / "evil.png").exists() and not any(tmp_path.rglob("*.png"))
