"""The fuzzing campaign of ``benchmarks/fuzz_inputs.py``, seeded and short: 500 broken or
hostile products, every one through ``read_image`` (the reader every stage starts with), and
those of every 25th round of the eight kinds through every stage (``read_label``,
``select_pairs`` / ``pair_products``, ``compress``, ``dequantize``); every 5th input of the
compressed pair that reads also goes through the ``apply`` CLI. Every call ends well or as a one-line ``KaguyaDemError`` naming a
file, within the time bound, with nothing left in its output folder. The long run and its
counts: ``docs/robustness.md``."""

from __future__ import annotations

from collections import Counter

from conftest import load_benchmark

fuzz = load_benchmark("fuzz_inputs")


def test_500_fuzzed_inputs_end_in_one_line_errors_within_the_bound(tmp_path):
    results = fuzz.campaign(500, seed=2024, work=tmp_path, apply_every=5, full_every=25)
    bad = [r for r in results if r.outcome in ("crash", "hang", "partial")]
    assert not bad, [(r.outcome, r.kind, r.seed, r.mutation, r.stage, r.message) for r in bad[:5]]
    inputs = Counter(r.kind for r in results if r.stage == "read_image")
    assert sum(inputs.values()) == 500 and set(inputs) == set(fuzz.KINDS)
    outcomes = Counter(r.outcome for r in results)
    assert outcomes["refused"] > 250 and outcomes["ok"] > 20  # mutations that break, some not
    stages = {r.stage for r in results}
    assert stages == set(fuzz.STAGES), stages  # apply included
    assert {r.kind for r in results if r.stage == "compress"} == set(fuzz.KINDS)
    assert max(r.seconds for r in results) < fuzz.TIME_BOUND_S
