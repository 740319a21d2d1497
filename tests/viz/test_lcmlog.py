"""Decoding LCM events by fingerprint; the view of a hil log."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

pytest.importorskip("lcm")

from fovmpc.config import FieldOfView  # noqa: E402
from fovmpc.realtime import messages as m  # noqa: E402
from fovmpc.realtime.fovmpc_lcm import controller_telemetry_t, sim_truth_t  # noqa: E402
from fovmpc.viz.lcmlog import decode_event, lcm_types, read_events, recording_of, view_from_events  # noqa: E402

from .conftest import HIL_STEPS, HIL_T0_US, hil_truth_position  # noqa: E402


def _telemetry() -> bytes:
    tel = controller_telemetry_t()
    tel.utime, tel.tick, tel.barrier, tel.safe_mode = 123, 4, -61.5, True
    tel.position_estimate = [0.1, -0.2, 17.3]
    return tel.encode()


def test_every_type_of_the_package_is_known_by_its_fingerprint() -> None:
    types = lcm_types()
    assert set(m.CHANNEL_TYPES.values()) <= set(types.values())
    for fp, cls in types.items():
        assert cls._get_packed_fingerprint() == fp


def test_decode_event_takes_the_type_from_the_fingerprint_whatever_the_channel() -> None:
    msg = decode_event(_telemetry(), lcm_types())
    assert isinstance(msg, controller_telemetry_t)
    assert msg.tick == 4 and msg.barrier == -61.5 and msg.safe_mode is True
    assert list(msg.position_estimate) == [0.1, -0.2, 17.3]


@given(st.integers(min_value=0, max_value=len(_telemetry()) - 1))
def test_a_truncated_event_does_not_decode(n: int) -> None:
    assert decode_event(_telemetry()[:n], lcm_types()) is None


@given(st.binary(min_size=1, max_size=16))
def test_a_padded_event_does_not_decode(extra: bytes) -> None:
    assert decode_event(_telemetry() + extra, lcm_types()) is None


def test_an_unknown_fingerprint_or_a_bad_boolean_does_not_decode() -> None:
    data = bytearray(_telemetry())
    data[0] ^= 0xFF
    assert decode_event(bytes(data), lcm_types()) is None
    tr = sim_truth_t()
    raw = bytearray(tr.encode())
    raw[112] = 2  # the inside_fov boolean byte
    assert decode_event(bytes(raw), lcm_types()) is None


def test_read_events_counts_what_does_not_decode(hil_log: Path, hil_log_corrupt: Path) -> None:
    good = read_events(hil_log)
    assert good.skipped == {} and good.total == len(good.events)
    bad = read_events(hil_log_corrupt)
    assert bad.skipped == {m.CHANNEL_TELEMETRY: 2, m.CHANNEL_TRUTH: 1, "SOMETHING_ELSE": 1}
    assert bad.total == good.total + 4
    # the decodable events are exactly the good log's, in the same order
    assert [(e.timestamp, e.channel, e.message.encode()) for e in good.events] == [
        (e.timestamp, e.channel, e.message.encode()) for e in bad.events
    ]


def test_read_events_missing_file(tmp_path: Path) -> None:
    with pytest.raises(FileNotFoundError, match="no such log"):
        read_events(tmp_path / "none.lcmlog")


def test_view_of_a_hil_log(hil_log: Path) -> None:
    """The view is the run log of the recording (fovmpc.realtime.logs.run_log): one sample per tick."""
    v = view_from_events(read_events(hil_log))
    assert v.fov == FieldOfView(tan_half_x=0.25, tan_half_y=0.2, z_min=15.5, z_max=19.0)  # from the logged config
    assert v.samples == HIL_STEPS
    assert v.dt == pytest.approx(0.01)
    assert v.origin_ns == (HIL_T0_US + 100) * 1000  # the first tick's release
    truth = np.array([hil_truth_position(k) for k in range(HIL_STEPS)])
    np.testing.assert_array_equal(v.true_position, truth)  # the truth at each tick's release
    np.testing.assert_allclose(v.time, np.arange(HIL_STEPS) * 0.01, atol=1e-12)
    np.testing.assert_allclose(v.estimate_position, truth + 0.01)
    ticks = np.arange(HIL_STEPS)
    np.testing.assert_array_equal(v.safe_mode, (ticks >= 45) & (ticks < 60))
    np.testing.assert_array_equal(v.dropout, (ticks >= 40) & (ticks < 60))
    np.testing.assert_array_equal(v.fallback, ticks == 30)
    assert v.status[0] == 0 and v.status[50] == -1 and v.status[90] == 0
    assert v.skipped_events == 0 and not v.moving_camera


def test_the_view_of_a_corrupted_hil_log_is_that_of_the_intact_one(hil_log: Path, hil_log_corrupt: Path) -> None:
    good, bad = view_from_events(read_events(hil_log)), view_from_events(read_events(hil_log_corrupt))
    assert bad.skipped_events == 4
    for name in ("time", "true_position", "estimate_position", "margin_m", "barrier", "status", "safe_mode"):
        np.testing.assert_array_equal(getattr(bad, name), getattr(good, name), err_msg=name)


def test_recording_of_intact_events_is_what_read_log_makes(hil_log: Path) -> None:
    from fovmpc.realtime.logs import read_log

    a, b = recording_of(read_events(hil_log)), read_log(hil_log)
    assert a.counts == b.counts and a.duplicate_stamps == b.duplicate_stamps
    for name in ("commands", "telemetry", "truth", "configs"):
        assert [x.encode() for x in getattr(a, name)] == [x.encode() for x in getattr(b, name)], name
    assert {k: x.encode() for k, x in a.fixes.items()} == {k: x.encode() for k, x in b.fixes.items()}


def test_a_log_without_truth_has_no_view(tmp_path: Path) -> None:
    import lcm

    p = tmp_path / "x.lcmlog"
    log = lcm.EventLog(str(p), "w", overwrite=True)
    log.write_event(1, m.CHANNEL_TELEMETRY, _telemetry())
    log.close()
    with pytest.raises(ValueError, match="simulator truth"):
        view_from_events(read_events(p))
