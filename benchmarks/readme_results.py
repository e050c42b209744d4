"""Write a finished run's results/summary.md into docs/results.md and README's demo table.

The whole summary goes into a block of docs/results.md; one small table of it, the demo's
headline, into README.md's DEMO block.

Every number there comes from the workflow itself: ``results/summary.md`` (written by the
``report`` rule) and ``results/demo_time.txt`` (written by ``make demo``: the workflow's and
the report's wall time on this machine). Run after ``make demo``::

    .venv/bin/python benchmarks/readme_results.py            # or: make readme-results

That writes docs/results.md's ``RESULTS`` block and README's ``DEMO`` table, both from the
same ``results/summary.md``. Other runs go to their own block of docs/results.md only::

    .venv/bin/python benchmarks/readme_results.py --block REPRODUCE \\
        --what '`snakemake --configfile config/reproduce.yaml`' --timing reproduce_time.txt

``--target readme`` / ``--target doc`` writes one of the two files only; ``--from-doc``
rewrites README's table from the run already in docs/results.md (no ``results/`` needed).
The blocks lie between ``<!-- NAME:BEGIN -->`` and ``<!-- NAME:END -->``; nothing outside
them is touched.
"""

from __future__ import annotations

import argparse
import os
import platform
import re
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

#: The block of docs/results.md that holds the demo's run (the one README's table shows).
DEMO_RUN_BLOCK = "RESULTS"
#: README's block: the small table of the demo.
README_BLOCK = "DEMO"
#: The summary's table that README shows, and the one taken when a run has no dark tiles.
DEMO_SECTIONS = ("Dark test tiles", "All test tiles")
#: README's columns of that table, and the decimals each is rounded to.
DEMO_COLUMNS = {"method": None, "err_sd_px": 4, "err_sd_m": 2, "sd_cut_pct": 1, "r": 2}

#: The summary's table of the texture test tiles, and README's columns taken from it:
#: ``{README column: (summary column, decimals)}``.
TEXTURE_SECTION = "Texture test tiles"
TEXTURE_COLUMNS = {"texture_cut_pct": ("sd_cut_pct", 1), "texture_r": ("r", 2)}

_SUMMARY_TITLE = "# kaguya-dem run summary"
_PREAMBLE_END = "What follows is `results/summary.md` of that run, as the `report` rule wrote it."
_HEADER = re.compile(
    r"^Measured by (?P<what>.+?) at commit `(?P<commit>[^`]+)` on (?P<cores>\d+) CPU cores "
    r"\((?P<machine>[^,()]+), no GPU\)\. (?P<timing>.*)$",
    re.S,
)
_DEMO_TIME = re.compile(r"Workflow \d+ min \d+ s, HTML report \d+ s \(wall[^)]*\)\.")


class BlockError(ValueError):
    """A file lacks a block's markers, or a block is not what this script wrote."""


def markers(block: str) -> tuple[str, str]:
    """The markers of a named block (``RESULTS``: the demo's run, ``DEMO``: README's table)."""
    return f"<!-- {block}:BEGIN -->", f"<!-- {block}:END -->"


def results_block(
    summary: str,
    timing: str,
    commit: str,
    cores: int,
    what: str = "the demo's workflow",
    machine: str | None = None,
) -> str:
    """The Markdown between the markers: where and when it was measured, then the summary."""
    body = re.sub(r"^# kaguya-dem run summary\s*", "", summary.strip())
    body = re.sub(r"^(#+) ", lambda m: "#" * (len(m.group(1)) + 2) + " ", body, flags=re.M)
    return (
        f"Measured by {what} at commit `{commit}` on {cores} CPU cores "
        f"({machine or platform.machine()}, no GPU). {timing.strip()}\n\n"
        f"{_PREAMBLE_END}\n\n" + body + "\n"
    )


def get_block(text: str, block: str, where: str | os.PathLike = "text") -> str:
    """What lies between a block's markers (without the newline after BEGIN)."""
    begin, end = markers(block)
    if begin not in text or end not in text:
        raise BlockError(f"{where}: no {begin} ... {end} block")
    inner = text.split(begin, 1)[1].split(end, 1)[0]
    return inner[1:] if inner.startswith("\n") else inner


