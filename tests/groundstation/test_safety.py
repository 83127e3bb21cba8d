"""Safety checks in flight: the geofence and the tracking-error limit, each naming its numbers."""

import pytest

from groundstation.app.mission import SafetySpec
from groundstation.app.safety import Abort, check_in_flight

SAFETY = SafetySpec(geofence_min_ned_m=(-1.0, -1.0, -2.0), geofence_max_ned_m=(1.0, 1.0, 0.5),
                    max_tracking_error_m=0.6)


def test_inside_the_fence_and_on_track_passes():
    check_in_flight(SAFETY, (0.0, 0.0, -1.0), 0.59)


def test_a_geofence_breach_aborts_and_says_where():
    with pytest.raises(Abort, match=r"geofence breach at \[1.2, 0.0, -1.0\]") as exc:
        check_in_flight(SAFETY, (1.2, 0.0, -1.0), 0.0)
    assert exc.value.land and not exc.value.link_lost


def test_a_tracking_error_beyond_the_limit_aborts():
    with pytest.raises(Abort, match="tracking error 0.610 m exceeds max_tracking_error_m 0.6"):
        check_in_flight(SAFETY, (0.0, 0.0, -1.0), 0.61)


@pytest.mark.parametrize("error_m, shown", [(0.0201, "0.0201"), (0.02000004, "0.02000004"), (0.61, "0.610"),
                                            (0.0254, "0.025")])
def test_the_error_is_printed_with_the_digits_that_tell_it_from_the_limit(error_m, shown):
    with pytest.raises(Abort) as exc:
        check_in_flight(SafetySpec(max_tracking_error_m=0.02 if error_m < 0.1 else 0.6), (0.0, 0.0, -1.0), error_m)
    limit = "0.02" if error_m < 0.1 else "0.6"
    assert exc.value.reason == f"tracking error {shown} m exceeds max_tracking_error_m {limit} m"
