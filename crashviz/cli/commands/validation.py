"""crashviz validation [--json]: crashviz's impact model against 25 real crash tests.

21 IIHS small-overlap barrier tests with measured delta-v and yaw-rate change (Beauchamp et al.,
SAE 2019-01-0418) and four NHTSA oblique vehicle-to-vehicle tests with the analysts' published
impact-mechanics results (Rose, Fenton, Beauchamp, SAE 2006-01-0908), both as transcribed in the
public repository joe-cormier/pycrash. The output lists per test the published numbers,
crashviz's and the deviations, then the mean and max absolute deviations of two rows:

(a) re-run with the analysts' fitted parameters: restitution and impulse ratio as published
    (fitted by the analysts to the outcome), a consistency check, not a prediction;
(b) prediction with crashviz's own friction limit: geometry, speeds, masses and restitution as
    published, the impulse ratio from crashviz's friction model with the inter-vehicle friction
    --friction (default 0.5); the published impulse ratio is not read.

docs/validation.md explains the set-up and what the differences mean.

--markdown prints the deviation tables of docs/validation.md. --json prints the list of rows
instead: {"test", "kind": "barrier" or "vehicle", "title", "source", "inputs", "published",
"crashviz", "deviation"}, key names carrying their unit; row (b) is the variant "prediction".
--json-summary prints the summary (mean / max deviations, the two rows under "rerun" and
"prediction").
"""

from __future__ import annotations

import argparse
import json

NAME = "validation"
HELP = (
    "compare the impact model with 25 published real crash tests (IIHS barrier, NHTSA car-to-car)"
)
# The docstring doubles as the --help text, so it is plain text (no reST markup).
DESCRIPTION = (__doc__ or "").split("\n", 1)[1]


def add_arguments(p: argparse.ArgumentParser) -> None:
    out = p.add_mutually_exclusive_group()
    out.add_argument(
        "--json", action="store_true", help="print the rows as a JSON list instead of the table"
    )
    out.add_argument(
        "--markdown",
        action="store_true",
        help="print the deviation tables of docs/validation.md (Markdown) instead",
    )
    out.add_argument(
        "--json-summary",
        action="store_true",
        help="print the summary (mean / max deviations, rows 'rerun' and 'prediction') as JSON",
    )
    p.add_argument(
        "--friction",
        type=float,
        default=None,
        metavar="MU",
        help="inter-vehicle friction of the prediction row (>= 0, inf = no limit; default 0.5)",
    )


def run(args: argparse.Namespace) -> int:
    # the parser imports every command module for --help: the validation loads with the command
    from crashviz.analysis.validation import (
        PREDICTION_FRICTION,
        format_table,
        markdown_tables,
        run_validation,
        validation_summary,
    )
    from crashviz.cli.commands import kernels_for
    from crashviz.cli.main import UsageError, one_line
    from crashviz.core.errors import InputError

    friction = PREDICTION_FRICTION if args.friction is None else args.friction
    if not friction >= 0.0:
        raise UsageError(f"--friction {args.friction:g}: must be >= 0 (inf = no limit)")
    kernels_for("validation")
    try:
        rows = run_validation(friction=friction)
    except InputError as exc:
        raise UsageError(one_line(exc.messages)) from exc
    if args.json:
        print(json.dumps(rows, indent=2, allow_nan=False))
        return 0
    summary = validation_summary(rows)
    if args.json_summary:
        print(json.dumps(summary, indent=2, allow_nan=False))
        return 0
    print(markdown_tables(rows, summary) if args.markdown else format_table(rows, summary))
    return 0