def put_block(text: str, block: str, body: str, where: str | os.PathLike = "text") -> str:
    """``text`` with the block's content replaced by ``body`` (everything else kept)."""
    begin, end = markers(block)
    if begin not in text or end not in text:
        raise BlockError(f"{where}: no {begin} ... {end} block")
    head, rest = text.split(begin, 1)
    _, tail = rest.split(end, 1)
    return head + begin + "\n" + body.rstrip("\n") + "\n" + end + tail


def parse_results_block(block_text: str) -> dict[str, str]:
    """Invert :func:`results_block`: ``summary`` (as the report rule wrote it), ``what``,
    ``commit``, ``cores``, ``machine`` and ``timing``."""
    if _PREAMBLE_END not in block_text:
        raise BlockError("not a block of this script (no 'What follows is ...' line)")
    header, body = block_text.split(_PREAMBLE_END, 1)
    found = _HEADER.match(header.strip())
    if not found:
        raise BlockError(f"not a block of this script (header {header.strip()[:60]!r}...)")
    body = re.sub(r"^##(#+) ", r"\1 ", body.strip(), flags=re.M)
    return {
        **{k: v.strip() for k, v in found.groupdict().items()},
        "summary": f"{_SUMMARY_TITLE}\n\n{body}\n",
    }


def section_table(summary: str, title_start: str) -> tuple[list[str], list[list[str]]] | None:
    """The first Markdown table under the first heading that starts with ``title_start``:
    its column names and rows (cells as text), or None when there is no such heading."""
    lines = summary.splitlines()
    for i, line in enumerate(lines):
        title = line.lstrip("#").strip()
        if line.startswith("#") and title.startswith(title_start):
            rows = []
            for row in lines[i + 1 :]:
                if row.startswith("#"):
                    break
                if row.startswith("|"):
                    rows.append([c.strip() for c in row.strip().strip("|").split("|")])
                elif rows:
                    break
            if len(rows) >= 2:
                return rows[0], [r for r in rows[2:] if len(r) == len(rows[0])]
            return None
    return None


def _cell(value: str, digits: int | None) -> str:
    if digits is None:
        return value
    try:
        return f"{float(value):.{digits}f}"
    except ValueError:
        return value


def demo_timing(timing: str) -> str:
    """The sentence of ``make demo``'s timing (results/demo_time.txt) in a timing text."""
    found = _DEMO_TIME.search(timing)
    return found.group(0) if found else timing.strip()


def demo_table(summary: str, commit: str, cores: int | str, timing: str, machine: str) -> str:
    """README's DEMO block: where the run was measured and one small table of the summary:
    the remaining disparity error per method on the dark test tiles (all test tiles when the
    run has no dark ones)."""
    for title in DEMO_SECTIONS:
        found = section_table(summary, title)
        if found:
            break
    else:
        raise BlockError(f"the summary has no table under {' or '.join(DEMO_SECTIONS)!r}")
    cols, rows = found
    missing = [c for c in DEMO_COLUMNS if c not in cols]
    if missing:
        raise BlockError(f"the summary's {title!r} table lacks {', '.join(missing)}")
    heading = next(
        line.lstrip("#").strip()
        for line in summary.splitlines()
        if line.startswith("#") and line.lstrip("#").strip().startswith(title)
    )
    texture = section_table(summary, TEXTURE_SECTION)
    by_method: dict[str, dict[str, str]] = {}
    if texture:
        t_cols, t_rows = texture
        by_method = {r[0]: dict(zip(t_cols, r, strict=True)) for r in t_rows}
    extra = dict(TEXTURE_COLUMNS) if by_method else {}
    names = [*DEMO_COLUMNS, *extra]
    chain = next(
        (line.split(":", 1)[1].split("(")[0].strip(" .") for line in summary.splitlines()
         if line.startswith("Compression chain:")),
        None,
    )  # fmt: skip
    on_chain = f" On the {chain} compression chain ([docs/onboard.md](docs/onboard.md))." if chain else ""
    out = [
        f"`make demo` at commit `{commit}` on {cores} CPU cores ({machine}, no GPU). "
        f"{demo_timing(timing)}{on_chain} Remaining disparity error SD of `d_c - r_hat` against `d_u` "
        f"on the {heading[0].lower() + heading[1:]}, every method on the same pixels; "
        "`sd_cut_pct`: its cut against no correction (`none`); `r`: predicted against "
        "actual residual."
        + (
            " `texture_*`: the same on the texture test tiles, scenes rendered from a real "
            "image of a camera the models never saw ([docs/texture.md](docs/texture.md))."
            if extra
            else ""
        ),
        "",
        "| " + " | ".join(names) + " |",
        "|" + "---|" * len(names),
    ]
    for row in rows:
        cells = dict(zip(cols, row, strict=True))
        line = [_cell(cells[c], d) for c, d in DEMO_COLUMNS.items()]
        t = by_method.get(cells["method"], {})
        line += [_cell(t.get(src, "N/A"), d) for src, d in extra.values()]
        out.append("| " + " | ".join(line) + " |")
    return "\n".join(out) + "\n"


