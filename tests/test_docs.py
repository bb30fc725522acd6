"""The docs pages: the index, their links, no development history, and every measured number they
quote held to what the software computes now (tests/docs_facts.py explains the markers).

The numbers that are cheap to compute are compared here, from the committed generated/ folder
and in-process computations; a number that only an expensive run knows is compared by the test
that makes that run (tests/test_*.py, some of them in the thorough tier).  Every marker must be
named by some test, and every name a test uses must be a marker.
"""
import json
import math
import re
from pathlib import Path

import numpy as np
import pytest

from derive import analysis, geometry, paper, simulate, table1
from tests import docs_facts
from tests.conftest import GENERATED, SKEWED

ROOT = docs_facts.ROOT
DOCS = docs_facts.DOCS


# --- the pages ------------------------------------------------------------------------------------


def test_every_marker_is_checked_by_a_test_and_every_checked_name_is_a_marker():
    facts, tables, markers = docs_facts.parsed()
    named = {name for _, name, _ in markers}
    unparsed = [(n, w) for kind, n, w in markers if kind == "fact" and n not in facts]
    assert not unparsed, f"fact markers not right after a number or [list]: {unparsed}"
    unchecked = sorted(named - docs_facts.referenced())
    assert not unchecked, (f"markers that no test compares with the software: "
                           f"{[(n, docs_facts.where(n)) for n in unchecked]}")
    missing = sorted(docs_facts.referenced() - named)
    assert not missing, f"tests name facts or tables that no page has: {missing}"


def test_repeated_facts_and_tables_read_the_same_everywhere():
    facts, tables, _ = docs_facts.parsed()
    for name in facts:
        docs_facts.fact(name)
    for name in tables:
        docs_facts.table(name)


def test_the_fact_parser():
    text = ("a 36<!-- fact: t.a --> b [1.5, -2]<!-- fact: t.b --> c 2.9e-09<!-- fact: t.c --> "
            "d 893,101<!-- fact: t.d -->")
    assert [m.groups() for m in docs_facts.FACT.finditer(text)] == [
        ("36", "t.a"), ("[1.5, -2]", "t.b"), ("2.9e-09", "t.c"), ("893,101", "t.d")]
    assert docs_facts.render([0.0, -0.0001, 1.25], ".3f") == "[0.000, 0.000, 1.250]"
    assert docs_facts._cells(r"| a \| b | c |") == [r"a \| b", "c"]
