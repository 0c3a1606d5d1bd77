"""Run every benchmark and print one JSON object (the same as ``crashviz bench``).

    python benchmarks/run.py [--quick] [--only impact,contact]

Benchmarks report figures (medians over repeats in one process); they never fail CI.
"""

import sys

from crashviz.cli.main import main

if __name__ == "__main__":
    sys.exit(main(["bench", *sys.argv[1:]]))
