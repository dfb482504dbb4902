"""The one timer helper (vipfluid.timing)."""
import time

from vipfluid.timing import PhaseTimer, ms_since


def test_ms_since_and_phase_timer():
    t0 = time.perf_counter()
    time.sleep(0.01)
    assert ms_since(t0) >= 10.0
    syncs = []
    pt = PhaseTimer(sync=lambda: syncs.append(1))
    time.sleep(0.005)
    first = pt.lap("a")
    pt.lap("b")
    time.sleep(0.005)
    pt.lap("a")                                  # laps of one phase add up
    assert first >= 5.0 and pt.times["a"] >= 10.0 and set(pt.times) == {"a", "b"} and len(syncs) == 3
    off = PhaseTimer(sync=lambda: syncs.append(1), enabled=False)
    assert off.lap("x") == 0.0 and off.times == {} and len(syncs) == 3
