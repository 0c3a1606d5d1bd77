"""``crashviz compile``: compile the numerical kernels into numba's cache now.

Any command does this by itself when it needs to (see :mod:`crashviz.analysis.kernels`); this command
does it ahead of time: after an install, in a CI step before the tests, or to check the cache.
"""

from __future__ import annotations

import argparse

NAME = "compile"
HELP = "compile the simulation kernels into numba's cache now (first run only; --check reports)"
DESCRIPTION = """\
Compile the simulation kernels (numba) into the on-disk cache, so the next command starts at
once. Every command does this on its own when needed: a quick one (simulate, validate, view,
export, impact) runs the kernels interpreted meanwhile and compiles in the background, a batch
one (study, fit, bench, validation) compiles first. This command compiles in the foreground and
prints the seconds it took; with another compile already running it waits for that one.

--check compiles nothing: it lists the kernels the cache lacks, exit 1 if any, else 0.
The cache folder follows numba (NUMBA_CACHE_DIR, else __pycache__ beside the package).
"""


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--check", action="store_true", help="only report what the cache lacks")
    p.add_argument(
        "--background",
        action="store_true",
        help="compile quietly and return at once if another compile runs (what a quick command "
        "starts in the background)",
    )


def run(args: argparse.Namespace) -> int:
    from crashviz.analysis import kernels

    if args.check:
        cold = kernels.cold_kernels()
        for name in cold:
            print(f"not compiled: {name}")
        print(
            f"{kernels.cache_dir()}: "
            + (f"{len(cold)} kernels not compiled" if cold else "every kernel compiled")
        )
        return 1 if cold else 0
    if args.background:
        kernels.compile_locked(wait=False)
        return 0
    seconds = kernels.compile_locked(wait=True) or 0.0
    print(f"crashviz compile: kernels ready in {seconds:.1f} s ({kernels.cache_dir()})")
    return 0 if not kernels.cold_kernels() else 1
