"""A MAVSDK 4.1 user's log download, run in the tool environment.

``python mavsdk_log_session.py udpout://127.0.0.1:PORT FILE`` lists the robot's logs with
the log_files plugin and downloads the newest into FILE, printing one JSON object per
step on stdout. MAVSDK is the only import besides the standard library.
"""

from __future__ import annotations

import asyncio
import json
import sys
from typing import Any

from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
from mavsdk.asyncio.plugins.log_files import LogFilesAsync


def emit(step: str, **data: Any) -> None:
    print(json.dumps({"step": step, **data}), flush=True)


async def session(url: str, path: str) -> None:
    config = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
    async with Mavsdk(config) as sdk:
        await sdk.add_any_connection(url)
        system = await sdk.first_autopilot(timeout_s=30.0)
        if system is None:
            emit("connect", ok=False)
            return
        emit("connect", ok=True)
        logs = LogFilesAsync(system)
        entries = await logs.get_entries()
        emit("entries", entries=[{"id": e.id, "size": e.size_bytes} for e in entries])
        newest = entries[-1]
        progress = 0.0
        async for item in logs.download_log_file(newest, path):
            # MAVSDK 4.1 yields (result, ProgressData) pairs.
            parts = item if isinstance(item, tuple) else (item,)
            for part in parts:
                if hasattr(part, "progress"):
                    progress = float(part.progress)
        emit("download", id=newest.id, progress=progress)


def main() -> int:
    asyncio.run(asyncio.wait_for(session(sys.argv[1], sys.argv[2]), 240))
    return 0


if __name__ == "__main__":
    sys.exit(main())
