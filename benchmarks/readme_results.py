"""Copy a finished demo's numbers into README's Results block (between the RESULTS markers).

Every number there comes from the workflow itself: ``results/summary.md`` (written by the
``report`` rule) and ``results/demo_time.txt`` (written by ``make demo``: the workflow's and
the report's wall time on this machine). Run after ``make demo``::

    .venv/bin/python benchmarks/readme_results.py            # or: make readme-results
"""

from __future__ import annotations

import argparse
import platform
import re
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def markers(block: str) -> tuple[str, str]:
    """The README markers of a named block (``RESULTS``: the demo's)."""
    return f"<!-- {block}:BEGIN -->", f"<!-- {block}:END -->"


def results_block(
    summary: str, timing: str, commit: str, cores: int, what: str = "the demo's workflow"
) -> str:
    """The Markdown between the markers: where and when it was measured, then the summary."""
    body = re.sub(r"^# kaguya-dem run summary\s*", "", summary.strip())
    body = re.sub(r"^(#+) ", lambda m: "#" * (len(m.group(1)) + 2) + " ", body, flags=re.M)
    return (
        f"Measured by {what} at commit `{commit}` on {cores} CPU cores "
        f"({platform.machine()}, no GPU). {timing.strip()}\n\n"
        "What follows is `results/summary.md` of that run, as the `report` rule wrote it.\n\n"
        + body
        + "\n"
    )


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--results", type=Path, default=ROOT / "results")
    parser.add_argument("--readme", type=Path, default=ROOT / "README.md")
    parser.add_argument("--commit", default=None, help="the commit the run used (default HEAD)")
    parser.add_argument("--block", default="RESULTS", help="README block name (markers)")
    parser.add_argument("--what", default="the demo's workflow", help="what produced the run")
    parser.add_argument(
        "--timing", type=Path, default=None, help="timing text file (default RESULTS/demo_time.txt)"
    )
    args = parser.parse_args(argv)
    begin, end = markers(args.block)
    summary = args.results / "summary.md"
    timing = args.timing or args.results / "demo_time.txt"
    for path in (summary, timing):
        if not path.is_file():
            print(f"{path}: missing (run make demo first)", file=sys.stderr)
            return 1
    text = args.readme.read_text()
    if begin not in text or end not in text:
        print(f"{args.readme}: no {begin} ... {end} block", file=sys.stderr)
        return 1
    commit = args.commit or (
        subprocess.run(
            ["git", "rev-parse", "--short=8", "HEAD"], cwd=ROOT, capture_output=True, text=True
        ).stdout.strip()
        or "unknown"
    )
    import os

    block = results_block(
        summary.read_text(), timing.read_text(), commit, os.cpu_count() or 0, args.what
    )
    head, rest = text.split(begin, 1)
    _, tail = rest.split(end, 1)
    args.readme.write_text(head + begin + "\n" + block + end + tail)
    print(f"{args.readme}: Results updated from {summary}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
