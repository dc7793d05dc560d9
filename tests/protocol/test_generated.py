"""The generated dialect module is exactly what mavgen makes of the XML, and loads in mavutil."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import lxml.etree as ET

from protocol import generate, messages

ROOT = Path(__file__).resolve().parents[2]


def test_checked_in_module_matches_a_fresh_generation() -> None:
    fresh = generate.generate_source()
    checked_in = generate.OUTPUT.read_text()
    assert fresh == checked_in, (
        "protocol/generated/balancebot.py is stale: run python -m protocol.generate"
    )
    assert checked_in.startswith("# GENERATED FILE")


def test_dialect_ids_stay_clear_of_common_and_ardupilot() -> None:
    tree = ET.parse(str(ROOT / "protocol" / "balancebot.xml"))
    ids = [int(e.get("id")) for e in tree.iter("message")]
    assert ids
    for i in ids:
        assert not (0 <= i <= 255 or 300 <= i <= 10000 or 11000 <= i <= 11999), i
    own = {"BALANCE_STATE", "BALANCE_TRUTH", "BALANCE_SENSORS", "BALANCE_LOOP"}
    assert own <= set(messages.message_classes())


def test_balance_state_carries_what_the_spec_asks_for() -> None:
    wanted = {
        "time_usec",
        "accel_pitch",
        "gyro_rate",
        "pitch",
        "gyro_bias",
        "pitch_ref",
        "x",
        "x_ref",
        "velocity",
        "yaw",
        "yaw_ref",
        "torque_left",
        "torque_right",
        "mode",
        "cov_angle",
        "cov_angle_bias",
        "cov_bias",
    }
    assert wanted <= set(messages.BalanceState.fieldnames)
    truth = {"theta", "theta_dot", "x", "x_dot", "yaw", "gyro_bias"}
    assert truth <= set(messages.BalanceTruth.fieldnames)


def test_plain_mavutil_user_can_load_the_dialect() -> None:
    # A separate interpreter, as a user's script would be.
    script = (
        "import os; os.environ['MAVLINK20'] = '1'\n"
        "from protocol.messages import register_with_mavutil\n"
        "register_with_mavutil()\n"
        "from pymavlink import mavutil\n"
        "mavutil.set_dialect('balancebot')\n"
        "m = mavutil.mavlink\n"
        "msg = m.MAVLink_balance_truth_message(5, 0.1, 0, 0, 0, 0, 0, 0, 0)\n"
        "buf = msg.pack(m.MAVLink(None, 1, 1))\n"
        "print(m.MAVLink(None).parse_buffer(bytes(buf))[0].get_type())\n"
    )
    env = dict(os.environ)
    out = subprocess.run(
        [sys.executable, "-c", script],
        capture_output=True,
        text=True,
        env=env,
        timeout=60,
        cwd=ROOT,
    )
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "BALANCE_TRUTH"
