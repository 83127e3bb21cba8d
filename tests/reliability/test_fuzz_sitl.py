"""The SITL under hostile input (issue 13, item 3, the vehicle's side): a short seeded fuzz of its API
and GCS links while it hovers; the long run is ``bench/fuzz.py``."""

from __future__ import annotations

from pymavlink.dialects.v20 import common as mavlink

from hostile_sitl import FuzzedHover

HOVER_TOLERANCE_M = 0.05
"""The issue's bound on the distance from the commanded hover while fuzzed. Unfuzzed, the same
seeded hover stays within 3 mm (the estimator's noise), so 5 cm is not a margin the noise uses."""
SHORT_FUZZ_FRAMES = 4000


def test_a_hover_holds_within_5_cm_while_both_links_are_fuzzed():
    hover = FuzzedHover(seed=1)
    try:
        hover.take_off()
        out = hover.fuzz(seed=11, frames=SHORT_FUZZ_FRAMES)
        snap = hover.sim.snapshot()
    finally:
        hover.close()
    assert out.frames == SHORT_FUZZ_FRAMES
    assert out.handler_errors == 0, out.errors_logged
    assert out.max_error_m < HOVER_TOLERANCE_M
    assert snap.armed and (snap.custom_mode >> 16) & 0xFF == 6          # still flying in OFFBOARD
    assert out.rejected.get("other_sender", 0) > 0                      # the rogue setpoints were refused


def test_message_ids_beyond_message_interval_s_range_are_denied_not_raised():
    """The fuzzer's first find on the in-process vehicle: GET_MESSAGE_INTERVAL (and REQUEST_MESSAGE
    of MESSAGE_INTERVAL) with a message id of 1e6 reached the encoder, whose uint16 field raised."""
    hover = FuzzedHover(seed=1)
    try:
        for p in ((mavlink.MAV_CMD_GET_MESSAGE_INTERVAL, 1e6), (mavlink.MAV_CMD_REQUEST_MESSAGE, 244, 3e38),
                  (mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 1e9, 1000)):
            assert hover.command(*p) == mavlink.MAV_RESULT_DENIED
        assert hover.server.tally.handler_errors == 0
    finally:
        hover.close()


def test_heartbeat_cannot_be_turned_off_or_flooded():
    """The real-time fuzz of a ``sitl`` process (bench/fuzz.py) turned HEARTBEAT off with interval -1
    (the issue's symptom, by another road) and raised it to 8 kHz with 1 us."""
    hover = FuzzedHover(seed=1)
    try:
        for interval_us in (-1, 1, 10_000_000):
            assert hover.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 0, interval_us) == mavlink.MAV_RESULT_DENIED
        assert hover.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 0, 500_000) == mavlink.MAV_RESULT_ACCEPTED
        assert hover.server.endpoints[0].heartbeat.period_s == 0.5
    finally:
        hover.close()