def _commit() -> str:
    out = subprocess.run(
        ["git", "rev-parse", "--short=8", "HEAD"], cwd=ROOT, capture_output=True, text=True
    )
    return out.stdout.strip() or "unknown"


def _write(path: Path, block: str, body: str) -> None:
    path.write_text(put_block(path.read_text(), block, body, path))
    print(f"{path}: {block} block updated")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--results", type=Path, default=ROOT / "results")
    parser.add_argument("--readme", type=Path, default=ROOT / "README.md")
    parser.add_argument("--doc", type=Path, default=ROOT / "docs" / "results.md")
    parser.add_argument(
        "--block", default=DEMO_RUN_BLOCK, help="the run's block in --doc (markers' name)"
    )
    parser.add_argument(
        "--target",
        choices=("both", "readme", "doc"),
        default="both",
        help="both (default): the run's block in --doc and, for the demo's block, README's "
        "table; readme / doc: only that file",
    )
    parser.add_argument(
        "--from-doc",
        action="store_true",
        help="README's table from the demo's run already in --doc (no --results needed)",
    )
    parser.add_argument("--commit", default=None, help="the commit the run used (default HEAD)")
    parser.add_argument("--cores", type=int, default=None, help="its CPU cores (default: here)")
    parser.add_argument("--what", default="the demo's workflow", help="what produced the run")
    parser.add_argument(
        "--timing", type=Path, default=None, help="timing text file (default RESULTS/demo_time.txt)"
    )
    args = parser.parse_args(argv)
    demo = args.block == DEMO_RUN_BLOCK
    try:
        if args.from_doc:
            if args.target == "doc" or not demo:
                parser.error("--from-doc writes README's table of the demo's run only")
            run = parse_results_block(get_block(args.doc.read_text(), DEMO_RUN_BLOCK, args.doc))
            table = demo_table(
                run["summary"], run["commit"], run["cores"], run["timing"], run["machine"]
            )
            _write(args.readme, README_BLOCK, table)
            return 0
        if args.target == "readme" and not demo:
            parser.error(f"README's table shows the demo's run (--block {DEMO_RUN_BLOCK})")
        summary = args.results / "summary.md"
        timing = args.timing or args.results / "demo_time.txt"
        for path in (summary, timing):
            if not path.is_file():
                print(f"{path}: missing (run make demo first)", file=sys.stderr)
                return 1
        targets = [args.doc] if args.target in ("both", "doc") else []
        if demo and args.target in ("both", "readme"):
            targets.append(args.readme)
        texts = {p: p.read_text() for p in targets}
        for path in targets:  # both blocks checked before either file is written
            get_block(texts[path], README_BLOCK if path == args.readme else args.block, path)
        commit = args.commit or _commit()
        cores = args.cores or os.cpu_count() or 0
        summary_text, timing_text = summary.read_text(), timing.read_text()
        if args.doc in targets:
            body = results_block(summary_text, timing_text, commit, cores, args.what)
            _write(args.doc, args.block, body)
        if args.readme in targets:
            body = demo_table(summary_text, commit, cores, timing_text, platform.machine())
            _write(args.readme, README_BLOCK, body)
    except BlockError as exc:
        print(exc, file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
