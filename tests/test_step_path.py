"""What a snapshot boundary with nothing to do does not redo (issue 18: the fixed cost of a one-node step)."""

from __future__ import annotations

import numpy as np
import pytest

from datalink_helpers import broadcast, datalink, nodes, spec
from imflysim.datalink.network import DataLink


def test_an_ideal_link_with_nothing_sent_builds_no_batch_and_still_delivers_later(monkeypatch):
    members = nodes(("a", "red"), ("b", "red"), ("c", "blue"))
    link = datalink(spec(enabled=False), members)
    built = []
    real_batch = DataLink.batch

    def counting_batch(self, messages):
        built.append(len(messages))
        return real_batch(self, messages)

    monkeypatch.setattr(DataLink, "batch", counting_batch)
    first = link.step(0.1)  # the empty result is made once
    made = len(built)
    for k in range(2, 40):
        quiet = link.step(0.1 * k)
        assert quiet.time_s == pytest.approx(0.1 * k) and link.time_s == quiet.time_s
        assert len(quiet.deliveries) == 0 and len(quiet.drops) == 0
    assert len(built) == made, "a boundary with no message resolved a batch"
    assert quiet.deliveries is first.deliveries
    with pytest.raises(ValueError, match="before the previous step"):
        link.step(1.0)  # a quiet step checks its time like any other
    result = link.step(4.0, [broadcast("a", 3.95)])
    assert sorted((d.sender, d.receiver) for d in result.deliveries) == [("a", "b")]
    assert np.array_equal(link.messages_sent, [1, 0, 0]) and np.array_equal(link.messages_received, [0, 1, 0])
