"""Signing: key files, and what a keyed endpoint accepts, rejects and counts."""

from __future__ import annotations

import stat
import time
from collections.abc import Callable
from pathlib import Path

import pytest

from protocol.endpoint import (
    AcceptUnsigned,
    Endpoint,
    EndpointCore,
    PeerStats,
    allow_heartbeats_from_others,
)
from protocol.errors import KeyFileError
from protocol.links import Peer, open_link
from protocol.messages import Attitude, CommandLong, Heartbeat, MAVLink, Message
from protocol.signing import load_key, write_key

KEY = bytes(range(32))
OTHER_KEY = bytes(range(100, 132))
GCS_PEER = Peer("udp", "127.0.0.1:50001")
SPY_PEER = Peer("udp", "127.0.0.1:50002")
ROBOT_PEER = Peer("udp", "127.0.0.1:14550")


# -- key files -----------------------------------------------------------------------------


def test_write_key_then_load_key(tmp_path: Path) -> None:
    path = tmp_path / "robot.key"
    write_key(path)
    assert stat.S_IMODE(path.stat().st_mode) == 0o600
    key = load_key(path)
    assert len(key) == 32
    assert path.read_text().strip() == key.hex()
    other = tmp_path / "other.key"
    write_key(other)
    assert load_key(other) != key  # fresh randomness each time


def test_write_key_refuses_to_overwrite(tmp_path: Path) -> None:
    path = tmp_path / "robot.key"
    path.write_text("precious")
    with pytest.raises(KeyFileError, match=rf"^signing key file {path}: already exists"):
        write_key(path)
    assert path.read_text() == "precious"


def test_load_key_accepts_raw_bytes_and_hex(tmp_path: Path) -> None:
    raw = tmp_path / "raw.key"
    raw.write_bytes(KEY)
    raw.chmod(0o600)
    assert load_key(raw) == KEY
    text = tmp_path / "hex.key"
    text.write_text("  " + KEY.hex().upper() + "\n")
    text.chmod(0o400)
    assert load_key(text) == KEY


@pytest.mark.parametrize("mode", [0o644, 0o640, 0o604, 0o620, 0o666])
def test_a_key_others_can_reach_is_refused_as_ssh_does(tmp_path: Path, mode: int) -> None:
    path = tmp_path / "robot.key"
    write_key(path)
    path.chmod(mode)
    with pytest.raises(KeyFileError) as info:
        load_key(path)
    assert str(info.value) == (
        f"signing key file {path}: permissions {mode:04o} are too open: a signing key"
        f" must be accessible by its owner only (chmod 600 {path})"
    )


@pytest.mark.parametrize(
    ("content", "what"),
    [
        (b"", "found 0 bytes"),
        (b"abc", "found 3 bytes"),
        (bytes(33), "found 33 bytes"),
        (b"zz" * 32, "that are not hex"),
        (KEY.hex().encode()[:-1], "found 63 bytes"),
    ],
)
def test_load_key_rejects_wrong_sizes(tmp_path: Path, content: bytes, what: str) -> None:
    path = tmp_path / "bad.key"
    path.write_bytes(content)
    with pytest.raises(KeyFileError) as info:
        load_key(path)
    message = str(info.value)
    assert message.startswith(f"signing key file {path}: expected 32 raw bytes or 64 hex")
    assert what in message


def test_load_key_missing_or_a_directory(tmp_path: Path) -> None:
    with pytest.raises(KeyFileError, match=r": no such file$"):
        load_key(tmp_path / "absent.key")
    with pytest.raises(KeyFileError, match=r": is a directory$"):
        load_key(tmp_path)


# -- what a keyed endpoint accepts ---------------------------------------------------------


class Keyed:
    """The sans-I/O core fed bytes directly, told the time by a wall clock of the test's
    (as the link-bound endpoint is by its own)."""

    def __init__(
        self,
        system_id: int,
        component_id: int,
        key: bytes | None,
        *,
        wall_clock: Callable[[], float] = time.time,
        accept_unsigned: AcceptUnsigned | None = None,
    ):
        self.wall_clock = wall_clock
        self.core = EndpointCore(
            system_id, component_id, key, accept_unsigned=accept_unsigned, wall=wall_clock()
        )

    def pack(self, msg: Message) -> bytes:
        return self.core.pack(msg, self.wall_clock())

    def feed(self, peer: Peer, data: bytes) -> list[Message]:
        return self.core.receive(peer, data, 0.0)

    def stats(self) -> dict[Peer, PeerStats]:
        return self.core.stats()


def sender(key: bytes | None, system_id: int = 255) -> Keyed:
    return Keyed(system_id, 190, key)


def command() -> Message:
    return CommandLong(1, 1, 44100, 0, 0, 0, 0, 0, 0, 0, 0)


