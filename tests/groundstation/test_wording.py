"""Counts in words: one is singular, anything else plural, a range only where its ends differ."""

from groundstation.app.wording import counted


def test_one_is_singular_and_the_rest_plural():
    assert counted(1, "trip") == "1 trip"
    assert counted(0, "trip") == "0 trips"
    assert counted(3.0, "learning step") == "3 learning steps"


def test_a_range_is_shown_only_where_its_ends_differ():
    assert counted(2, "trip", 2) == "2 trips"
    assert counted(1.0, "trip", 1.0) == "1 trip"
    assert counted(2, "trip", 4) == "2-4 trips"
    assert counted(1, "trip", 2) == "1-2 trips"
