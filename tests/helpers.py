"""Helpers shared by test modules: case files built for a test, and the CLI run in-process.
Not a test module (pytest collects test_*.py only)."""

from __future__ import annotations

from pathlib import Path

import msgspec

from crashviz.analysis import reconstruct
from crashviz.case.schema import RestPose, default_case_path, save_case
from crashviz.case.tools import load_case
from crashviz.cli.main import main


def run_cli(capsys, *argv: str) -> tuple[int, str, str]:
    """``crashviz ARGV`` in-process: (exit code, stdout, stderr); a traceback fails the test."""
    try:
        code = main(list(argv))
    except SystemExit as exc:  # argparse reports its errors by exiting
        code = int(exc.code or 0)
    cap = capsys.readouterr()
    assert "Traceback" not in cap.err
    return code, cap.out, cap.err


def write_rest_case(folder: Path, *, speed_factors=(1.04, 0.97)) -> Path:
    """The default case with rest poses recorded: where its run-out ends with both pre-impact
    speeds scaled by ``speed_factors`` (so the case's own speeds leave a visible rest error).
    Written to ``folder/rest_recorded.toml``."""
    case = load_case(default_case_path())
    rec = reconstruct.from_case(case)
    for i, f in enumerate(speed_factors):
        rec = rec.with_speed(i, f * rec.speed(i))
    rest = reconstruct.post_crash(rec).rest
    cvs = [
        msgspec.structs.replace(
            cv, rest=RestPose(position=(float(r[0]), float(r[1])), heading=float(r[2]))
        )
        for cv, r in zip(case.collision.vehicles, rest, strict=True)
    ]
    col = msgspec.structs.replace(case.collision, vehicles=cvs)
    path = folder / "rest_recorded.toml"
    save_case(msgspec.structs.replace(case, id="rest_recorded", collision=col), path)
    return path
