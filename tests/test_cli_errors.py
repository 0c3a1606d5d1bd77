"""Every user mistake exits 2 with one line on stderr naming the file or flag and the rule.

argparse's own errors (an unknown ``--system``) are one line too, ending with where the help is
(crashviz.cli.main.ArgumentParser). No mistake here may reach the user as a traceback.
"""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from crashviz.core import resources
from crashviz.core.resources import library_dir
from tests import helpers

DEFAULT = "15_scp_farside_obstructed_slide_manual"


def run_cli(capsys, *argv: str) -> tuple[int, str]:
    """:func:`tests.helpers.run_cli` returning (exit code, stderr); stdout is kept in
    ``run_cli.stdout`` for the few tests that read it."""
    code, out, err = helpers.run_cli(capsys, *argv)
    run_cli.stdout = out  # type: ignore[attr-defined]
    return code, err


def one_line(err: str) -> str:
    lines = [ln for ln in err.strip().splitlines() if ln.strip()]
    assert lines, "nothing on stderr"
    return lines[-1]


@pytest.fixture
def a_file(tmp_path):
    p = tmp_path / "results.txt"
    p.write_text("not a folder")
    return p


def test_study_out_naming_an_existing_file(capsys, a_file):
    code, err = run_cli(capsys, "study", DEFAULT, "--out", str(a_file))
    assert code == 2 and err.count("\n") == 1
    assert f"--out {a_file}: is a file, not a folder" in err


def test_study_without_cases_says_how(capsys, tmp_path):
    code, err = run_cli(capsys, "study", "--out", str(tmp_path / "r"))
    assert code == 2 and "--library" in one_line(err)


def test_study_typo_in_case_id_suggests_the_closest(capsys, tmp_path):
    code, err = run_cli(capsys, "study", DEFAULT.replace("slide", "slid"), "--out", str(tmp_path))
    assert code == 2 and err.count("\n") == 1 and f"did you mean {DEFAULT}" in err


def test_study_sweep_given_a_folder(capsys, tmp_path):
    code, err = run_cli(capsys, "study", DEFAULT, "--out", str(tmp_path / "r"),
                        "--sweep", str(tmp_path))  # fmt: skip
    assert code == 2 and f"--sweep {tmp_path}: is a folder" in err


def test_simulate_typo_in_case_id_suggests_the_closest(capsys):
    code, err = run_cli(capsys, "simulate", DEFAULT[:-3])
    assert code == 2 and err.count("\n") == 1
    assert "no such case file or library case id" in err and DEFAULT in err


def test_simulate_case_given_a_folder(capsys):
    code, err = run_cli(capsys, "simulate", str(library_dir()))
    assert code == 2 and "is a folder" in one_line(err)


def test_simulate_missing_case_file(capsys, tmp_path):
    code, err = run_cli(capsys, "simulate", str(tmp_path / "nope.toml"))
    assert code == 2 and one_line(err).endswith("nope.toml: no such case file")


def test_simulate_unknown_system_last_line_says_it(capsys):
    code, err = run_cli(capsys, "simulate", DEFAULT, "--system", "cms-3")
    assert code == 2
    last = one_line(err)
    assert "--system" in last and "cms-3" in last and "baseline" in last


def test_simulate_settings_given_a_folder(capsys, tmp_path):
    code, err = run_cli(capsys, "simulate", DEFAULT, "--settings", str(tmp_path))
    assert code == 2 and f"--settings {tmp_path}: is a folder, not a file" in err


def test_simulate_trajectory_given_a_folder(capsys, tmp_path):
    code, err = run_cli(capsys, "simulate", DEFAULT, "--trajectory", str(tmp_path))
    assert code == 2 and f"--trajectory {tmp_path}: is a folder, not a file" in err


def test_impact_file_given_a_folder(capsys, tmp_path):
    code, err = run_cli(capsys, "impact", str(tmp_path))
    assert code == 2 and "is a folder" in one_line(err)


def test_cases_dir_given_a_file(capsys, a_file):
    code, err = run_cli(capsys, "cases", str(a_file))
    assert code == 2 and "is a file, not a folder" in one_line(err)


def test_view_missing_case(capsys, tmp_path):
    code, err = run_cli(capsys, "view", str(tmp_path / "missing.toml"), "--port", "0")
    assert code == 2 and err.count("\n") == 1 and "missing.toml: no such case file" in err


def test_view_typo_in_case_id(capsys):
    code, err = run_cli(capsys, "view", DEFAULT + "x", "--port", "0")
    assert code == 2 and f"did you mean {DEFAULT}" in err


def test_view_broken_case_says_it_in_the_terminal(capsys, tmp_path):
    bad = tmp_path / "broken.toml"
    bad.write_text(
        (library_dir() / f"{DEFAULT}.toml").read_text().replace("mass = ", "mass = -", 1)
    )
    code, err = run_cli(capsys, "view", str(bad), "--port", "0")
    assert code == 2 and err.count("\n") == 1
    assert "broken.toml" in err and "mass" in err


