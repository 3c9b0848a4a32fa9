"""Command line: ``python -m cdfbench run``."""

from __future__ import annotations

import argparse
import json
import sys


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="cdfbench", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)
    run = sub.add_parser("run", help="reproduce the paper's examples")
    run.add_argument("--out", default="reports/figures")
    run.add_argument("--solver", default="piqp")
    args = parser.parse_args(argv)
    if args.command == "run":
        from cdfbench.paper import reproduce_paper

        print(json.dumps(reproduce_paper(args.out, args.solver), indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
