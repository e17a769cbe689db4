"""Artefacts stay byte for byte what they were: a refactor that changes one fails here.

``tests/golden/tiny.json`` holds the SHA-256 of every Parquet file of the dataset of a
``rplan build --spec tiny`` and the plan ids of its plan set (content hashes of the plans).
The dataset bytes were those of commit 40add65, before the layered move, until the partitions'
per-column encodings changed for a faster write (the same rows and values; ``check_golden.py --record``
re-recorded them, and no plan id changed then); the plan ids changed
twice, on purpose: when a plan's provenance stopped carrying spec sections it does not depend
on, and when a plan began to carry its execution parameters (``params["execution"]``). ``bench/check_golden.py paper`` checks the same of ``tests/golden/paper.json`` (minutes).
"""

import json

from conftest import REPO

from bench.check_golden import compare

GOLDEN = REPO / "tests" / "golden"


def test_tiny_artefacts_are_byte_for_byte_the_golden_ones(tiny_data):
    problems = compare(json.loads((GOLDEN / "tiny.json").read_text()), tiny_data)
    assert not problems, f"{len(problems)} differences, e.g. {problems[:5]}"


def test_the_comparison_catches_a_changed_byte(tiny_data, tmp_path):
    golden = json.loads((GOLDEN / "tiny.json").read_text())
    rel = sorted(golden["files"])[0]
    golden["files"][rel] = "0" * 64
    golden["plan_ids"] = [*golden["plan_ids"], "f" * 64]
    problems = compare(golden, tiny_data)
    assert any(rel in p for p in problems) and any("f" * 64 in p for p in problems)
