"""docs/benchmarks.md is the benchmarks' own tables, as they last wrote them."""

from __future__ import annotations

import json

from benchmarks.report import DOCS, RESULTS, render, script


def test_the_page_is_generated_from_the_results_folder():
    # a table edited by hand, or a rerun whose tables were not collected, fails here:
    # rerun `python -m benchmarks.report`
    assert DOCS.read_text() == render()


def test_each_table_names_a_script_that_exists_and_has_its_data():
    for md in RESULTS.glob("*.md"):
        origin = script(md)
        assert origin.startswith("markovrl ") or (RESULTS.parent.parent / origin).is_file(), md.name
        data = json.loads(md.with_suffix(".json").read_text())
        if origin.startswith("benchmarks/"):  # a benchmark says where it was measured
            assert data.get("machine", {}).get("cores"), md.name
