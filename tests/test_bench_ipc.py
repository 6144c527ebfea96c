"""``lola bench ipc``'s actuator-bus latency: a writer process and this one, over a real segment."""

from __future__ import annotations

from deploy.bench.ipc import measure_one_way_latency


def test_one_way_latency_is_measured_up_to_the_last_message():
    lat = measure_one_way_latency(count=100, period=0.001)
    assert 0 < len(lat) <= 100  # states overwritten before the reader woke are not seen
    assert all(x > 0 for x in lat)
