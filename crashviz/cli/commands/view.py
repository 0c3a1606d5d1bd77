"""``crashviz view``: the interactive browser app (explorer, explain panel, sensitivity map, replay)."""

from __future__ import annotations

import argparse

NAME = "view"
HELP = "open the interactive app in the browser (explore POI and contact plane, replay CMS runs)"
DESCRIPTION = """\
Serve the interactive app and print its URL. Open the URL in a browser.

Explorer: drag the point of impact (POI) and rotate the contact plane with the gizmo, or type
"POI x [m]", "POI y [m]" and "Contact plane [deg]"; restitution and friction sliders; "Geometric
rule" and "Reconstruction" snap the POI and plane; readouts, the Explain panel (paper eqs 15-25) and
the POI sensitivity map update live. Replay: baseline versus CMS runs with sensor rays.

Without CASE the default case opens; the Case dropdown switches among the cases in cases/.
The server binds 127.0.0.1 unless --host says otherwise. Stop it with Ctrl+C.
"""


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "case",
        nargs="?",
        default=None,
        help="case file (TOML or JSON) or library case id; default: the default case",
    )
    p.add_argument(
        "--host",
        default="127.0.0.1",
        help="address to bind (default 127.0.0.1; 0.0.0.0 exposes it)",
    )
    p.add_argument("--port", type=int, default=8080, help="port (default 8080; 0 picks a free one)")


def run(args: argparse.Namespace) -> int:
    import sys
    import time

    from crashviz.app.server import serve
    from crashviz.case.tools import validate_file
    from crashviz.cli.commands import kernels_for
    from crashviz.cli.main import UsageError, case_argument, one_line

    if not 0 <= args.port <= 65535:
        raise UsageError(f"--port: must be between 0 and 65535 (got {args.port})")
    case = None
    if args.case is not None:
        # a case named on the command line must exist and be valid: say so here, before serving
        # (a case opened later in the page shows its error in the page instead)
        case = case_argument(args.case)
        problems = validate_file(case)
        if problems:
            raise UsageError(one_line(problems))
    from crashviz.analysis import kernels
    from crashviz.sim.simulate import warm_up

    interpreted = kernels_for("view") == "interpreted"
    if not interpreted:
        # load the compiled kernels from numba's cache before serving (a fraction of a
        # second), so no click waits for them
        warm_up()
    try:
        app = serve(case, host=args.host, port=args.port)
    except OSError as exc:
        raise UsageError(f"--port {args.port}: cannot listen on {args.host}: {exc}") from exc
    if interpreted and kernels.mode() == "auto":
        # a cold cache: the page is served with the interpreted kernels; once the background
        # compile has filled numba's cache the compiled ones take over and load here, off the
        # user's path, and the open pages drop their "first start" note
        def ready() -> None:
            warm_up()
            for session in list(app.sessions.values()):
                with session.lock:
                    session.refresh(with_map=False)
            print("crashviz view: compiled kernels in use", file=sys.stderr, flush=True)

        kernels.watch_background_compile(ready)
    # the URL stays the first token after "serving at" (tests/browser/conftest.py reads it)
    print(f"crashviz view: serving at {app.url} (press Ctrl+C to stop)", flush=True)
    if args.case is not None:
        print(f"crashviz view: case {args.case}", flush=True)
    try:
        while True:
            time.sleep(3600.0)
    except KeyboardInterrupt:
        print("crashviz view: stopped", file=sys.stderr)
    finally:
        app.stop()
    return 0
