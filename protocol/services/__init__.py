"""Sans-I/O MAVLink services shared by the robot and the ground station.

Every service is a plain object: it is given a ``send(msg, peer)`` callable (peer None
means every peer), is fed decoded messages with ``on_message(peer, msg, now)``, and does
its timed work in ``tick(now)``. It is told the time (clock seconds) by whoever drives
it, and reads no clock itself: a client's operations start at the ``now`` they are given
too. No sockets, no threads: the robot's loop, the ground station's receive thread and
the tests drive the same code. A command handler is given the peer the command came
from, so that what it sends goes to the requester, as the COMMAND_ACK does.

- :class:`HeartbeatService` (``heartbeat.py``): our HEARTBEAT at 1 Hz; remote systems'
  link up/down.
- :class:`CommandServer` / :class:`CommandClient` (``command_server.py``,
  ``command_client.py``): COMMAND_LONG answered by COMMAND_ACK, with retries
  (``confirmation`` incremented) that never run a handler twice.
- :class:`ParamServer` / :class:`ParamClient` (``param_server.py``, ``param_client.py``):
  the parameter protocol with paced listing, re-requests of what was missed, and
  verified sets.
- :class:`MissionServer` / :class:`MissionClient` (``mission_server.py``,
  ``mission_client.py``): the mission protocol (missions and fences uploaded, read back,
  cleared; the current item), with the receiver's re-requests; ``mission_items.py``:
  :class:`MissionItem`, an item as MISSION_ITEM_INT carries it.
- :class:`LogServer` / :class:`LogListOp`, :class:`LogDownloadOp` (``log_server.py``,
  ``log_client.py``): MAVLink's log protocol as ArduPilot serves it, and its client's
  list and resumable download with gaps asked for again.
- ``statustext.py``: STATUSTEXT chunking and reassembly; ``fields.py``: names and float32
  values as MAVLink fields carry them; ``common.py``: the ``send`` type and addressing.

Conventions of this project, beyond MAVLink's:

- A refusal's reason travels as STATUSTEXT, sent just before the COMMAND_ACK or
  PARAM_VALUE it explains, to the requester only. For commands, the STATUSTEXT's ``id``
  is repeated in COMMAND_ACK.result_param2, so the client knows which text is the reason
  (reasons longer than 50 characters are sent as chunks of that id).
- A PARAM_SET of an unknown name gets no PARAM_VALUE, only the STATUSTEXT, as ArduPilot
  and PX4 do: a PARAM_VALUE with the unknown name (and NaN) would make QGroundControl and
  MAVProxy add a parameter that does not exist. A refused set of a known name gets the
  unchanged value back, to the requester; an accepted one is broadcast, so every ground
  station sees the change. Every value is sent as MAV_PARAM_TYPE_REAL32, which every
  ground station shows correctly (integer parameters hold whole numbers).
- STATUSTEXTs are one message of id 0 when they fit in 50 characters, else chunks of an
  id from the system's :class:`StatustextIds` (:func:`statustext_messages` chooses).
- The dialect's own commands carry an instance number in param7, which none of them
  uses: a new one for each command, the same for its resends. The robot's test for a
  resend (same sender, command and bitwise parameters) then tells a new ``turn 10`` from
  a resend of the last one; without it (a client that leaves param7 at 0) a new command
  identical to the previous one, whose first try is lost, is answered as a resend.
- A ground station's client gives up on a command, a read or a set at a deadline (6 s;
  30 s for the whole list), resending every 0.25 s until then, rather than after a
  count of tries: on a lossy link the count is what fails.
- A COMMAND_ACK of UNSUPPORTED comes without STATUSTEXT: ground stations probe commands
  at connect time, and the result says it all.
- The parameter client verifies values, not texts. A set succeeds when a PARAM_VALUE of
  the name carries the float32 of the requested value, a get when a PARAM_VALUE of the
  name arrives, whatever STATUSTEXTs came (the robot may broadcast a NOTICE such as
  "LOOP_RATE: takes effect at restart" with an accepted set). A STATUSTEXT from the
  target that names the parameter, has severity WARNING or more serious, and arrives
  after the request went out is the refusal reason only if the echo carries another
  value (a refused set) or no PARAM_VALUE follows it within :data:`REASON_WAIT` s (an
  unknown name).
"""

from __future__ import annotations

from protocol.services.command_client import CommandClient, CommandOp, CommandOutcome
from protocol.services.command_server import CommandHandler, CommandServer
from protocol.services.common import Send
from protocol.services.fields import decode_name, encode_name, float32, same_float32
from protocol.services.heartbeat import MAVLINK_VERSION, HeartbeatService, OwnStatus, Remote
from protocol.services.log_client import LogDownloadOp, LogListOp, LogTransferError
from protocol.services.log_server import LogInfo, LogServer, LogStore, NoLogs
from protocol.services.mission_client import (
    MissionClearOp,
    MissionClient,
    MissionDownloadOp,
    MissionList,
    MissionOp,
    MissionSetCurrentOp,
    MissionUploadOp,
)
from protocol.services.mission_items import MissionItem, plan_id
from protocol.services.mission_server import MissionRefused, MissionServer
from protocol.services.param_client import (
    REASON_WAIT,
    ParamClient,
    ParamGetOp,
    ParamListOp,
    ParamOp,
    ParamSetOp,
)
from protocol.services.param_server import ParamServer, param_value_message
from protocol.services.statustext import (
    STATUSTEXT_LEN,
    StatustextAssembler,
    StatustextIds,
    statustext_messages,
)

__all__ = [
    "MAVLINK_VERSION",
    "REASON_WAIT",
    "STATUSTEXT_LEN",
    "CommandClient",
    "CommandHandler",
    "CommandOp",
    "CommandOutcome",
    "CommandServer",
    "HeartbeatService",
    "LogDownloadOp",
    "LogInfo",
    "LogListOp",
    "LogServer",
    "LogStore",
    "LogTransferError",
    "MissionClearOp",
    "MissionClient",
    "MissionDownloadOp",
    "MissionItem",
    "MissionList",
    "MissionOp",
    "MissionRefused",
    "MissionServer",
    "MissionSetCurrentOp",
    "MissionUploadOp",
    "NoLogs",
    "OwnStatus",
    "ParamClient",
    "ParamGetOp",
    "ParamListOp",
    "ParamOp",
    "ParamServer",
    "ParamSetOp",
    "Remote",
    "Send",
    "StatustextAssembler",
    "StatustextIds",
    "decode_name",
    "encode_name",
    "float32",
    "param_value_message",
    "plan_id",
    "same_float32",
    "statustext_messages",
]
