"""Tests for kaguyadem.console: Snakemake's console output condensed to a line per job."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

from kaguyadem.console import condense

ROOT = Path(__file__).resolve().parents[1]

# Snakemake 9.27 console output of a run with a failing job (`-k`), trimmed
RAW = """\
Building DAG of jobs...
Job stats:
job      count
-----  -------
bad          1
ok           2
all          1
total        4

Select jobs to execute...
Execute 1 jobs...

[Tue Dec 15 08:05:24 2026]
localrule ok:
    output: out/1.txt
    log: logs/ok/1.log
    jobid: 2
    reason: Missing output files: out/1.txt
    wildcards: i=1
    resources: tmpdir=/tmp
[Tue Dec 15 08:05:25 2026]
Finished jobid: 2 (Rule: ok)
1 of 4 steps (25%) done
Select jobs to execute...
Execute 1 jobs...

[Tue Dec 15 08:05:26 2026]
localrule bad:
    output: out/bad.txt
    log: logs/bad.log
    jobid: 5
    reason: Missing output files: out/bad.txt
    resources: tmpdir=/tmp
Select jobs to execute...
error: data/x.img: truncated image
RuleException:
CalledProcessError in file "/tmp/i18q/Snakefile", line 13:
Command 'set -euo pipefail;  python3 bad.py' returned non-zero exit status 1.
[Tue Dec 15 08:05:26 2026]
Error in rule bad:
    message: None
    jobid: 5
    output: out/bad.txt
    log: logs/bad.log (check log file(s) for error details)
Execute 1 jobs...

[Tue Dec 15 08:05:26 2026]
localcheckpoint select_pairs:
    input: results/synthetic/scene00/scene.json
    output: results/pairs.csv
DAG of jobs will be updated after completion.
[Tue Dec 15 08:05:27 2026]
Finished jobid: 4 (Rule: select_pairs)
2 of 4 steps (50%) done
Exiting because a job execution failed. Look above for error messages
Complete log(s): /tmp/i18q/.snakemake/log/2026-12-15T080523.442110.snakemake.log
"""

EXPECTED = """\
Building DAG of jobs...
Job stats:
job      count
-----  -------
bad          1
ok           2
all          1
total        4
08:05:25  1/4 (25%)  done: ok

error: data/x.img: truncated image
RuleException:
CalledProcessError in file "/tmp/i18q/Snakefile", line 13:
Command 'set -euo pipefail;  python3 bad.py' returned non-zero exit status 1.
Error in rule bad:
    message: None
    jobid: 5
    output: out/bad.txt
    log: logs/bad.log (check log file(s) for error details)

DAG of jobs will be updated after completion.
08:05:27  2/4 (50%)  done: select_pairs
Exiting because a job execution failed. Look above for error messages
Complete log(s): /tmp/i18q/.snakemake/log/2026-12-15T080523.442110.snakemake.log
"""


def test_condense_keeps_progress_errors_and_summary_only():
    out = list(condense(RAW.splitlines(keepends=True)))
    assert "\n".join(out) + "\n" == EXPECTED
    # job descriptions are gone, the errors' details are not
    assert not any(line.startswith("    reason:") for line in out)
    assert "    log: logs/bad.log (check log file(s) for error details)" in out


def test_progress_without_a_finished_line_and_trailing_blank():
    out = list(condense(["[Tue Dec 15 08:05:25 2026]\n", "3 of 9 steps (33%) done\n", "\n"]))
    assert out == ["08:05:25  3/9 (33%)", ""]


def test_console_filter_as_a_pipe():
    out = subprocess.run(
        [sys.executable, "-m", "kaguyadem.console"],
        input=RAW,
        cwd=ROOT,
        capture_output=True,
        text=True,
        check=True,
    )
    assert out.stdout == EXPECTED
