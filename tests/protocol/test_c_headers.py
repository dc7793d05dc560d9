"""The dialect's C headers, as a robot's firmware uses them: generated with the pinned
mavgen, compiled, and the frames a C program packs with them decoded by pymavlink (a
second implementation of the same dialect) to the same values."""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import pytest

from protocol import messages as m
from protocol.endpoint import EndpointCore
from protocol.generate import generate_c
from protocol.links import Peer

CHECK = Path(__file__).resolve().parents[2] / "protocol" / "c" / "check_headers.c"


def test_frames_packed_in_c_decode_in_python(tmp_path: Path) -> None:
    headers = generate_c(tmp_path / "mavlink")
    assert tmp_path / "mavlink" / "balancebot" / "mavlink_msg_balance_link.h" in headers
    cc = shutil.which("cc") or shutil.which("gcc")
    if cc is None:
        pytest.skip("no C compiler here: the headers were generated, not compiled")
    program = tmp_path / "check_headers"
    flags = ["-std=c99", "-Wall", "-Wextra", "-Werror", "-Wno-address-of-packed-member"]
    subprocess.run(
        [cc, *flags, f"-I{tmp_path / 'mavlink'}", str(CHECK), "-o", str(program)],
        check=True,
        capture_output=True,
    )
    out = subprocess.run([str(program)], check=True, capture_output=True).stdout
    core = EndpointCore(m.GCS_SYSID, m.GCS_COMPID)
    msgs = core.receive(Peer("pipe", "check_headers"), out, 0.0)
    assert [type(x) for x in msgs] == [m.Heartbeat, m.BalanceState, m.BalanceLink]
    beat, state, link = msgs
    assert (beat.get_srcSystem(), beat.type, beat.custom_mode) == (1, m.MAV_TYPE_GROUND_ROVER, 2)
    assert (state.time_usec, state.mode, state.x, state.x_ref) == (1234567, 4, 0.5, 0.75)
    assert state.accel_pitch == pytest.approx(0.0125) and state.torque_right == -1.5
    assert (link.line_rate, link.budget, link.held_back, link.slowdown) == (5760, 4032, 3, 40)
    assert list(link.stream_id[:3]) == [m.BalanceState.id, m.Attitude.id, 0]
    assert list(link.granted[:2]) == [35.5, 1.75]
    assert (link.source, link.txbuf, link.log_data) == (m.LineSource.BAUD, 87, 9350.0)