def heartbeat() -> Message:
    return Heartbeat(6, 8, 0, 0, 4, 3)


def test_signed_frames_are_accepted() -> None:
    robot = Keyed(1, 1, KEY)
    gcs = sender(KEY)
    frames = [gcs.pack(command()) for _ in range(5)]
    got = robot.feed(GCS_PEER, b"".join(frames))
    assert len(got) == 5 and all(m.get_signed() for m in got)
    stats = robot.stats()[GCS_PEER]
    assert stats.frames_ok == 5 and stats.signing_rejects == 0


def test_unsigned_and_wrong_key_frames_are_rejected_and_counted() -> None:
    robot = Keyed(1, 1, KEY)
    plain = sender(None)
    forger = sender(OTHER_KEY)
    assert robot.feed(GCS_PEER, plain.pack(command()) + plain.pack(command())) == []
    assert robot.feed(GCS_PEER, forger.pack(command())) == []
    stats = robot.stats()[GCS_PEER]
    assert (stats.unsigned_rejects, stats.bad_signatures, stats.replays) == (2, 1, 0)
    assert stats.signing_rejects == 3 and stats.frames_ok == 0
    assert stats.bad_crc == 0  # refused for signing, not for corruption


def test_replays_are_rejected_on_the_same_peer_and_from_another() -> None:
    robot = Keyed(1, 1, KEY)
    gcs = sender(KEY)
    first, second = gcs.pack(command()), gcs.pack(command())
    assert len(robot.feed(GCS_PEER, first + second)) == 2
    assert robot.feed(GCS_PEER, first) == []  # replayed on the same stream
    # From another address the frame opens a "new stream" (pymavlink alone accepts it).
    assert robot.feed(SPY_PEER, second) == []
    assert robot.stats()[GCS_PEER].replays == 1
    assert robot.stats()[SPY_PEER].replays == 1
    assert len(robot.feed(GCS_PEER, gcs.pack(command()))) == 1  # the real sender goes on


def test_a_frame_older_than_a_minute_is_rejected() -> None:
    now = [1_800_000_000.0 - 120.0]
    robot = Keyed(1, 1, KEY, wall_clock=lambda: now[0])  # started 2 minutes ago
    now[0] += 120.0
    robot.pack(heartbeat())  # it keeps its time as it sends
    old = Keyed(255, 190, KEY, wall_clock=lambda: now[0] - 61.0)
    recent = Keyed(254, 190, KEY, wall_clock=lambda: now[0] - 30.0)
    assert robot.feed(GCS_PEER, old.pack(command())) == []
    assert robot.stats()[GCS_PEER].replays == 1
    assert len(robot.feed(SPY_PEER, recent.pack(command()))) == 1


def test_nothing_sent_before_a_restart_is_accepted_after_it() -> None:
    """The robot restarts: a frame captured from the ground station a second before, well
    within MAVLink's minute, is refused; the ground station's next frame is accepted."""
    now = [1_800_000_000.0]
    gcs = Keyed(255, 190, KEY, wall_clock=lambda: now[0])
    before = Keyed(1, 1, KEY, wall_clock=lambda: now[0])
    captured = gcs.pack(command())
    assert len(before.feed(GCS_PEER, captured)) == 1
    now[0] += 1.0
    after = Keyed(1, 1, KEY, wall_clock=lambda: now[0])  # the restarted robot
    assert after.feed(GCS_PEER, captured) == []
    assert after.feed(SPY_PEER, captured) == []  # nor from anywhere else
    assert after.stats()[GCS_PEER].replays == after.stats()[SPY_PEER].replays == 1
    now[0] += 0.01
    assert len(after.feed(GCS_PEER, gcs.pack(command()))) == 1


def test_a_restarted_sender_is_newer_than_before() -> None:
    """The ground station restarts (same system and component): its frames are newer than
    the ones the robot last accepted from it, even after it had taken up the robot's
    faster clock, once it has heard the robot again."""
    now = [1_800_000_000.0]
    robot = Keyed(1, 1, KEY, wall_clock=lambda: now[0] + 20.0)  # 20 s ahead
    first = Keyed(255, 190, KEY, wall_clock=lambda: now[0])
    first.feed(ROBOT_PEER, robot.pack(heartbeat()))  # takes up the robot's time
    assert len(robot.feed(GCS_PEER, first.pack(command()))) == 1
    now[0] += 1.0
    second = Keyed(255, 190, KEY, wall_clock=lambda: now[0])  # restarted
    assert robot.feed(GCS_PEER, second.pack(command())) == []  # 19 s behind its last frame
    assert len(second.feed(ROBOT_PEER, robot.pack(heartbeat()))) == 1
    assert len(robot.feed(GCS_PEER, second.pack(command()))) == 1


