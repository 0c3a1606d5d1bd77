"""Every user mistake exits 2 with one line on stderr naming the file or flag and the rule.

argparse's own errors (an unknown ``--system``) print the usage first; their last line must still
say the mistake plainly. No mistake here may reach the user as a traceback.
"""

from __future__ import annotations

import pytest

from crashviz import resources
from crashviz.cli import main
from crashviz.resources import library_dir

DEFAULT = "15_scp_farside_obstructed_slide_manual"


def run_cli(capsys, *argv: str) -> tuple[int, str]:
    try:
        code = main(list(argv))
    except SystemExit as exc:  # argparse reports its errors by exiting
        code = int(exc.code or 0)
    captured = capsys.readouterr()
    assert "Traceback" not in captured.err
    run_cli.stdout = captured.out  # type: ignore[attr-defined]
    return code, captured.err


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
    assert code == 1 and "study" in err and "study_library_cases" not in out
