"""The evaluation protocols' window choice (hapose.eval.protocol)."""

from hapose.eval.protocol import evenly_spaced_windows


def test_evenly_spaced_windows():
    assert evenly_spaced_windows(100, 10, 4) == [0, 30, 60, 90]
    assert evenly_spaced_windows(12, 10, 100) == [0, 1, 2]
    assert evenly_spaced_windows(10, 10, 5) == [0]
    assert evenly_spaced_windows(9, 10, 5) == []


def test_the_windows_span_the_sequence_and_fit_in_it():
    starts = evenly_spaced_windows(1001, 20, 7)
    # the first at the start, the last ending at the last scan, the gaps within one scan of each other
    assert starts[0] == 0 and starts[-1] == 1001 - 20 and len(starts) == 7
    gaps = {b - a for a, b in zip(starts, starts[1:])}
    assert max(gaps) - min(gaps) <= 1
    assert evenly_spaced_windows(1001, 20, 7) == starts  # no randomness
    # one window asked: the first; no window asked: still the first (never an empty choice)
    assert evenly_spaced_windows(1001, 20, 1) == [0]
    assert evenly_spaced_windows(1001, 20, 0) == [0]
