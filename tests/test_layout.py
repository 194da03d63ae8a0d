"""The suite's own layout: pytest imports every test file by its basename (no packages under tests/), so two test
files of one name in different folders stop the whole collection ("import file mismatch")."""
from collections import Counter

from conftest import REPO


def test_no_two_test_files_share_a_name():
    names = Counter(p.name for p in (REPO / "tests").rglob("test_*.py"))
    assert not [n for n, k in names.items() if k > 1], sorted(n for n, k in names.items() if k > 1)
