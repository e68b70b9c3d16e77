"""`zswarm reproduce --variant`: the variants, their grids and the claim x variant table."""

from __future__ import annotations

import argparse
from dataclasses import replace

import pytest

from zswarm.repro import claims, command, report
from zswarm.repro.plan import (
    FULL,
    VARIANT_GRID,
    VARIANTS,
    base_params,
    kstar_curves,
    plan,
    refined_ks,
    variant_grid,
)


def test_an_option_brings_the_defaults_column_and_all_is_every_variant() -> None:
    asked = command.requested_variants(argparse.Namespace(variant=["evasion-literal"]))
    assert [v.name for v in asked] == ["defaults", "evasion-literal"]
    assert [v.name for v in command.requested_variants(argparse.Namespace(variant=["moderate-50"]))] == [
        "moderate-50"
    ]
    assert command.requested_variants(argparse.Namespace(variant=["all"])) == list(VARIANTS.values())
    assert command.requested_variants(argparse.Namespace(variant=None)) == []


def test_a_variants_grid_sets_its_options_in_every_run_and_keeps_the_defaults_otherwise() -> None:
    g = variant_grid(VARIANTS["update-sequential"], VARIANT_GRID)
    assert base_params(g).update == "sequential" and base_params(VARIANT_GRID).update == "sync"
    assert all(r.params.update == "sequential" for r in plan(g).runs[:50])
    assert g.fingerprint() != VARIANT_GRID.fingerprint()
    assert base_params(FULL) == base_params(variant_grid(VARIANTS["defaults"], FULL))
    with pytest.raises(ValueError, match="options may not set 'k'"):
        replace(FULL, options=(("k", 3),))
    with pytest.raises(ValueError, match="evasion"):
        replace(FULL, options=(("evasion", "nonsense"),))


def test_the_refinement_fills_the_integer_k_around_an_interior_optimum() -> None:
    g = replace(FULL, ks=(1, 4, 8, 12, 20))
    assert refined_ks(g, {1: 0.1, 4: 0.3, 8: 0.5, 12: 0.4, 20: 0.2}) == [5, 6, 7, 9, 10, 11]
    assert refined_ks(g, {1: 0.9, 4: 0.3, 8: 0.5, 12: 0.4, 20: 0.2}) == []  # the optimum at an end
    assert ("evasive", 0.2, 1, 20) in kstar_curves(FULL)


def test_the_table_shows_each_variants_verdicts_and_what_changed() -> None:
    def verdicts(*status: str) -> list[claims.Verdict]:
        return [
            claims.Verdict(i + 1, "c", s, (claims.Check(f"check {i + 1}", s),)) for i, s in enumerate(status)
        ]

    own = verdicts("PASS", "FAIL")
    outcomes = [
        report.VariantOutcome(VARIANTS["moderate-50"], verdicts("PASS", "PASS")),
        report.VariantOutcome(VARIANTS["defaults"], verdicts("PASS", "FAIL"), VARIANT_GRID, 10),
        report.VariantOutcome(
            VARIANTS["evasion-literal"], verdicts("INCONCLUSIVE", "FAIL"), VARIANT_GRID, 10
        ),
    ]
    lines: list[str] = []
    report._variants(lines, own, outcomes)
    text = "\n".join(lines)
    assert "| claim | this report | moderate-50 | defaults | evasion-literal |" in text
    assert "| 1 | ✔ PASS | ✔ PASS | ✔ PASS | ? inconcl. |" in text
    assert "| 2 | ✘ FAIL | ✔ PASS | ✘ FAIL | ✘ FAIL |" in text
    assert "- moderate-50, claim 2: PASS (check 2)" in text
    assert "- evasion-literal, claim 1: INCONCLUSIVE (check 1)" in text
    assert text.count("Options' grid") == 1
    empty: list[str] = []
    report._variants(empty, own, [])
    assert empty == []