def test_bench_only_lists_the_valid_names(capsys):
    code, err = run_cli(capsys, "bench", "--only", "impact,nope")
    assert code == 2 and "'nope'" in err
    assert "impact, contact, simulate, app, study" in err


def test_bench_fails_instead_of_reporting_zero(capsys, tmp_path, monkeypatch):
    # an install without a case library: the study figures cannot be measured
    monkeypatch.setattr(resources, "_extracted", {resources.LIBRARY_PACKAGE: tmp_path})
    code, err = run_cli(capsys, "bench", "--only", "study", "--quick")
    out = run_cli.stdout  # type: ignore[attr-defined]
    assert code == 1 and "study" in err and "study_library_cases" not in out, err


# ------------------------------------------------------------------------ argparse's own errors


@pytest.mark.parametrize(
    ("argv", "prog", "says"),
    [
        (["--bogus"], "crashviz", "unrecognized arguments: --bogus"),
        (["simulat"], "crashviz", "invalid choice: 'simulat'"),
        (["simulate"], "crashviz simulate", "the following arguments are required: CASE"),
        (["study", DEFAULT], "crashviz study", "the following arguments are required: --out"),
        (["cases", "--bogus"], "crashviz cases", "unrecognized arguments: --bogus"),
        (
            ["simulate", DEFAULT, "--system", "cms-3"],
            "crashviz simulate",
            "invalid choice: 'cms-3'",
        ),
        (["study", DEFAULT, "--out"], "crashviz study", "argument --out: expected one argument"),
        (["impact", "-", "--indent", "x"], "crashviz impact", "invalid int value: 'x'"),
    ],
)
def test_an_argparse_mistake_is_one_line_with_where_the_help_is(capsys, argv, prog, says):
    code, err = run_cli(capsys, *argv)
    assert code == 2 and err.count("\n") == 1, err
    assert err.startswith(f"{prog}: ") and says in err
    assert err.rstrip().endswith(f"(see {prog} --help)") and "usage:" not in err


# ------------------------------------------------------------- validate takes library ids


def test_validate_takes_a_library_case_id(capsys):
    code, _ = run_cli(capsys, "validate", DEFAULT)
    out = run_cli.stdout  # type: ignore[attr-defined]
    assert code == 0 and f"{DEFAULT}.toml: ok" in out and "1 case files valid" in out


def test_validate_typo_in_case_id_suggests_the_closest(capsys):
    code, err = run_cli(capsys, "validate", DEFAULT[:-3])
    assert code == 2 and err.count("\n") == 1 and f"did you mean {DEFAULT}" in err


def test_validate_missing_path_is_no_such_file_or_folder(capsys, tmp_path):
    code, err = run_cli(capsys, "validate", str(tmp_path / "nope.toml"), str(tmp_path / "a" / "b"))
    assert code == 2 and err.count("\n") == 1
    assert f"{tmp_path / 'nope.toml'}: no such file or folder" in err
    assert f"{tmp_path / 'a' / 'b'}: no such file or folder" in err


# --------------------------------------------------------------- the listing has a header


def test_cases_listing_has_a_column_header(capsys):
    code, _ = run_cli(capsys, "cases")
    head, first = run_cli.stdout.splitlines()[:2]  # type: ignore[attr-defined]
    assert code == 0 and head.split() == ["case", "family", "rule", "sight", "title"]
    assert first.startswith("01_")
    # each heading stands above its column
    for word, value in (("family", "tap"), ("sight", "open")):
        assert head.index(word) == first.index(f" {value} ") + 1


# -------------------------------------------------- outputs that cannot be written: one line

# Where a file should go but a file is in the way of its folder, where nothing can be created
# even by root (/proc), and a read-only folder (chmod 0o500: root writes there anyway). Each is
# checked before the command does its work, and named with the flag, the path and the reason.

ROOT = os.geteuid() == 0
ROOT_WRITES = pytest.mark.skipif(ROOT, reason="root writes into a read-only (0o500) folder anyway")
NO_PROC = pytest.mark.skipif(not Path("/proc/self").is_dir(), reason="needs Linux's /proc")
CASE_FILE = str(library_dir() / f"{DEFAULT}.toml")


def _outputs(target: str) -> dict[str, list[str]]:
    """Each command's output flag given ``target``: name -> argv."""
    return {
        "study": ["study", DEFAULT, "--out", target, "--workers", "1", "--no-progress"],
        "export": ["export", DEFAULT, "--out", target],
        "trajectory": ["simulate", DEFAULT, "--trajectory", f"{target}/run.json"],
        "openscenario": ["simulate", DEFAULT, "--openscenario", f"{target}/run.xosc"],
        "complete": ["cases", "--complete", CASE_FILE, "--out", f"{target}/case.toml"],
    }


def _flag_and_path(argv: list[str]) -> str:
    flag = next(a for a in argv if a in ("--out", "--trajectory", "--openscenario"))
    return f"{flag} {argv[argv.index(flag) + 1]}: "