def test_a_forged_future_timestamp_does_not_lock_out_the_real_sender() -> None:
    now = [1_800_000_000.0]
    robot = Keyed(1, 1, KEY, wall_clock=lambda: now[0])
    gcs = Keyed(255, 190, KEY, wall_clock=lambda: now[0])
    forger = Keyed(255, 190, OTHER_KEY, wall_clock=lambda: now[0] + 86400.0)
    assert len(robot.feed(GCS_PEER, gcs.pack(command()))) == 1
    assert robot.feed(GCS_PEER, forger.pack(command())) == []
    assert len(robot.feed(GCS_PEER, gcs.pack(command()))) == 1


def test_pymavlink_alone_is_locked_out_by_a_forged_future_timestamp() -> None:
    """Why the endpoint checks signatures itself (pymavlink 2.4.50 behaviour)."""
    mine, forged = MAVLink(None, 255, 190), MAVLink(None, 255, 190)
    for mav, key, stamp in ((mine, KEY, 1000), (forged, OTHER_KEY, 10**12)):
        mav.signing.secret_key, mav.signing.sign_outgoing = key, True
        mav.signing.timestamp = stamp
    receiver = MAVLink(None, 1, 1)
    receiver.robust_parsing = True
    receiver.signing.secret_key = KEY
    assert isinstance(receiver.parse_buffer(heartbeat().pack(mine))[0], Heartbeat)
    receiver.parse_buffer(heartbeat().pack(forged))
    after = receiver.parse_buffer(heartbeat().pack(mine))[0]
    assert not isinstance(after, Heartbeat)  # the genuine frame is now refused


def test_a_frame_cut_in_its_signature_does_not_take_the_next_one() -> None:
    """Cut 5 bytes into its signature, a frame's checksum still holds, and the next
    frame's first bytes would make up the rest of it: the next frame is kept whole."""
    robot = Keyed(1, 1, KEY)
    gcs = sender(KEY)
    cut, good = gcs.pack(command())[:-8], gcs.pack(command())
    got = robot.feed(GCS_PEER, cut + good)
    assert [bytes(m.get_msgbuf()) for m in got] == [good]
    stats = robot.stats()[GCS_PEER]
    assert (stats.bad_crc, stats.bad_signatures) == (1, 0)  # counted as damage, not forgery


def test_heartbeats_of_other_systems_pass_the_callback() -> None:
    robot = Keyed(1, 1, KEY, accept_unsigned=allow_heartbeats_from_others(1))
    plain_gcs = sender(None, system_id=255)
    impostor = sender(None, system_id=1)  # claims to be the robot itself
    got = robot.feed(GCS_PEER, plain_gcs.pack(heartbeat()) + plain_gcs.pack(command()))
    assert [type(m) for m in got] == [Heartbeat]
    assert robot.feed(SPY_PEER, impostor.pack(heartbeat())) == []
    assert robot.stats()[GCS_PEER].unsigned_rejects == 1
    assert robot.stats()[SPY_PEER].unsigned_rejects == 1


def test_without_a_key_signed_frames_are_accepted_unverified() -> None:
    gcs_without_key = Keyed(255, 190, None)
    robot = sender(KEY, system_id=1)
    got = gcs_without_key.feed(GCS_PEER, robot.pack(Attitude(1, 0, 0, 0, 0, 0, 0)))
    assert len(got) == 1 and not got[0].get_signed()


def test_signed_link_end_to_end_over_udp() -> None:
    with open_link("udpin:127.0.0.1:0") as link:
        robot = Endpoint(link, 1, 1, KEY, accept_unsigned=allow_heartbeats_from_others(1))
        target = "udpout:127.0.0.1:" + link.url.rpartition(":")[2]
        with open_link(target) as signed_link, open_link(target) as plain_link:
            signed, plain = Endpoint(signed_link, 255, 190, KEY), Endpoint(plain_link, 254, 190)
            signed.send(command())
            plain.send(command())
            plain.send(heartbeat())
            got: list[tuple[Peer, Message]] = []
            for _ in range(200):
                got.extend(robot.poll(0.01))
                if len(got) == 2:
                    break
            assert sorted((m.get_srcSystem(), type(m).__name__) for _, m in got) == [
                (254, Heartbeat.__name__),
                (255, CommandLong.__name__),
            ]
            robot.send(Attitude(7, 0, 0, 0, 0, 0, 0))  # to both; only the keyed one accepts
            for _ in range(200):
                answer = signed.poll(0.01)
                if answer:
                    break
            assert answer and answer[0][1].get_signed()
            assert all(s.signing_rejects == 0 for s in signed.stats().values())
