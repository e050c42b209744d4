"""Condense Snakemake's console output to one line per finished job.

    snakemake --cores all 2>&1 | python -m kaguyadem.console     # what `make demo` runs

Snakemake prints every job's full description (inputs, outputs, log, wildcards, reason:
~15 lines a job, and a train job's input list is 160 shards long) on the console. This
filter drops those descriptions and Snakemake's scheduling chatter, and turns each
``Finished jobid: N (Rule: R)`` / ``k of n steps (p%) done`` pair into one line::

    08:01:02  17/603 (3%)  done: disparity

Everything else passes unchanged: the run's header and job counts, warnings, the
one-line errors of failed jobs (see :mod:`kaguyadem.runner`), Snakemake's ``Error in rule``
blocks with their log paths, and the final summary. The full output, job descriptions
included, is in the log Snakemake always writes (``.snakemake/log/*.snakemake.log``, named
at the end of the run). Snakemake's own ``--quiet rules`` is not used because it also
drops the ``Error in rule`` blocks, from the console and from that log.

The filter ignores Ctrl-C (SIGINT): it keeps reading until Snakemake, which gets the same
signal, has finished cleaning up and closes the pipe, so its last messages are shown.
"""

from __future__ import annotations

import re
import signal
import sys
from collections.abc import Iterable, Iterator

#: The first line of a job description: ``rule R:``, ``localrule R:``, ``checkpoint R:``.
JOB_HEADER = re.compile(r"^(local)?(rule|checkpoint) [A-Za-z_][A-Za-z0-9_]*:$")
#: The time stamp line before each job description and finished message.
TIME_STAMP = re.compile(r"^\[\w{3} \w{3} +\d+ (\d\d:\d\d:\d\d) \d{4}\]$")
FINISHED = re.compile(r"^Finished jobid: \d+ \(Rule: ([A-Za-z0-9_]+)\)$")
PROGRESS = re.compile(r"^(\d+) of (\d+) steps \((\d+%)\) done$")
CHATTER = re.compile(r"^(Select jobs to execute\.\.\.|Execute \d+ jobs\.\.\.)$")


def condense(lines: Iterable[str]) -> Iterator[str]:
    """Snakemake's console lines (newline-terminated or not) -> the condensed lines.

    A job description is its header line and the indented (4 spaces) lines after it. A
    blank line is kept only when the next kept line is not a progress line (Snakemake puts
    one before every job description).
    """
    in_job = False
    blank = False
    clock = ""
    finished: str | None = None
    for raw in lines:
        line = raw.rstrip("\r\n")
        if JOB_HEADER.match(line):
            in_job = True
            continue
        if in_job and line.startswith("    "):
            continue
        in_job = False
        if not line.strip():
            blank = True
            continue
        stamp = TIME_STAMP.match(line)
        if stamp:
            clock = stamp.group(1)
            continue
        done = FINISHED.match(line)
        if done:
            finished = done.group(1)
            continue
        if CHATTER.match(line):
            continue
        progress = PROGRESS.match(line)
        if progress:
            k, n, pct = progress.groups()
            what = f"  done: {finished}" if finished else ""
            yield f"{clock}  {k}/{n} ({pct}){what}".strip()
            finished = None
        else:
            if blank:
                yield ""
            yield line
        blank = False
    if blank:
        yield ""


def main() -> int:
    """Filter stdin to stdout, line by line (flushed), ignoring SIGINT."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    for line in condense(sys.stdin):
        print(line, flush=True)
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