@pytest.fixture
def read_only(tmp_path):
    d = tmp_path / "ro"
    d.mkdir()
    d.chmod(0o500)
    yield d
    d.chmod(0o700)


@pytest.mark.parametrize("what", sorted(_outputs("x")))
def test_an_output_under_a_file_is_one_line(capsys, a_file, what):
    argv = _outputs(f"{a_file}/sub")[what]
    code, err = run_cli(capsys, *argv)
    assert code == 2 and err.count("\n") == 1, err
    assert _flag_and_path(argv) in err and f"{a_file} is a file, not a folder" in err


@NO_PROC
@pytest.mark.parametrize("what", sorted(_outputs("x")))
def test_an_output_that_cannot_be_created_is_one_line(capsys, what):
    # a new folder for the folder outputs, a new file in /proc for the file outputs
    argv = _outputs("/proc/crashviz-no-such" if what in ("study", "export") else "/proc")[what]
    code, err = run_cli(capsys, *argv)
    assert code == 2 and err.count("\n") == 1, err
    assert _flag_and_path(argv) in err and "cannot" in err and "/proc" in err


@ROOT_WRITES
@pytest.mark.parametrize("what", sorted(_outputs("x")))
def test_an_output_in_a_read_only_folder_is_one_line(capsys, read_only, what):
    argv = _outputs(str(read_only))[what]
    code, err = run_cli(capsys, *argv)
    assert code == 2 and err.count("\n") == 1, err
    assert _flag_and_path(argv) in err and "Permission denied" in err


@ROOT_WRITES
def test_study_out_to_create_in_a_read_only_folder_is_one_line(capsys, read_only):
    code, err = run_cli(capsys, "study", DEFAULT, "--out", str(read_only / "new"))
    assert code == 2 and err.count("\n") == 1
    assert f"cannot create it in {read_only} (Permission denied)" in err


@pytest.mark.parametrize(
    ("argv", "folder"),
    [
        (["study", DEFAULT, "--out", "{d}", "--no-progress"], "summary.json"),
        (["study", DEFAULT, "--out", "{d}", "--no-progress"], "report.html"),
        (["study", DEFAULT, "--out", "{d}", "--csv", "--no-progress"], "runs.csv"),
        (["study", DEFAULT, "--out", "{d}", "--store", "jsonl", "--no-progress"], "runs.jsonl"),
        (["export", DEFAULT, "--out", "{d}"], f"{DEFAULT}.xosc"),
        (["export", DEFAULT, "--out", "{d}"], f"{DEFAULT}.xodr"),
        (["simulate", DEFAULT, "--openscenario", "{d}/run.xosc"], "run.xodr"),
        (["cases", "--complete", CASE_FILE, "--out", "{d}/c.toml"], "c.toml"),
    ],
)
def test_a_folder_where_an_output_file_goes_is_one_line(capsys, tmp_path, argv, folder):
    (tmp_path / folder).mkdir()
    argv = [a.replace("{d}", str(tmp_path)) for a in argv]
    code, err = run_cli(capsys, *argv)
    assert code == 2 and err.count("\n") == 1, err
    assert f"{tmp_path / folder}: is a folder, not a file" in err or (
        f"{tmp_path / folder} is a folder, not a file" in err
    )


@pytest.mark.parametrize("folder", ["figures", "runs.parquet"])
def test_a_file_where_a_study_folder_goes_is_one_line(capsys, tmp_path, folder):
    (tmp_path / folder).write_text("x")
    code, err = run_cli(capsys, "study", DEFAULT, "--out", str(tmp_path), "--no-progress")
    assert code == 2 and err.count("\n") == 1
    assert f"--out {tmp_path}: {tmp_path / folder} is a file, not a folder" in err


def test_a_write_that_fails_after_the_checks_is_one_line(capsys, tmp_path, monkeypatch):
    """What no check foresees (a full disk, a folder made read-only meanwhile) still names the
    path and the reason on one line, exit 2 (crashviz.cli.main.main's last resort)."""
    import crashviz.case.schema

    target = tmp_path / "c.toml"

    def full(case, path):
        raise OSError(28, "No space left on device", str(path))

    monkeypatch.setattr(crashviz.case.schema, "save_case", full)
    code, err = run_cli(capsys, "cases", "--complete", CASE_FILE, "--out", str(target))
    assert code == 2 and err == f"crashviz cases: {target}: No space left on device\n"


def test_a_trajectory_write_that_fails_names_the_flag(capsys, tmp_path, monkeypatch):
    target = tmp_path / "run.json"

    def denied(self, *a, **k):
        raise PermissionError(13, "Permission denied", str(self))

    monkeypatch.setattr(Path, "write_text", denied)
    code, err = run_cli(capsys, "simulate", DEFAULT, "--trajectory", str(target))
    assert code == 2
    assert err == f"crashviz simulate: --trajectory {target}: cannot write (Permission denied)\n"
