"""dr_qp.tick: the tick's record and its timer."""

from __future__ import annotations

import time

from dr_qp.tick import TickRecord


def test_timed_adds_up_per_stage_also_when_the_block_raises():
    record = TickRecord()
    with record.timed("build"):
        time.sleep(0.001)
    with record.timed("build"):
        pass
    try:
        with record.timed("solve"):
            raise RuntimeError
    except RuntimeError:
        pass
    assert record.timings["build"] >= 0.001 and set(record.timings) == {"build", "solve"}
