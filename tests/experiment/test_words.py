"""The report's words for an experiment's seeds."""

from __future__ import annotations

from needlebot.experiment.words import seed_list


def test_runs_of_three_or_more_seeds_are_ranges():
    assert seed_list(tuple(range(1000))) == "0–999"
    assert seed_list([0, 1, 2, 3, 7]) == "0–3, 7"
    assert seed_list([4, 5, 9, 10, 11, 20]) == "4, 5, 9–11, 20"
    assert seed_list([3]) == "3" and seed_list([]) == ""
    assert seed_list([2, 1, 0]) == "2, 1, 0"  # as given, not sorted
